"""Digital segments of 2^k pixels along each span, shared by the paper's combined methods.

A span of ``len`` pixels starting at ``x_0`` is cut from its left end into segments of
``2^k`` pixels; segment ``j`` has end points at offsets ``j·2^k`` and ``(j+1)·2^k``.
A covered pixel at offset ``o`` lies at ``v = o mod 2^k`` inside its segment. End points
are shaded exactly; the inside is reconstructed by each method.

The last segment usually runs past the span's end. Two treatments (``end``):

* ``"extrapolate"`` (the paper's): the segment keeps length 2^k; its right end point is
  the triangle's normal function evaluated at ``x_0 + (j+1)·2^k``, a pixel the triangle
  may not cover (``N_l + ΔN·2^k``).
* ``"clamp"``: the right end point is the span's last pixel, and the segment is shorter.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from ..gbuffer import GBuffer, triangle_at_pixel
from ..spans import Spans

ENDS = ("extrapolate", "clamp")


def check_k(k: object, width: int) -> int:
    """``k`` must be an integer with ``0 <= k`` and ``2^k <= width``."""
    k_max = width.bit_length() - 1
    if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= k_max:
        raise ValueError(f"k must be an integer in [0, {k_max}] for an image {width} pixels wide "
                         f"(segments of 2^k pixels), got {k!r}")
    return k


def check_end(end: object) -> str:
    if end not in ENDS:
        raise ValueError(f"end {end!r} is unknown; allowed: {', '.join(ENDS)}")
    return end  # type: ignore[return-value]


@dataclass
class SegmentLayout:
    """Where every covered pixel sits in its segment, and which points are shaded exactly.

    Attributes:
        k: Segment size exponent.
        v: Offset of each pixel inside its segment, ``0 <= v < 2^k``.
        left: Flat index of the pixel's left end point.
        right_in_span: The right end point is a pixel of the span (else it is the span's tail).
        length: Segment length the pixel interpolates over (``2^k``, or shorter if clamped).
        end_pixels: Flat indices of all in-span end points (``v == 0``).
        tail_spans: Spans whose last segment needs an extra end point (its "tail").
        tail_n, tail_p, tail_v: Normal (unit), position and view vector at each tail
            (``None`` when no span needs a tail).
    """

    k: int
    v: mi.UInt32
    left: mi.UInt32
    right_in_span: mi.Bool
    length: mi.UInt32
    end_pixels: mi.UInt32
    tail_spans: mi.UInt32
    tail_n: mi.Vector3f | None
    tail_p: mi.Point3f | None
    tail_v: mi.Vector3f | None

    @property
    def has_tails(self) -> bool:
        return self.tail_n is not None

    @property
    def exact_evals(self) -> int:
        return dr.width(self.end_pixels) + dr.width(self.tail_spans)


def segment_layout(gb: GBuffer, spans: Spans, k: int, end: str) -> SegmentLayout:
    """Cut every span of ``gb`` into segments of ``2^k`` pixels (see the module docstring)."""
    size = 1 << k
    idx = dr.arange(mi.UInt32, gb.pixels)
    offset = spans.pixel_offset
    v = offset & (size - 1)
    span_len = dr.gather(mi.UInt32, spans.length, spans.pixel_span, gb.valid)
    seg_start = offset - v
    right_in_span = seg_start + size <= span_len - 1
    length = mi.UInt32(size)
    if end == "clamp":
        length = dr.select(right_in_span, size, dr.maximum(span_len - 1 - seg_start, 1))

    last = spans.length - 1
    tail_spans = dr.compress((last & (size - 1)) != 0)
    tail_start = dr.gather(mi.UInt32, spans.start, tail_spans)
    tail_last = dr.gather(mi.UInt32, last, tail_spans)
    if dr.width(tail_spans) == 0:  # Dr.Jit cannot broadcast a literal to an empty array
        tail_n = tail_p = tail_v = None
    elif end == "clamp":
        pixel = tail_start + tail_last
        tail_n = dr.gather(mi.Vector3f, gb.n_shading, pixel)
        tail_p = dr.gather(mi.Point3f, gb.p, pixel)
        tail_v = dr.gather(mi.Vector3f, gb.v, pixel)
    else:
        x = tail_start % gb.width + ((tail_last >> k) << k) + size
        prim = dr.gather(mi.UInt32, gb.prim_id, tail_start)
        tail_p, tail_v, n = triangle_at_pixel(gb, prim, x, tail_start // gb.width)
        tail_n = dr.normalize(n)
    layout = SegmentLayout(
        k=k, v=v, left=idx - v, right_in_span=right_in_span, length=length,
        end_pixels=dr.compress(gb.valid & (v == 0)), tail_spans=tail_spans,
        tail_n=tail_n, tail_p=tail_p, tail_v=tail_v,
    )
    dr.eval(layout.v, layout.left, layout.right_in_span, layout.length, layout.end_pixels, tail_n, tail_p, tail_v)
    return layout


def end_geometry(gb: GBuffer, layout: SegmentLayout) -> tuple[mi.Vector3f, mi.Point3f, mi.Vector3f]:
    """Unit normal, position and **V** at the in-span end points."""
    i = layout.end_pixels
    return (dr.gather(mi.Vector3f, gb.n_shading, i), dr.gather(mi.Point3f, gb.p, i),
            dr.gather(mi.Vector3f, gb.v, i))


def scatter_to_pixels(values, pixels: mi.UInt32, size: int):
    """A per-pixel buffer holding ``values`` at ``pixels`` (zero elsewhere)."""
    out = dr.zeros(type(values), size)
    dr.scatter(out, values, pixels)
    return out


def end_values(layout: SegmentLayout, spans: Spans, at_pixels, at_tails, valid: mi.Bool):
    """The values at each pixel's left and right end points.

    Args:
        at_pixels: A per-pixel buffer filled at the in-span end points.
        at_tails: Values at the tails, one per entry of ``layout.tail_spans``, or ``None``
            when there are no tails.
    """
    size = 1 << layout.k
    tp = type(at_pixels)
    left = dr.gather(tp, at_pixels, layout.left, valid)
    right = dr.gather(tp, at_pixels, layout.left + size, valid & layout.right_in_span)
    if at_tails is not None:
        tails = scatter_to_pixels(at_tails, layout.tail_spans, spans.count)
        right = dr.select(layout.right_in_span, right,
                          dr.gather(tp, tails, spans.pixel_span, valid & ~layout.right_in_span))
    return left, right
