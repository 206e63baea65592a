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

End points are listed span by span, left to right, each span's extra right end (its
"tail") right after its last segment's left end, so the right end of the segment whose
left end is end point ``e`` is always ``e + 1``. Covered end points are read from the
G-buffer (so k = 0 is Phong exactly); an extrapolated tail is evaluated from its
triangle's normal function (the pixel ray meets the triangle's plane, the vertex normals
are blended there). The layout itself is
geometry, like the spans: it depends on the G-buffer and k only, so it is computed once
and cached, and methods time only the shading that uses it.
"""

from __future__ import annotations

from collections.abc import Callable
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
    """The segments of every span and the end points to shade exactly.

    Attributes:
        k: Segment size exponent.
        end: Treatment of the last segment of a span.
        end_prim: Triangle of each end point.
        end_x, end_y: Pixel of each end point (``end_x`` may lie beyond the span, or the
            image, for an extrapolated tail).
        end_is_tail: Whether each end point is a tail (for tests and statistics).
        inv_length: Per end point, ``1 / length`` of the segment it is the left end of
            (``2^-k`` except for clamped last segments; a scalar when all are ``2^-k``).
        covered_ends: End points at covered pixels (read from the G-buffer).
        extrapolated_ends: Tails beyond their span (``end="extrapolate"`` only).
        pixel_code: Per pixel ``(e << k) | v``: the segment's left end point ``e`` and the
            pixel's offset ``v`` in it; :data:`NO_SEGMENT` for uncovered pixels.
        segments: Number of segments.
    """

    k: int
    end: str
    end_prim: mi.UInt32
    end_x: mi.UInt32
    end_y: mi.UInt32
    end_is_tail: mi.Bool
    inv_length: mi.Float
    covered_ends: mi.UInt32
    extrapolated_ends: mi.UInt32
    pixel_code: mi.UInt32
    segments: int

    @property
    def end_points(self) -> int:
        return dr.width(self.end_prim)

    @property
    def exact_evals(self) -> int:
        return self.end_points


def segment_layout(gb: GBuffer, spans: Spans, k: int, end: str) -> SegmentLayout:
    """Cut every span of ``gb`` into segments of ``2^k`` pixels (cached on ``spans``)."""
    key = ("segments", k, end)
    if key not in spans.layouts:
        spans.layouts[key] = _build_layout(gb, spans, k, end)
    return spans.layouts[key]


def _build_layout(gb: GBuffer, spans: Spans, k: int, end: str) -> SegmentLayout:
    size = 1 << k
    last = spans.length - 1
    per_span = (last >> k) + 1
    has_tail = (last & (size - 1)) != 0
    ends_per_span = per_span + mi.UInt32(has_tail)
    first_end = dr.prefix_sum(ends_per_span)
    total = int(dr.sum(ends_per_span)[0])
    if (total << k) >= NO_SEGMENT:
        raise ValueError(f"k = {k} is too large for this image: segment codes overflow 32 bits")

    # End point e belongs to span s = (number of spans starting at or before e) − 1.
    e = dr.arange(mi.UInt32, total)
    marks = dr.zeros(mi.UInt32, total)
    dr.scatter(marks, 1, first_end)
    span = dr.cumsum(marks) - 1
    j = e - dr.gather(mi.UInt32, first_end, span)
    span_last = dr.gather(mi.UInt32, last, span)
    is_tail = j == dr.gather(mi.UInt32, per_span, span)
    offset = dr.select(is_tail & (end == "clamp"), span_last, j << k)
    start = dr.gather(mi.UInt32, spans.start, span)
    inv_length = mi.Float(1.0 / size)
    if end == "clamp":
        next_is_tail = (j + 1 == dr.gather(mi.UInt32, per_span, span)) & dr.gather(mi.Bool, has_tail, span)
        inv_length = dr.select(next_is_tail, dr.rcp(mi.Float(span_last - offset)), inv_length)

    extrapolated = is_tail & (end == "extrapolate")
    covered = gb.valid
    v = spans.pixel_offset & (size - 1)
    seg_end = dr.gather(mi.UInt32, first_end, spans.pixel_span, covered) + (spans.pixel_offset >> k)
    layout = SegmentLayout(
        k=k, end=end, end_prim=dr.gather(mi.UInt32, gb.prim_id, start),
        end_x=start % gb.width + offset, end_y=start // gb.width, end_is_tail=is_tail,
        inv_length=inv_length, covered_ends=dr.compress(~extrapolated),
        extrapolated_ends=dr.compress(extrapolated), pixel_code=dr.select(covered, (seg_end << k) | v, NO_SEGMENT),
        segments=int(dr.sum(per_span)[0]),
    )
    dr.eval(layout.end_prim, layout.end_x, layout.end_y, layout.end_is_tail, layout.inv_length,
            layout.pixel_code)
    return layout


def end_point_values(gb: GBuffer, layout: SegmentLayout, evaluate: Callable[..., tuple]) -> list:
    """``evaluate(n, p, v)`` at every end point, as arrays indexed by end point.

    Covered end points are read from the G-buffer (so k = 0 is Phong exactly); extrapolated
    tails come from their triangle's normal function at the pixel beyond the span. Each
    group is one kernel that writes its results in place.
    """
    outputs: list = []
    for ends, from_gbuffer in ((layout.covered_ends, True), (layout.extrapolated_ends, False)):
        if dr.width(ends) == 0:
            continue
        prim, x, y = (dr.gather(mi.UInt32, a, ends) for a in (layout.end_prim, layout.end_x, layout.end_y))
        if from_gbuffer:  # as phong reads them (p only matters to point lights)
            px = y * gb.width + x
            n = dr.gather(mi.Vector3f, gb.n_shading, px)
            p = dr.gather(mi.Point3f, gb.p, px)
            v = dr.gather(mi.Vector3f, gb.v, px)
        else:
            p, v, n = triangle_at_pixel(gb, prim, x, y)
            n = dr.normalize(n)
        values = evaluate(n, p, v)
        if not outputs:
            outputs = [dr.zeros(type(value), layout.end_points) for value in values]
        for out, value in zip(outputs, values):
            dr.scatter(out, value, ends)
        dr.eval(outputs)
    return outputs


@dataclass
class PixelSegments:
    """Each pixel's place in its segment: ``v``, and the end points that bound it."""

    active: mi.Bool
    v: mi.UInt32
    left: mi.UInt32
    right: mi.UInt32
    inv_length: mi.Float


def pixel_segments(gb: GBuffer, layout: SegmentLayout) -> PixelSegments:
    """Per pixel: its offset ``v`` in its segment and the indices of both end points."""
    code = layout.pixel_code
    active = code != NO_SEGMENT
    left = code >> layout.k
    inv_length = layout.inv_length if dr.width(layout.inv_length) == 1 else dr.gather(
        mi.Float, layout.inv_length, left, active)
    return PixelSegments(active=active, v=code & ((1 << layout.k) - 1), left=left,
                         right=dr.minimum(left + 1, layout.end_points - 1), inv_length=inv_length)


def ends_at(values, ps: PixelSegments):
    """The end-point ``values`` at each pixel's left and right end."""
    tp = type(values)
    return dr.gather(tp, values, ps.left, ps.active), dr.gather(tp, values, ps.right, ps.active)
