"""2D methods on square tiles of 2^k × 2^k pixels: bilinear ``tile`` and copying ``vrs``.

The image is cut into tiles owning pixels ``[x_0, x_0 + s) × [y_0, y_0 + s)``,
``s = 2^k``, ``x_0 = s·i``, ``y_0 = s·j``. A tile is smooth when every pixel of its closed
square ``[x_0, x_0 + s] × [y_0, y_0 + s]`` is covered and joined to its neighbours inside
it (:mod:`shadelib.edges`: no coverage edge, shape change, crease or depth jump), which
needs the far corner inside the image. Pixels of other tiles are shaded exactly.

* ``tile``: smooth tiles shade their four corners exactly and fill the inside by
  ``I(u, v) = (1−u)(1−v) I_00 + u(1−v) I_10 + (1−u)v I_01 + uv I_11``,
  ``u = (x − x_0)/s``, ``v = (y − y_0)/s``; neighbouring tiles share corners.
* ``vrs`` (variable rate shading, coarse pixel shading): smooth tiles shade once, at the
  pixel ``(x_0 + s/2, y_0 + s/2)``, and copy that colour to all their pixels.

With ``k = 0`` every pixel is its own corner (or its own block), so both are Phong.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from ..edges import check_thresholds, joins
from ..gbuffer import GBuffer
from ..scene import Light, Material
from ..shading import shade
from ..spans import Spans
from .layout import check_k
from .registry import ShadingResult, register_method


@dataclass
class TileLayout:
    """Tiles of one G-buffer: which are smooth, and the points each method shades.

    Attributes:
        size: Tile side ``s = 2^k``.
        tiles_x: Tiles per row (``ceil(W / s)``).
        pixel_tile: Tile of every pixel.
        pixel_smooth: Whether the pixel's tile is smooth (False for uncovered pixels).
        exact_pixels: Covered pixels of tiles that are not smooth.
        corners: Flat pixel index of every corner of a smooth tile, as a grid of
            ``(tiles_x + 1)`` columns (unused grid entries point at pixel 0).
        corner_used: Which corner grid entries belong to a smooth tile.
        centres: Per tile, the flat index of its centre pixel.
    """

    size: int
    tiles_x: int
    pixel_tile: mi.UInt32
    pixel_smooth: mi.Bool
    exact_pixels: mi.UInt32
    corners: mi.UInt32
    corner_used: mi.Bool
    centres: mi.UInt32
    tile_smooth: mi.Bool


def tile_layout(gb: GBuffer, spans: Spans, k: int, max_angle: float, max_depth: float) -> TileLayout:
    """The tiles of ``gb`` (cached on ``spans``, like the segment layouts)."""
    key = ("tiles", k, max_angle, max_depth)
    if key not in spans.layouts:
        spans.layouts[key] = _build(gb, k, max_angle, max_depth)
    return spans.layouts[key]


def _build(gb: GBuffer, k: int, max_angle: float, max_depth: float) -> TileLayout:
    s = 1 << k
    w, h = gb.width, gb.height
    tiles_x, tiles_y = -(-w // s), -(-h // s)
    idx = dr.arange(mi.UInt32, gb.pixels)
    x, y = idx % w, idx // w
    left_break = (x > 0) & ~joins(gb, 1, max_angle=max_angle, max_depth=max_depth)
    up_break = (y > 0) & ~joins(gb, w, max_angle=max_angle, max_depth=max_depth)
    # A pixel on a tile border lies in the closed squares of up to four tiles; each square
    # is broken by an uncovered pixel, or by a break between two of its own pixels.
    bad = dr.zeros(mi.UInt32, tiles_x * tiles_y)
    on_left_edge, on_top_edge = x % s == 0, y % s == 0
    for dx in (0, 1):
        for dy in (0, 1):
            # dx = 1: the pixel is the right edge of the tile to its left (likewise dy).
            inside = gb.valid | True
            if dx:
                inside = inside & on_left_edge & (x >= s)
            if dy:
                inside = inside & on_top_edge & (y >= s)
            left_inside = mi.Bool(True) if dx else ~on_left_edge
            up_inside = mi.Bool(True) if dy else ~on_top_edge
            breaks = ~gb.valid | (left_break & left_inside) | (up_break & up_inside)
            dr.scatter_reduce(dr.ReduceOp.Or, bad, mi.UInt32(breaks), (y // s - dy) * tiles_x + x // s - dx, inside)
    t = dr.arange(mi.UInt32, tiles_x * tiles_y)
    tx, ty = t % tiles_x, t // tiles_x
    tile_smooth = (bad == 0) & ((tx + 1) * s < w) & ((ty + 1) * s < h)

    pixel_tile = (y // s) * tiles_x + x // s
    pixel_smooth = gb.valid & dr.gather(mi.Bool, tile_smooth, pixel_tile)
    corner_x, corner_y = tiles_x + 1, tiles_y + 1
    c = dr.arange(mi.UInt32, corner_x * corner_y)
    cx, cy = c % corner_x, c // corner_x
    corner_used = dr.zeros(mi.Bool, corner_x * corner_y)
    for dx in (0, 1):
        for dy in (0, 1):
            dr.scatter(corner_used, True, (ty + dy) * corner_x + tx + dx, tile_smooth)
    in_image = (cx * s < w) & (cy * s < h)
    layout = TileLayout(
        size=s, tiles_x=tiles_x, pixel_tile=pixel_tile, pixel_smooth=pixel_smooth,
        exact_pixels=dr.compress(gb.valid & ~pixel_smooth),
        corners=dr.select(in_image, cy * s * w + cx * s, 0), corner_used=corner_used,
        centres=dr.minimum(ty * s + s // 2, h - 1) * w + dr.minimum(tx * s + s // 2, w - 1),
        tile_smooth=tile_smooth,
    )
    dr.eval(layout.pixel_tile, layout.pixel_smooth, layout.exact_pixels, layout.corners, layout.corner_used,
            layout.centres, layout.tile_smooth)
    return layout


def _shade_at(gb: GBuffer, pixels: mi.UInt32, lights, material, component) -> mi.Color3f:
    n = dr.gather(mi.Vector3f, gb.n_shading, pixels)
    p = dr.gather(mi.Point3f, gb.p, pixels)
    v = dr.gather(mi.Vector3f, gb.v, pixels)
    return shade(n, p, v, lights, material, component)


def _with_exact_pixels(gb: GBuffer, layout: TileLayout, image: mi.Color3f, lights, material, component) -> mi.Color3f:
    """``image`` with the pixels of non-smooth tiles shaded exactly."""
    if dr.width(layout.exact_pixels):
        dr.scatter(image, _shade_at(gb, layout.exact_pixels, lights, material, component), layout.exact_pixels)
    return image


def _shade_points(gb: GBuffer, points: mi.UInt32, used: mi.Bool, lights, material, component) -> tuple:
    """Exact colours at ``points[used]``, as an array indexed like ``points``; and their count."""
    which = dr.compress(used)
    colour = dr.zeros(mi.Color3f, dr.width(points))
    if dr.width(which):
        dr.scatter(colour, _shade_at(gb, dr.gather(mi.UInt32, points, which), lights, material, component), which)
    dr.eval(colour)
    return colour, dr.width(which)


def tile(gb: GBuffer, spans: Spans, *, lights: tuple[Light, ...], material: Material, component: str,
         k: int = 2, max_angle: float = 10.0, max_depth: float = 0.05) -> ShadingResult:
    """2^k × 2^k tiles, exact at the corners, bilinear inside; exact pixels where not smooth."""
    layout = tile_layout(gb, spans, check_k(k, min(gb.width, gb.height)), *check_thresholds(max_angle, max_depth))
    colour, shaded = _shade_points(gb, layout.corners, layout.corner_used, lights, material, component)
    s, corner_x = layout.size, layout.tiles_x + 1
    idx = dr.arange(mi.UInt32, gb.pixels)
    x, y = idx % gb.width, idx // gb.width
    c00 = (y // s) * corner_x + x // s
    active = layout.pixel_smooth
    i00, i10, i01, i11 = (dr.gather(mi.Color3f, colour, c00 + d, active) for d in (0, 1, corner_x, corner_x + 1))
    u = mi.Float(x % s) * (1.0 / s)
    v = mi.Float(y % s) * (1.0 / s)
    top = dr.fma(i10, u, i00 * (1.0 - u))
    bottom = dr.fma(i11, u, i01 * (1.0 - u))
    image = dr.select(active, dr.fma(bottom, v, top * (1.0 - v)), 0.0)
    image = _with_exact_pixels(gb, layout, image, lights, material, component)
    return ShadingResult(image, shaded + dr.width(layout.exact_pixels), gb.covered)


def vrs(gb: GBuffer, spans: Spans, *, lights: tuple[Light, ...], material: Material, component: str,
        k: int = 2, max_angle: float = 10.0, max_depth: float = 0.05) -> ShadingResult:
    """Variable rate shading: one exact shading per smooth 2^k × 2^k block, copied to its pixels."""
    layout = tile_layout(gb, spans, check_k(k, min(gb.width, gb.height)), *check_thresholds(max_angle, max_depth))
    colour, shaded = _shade_points(gb, layout.centres, layout.tile_smooth, lights, material, component)
    image = dr.select(layout.pixel_smooth, dr.gather(mi.Color3f, colour, layout.pixel_tile, layout.pixel_smooth), 0.0)
    image = _with_exact_pixels(gb, layout, image, lights, material, component)
    return ShadingResult(image, shaded + dr.width(layout.exact_pixels), gb.covered)


register_method("tile", tile, params=("k", "max_angle", "max_depth"))
register_method("vrs", vrs, params=("k", "max_angle", "max_depth"))
