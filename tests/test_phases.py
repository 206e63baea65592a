"""Where a sweep's time goes (the summary line, the manifest's phases) and the background writer of
its image files (order, errors, pauses, nothing lost on an interruption)."""

from __future__ import annotations

import contextlib
import csv
import json
import re
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from experiments import cli
from experiments.sweep import worker
from experiments.sweep.background import BackgroundWriter
from experiments.sweep.phases import PHASES, PhaseClock, add, phase_line
from experiments.sweep.worker import GroupWorker

#: 5 runs at 32x32 (one G-buffer group), two of them with images, one timed repeat.
SMALL: dict[str, Any] = {
    "name": "small",
    "image": {"width": 32, "height": 32},
    "scenes": [{"name": "sphere", "shape": "uv_sphere", "density": 8}],
    "lights": [{"type": "directional", "direction": [-1.0, -1.0, -1.0]}],
    "material": {"kd": 0.7, "ks": 0.3, "n": 20},
    "sweep": {"method": ["flat", "phong", "segment"], "k": [1, 2, 3], "n": [10]},
    "timing": {"warmup": 0, "repeats": 1},
    "images": {"select": [{"method": "flat"}, {"method": "segment", "k": 2}]},
}
NUMBER = r"\d+\.\d"


def line_pattern() -> str:
    """The summary line: every phase by its label, the background's share of images optional."""
    parts = [rf"{re.escape(label)} {NUMBER} s" for label in PHASES.values()]
    parts[list(PHASES).index("images")] += rf"(?: \(\+{NUMBER} s in the background\))?"
    return rf"time: {NUMBER} s: " + ", ".join(parts) + rf", other {NUMBER} s"


def sweep(tmp_path: Path, capsys, data: dict[str, Any] = SMALL) -> tuple[int, Path, list[str], str]:
    """Run ``data`` through the command line: exit status, output folder, stdout lines, stderr."""
    config = tmp_path / "small.yaml"
    config.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "out"
    rc = cli.main(["run", str(config), "--out", str(out), "--no-progress"])
    captured = capsys.readouterr()
    return rc, out, captured.out.splitlines(), captured.err


