"""Where a sweep's time goes: seconds per phase, measured where the work is done.

The worker times its own phases (:class:`PhaseClock`) and hands each run's share to the driver
with the run's outcome; the driver sums them per session (``manifest.json``, ``phases``) and
``shadelab run`` ends with :func:`phase_line`. Each phase is wall time of the thread that
computes the runs; image files written in the background (:mod:`experiments.sweep.background`)
count only where that thread waits for them, their own time is ``images_background``.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Mapping

#: The phases, in the order a run goes through them, with the words the summary line uses.
PHASES = {
    "gbuffers": "G-buffers",
    "references": "references",  # per-pixel Phong and the ground truth (rendered, or read from the cache)
    "shading": "shading and timing",
    "metrics": "metrics",
    "images": "images",
    "reports": "tables and plots",
}


class PhaseClock:
    """Seconds per phase in this process; ``with clock("metrics"): ...`` adds the block's time."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(PHASES, 0.0)
        self._reported = dict(self.seconds)

    @contextlib.contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] += time.perf_counter() - start

    def since_reported(self) -> dict[str, float]:
        """The seconds added per phase since the last call (phases without any left out)."""
        delta = {name: value - self._reported[name] for name, value in self.seconds.items()}
        self._reported = dict(self.seconds)
        return {name: value for name, value in delta.items() if value > 0}


def add(total: dict[str, float], part: Mapping[str, float]) -> None:
    """Add ``part``'s seconds into ``total``, phase by phase."""
    for name, value in part.items():
        total[name] = total.get(name, 0.0) + value


def phase_cells(phases: Mapping[str, float], unit: str = "", background: str = "") -> list[str]:
    """Each phase's seconds in :data:`PHASES`' order, ``unit`` after each number (``1.2 s``);
    images with their background seconds, if any, and ``background`` after them (``1.2 (+1.3)``)."""
    cells = [f"{phases.get(name, 0.0):.1f}{unit}" for name in PHASES]
    if seconds := phases.get("images_background", 0.0):
        cells[list(PHASES).index("images")] += f" (+{seconds:.1f}{unit}{background})"
    return cells


def phase_line(phases: Mapping[str, float], wall: float, *, summed_over_workers: bool = False) -> str:
    """``time: 6.1 s: G-buffers 0.1 s, ..., tables and plots 1.2 s, other 0.4 s``: one line.

    ``other`` is what no phase covers (writing results.csv, the progress bar, Python); with the
    phases ``summed_over_workers`` (a Dask cluster) they may add up to more than ``wall`` and
    ``other`` is left out.
    """
    cells = phase_cells(phases, " s", " in the background")
    parts = [f"{label} {cell}" for label, cell in zip(PHASES.values(), cells)]
    if summed_over_workers:
        return f"time: {wall:.1f} s; summed over the workers: " + ", ".join(parts)
    other = wall - sum(phases.get(name, 0.0) for name in PHASES)
    return f"time: {wall:.1f} s: " + ", ".join([*parts, f"other {max(other, 0.0):.1f} s"])
