"""experiments.outputs.images.HeatMap: a map drawn over its figure's cached background (blitting) writes
the pixels a full draw of the same figure makes, through changes of size, title and outline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from experiments.outputs.images import HeatMaps


def _full_draw(heat_map, values: np.ndarray, title: str, outline: np.ndarray | None) -> np.ndarray:
    """The map's RGB pixels as a full draw makes them (savefig's draw): the oracle."""
    contour = heat_map.show(values, title, outline)
    heat_map.fig.canvas.draw()
    pixels = np.asarray(heat_map.fig.canvas.buffer_rgba())[..., :3].copy()
    if contour is not None:
        contour.remove()
    return pixels


@pytest.mark.parametrize("kind", ["error", "flip"])
def test_blitted_maps_are_the_full_draws_pixels(tmp_path: Path, kind: str) -> None:
    rng = np.random.default_rng(3)
    blitted, drawn = (getattr(HeatMaps(error_max=0.5, flip_max=0.8), kind) for _ in range(2))
    for i, shape in enumerate([(64, 64), (64, 64), (30, 48), (30, 48), (30, 48), (50, 20), (50, 20), (64, 64)]):
        values = rng.random(shape) * 0.6
        values[values < 0.05] = np.nan  # not measured: the colour map's "bad" colour
        outline = rng.random(shape) < 0.05 if i % 2 else None  # an outline on every other map
        title = "\n".join([f"run {i}"] * (1 + i % 3))
        blitted.save(tmp_path / "blitted.png", values, title, outline)
        assert np.array_equal(np.asarray(Image.open(tmp_path / "blitted.png")),
                              _full_draw(drawn, values, title, outline)), (i, shape)


def test_a_used_heat_map_draws_what_a_fresh_one_draws(tmp_path: Path) -> None:
    """A process's groups share their heat maps (HeatMaps.shared): what a figure drew before,
    outlines included, leaves no trace in the next map."""
    rng = np.random.default_rng(5)
    used = HeatMaps(error_max=0.5)
    for shape in [(64, 64), (30, 48), (50, 20), (64, 64)]:
        used.error.save(tmp_path / "used.png", rng.random(shape) * 0.6, "before", rng.random(shape) < 0.05)
    values, outline = rng.random((40, 40)) * 0.6, rng.random((40, 40)) < 0.05
    for shown in (None, outline):
        used.error.save(tmp_path / "used.png", values, "the map", shown)
        HeatMaps(error_max=0.5).error.save(tmp_path / "fresh.png", values, "the map", shown)
        used_pixels, fresh_pixels = (np.asarray(Image.open(tmp_path / f"{name}.png")) for name in ("used", "fresh"))
        assert np.array_equal(used_pixels, fresh_pixels)


def test_shared_heat_maps_are_one_per_pair_of_scales() -> None:
    assert HeatMaps.shared(error_max=0.3, flip_max=0.7) is HeatMaps.shared(error_max=0.3, flip_max=0.7)
    assert HeatMaps.shared(error_max=0.3, flip_max=0.7) is not HeatMaps.shared(error_max=0.3, flip_max=1.0)