def rows(out: Path) -> list[dict[str, str]]:
    with (out / "results.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def session(out: Path) -> dict[str, Any]:
    (only,) = json.loads((out / "manifest.json").read_text())["sessions"]
    return only


# --- the summary line and the manifest ------------------------------------------------------


def test_phase_line_names_every_phase_and_what_is_left() -> None:
    phases = dict(zip(PHASES, (0.1, 0.2, 1.0, 0.5, 0.3, 2.0)))
    line = phase_line(phases, wall=5.0)
    assert line == ("time: 5.0 s: G-buffers 0.1 s, references 0.2 s, shading and timing 1.0 s, metrics 0.5 s, "
                    "images 0.3 s, tables and plots 2.0 s, other 0.9 s")
    with_background = phase_line({**phases, "images_background": 3.0}, wall=5.0)
    assert "images 0.3 s (+3.0 s in the background)," in with_background
    summed = phase_line(phases, wall=1.0, summed_over_workers=True)
    assert summed.startswith("time: 1.0 s; summed over the workers: G-buffers 0.1 s") and "other" not in summed
    assert phase_line({}, wall=0.0).endswith("tables and plots 0.0 s, other 0.0 s")


def test_phase_clock_adds_each_block_and_reports_the_new_seconds_once() -> None:
    clock = PhaseClock()
    with clock("metrics"):
        time.sleep(0.01)
    with clock("metrics"):
        pass
    with pytest.raises(RuntimeError), clock("images"):  # a block that raises still counts
        raise RuntimeError
    first = clock.since_reported()
    assert set(first) == {"metrics", "images"} and first["metrics"] >= 0.01
    assert clock.since_reported() == {}
    total = {"metrics": 1.0}
    add(total, first)
    assert total == {"metrics": 1.0 + first["metrics"], "images": first["images"]}


def test_a_sweep_ends_with_one_line_of_where_the_time_went_and_records_it(tmp_path: Path, capsys) -> None:
    rc, out, lines, _ = sweep(tmp_path, capsys)
    assert rc == 0
    assert re.fullmatch(line_pattern(), lines[-1]), lines[-1]
    assert sum(line.startswith("time: ") for line in lines) == 1
    recorded = session(out)
    assert set(recorded["phases"]) == {*PHASES, "images_background"}
    assert all(seconds >= 0 for seconds in recorded["phases"].values())
    assert recorded["phases"]["shading"] > 0 and recorded["phases"]["reports"] > 0
    assert recorded["phases"]["images_background"] > 0  # two runs' files were written in the background
    assert sum(recorded["phases"][name] for name in PHASES) <= recorded["wall_s"]
    assert lines[-1].startswith(f"time: {recorded['wall_s']:.1f} s: ")


# --- the background writer ------------------------------------------------------------------


def test_writer_runs_jobs_in_order_and_keeps_each_keys_first_error() -> None:
    done: list[str] = []

    def fail(message: str) -> None:
        raise OSError(message)

    with BackgroundWriter() as writer:
        writer.submit("a", done.append, "a1")
        writer.submit("b", fail, "disk full")
        writer.submit("b", fail, "second")
        writer.submit("a", done.append, "a2")
        error_a, seconds_a = writer.finish("a")
        error_b, _ = writer.finish("b")
        assert writer.done("never submitted") and writer.finish("never submitted") == (None, 0)
    assert done == ["a1", "a2"] and error_a is None and seconds_a >= 0
    assert isinstance(error_b, OSError) and str(error_b) == "disk full"


def test_no_job_runs_while_the_writer_is_paused_and_close_waits_for_every_job() -> None:
    ran = threading.Event()
    writer = BackgroundWriter()
    with writer.paused():
        writer.submit("a", ran.set)
        time.sleep(0.05)
        assert not ran.is_set()
    writer.close()
    assert ran.is_set() and writer.done("a")


def test_images_are_all_written_and_named_in_the_rows(tmp_path: Path, capsys) -> None:
    rc, out, _, _ = sweep(tmp_path, capsys)
    assert rc == 0
    images = {p.name for p in (out / "images").iterdir()}
    assert len(images) == 2 * 5  # flat and segment k=2: image, EXR, reference, error and FLIP maps
    named = [row["image"] for row in rows(out) if row["image"]]
    assert len(named) == 2 and all(f"{stem}{suffix}" in images for stem in named
                                   for suffix in (".exr", "_reference.png", "_error.png", "_flip.png"))
    assert all((out / "images" / name).stat().st_size > 0 for name in images)
    # both runs are measured against the group's one reference: the same file
    first, second = ((out / "images" / f"{stem}_reference.png").read_bytes() for stem in named)
    assert first == second


def test_a_file_that_cannot_be_written_fails_its_run_with_a_clear_error(tmp_path: Path, capsys, monkeypatch) -> None:
    def no_space(folder: Path, stem: str, *args, **kwargs) -> list:
        def job() -> None:
            raise OSError(28, "No space left on device", str(folder / f"{stem}.exr"))
        return [job]

    monkeypatch.setattr(worker, "error_image_jobs", no_space)
    rc, out, _, err = sweep(tmp_path, capsys)
    assert rc == 1
    written = rows(out)
    assert len(written) == 5  # the sweep went on: every run has its row
    failed = [row for row in written if row["status"] == "failed"]
    assert {row["method"] for row in failed} == {"flat", "segment"} and len(failed) == 2  # the runs with images
    assert all(row["error"].startswith("images: OSError: [Errno 28]") for row in failed)
    assert err.count("failed:") == 2 and "images: OSError: [Errno 28] No space left on device" in err


def test_an_interrupted_sweep_keeps_every_finished_run_and_its_files(tmp_path: Path, capsys, interrupt_run) -> None:
    stop_at = 4  # the 4th run raises: flat (with images), phong and segment k=1 finished
    interrupt_run(stop_at)
    rc, out, _, err = sweep(tmp_path, capsys)
    assert rc == 130 and "interrupted" in err
    assert [row["status"] for row in rows(out)] == ["ok"] * (stop_at - 1)
    assert len([p for p in (out / "images").iterdir() if "_flat_" in p.name]) == 5


def test_a_slow_writer_holds_back_the_sweep_not_its_memory(tmp_path: Path, capsys, monkeypatch) -> None:
    """Every run has images and each run's files take 0.5 s more: at most MAX_PENDING runs wait for theirs
    (their images held in memory) while the next one computes. The writer is not paused here (a
    timed call pauses it, which alone would keep the queue short when runs are short)."""
    real_submit, real_jobs = BackgroundWriter.submit, worker.error_image_jobs
    waiting: list[int] = []

    def submit(self, key, job, /, *args, **kwargs):
        waiting.append(len({k for k, jobs in self._jobs.items() if not all(j.done() for j in jobs)} | {key}))
        real_submit(self, key, job, *args, **kwargs)

    def slowed(job):
        def slow_job() -> None:
            time.sleep(0.5)
            job()
        return slow_job

    def slow(*args, **kwargs):
        first, *rest = real_jobs(*args, **kwargs)
        return [slowed(first), *rest]

    monkeypatch.setattr(BackgroundWriter, "submit", submit)
    monkeypatch.setattr(worker, "error_image_jobs", slow)
    monkeypatch.setattr(GroupWorker, "_quiet", lambda self: contextlib.nullcontext())
    rc, out, _, _ = sweep(tmp_path, capsys, {**SMALL, "images": {"select": [{"density": 8}]}})
    assert rc == 0 and len(rows(out)) == 5
    assert max(waiting) == worker.MAX_PENDING + 1  # the runs waiting, and the one computing
