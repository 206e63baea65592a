"""LDR-FLIP on Dr.Jit arrays, from its publication.

P. Andersson, J. Nilsson, T. Akenine-Möller, M. Oskarsson, K. Åström and M. D. Fairchild,
"FLIP: A Difference Evaluator for Alternating Images", Proc. ACM Comput. Graph. Interact. Tech.
3(2), article 15, 2020 (https://doi.org/10.1145/3406183), with the paper's erratum (the
achromatic channel is divided by 116, not 100, before feature detection).

Both images (sRGB-encoded, or linear, in [0, 1]) are compared at ``ppd`` pixels per degree of
visual angle, by default flip-evaluator's 0.7 m from a 0.7 m wide, 3840 px wide monitor
(67.02 ppd). The per-pixel error is

    ``FLIP = dE_c ** (1 - dE_f)``

Colour (``dE_c``): linear RGB -> XYZ -> the opponent space YyCxCz
(``Yy = 116 Y/Yn - 16, Cx = 500 (X/Xn - Y/Yn), Cz = 200 (Y/Yn - Z/Zn)``); each channel filtered
with its contrast sensitivity function, in space a sum of Gaussians
``s(x) = sum_i a_i sqrt(pi/b_i) exp(-pi^2 x^2 / b_i)`` (x in degrees; achromatic a = 1,
b = 0.0047; red-green a = 1, b = 0.0053; blue-yellow a = (34.1, 13.5), b = (0.04, 0.025)),
normalised to unit sum over a square of radius ``ceil(3 sqrt(b_max / (2 pi^2)) ppd)`` px;
back to linear RGB, clamped to [0, 1]; CIELab with the Hunt adjustment ``a, b *= 0.01 L``;
the HyAB distance ``|dL| + ||(da, db)||`` raised to ``q_c = 0.7``; that value ``e`` mapped
against ``c_max``, the same distance between Hunt-adjusted green and blue:
``dE_c = p_t e / (p_c c_max)`` below ``p_c c_max``, else
``p_t + (1 - p_t) (e - p_c c_max) / ((1 - p_c) c_max)``, with ``p_c = 0.4, p_t = 0.95``.

Features (``dE_f``), on the unfiltered luminance ``(Yy + 16) / 116``: edges and points are the
magnitudes of the (x, y) responses to the first and second derivatives of a Gaussian of
``sigma = 0.5 w ppd`` px (``w = 0.082`` degrees), radius ``ceil(3 sigma)``, each derivative's
positive and negative weights normalised to sum to +1 and -1;
``dE_f = (max(|edge_R - edge_T|, |point_R - point_T|) / sqrt(2)) ** q_f``, ``q_f = 0.5``.

Every 2-D filter here is a sum of products of 1-D filters, so it runs as a horizontal and a
vertical pass of gathers; image borders repeat the edge pixel (flip-evaluator's handling,
found by comparing with it). Each image takes three kernels (decode, horizontal, vertical pass;
the test image's vertical pass computes the per-pixel error too), the image size an opaque
value so a new size compiles nothing. A reference compared with many test images is filtered
once (:func:`prepare_reference`): half the work of each further map.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np
from numpy.typing import NDArray

from ..backend import require_variant
from .checks import checked_pixels

__all__ = ["DEFAULT_PPD", "Filtered", "flip_map", "flip_values", "pixels_per_degree", "prepare_reference"]


def pixels_per_degree(distance_m: float, resolution_px: float, width_m: float) -> float:
    """Pixels per degree of visual angle at the centre of a monitor ``width_m`` wide with
    ``resolution_px`` pixels across, seen from ``distance_m`` (FLIP's viewing condition)."""
    return distance_m * (resolution_px / width_m) * math.pi / 180.0


#: flip-evaluator's default viewing condition: 0.7 m from a 0.7 m wide 4K monitor.
DEFAULT_PPD = pixels_per_degree(0.7, 3840.0, 0.7)

#: Contrast sensitivity functions (a_i, b_i) per opponent channel (the paper's Table 1).
CSF_ACHROMATIC = ((1.0, 0.0047),)
CSF_RED_GREEN = ((1.0, 0.0053),)
CSF_BLUE_YELLOW = ((34.1, 0.04), (13.5, 0.025))
Q_C, P_C, P_T = 0.7, 0.4, 0.95
W_FEATURE, Q_F = 0.082, 0.5
HUNT = 0.01

#: Linear sRGB -> XYZ from the sRGB primaries and D65 white, its inverse as flip-evaluator
#: rounds it, and the white (the matrix's row sums), as the reference uses them.
RGB_TO_XYZ = np.array([[10135552 / 24577794, 8788810 / 24577794, 4435075 / 24577794],
                       [2613072 / 12288897, 8788810 / 12288897, 887015 / 12288897],
                       [1425312 / 73733382, 8788810 / 73733382, 70074185 / 73733382]])
XYZ_TO_RGB = np.array([[3.241003275, -1.537398934, -0.498615861],
                       [-0.969224334, 1.875930071, 0.041554224],
                       [0.055639423, -0.204011202, 1.057148933]])
WHITE = np.array([0.950428545, 1.0, 1.088900371])


@dataclass(frozen=True)
class Taps:
    """One-sided 1-D filter weights ``w[0..r]`` (``w[-d]`` is ``+w[d]`` or ``-w[d]``)."""

    csf_y: tuple[float, ...]
    csf_rg: tuple[float, ...]
    csf_by: tuple[tuple[float, ...], tuple[float, ...]]
    gauss: tuple[float, ...]
    edge: tuple[float, ...]
    point: tuple[float, ...]


def _csf_taps(terms: tuple[tuple[float, float], ...], ppd: float, radius: int) -> list[tuple[float, ...]]:
    """Per Gaussian term, 1-D weights ``sqrt(A_i / T) g_i`` whose outer products sum to the
    channel's 2-D filter ``sum_i A_i g_i(x) g_i(y) / T`` of unit sum (``T = sum_i A_i S_i^2``)."""
    x = np.arange(radius + 1) / ppd
    gaussians = [(a * math.sqrt(math.pi / b), np.exp(-math.pi**2 * x**2 / b)) for a, b in terms]
    total = sum(amp * (2.0 * g.sum() - g[0]) ** 2 for amp, g in gaussians)
    return [_trimmed(math.sqrt(amp / total) * g) for amp, g in gaussians]


def _trimmed(w: NDArray[np.float64]) -> tuple[float, ...]:
    """One-sided weights without the tail below float32 resolution (``|w[d]| < 2^-24 max |w|``): the
    sharp achromatic and red-green Gaussians (sigma ~ 1 px at 67 ppd) need 6-7 of their 11 taps."""
    kept = np.flatnonzero(np.abs(w) >= 2.0**-24 * np.abs(w).max())
    return tuple(float(v) for v in w[: kept[-1] + 1])


def _normalised(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Two-sided ``w`` with its positive weights scaled to sum to 1 and its negative ones to -1."""
    return np.where(w > 0, w / w[w > 0].sum(), w / -w[w < 0].sum())


@functools.cache
def filter_taps(ppd: float) -> Taps:
    """The CSF and feature filters at ``ppd`` pixels per degree (module docstring)."""
    b_max = max(b for a, b in CSF_ACHROMATIC + CSF_RED_GREEN + CSF_BLUE_YELLOW)
    radius = math.ceil(3.0 * math.sqrt(b_max / (2.0 * math.pi**2)) * ppd)
    sigma = 0.5 * W_FEATURE * ppd
    r_f = math.ceil(3.0 * sigma)
    x = np.arange(-r_f, r_f + 1, dtype=np.float64)
    g = np.exp(-x**2 / (2.0 * sigma**2))
    one_sided = slice(r_f, None)
    by1, by2 = _csf_taps(CSF_BLUE_YELLOW, ppd, radius)
    return Taps(csf_y=_csf_taps(CSF_ACHROMATIC, ppd, radius)[0], csf_rg=_csf_taps(CSF_RED_GREEN, ppd, radius)[0],
                csf_by=(by1, by2), gauss=_trimmed((g / g.sum())[one_sided]),
                edge=_trimmed(_normalised(-x * g)[one_sided]),
                point=_trimmed(_normalised((x**2 / sigma**2 - 1.0) * g)[one_sided]))



#: How a 1-D filter's two sides combine around the centre pixel ``v0``: symmetric
#: (``w[d] (v[d] + v[-d])``), antisymmetric (``w[d] (v[d] - v[-d])``) or symmetric with zero sum
#: (``w[d] (v[d] + v[-d] - 2 v0)``: the centre weight folded in, so a constant gives exactly 0).
EVEN, ODD, ZERO_SUM = "even", "odd", "zero_sum"
#: A 1-D filter applied in a pass: (index of the source plane, one-sided weights, symmetry).
Filter = tuple[int, tuple[float, ...], str]


class _Grid:
    """Flat pixel indices of an image (all, or ``pixels``: flat indices ``y W + x``), its size opaque
    so that every size runs the same kernels."""

    def __init__(self, height: int, width: int, pixels: mi.UInt32 | None = None) -> None:
        self.full = pixels is None
        self.index = dr.arange(mi.Int32, height * width) if self.full else mi.Int32(pixels)
        self.size = (dr.opaque(mi.Int32, width), dr.opaque(mi.Int32, height))
        row = self.index // self.size[0]
        self.coord = (self.index - row * self.size[0], row)

    def neighbour(self, axis: int, d: int) -> mi.UInt32:
        """The pixel ``d`` steps along ``axis`` (0: x, 1: y); beyond the border, the border pixel."""
        coord, size = self.coord[axis], self.size[axis]
        step = dr.clip(coord + d, 0, size - 1) - coord
        return mi.UInt32(self.index + (step if axis == 0 else step * self.size[0]))

    def at(self, plane: mi.Float) -> mi.Float:
        """A whole image's ``plane`` at this grid's pixels."""
        return plane if self.full else dr.gather(mi.Float, plane, mi.UInt32(self.index))


def _filter_pass(grid: _Grid, axis: int, sources: list[mi.Float], filters: list[Filter]) -> list[mi.Float]:
    """Each filter's 1-D correlation of its source plane along ``axis``; the taps' gathers are shared
    between the filters that read one plane (a Python loop over the taps, unrolled into one kernel)."""
    centre = {s: grid.at(sources[s]) for s, _, kind in filters if kind != ODD}
    out = [centre[s] * w[0] if kind == EVEN else mi.Float(0.0) for s, w, kind in filters]
    for d in range(1, max(len(w) for _, w, _ in filters)):
        ahead, behind = grid.neighbour(axis, d), grid.neighbour(axis, -d)
        used = {s for s, w, _ in filters if d < len(w)}
        plus = {s: dr.gather(mi.Float, sources[s], ahead) for s in used}
        minus = {s: dr.gather(mi.Float, sources[s], behind) for s in used}
        for k, (s, w, kind) in enumerate(filters):
            if d >= len(w):
                continue
            pair = plus[s] - minus[s] if kind == ODD else plus[s] + minus[s]
            if kind == ZERO_SUM:
                pair = dr.fma(centre[s], -2.0, pair)
            out[k] = dr.fma(pair, w[d], out[k])
    return out


def _horizontal_filters(taps: Taps) -> list[Filter]:
    """The x pass over an image's planes (Y, Cx, Cz): the CSF terms of Y, Cx and Cz (two), then the
    luminance's Gaussian, edge and point responses."""
    y, cx, cz = range(3)
    return [(y, taps.csf_y, EVEN), (cx, taps.csf_rg, EVEN), (cz, taps.csf_by[0], EVEN), (cz, taps.csf_by[1], EVEN),
            (y, taps.gauss, EVEN), (y, taps.edge, ODD), (y, taps.point, ZERO_SUM)]


def _vertical_filters(taps: Taps) -> list[Filter]:
    """The y pass over an image's seven x-pass planes: the CSF terms, then the edge responses along
    x and y and the point responses along x and y."""
    y, rg, by1, by2, gauss, edge, point = range(7)
    return [(y, taps.csf_y, EVEN), (rg, taps.csf_rg, EVEN), (by1, taps.csf_by[0], EVEN), (by2, taps.csf_by[1], EVEN),
            (edge, taps.gauss, EVEN), (gauss, taps.edge, ODD), (point, taps.gauss, EVEN), (gauss, taps.point, ZERO_SUM)]


def _times(m: NDArray[np.float64], v: list[mi.Float]) -> list[mi.Float]:
    return [float(m[r, 0]) * v[0] + float(m[r, 1]) * v[1] + float(m[r, 2]) * v[2] for r in range(3)]


def _srgb_decode(v: mi.Float) -> mi.Float:
    """IEC 61966-2-1: ``V / 12.92`` up to 0.04045, else ``((V + 0.055) / 1.055) ** 2.4``."""
    return dr.select(v <= 0.04045, v / 12.92, dr.power((v + 0.055) / 1.055, 2.4))


def _opponent(rgb: list[mi.Float]) -> list[mi.Float]:
    """Linear RGB -> (Y/Yn, Cx, Cz); the luminance is kept as ``(Yy + 16) / 116`` (filtering is linear)."""
    x, y, z = _times(RGB_TO_XYZ, rgb)
    x, z = x * float(1.0 / WHITE[0]), z * float(1.0 / WHITE[2])
    return [y, 500.0 * (x - y), 200.0 * (y - z)]


def _linear_rgb(y: mi.Float, cx: mi.Float, cz: mi.Float) -> list[mi.Float]:
    """(Y/Yn, Cx, Cz) -> linear RGB clamped to [0, 1]."""
    xyz = [(y + cx / 500.0) * float(WHITE[0]), y, (y - cz / 200.0) * float(WHITE[2])]
    return [dr.clip(c, 0.0, 1.0) for c in _times(XYZ_TO_RGB, xyz)]


def _hunt_lab(rgb: list[mi.Float]) -> tuple[mi.Float, mi.Float, mi.Float]:
    """Linear RGB -> CIELab (white ``WHITE``), then ``a, b *= 0.01 L`` (the Hunt effect)."""
    delta = 6.0 / 29.0
    f = [dr.select(t > delta**3, dr.cbrt(t), t * (1.0 / (3.0 * delta**2)) + 4.0 / 29.0)
         for t in (c * float(1.0 / w) for c, w in zip(_times(RGB_TO_XYZ, rgb), WHITE))]
    lightness = 116.0 * f[1] - 16.0
    return lightness, HUNT * lightness * 500.0 * (f[0] - f[1]), HUNT * lightness * 200.0 * (f[1] - f[2])


def _hyab(p: tuple[mi.Float, ...], q: tuple[mi.Float, ...]) -> mi.Float:
    return dr.abs(p[0] - q[0]) + dr.hypot(p[1] - q[1], p[2] - q[2])


@functools.cache
def _c_max() -> float:
    """``HyAB(green, blue) ** q_c``, the largest colour difference the mapping normalises by."""
    green, blue = ([mi.Float(v) for v in rgb] for rgb in ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
    return float(dr.power(_hyab(_hunt_lab(green), _hunt_lab(blue)), Q_C)[0])


def _colour_error(p: tuple[mi.Float, ...], q: tuple[mi.Float, ...]) -> mi.Float:
    """``dE_c`` from two Hunt-adjusted Lab colours: HyAB ** q_c mapped against ``c_max``."""
    c_max = _c_max()
    e = dr.power(_hyab(p, q), Q_C)
    return dr.select(e < P_C * c_max, e * (P_T / (P_C * c_max)),
                     P_T + (e - P_C * c_max) * ((1.0 - P_T) / ((1.0 - P_C) * c_max)))


@dataclass(frozen=True)
class Filtered:
    """One image after both filter passes, what the per-pixel error needs of it: its CSF-filtered
    (Y, Cx, Cz) terms and its edge and point responses along x and y (:func:`_vertical_filters`'
    order), for an image of ``shape`` (H, W) seen at ``ppd``, its input ``linear`` or sRGB-encoded."""

    shape: tuple[int, int]
    ppd: float
    linear: bool
    planes: tuple[mi.Float, ...]


def _filtered(image: mi.TensorXf, ppd: float, linear: bool, pixels: mi.UInt32 | None = None) -> Filtered:
    """``image`` (checked) through both passes, the vertical one only at ``pixels`` (flat indices; all
    if None) and left unevaluated (it can join a kernel)."""
    height, width = image.shape[:2]
    grid = _Grid(height, width)
    texel = mi.UInt32(grid.index) * 3
    rgb = [dr.gather(mi.Float, image.array, texel + c) for c in range(3)]
    planes = _opponent(rgb if linear else [_srgb_decode(v) for v in rgb])
    dr.eval(planes)
    taps = filter_taps(ppd)
    horizontal = _filter_pass(grid, 0, planes, _horizontal_filters(taps))
    dr.eval(horizontal)
    at = grid if pixels is None else _Grid(height, width, pixels)
    return Filtered((height, width), ppd, linear, tuple(_filter_pass(at, 1, horizontal, _vertical_filters(taps))))


def _error_map(reference: tuple[mi.Float, ...], test: tuple[mi.Float, ...]) -> mi.Float:
    """The FLIP values of two filtered images' planes (:class:`Filtered`), pixel by pixel."""
    colours, edges, points = [], [], []
    for y, rg, by1, by2, edge_x, edge_y, point_x, point_y in (reference, test):
        colours.append(_hunt_lab(_linear_rgb(y, rg, by1 + by2)))
        edges.append(dr.hypot(edge_x, edge_y))
        points.append(dr.hypot(point_x, point_y))
    feature = dr.maximum(dr.abs(edges[0] - edges[1]), dr.abs(points[0] - points[1]))
    feature_error = dr.power(feature * float(1.0 / math.sqrt(2.0)), Q_F)
    # dE_f < 1 (no pixel has the largest edge response along x and y at once), so a colour error of
    # 0 gives 0 ** (1 - dE_f) = 0, never the undefined 0 ** 0.
    return dr.power(_colour_error(*colours), 1.0 - feature_error)


def _check_ppd(ppd: float) -> float:
    if not (math.isfinite(ppd) and ppd > 0.0):
        raise ValueError(f"ppd must be finite and > 0, got {ppd!r}")
    return float(ppd)


def _as_tensor(name: str, value: NDArray[np.floating] | mi.TensorXf) -> mi.TensorXf:
    """``value`` as a float32 (H, W, 3) tensor with every entry in [0, 1], or a ValueError naming it."""
    array = None if dr.is_tensor_v(value) else np.asarray(value)
    if array is not None and not np.issubdtype(array.dtype, np.floating):
        raise ValueError(f"{name} must be a floating-point array in [0, 1], got dtype {array.dtype}")
    shape = tuple(value.shape if array is None else array.shape)
    if len(shape) != 3 or shape[-1] != 3 or 0 in shape:
        raise ValueError(f"{name} must have shape (H, W, 3) with H, W >= 1, got {shape}")
    if array is None:
        tensor = mi.TensorXf(value)
        in_range = bool(dr.all((tensor.array >= 0.0) & (tensor.array <= 1.0), axis=None))
    else:
        tensor = mi.TensorXf(np.ascontiguousarray(array, dtype=np.float32))
        in_range = bool(np.all((array >= 0.0) & (array <= 1.0)))
    if not in_range:
        raise ValueError(f"{name} must hold finite values in [0, 1] (LDR-FLIP's input), found others")
    return tensor


def prepare_reference(reference_srgb: NDArray[np.floating] | mi.TensorXf, *, ppd: float = DEFAULT_PPD,
                      linear: bool = False) -> Filtered:
    """``reference_srgb`` filtered once, for :func:`flip_map` against many test images (arguments and
    errors as there); it holds eight float planes of the image's size."""
    require_variant()
    ppd = _check_ppd(ppd)
    prepared = _filtered(_as_tensor("reference_srgb", reference_srgb), ppd, linear)
    dr.eval(prepared.planes)
    return prepared


def flip_map(reference_srgb: NDArray[np.floating] | mi.TensorXf | Filtered,
             test_srgb: NDArray[np.floating] | mi.TensorXf, *, ppd: float = DEFAULT_PPD,
             linear: bool = False, pixels: NDArray[np.integer] | None = None) -> NDArray[np.float32]:
    """The LDR-FLIP error of ``test_srgb`` against ``reference_srgb`` per pixel (module docstring).

    Args:
        reference_srgb: (H, W, 3) sRGB-encoded values in [0, 1], NumPy or a Dr.Jit tensor; or
            :func:`prepare_reference`'s of them (at this ``ppd`` and ``linear``).
        test_srgb: The test image, like ``reference_srgb``.
        ppd: Pixels per degree of visual angle; flip-evaluator's default (67.02).
        linear: The inputs are linear RGB in [0, 1], not sRGB-encoded (the decode is skipped).
        pixels: Flat indices ``y W + x`` of the only pixels wanted (:func:`~.checks.checked_pixels`); the
            last filter pass and the error then run there alone.

    Returns:
        (H, W) float32 map in [0, 1], 0 where the images agree; with ``pixels``, its values at
        them, in their order (bit for bit the map's).

    Raises:
        ValueError: Shapes other than (H, W, 3) or differing, non-float arrays, values outside
            [0, 1] or not finite, a ``ppd`` that is not finite and > 0, a prepared reference
            of another ``ppd`` or ``linear``, bad ``pixels``.
    """
    require_variant()
    ppd = _check_ppd(ppd)
    reference = reference_srgb if isinstance(reference_srgb, Filtered) else _as_tensor("reference_srgb",
                                                                                      reference_srgb)
    test = _as_tensor("test_srgb", test_srgb)
    shape = reference.shape if isinstance(reference, Filtered) else tuple(reference.shape[:2])
    if shape != tuple(test.shape[:2]):
        raise ValueError(f"reference_srgb and test_srgb must have one shape, got {shape} and {tuple(test.shape[:2])}")
    if isinstance(reference, Filtered) and (reference.ppd, reference.linear) != (ppd, linear):
        raise ValueError(f"reference_srgb was prepared at ppd={reference.ppd:g}, linear={reference.linear}, "
                         f"not at ppd={ppd:g}, linear={linear}")
    index = None if pixels is None else checked_pixels(pixels, shape)
    if not isinstance(reference, Filtered):
        reference = _filtered(reference, ppd, linear)
        dr.eval(reference.planes)
    values = flip_values(reference, test, index).numpy()
    return values.reshape(shape) if index is None else values


def flip_values(reference: Filtered, test: mi.TensorXf, pixels: mi.UInt32 | None = None) -> mi.Float:
    """:func:`flip_map`'s values (at ``pixels``, else everywhere, row-major) on Dr.Jit, its arguments
    unchecked: for a caller that has checked them once (``test`` an (H, W, 3) tensor in [0, 1]
    of the reference's shape, ``pixels`` indices into it; ppd and linear the reference's)."""
    planes = reference.planes if pixels is None else tuple(dr.gather(mi.Float, p, pixels) for p in reference.planes)
    return _error_map(planes, _filtered(test, reference.ppd, reference.linear, pixels).planes)
