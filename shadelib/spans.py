"""Scanline spans of a G-buffer: per image row, the maximal runs of covered pixels that
show the same triangle (the visible part of the triangle's scanline span).

Found without loops over pixels: a pixel starts a span when its left neighbour is
uncovered, in another row, or shows another triangle; a running count of the start flags
numbers the spans, and compressing the start and end flags lists them in order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import drjit as dr
import mitsuba as mi
import numpy as np

from .gbuffer import GBuffer


@dataclass
class Spans:
    """Span list plus the per-pixel view of it.

    Attributes:
        start: Flat pixel index of each span's left end.
        length: Number of pixels in each span (>= 1).
        pixel_span: Span index of every pixel (0 for uncovered pixels; mask with ``valid``).
        pixel_offset: Offset ``x − x_start`` of every covered pixel within its span.
        layouts: Segment layouts derived from the spans, cached by the methods that use
            them (geometry, like the spans themselves: independent of lights and material).
    """

    start: mi.UInt32
    length: mi.UInt32
    pixel_span: mi.UInt32
    pixel_offset: mi.UInt32
    layouts: dict[Any, Any] = field(default_factory=dict, repr=False)

    @property
    def count(self) -> int:
        return dr.width(self.start)

    def lengths(self) -> np.ndarray:
        return np.array(self.length)


def find_spans(gb: GBuffer) -> Spans:
    """The spans of ``gb``, per row, left to right, top row first."""
    idx = dr.arange(mi.UInt32, gb.pixels)
    x = idx % gb.width
    has_left = gb.valid & (x > 0)
    has_right = gb.valid & (x + 1 < gb.width)
    left_same = dr.gather(mi.Bool, gb.valid, idx - 1, has_left) & (
        dr.gather(mi.UInt32, gb.prim_id, idx - 1, has_left) == gb.prim_id)
    right_same = dr.gather(mi.Bool, gb.valid, idx + 1, has_right) & (
        dr.gather(mi.UInt32, gb.prim_id, idx + 1, has_right) == gb.prim_id)
    is_start = gb.valid & ~(has_left & left_same)
    is_end = gb.valid & ~(has_right & right_same)
    start = dr.compress(is_start)
    end = dr.compress(is_end)
    span = dr.cumsum(mi.UInt32(is_start)) - 1
    span = dr.select(gb.valid, span, 0)
    offset = dr.select(gb.valid, idx - dr.gather(mi.UInt32, start, span, gb.valid), 0)
    spans = Spans(start=start, length=end - start + 1, pixel_span=span, pixel_offset=offset)
    dr.eval(spans.start, spans.length, spans.pixel_span, spans.pixel_offset)
    return spans
