"""scripts/compare_sweeps.py: two sweeps' results agree when only their timings differ, also
inside a camera path's per-frame ``method_stats``; an error column that moves is a difference."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pandas as pd

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "compare_sweeps.py"
spec = importlib.util.spec_from_file_location("compare_sweeps", SCRIPT)
compare_sweeps = importlib.util.module_from_spec(spec)
spec.loader.exec_module(compare_sweeps)


def _sweep(path: Path, *, choice_ms: float, error: float) -> Path:
    frames = [{"choice_wall_ms": choice_ms, "k_hist": {"0": 3, "1": 5}}, {"choice_wall_ms": 1.0, "k_hist": {"0": 4}}]
    pd.DataFrame([
        {"run_id": "a", "ref": "phong", "mean_rel_err": error, "time_ms": choice_ms,
         "method_stats": json.dumps(frames)},
        {"run_id": "b", "ref": "phong", "mean_rel_err": 0.5, "time_ms": 2.0, "method_stats": ""},
    ]).to_csv(path, index=False)
    return path


def test_timings_inside_per_frame_stats_are_not_compared(tmp_path: Path, capsys) -> None:
    old = _sweep(tmp_path / "old.csv", choice_ms=189.1, error=0.25)
    new = _sweep(tmp_path / "new.csv", choice_ms=5.7, error=0.25)
    assert compare_sweeps.main([str(old), str(new), "--tol", "0"]) == 0
    assert "the same" in capsys.readouterr().out


def test_a_moved_error_or_frame_statistic_is_a_difference(tmp_path: Path, capsys) -> None:
    old = _sweep(tmp_path / "old.csv", choice_ms=1.0, error=0.25)
    assert compare_sweeps.main([str(old), str(_sweep(tmp_path / "new.csv", choice_ms=1.0, error=0.26))]) == 1
    assert "mean_rel_err: 1 rows differ" in capsys.readouterr().out
    moved = pd.read_csv(old, keep_default_na=False)
    moved.loc[0, "method_stats"] = moved.loc[0, "method_stats"].replace('"1": 5', '"1": 6')
    moved.to_csv(tmp_path / "moved.csv", index=False)
    assert compare_sweeps.main([str(old), str(tmp_path / "moved.csv")]) == 1
    assert "method_stats: 1 rows differ" in capsys.readouterr().out


def test_timings_report_how_far_each_methods_timings_moved(tmp_path: Path, capsys) -> None:
    """Per method, NEW / OLD per run, each run once however many references it has."""
    def sweep(path: Path, times: dict[str, float]) -> Path:
        rows = [{"run_id": run, "ref": ref, "method": run[0] == "s" and "segment" or "phong",
                 "mean_rel_err": 0.1, "time_ms": ms, "speedup": 1.0 / ms}
                for run, ms in times.items() for ref in ("phong", "ground_truth")]
        pd.DataFrame(rows).to_csv(path, index=False)
        return path

    old = sweep(tmp_path / "a.csv", {"s1": 1.0, "s2": 2.0, "p1": 4.0})
    new = sweep(tmp_path / "b.csv", {"s1": 1.5, "s2": 2.0, "p1": 4.0})
    assert compare_sweeps.main([str(old), str(new), "--timings"]) == 0  # timings never fail a comparison
    lines = capsys.readouterr().out.splitlines()
    segment = next(line.split() for line in lines if line.startswith("segment"))
    phong = next(line.split() for line in lines if line.startswith("phong"))
    # speedup median/min/max, time_ms median/min/max, runs
    assert segment == ["segment", "0.83", "0.67", "1.00", "1.25", "1.00", "1.50", "2"]
    assert phong == ["phong", "1.00", "1.00", "1.00", "1.00", "1.00", "1.00", "1"]


def test_timings_of_sweeps_without_common_runs_say_so(tmp_path: Path, capsys) -> None:
    old = _sweep(tmp_path / "old.csv", choice_ms=1.0, error=0.25)
    other = pd.read_csv(old, keep_default_na=False).assign(run_id=lambda d: d["run_id"] + "x")
    other.to_csv(tmp_path / "other.csv", index=False)
    compare_sweeps.main([str(old), str(tmp_path / "other.csv"), "--timings"])
    assert "timings: nothing to compare (no common runs" in capsys.readouterr().out
