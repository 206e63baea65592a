"""Digital segments of 2^k pixels along each span, shared by the paper's combined methods.

A span of ``len`` pixels starting at ``x_0`` is cut from its left end into segments of
``2^k`` pixels; segment ``j`` owns the pixels at offsets ``j·2^k … j·2^k + 2^k − 1``
(clipped to the span) and has its end points at offsets ``j·2^k`` and ``(j+1)·2^k``. A
pixel at offset ``v`` inside its segment is reconstructed from the two end points, which
are shaded exactly. The right end of a segment is the left end of the next one, so each
end point is shaded once.

The last segment usually runs past the span's end. Two treatments (``end``):

* ``"extrapolate"`` (the paper's): the segment keeps length 2^k; its right end point is
  the triangle's normal function evaluated at ``x_0 + (j+1)·2^k``, a pixel the triangle
  may not cover (``N_l + ΔN·2^k``).
* ``"clamp"``: the right end point is the span's last pixel, and the segment is shorter.

The layout is geometry: it depends on the G-buffer and k only, like the spans, so it is
computed once and cached; methods time only the shading that uses it.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from ..gbuffer import GBuffer, triangle_at_pixel
from ..spans import Spans

ENDS = ("extrapolate", "clamp")
NO_SEGMENT = 0xFFFFFFFF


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
    """The segments of every span, and the end points to shade exactly.

    End points are numbered: ``0 … S−1`` are the segments' left ends (pixels of the
    G-buffer), ``S … S+T−1`` the tails: right ends of last segments that lie beyond the
    span (``extrapolate``) or at its last pixel (``clamp``).

    Attributes:
        k: Segment size exponent.
        end: Treatment of the last segment of a span.
        left_px: Flat pixel index of each segment's left end (``S`` entries).
        count: Pixels each segment owns, ``1 … 2^k``.
        right: End-point index of each segment's right end.
        inv_length: ``1 / length`` of the interval each segment interpolates over.
        tail_n, tail_p, tail_v: Unit normal, position and **V** at each tail, or ``None``.
        pixel_segment: Segment of every pixel (:data:`NO_SEGMENT` where uncovered).
    """

    k: int
    end: str
    left_px: mi.UInt32
    count: mi.UInt32
    right: mi.UInt32
    inv_length: mi.Float
    tail_n: mi.Vector3f | None
    tail_p: mi.Point3f | None
    tail_v: mi.Vector3f | None
    pixel_segment: mi.UInt32

    @property
    def segments(self) -> int:
        return dr.width(self.left_px)

    @property
    def tails(self) -> int:
        return 0 if self.tail_n is None else dr.width(self.tail_n)

    @property
    def exact_evals(self) -> int:
        return self.segments + self.tails


def segment_layout(gb: GBuffer, spans: Spans, k: int, end: str) -> SegmentLayout:
    """Cut every span of ``gb`` into segments of ``2^k`` pixels (cached on ``spans``)."""
    key = ("segments", k, end)
    if key not in spans.layouts:
        spans.layouts[key] = _build_layout(gb, spans, k, end)
    return spans.layouts[key]


def _build_layout(gb: GBuffer, spans: Spans, k: int, end: str) -> SegmentLayout:
    size = 1 << k
    left_px = dr.compress(gb.valid & ((spans.pixel_offset & (size - 1)) == 0))
    offset = dr.gather(mi.UInt32, spans.pixel_offset, left_px)
    span_len = dr.gather(mi.UInt32, spans.length, dr.gather(mi.UInt32, spans.pixel_span, left_px))
    count = dr.minimum(span_len - offset, size)
    is_last = offset + size > span_len - 1
    has_tail = is_last & (count > 1)
    segments = dr.width(left_px)
    tail_rank = dr.prefix_sum(mi.UInt32(has_tail))
    seg = dr.arange(mi.UInt32, segments)
    right = dr.select(is_last, dr.select(has_tail, segments + tail_rank, seg), seg + 1)
    inv_length = mi.Float(1.0 / size)
    if end == "clamp":
        inv_length = dr.select(has_tail, dr.rcp(mi.Float(count - 1)), inv_length)

    tail_seg = dr.compress(has_tail)
    tail_n = tail_p = tail_v = None
    if dr.width(tail_seg):  # Dr.Jit cannot broadcast a literal to an empty array
        tail_left = dr.gather(mi.UInt32, left_px, tail_seg)
        if end == "clamp":
            pixel = tail_left + dr.gather(mi.UInt32, count, tail_seg) - 1
            tail_n = dr.gather(mi.Vector3f, gb.n_shading, pixel)
            tail_p = dr.gather(mi.Point3f, gb.p, pixel)
            tail_v = dr.gather(mi.Vector3f, gb.v, pixel)
        else:
            prim = dr.gather(mi.UInt32, gb.prim_id, tail_left)
            tail_p, tail_v, n = triangle_at_pixel(gb, prim, tail_left % gb.width + size, tail_left // gb.width)
            tail_n = dr.normalize(n)
    # Segments are numbered in pixel order, so a running count of left ends numbers them.
    is_left = gb.valid & ((spans.pixel_offset & (size - 1)) == 0)
    pixel_segment = dr.select(gb.valid, dr.cumsum(mi.UInt32(is_left)) - 1, NO_SEGMENT)
    layout = SegmentLayout(k=k, end=end, left_px=left_px, count=count, right=right,
                           inv_length=mi.Float(inv_length), tail_n=tail_n, tail_p=tail_p, tail_v=tail_v,
                           pixel_segment=pixel_segment)
    dr.eval(layout.left_px, layout.count, layout.right, layout.inv_length, tail_n, tail_p, tail_v,
            layout.pixel_segment)
    return layout


def end_geometry(gb: GBuffer, layout: SegmentLayout) -> tuple[mi.Vector3f, mi.Point3f, mi.Vector3f]:
    """Unit normal, position and **V** at every end point (segment left ends, then tails).

    The left ends are read from the G-buffer inside the caller's kernel, so reading them
    counts in the method's time.
    """
    e = dr.arange(mi.UInt32, layout.exact_evals)
    is_left = e < layout.segments
    px = dr.gather(mi.UInt32, layout.left_px, e, is_left)
    n = dr.gather(mi.Vector3f, gb.n_shading, px, is_left)
    p = dr.gather(mi.Point3f, gb.p, px, is_left)
    v = dr.gather(mi.Vector3f, gb.v, px, is_left)
    if layout.tails:
        t, is_tail = e - layout.segments, ~is_left
        n = dr.select(is_left, n, dr.gather(mi.Vector3f, layout.tail_n, t, is_tail))
        p = dr.select(is_left, p, dr.gather(mi.Point3f, layout.tail_p, t, is_tail))
        v = dr.select(is_left, v, dr.gather(mi.Vector3f, layout.tail_v, t, is_tail))
    return n, p, v


@dataclass
class PixelSegments:
    """Each pixel's place in its segment: ``v``, and which end points bound it."""

    active: mi.Bool
    v: mi.UInt32
    left: mi.UInt32
    right: mi.UInt32
    inv_length: mi.Float


def pixel_segments(gb: GBuffer, layout: SegmentLayout) -> PixelSegments:
    """Per pixel: its offset ``v`` in its segment and the end-point indices of both ends."""
    seg = layout.pixel_segment
    active = seg != NO_SEGMENT
    v = dr.arange(mi.UInt32, gb.pixels) - dr.gather(mi.UInt32, layout.left_px, seg, active)
    inv_length = layout.inv_length if dr.width(layout.inv_length) == 1 else dr.gather(
        mi.Float, layout.inv_length, seg, active)
    return PixelSegments(active=active, v=v, left=seg, right=dr.gather(mi.UInt32, layout.right, seg, active),
                         inv_length=inv_length)


def ends_at(values, ps: PixelSegments):
    """The end-point ``values`` at each pixel's left and right end."""
    tp = type(values)
    return dr.gather(tp, values, ps.left, ps.active), dr.gather(tp, values, ps.right, ps.active)
