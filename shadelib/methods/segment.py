"""The paper's combined method A: segments of 2^k pixels with linear interpolation.

End points of every segment are shaded exactly (Phong); a pixel at offset v inside a
segment of length 2^k takes

    I_v = I_l + (I_r − I_l) · v / 2^k

(a shift instead of a division in the paper). ``k = 0`` is per-pixel Phong; ``k = 1``
puts the mean of the two ends at each segment's midpoint.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from ..gbuffer import GBuffer
from ..scene import Light, Material
from ..shading import shade
from ..spans import Spans
from .layout import check_end, check_k, end_geometry, end_values, scatter_to_pixels, segment_layout
from .registry import ShadingResult, register_method


def segment(gb: GBuffer, spans: Spans, *, lights: tuple[Light, ...], material: Material, component: str,
            k: int = 2, end: str = "extrapolate") -> ShadingResult:
    """Segments of 2^k pixels, exact at the end points, linear intensity inside."""
    layout = segment_layout(gb, spans, check_k(k, gb.width), check_end(end))
    n, p, v = end_geometry(gb, layout)
    at_pixels = scatter_to_pixels(shade(n, p, v, lights, material, component), layout.end_pixels, gb.pixels)
    at_tails = (shade(layout.tail_n, layout.tail_p, layout.tail_v, lights, material, component)
                if layout.has_tails else None)
    left, right = end_values(layout, spans, at_pixels, at_tails, gb.valid)
    t = mi.Float(layout.v) / mi.Float(layout.length)
    colour = dr.fma(right - left, t, left)
    return ShadingResult(dr.select(gb.valid, colour, 0.0), layout.exact_evals, gb.covered)


register_method("segment", segment, params=("k", "end"))
