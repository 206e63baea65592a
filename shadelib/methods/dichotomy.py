"""The paper's combined method B: recursive bisection (dichotomy) of segments of 2^k pixels.

End points are shaded exactly. Halving a segment whose unit end normals ``N_a, N_b``
satisfy ``z = 2 N_a·N_b`` gives the midpoint normal

    N_mid = (N_a + N_b) · f(z),      f(z) ≈ 1 / sqrt(2 + z),

and since diffuse ``N·L`` and specular ``s = N·H`` are linear in N, the scalars bisect
the same way: ``s_mid = (s_a + s_b) · f(z)``. After each halving the two ends are half as
far apart and ``z' = (2 + z) · f(z)`` (``= sqrt(2 + z)`` when f is exact), shared by all
sub-segments of a level, so no per-pixel normal or square root is needed. A pixel at
offset v is reached after at most k halvings; it then takes

    I = k_a + Σ_lights E · ( k_d max(N·L, 0) + k_s [N·L > 0] max(s, 0)^n ).

``f`` is exact, the paper's linear ``−0.07 z + 0.64``, its quadratic
``0.014 z² − 0.119 z + 0.681``, or a user polynomial (coefficients in ascending powers of
z). The scalars are those of each end point with its own **L** and **V**, so where L and V
vary along a segment (point lights, perspective) the bisection mixes them; the
irradiance E of a point light is interpolated linearly.

With ``approx="exact"`` the bisected normals are the normalised sums of the end normals
(slerp at v / 2^k), not Phong's normalised linear blend.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import drjit as dr
import mitsuba as mi

from ..gbuffer import GBuffer
from ..scene import Light, Material
from ..shading import LightTerms, apply_material, light_terms
from ..spans import Spans
from .layout import check_end, check_k, end_geometry, end_values, scatter_to_pixels, segment_layout
from .registry import ShadingResult, register_method

#: Polynomials of the paper for ``1 / sqrt(2 + z)``, coefficients in ascending powers of z.
APPROXIMATIONS: dict[str, tuple[float, ...]] = {
    "linear": (0.64, -0.07),
    "quadratic": (0.681, -0.119, 0.014),
}


def check_approx(approx: object) -> str | tuple[float, ...]:
    """``exact``, a name in :data:`APPROXIMATIONS`, or a sequence of finite coefficients."""
    if isinstance(approx, str):
        if approx == "exact" or approx in APPROXIMATIONS:
            return approx
    elif isinstance(approx, Sequence) and 0 < len(approx) <= 8 and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in approx):
        return tuple(float(c) for c in approx)
    raise ValueError(f"approx {approx!r} is unknown; allowed: exact, {', '.join(APPROXIMATIONS)}, "
                     "or a list of 1 to 8 polynomial coefficients in ascending powers of z")


def inv_sqrt_two_plus_z(z: mi.Float, approx: str | tuple[float, ...]) -> mi.Float:
    """``f(z) ≈ 1 / sqrt(2 + z)``: exact or by a polynomial in z (Horner's rule)."""
    if approx == "exact":
        return dr.rsqrt(2.0 + z)
    coeffs = APPROXIMATIONS.get(approx, approx) if isinstance(approx, str) else approx
    result = mi.Float(dr.opaque(mi.Float, coeffs[-1]))
    for c in reversed(coeffs[:-1]):
        result = dr.fma(result, z, dr.opaque(mi.Float, c))
    return result


def _bisect(v: mi.UInt32, k: int, z: mi.Float, left: list, right: list, approx) -> list:
    """Values at offset ``v`` of a 2^k segment by repeated halving of ``[left, right]``."""
    lo_off = mi.UInt32(0)
    result = list(left)
    lo, hi = list(left), list(right)
    for level in range(k):
        f = inv_sqrt_two_plus_z(z, approx)
        mid = [(a + b) * f for a, b in zip(lo, hi)]
        m = lo_off + (1 << (k - 1 - level))
        hit, upper = v == m, v > m
        result = [dr.select(hit, c, r) for c, r in zip(mid, result)]
        lo = [dr.select(upper, c, a) for c, a in zip(mid, lo)]
        hi = [dr.select(upper, b, c) for c, b in zip(mid, hi)]
        lo_off = dr.select(upper, m, lo_off)
        z = (2.0 + z) * f
    return result


def _pack(n: mi.Vector3f, terms: LightTerms) -> list:
    return [n, *terms.irradiance, *terms.n_dot_l, *terms.n_dot_h]


def dichotomy(gb: GBuffer, spans: Spans, *, lights: tuple[Light, ...], material: Material, component: str,
              k: int = 2, approx: str | Sequence[float] = "linear", end: str = "extrapolate") -> ShadingResult:
    """Segments of 2^k pixels, exact at the end points, recursive bisection inside."""
    k = check_k(k, gb.width)
    approx = check_approx(approx)
    if check_end(end) != "extrapolate":
        raise ValueError("end 'clamp' does not apply to dichotomy: bisection needs segments of exactly 2^k "
                         "pixels; allowed: extrapolate")
    layout = segment_layout(gb, spans, k, end)
    n, p, v = end_geometry(gb, layout)
    at_pixels = [scatter_to_pixels(a, layout.end_pixels, gb.pixels) for a in _pack(n, light_terms(n, p, v, lights))]
    at_tails = (_pack(layout.tail_n, light_terms(layout.tail_n, layout.tail_p, layout.tail_v, lights))
                if layout.has_tails else [None] * len(at_pixels))
    ends = [end_values(layout, spans, a, t, gb.valid) for a, t in zip(at_pixels, at_tails)]
    (n_a, n_b), rest = ends[0], ends[1:]
    count = len(lights)
    e_ends, scalar_ends = rest[:count], rest[count:]
    t = mi.Float(layout.v) * (1.0 / (1 << k))
    irr = [dr.fma(b - a, t, a) for a, b in e_ends]
    scalars = _bisect(layout.v, k, 2.0 * dr.dot(n_a, n_b),
                      [a for a, _ in scalar_ends], [b for _, b in scalar_ends], approx)
    terms = LightTerms(irr, scalars[:count], scalars[count:])
    colour = apply_material(terms, material, component)
    return ShadingResult(dr.select(gb.valid, colour, 0.0), layout.exact_evals, gb.covered)


register_method("dichotomy", dichotomy, params=("k", "approx", "end"))
