"""The shading model: Lambert diffuse plus Blinn-Phong specular, on Dr.Jit arrays.

For one light of irradiance E at the surface, with unit normal **N**, unit light vector
**L**, unit view vector **V** and half vector ``H = (L + V) / |L + V|``:

    I = k_a + Σ_lights E · ( k_d · max(N·L, 0) + k_s · [N·L > 0] · max(N·H, 0)^n )

E is the light's intensity for a directional light and ``intensity / d²`` for a point
light at distance d. The specular term is dropped where the light is below the surface
(``N·L ≤ 0``), as a physically based renderer does. The model is split in two so that
the dichotomy method can carry the per-light scalars ``N·L`` and ``N·H`` through its
bisection and apply the material afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from .gbuffer import light_vector
from .scene import Light, Material, PointLight

COMPONENTS = ("diffuse", "specular", "both")


@dataclass
class LightTerms:
    """Per-light geometric scalars at a set of points: irradiance E, ``N·L`` and ``N·H``."""

    irradiance: list[mi.Color3f]
    n_dot_l: list[mi.Float]
    n_dot_h: list[mi.Float]


def check_component(component: str) -> str:
    if component not in COMPONENTS:
        raise ValueError(f"component {component!r} is unknown; allowed: {', '.join(COMPONENTS)}")
    return component


def irradiance(p: mi.Point3f, light: Light) -> mi.Color3f:
    """Irradiance from ``light`` at ``p`` on a surface facing it."""
    intensity = dr.opaque(mi.Color3f, light.intensity)
    if isinstance(light, PointLight):
        return intensity * dr.rcp(dr.squared_norm(dr.opaque(mi.Point3f, light.position) - p))
    return intensity


def light_terms(n: mi.Vector3f, p: mi.Point3f, v: mi.Vector3f, lights: tuple[Light, ...]) -> LightTerms:
    """``E``, ``N·L`` and ``N·H`` of every light at points ``p`` with unit normals ``n``."""
    terms = LightTerms([], [], [])
    for light in lights:
        l = light_vector(p, light)
        terms.irradiance.append(irradiance(p, light))
        terms.n_dot_l.append(dr.dot(n, l))
        terms.n_dot_h.append(dr.dot(n, dr.normalize(l + v)))
    return terms


def apply_material(terms: LightTerms, material: Material, component: str) -> mi.Color3f:
    """The colour ``k_a + Σ E (k_d max(N·L,0) + k_s [N·L>0] max(N·H,0)^n)``."""
    # Opaque scalars: a sweep over n, k_d or k_s reuses one compiled kernel.
    colour = dr.opaque(mi.Color3f, material.ka)
    kd = dr.opaque(mi.Color3f, material.kd)
    ks = dr.opaque(mi.Color3f, material.ks)
    exponent = dr.opaque(mi.Float, material.n)
    for e, nl, nh in zip(terms.irradiance, terms.n_dot_l, terms.n_dot_h):
        term = mi.Color3f(0.0)
        if component != "specular":
            term += kd * dr.maximum(nl, 0.0)
        if component != "diffuse":
            term += ks * dr.select(nl > 0.0, dr.power(dr.maximum(nh, 0.0), exponent), 0.0)
        colour = dr.fma(e, term, colour)
    return colour


def shade(n: mi.Vector3f, p: mi.Point3f, v: mi.Vector3f, lights: tuple[Light, ...],
          material: Material, component: str = "both") -> mi.Color3f:
    """Exact shading of points ``p`` with unit normals ``n`` seen along ``v``."""
    return apply_material(light_terms(n, p, v, lights), material, component)
