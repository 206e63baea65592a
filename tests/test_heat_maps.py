"""experiments.outputs.images.HeatMap: a map drawn over its figure's cached background (blitting) writes
the bytes a full draw of the same figure writes, through changes of size, title and outline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from experiments.outputs.images import HeatMaps


def _full_draw(heat_map, path: Path, values: np.ndarray, title: str, outline: np.ndarray | None) -> None:
    """The map as a full draw makes it (savefig): the oracle."""
    contour = heat_map.show(values, title, outline)
    heat_map.fig.savefig(path)
    if contour is not None:
        contour.remove()


@pytest.mark.parametrize("kind", ["error", "flip"])
def test_blitted_maps_are_the_full_draws_bytes(tmp_path: Path, kind: str) -> None:
    rng = np.random.default_rng(3)
    blitted, drawn = (getattr(HeatMaps(error_max=0.5, flip_max=0.8), kind) for _ in range(2))
    for i, shape in enumerate([(64, 64), (64, 64), (30, 48), (30, 48), (30, 48), (50, 20), (50, 20), (64, 64)]):
        values = rng.random(shape) * 0.6
        values[values < 0.05] = np.nan  # not measured: the colour map's "bad" colour
        outline = rng.random(shape) < 0.05 if i % 2 else None  # an outline on every other map
        title = "\n".join([f"run {i}"] * (1 + i % 3))
        blitted.save(tmp_path / "blitted.png", values, title, outline)
        _full_draw(drawn, tmp_path / "drawn.png", values, title, outline)
        assert (tmp_path / "blitted.png").read_bytes() == (tmp_path / "drawn.png").read_bytes(), (i, shape)
