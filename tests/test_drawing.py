"""experiments.outputs.drawing: figures built and saved half in a forked child give the files saved one by one,
and the child's error is the caller's."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from experiments.outputs import drawing


def figure(i: int) -> Figure:
    fig = Figure(figsize=(3.0, 2.0))
    ax = fig.subplots()
    ax.plot(np.arange(10), np.arange(10) ** (1 + i / 4))
    ax.set_yscale("log")
    ax.set_title(f"figure {i}")
    return fig


def figures(n: int) -> dict[str, functools.partial]:
    """Plans: each builds its figure when called (in whichever process saves it)."""
    return {f"fig{i}": functools.partial(figure, i) for i in range(n)}


@pytest.mark.parametrize("n", [drawing.MIN_SHARED - 1, 7])
def test_the_files_are_those_saved_one_by_one(tmp_path: Path, n: int) -> None:
    shared, alone = tmp_path / "shared", tmp_path / "alone"
    shared.mkdir()
    alone.mkdir()
    figs = figures(n)
    paths = drawing.save_figures(figs, shared, dpi=80)
    assert paths == [shared / f"{stem}.png" for stem in figs]
    for stem, plan in figs.items():
        plan().savefig(alone / f"{stem}.png", dpi=80)
        assert (shared / f"{stem}.png").read_bytes() == (alone / f"{stem}.png").read_bytes(), stem


def test_an_error_in_the_childs_share_is_raised_here(tmp_path: Path) -> None:
    figs = figures(6)
    # the child saves every other figure from the second on: make fig3's file a folder
    (tmp_path / "fig3.png").mkdir()
    with pytest.raises(IsADirectoryError, match="fig3.png"):
        drawing.save_figures(figs, tmp_path, dpi=80)
    assert (tmp_path / "fig4.png").is_file()  # this process's share was written


def test_a_child_that_never_answers_is_stopped_and_its_share_drawn_here(tmp_path: Path, monkeypatch) -> None:
    """A child stuck (a lock some thread held at the fork): the sweep's plots are still all written."""
    import time

    monkeypatch.setattr(drawing, "_save_in_child", lambda jobs, dpi, sender: time.sleep(600))
    monkeypatch.setattr(drawing, "CHILD_TIMEOUT_S", 0.5)
    monkeypatch.setattr(drawing, "CHILD_TIMEOUT_S_PER_FIGURE", 0.0)
    figs = figures(6)
    start = time.monotonic()
    paths = drawing.save_figures(figs, tmp_path, dpi=80)
    assert time.monotonic() - start < 60
    assert paths == [tmp_path / f"{stem}.png" for stem in figs] and all(p.is_file() for p in paths)
