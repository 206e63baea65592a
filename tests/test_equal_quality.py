"""Equal quality and equal time: exact values on known piecewise-linear curves (log error against log
speed-up, JOD linear), the Pareto front, no extrapolation, JOD's better direction, a missing
``jod`` or ``frame_speedup``, one curve per context, and a tiny timed sweep that writes the CSVs,
the table section and the figure."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from experiments import cli

from experiments.outputs import equal_quality as eq, plots
from experiments.outputs.tables import load_results


def runs(method: str, metric: str, points: list[tuple[float, float]], **extra) -> list[dict]:
    """Rows of one method at one context: (quality, speed-up) pairs."""
    return [{"scene": "s", "method": method, "ref": "phong", "density": 16, "n": 10.0, "component": "both",
             metric: q, "speedup": s, **extra} for q, s in points]


#: log10 speed-up rises by log10 2 per decade of error: 1e-3 → 1×, 1e-2 → 2×, 1e-1 → 4×; the run
#: at (5e-2, 1.5×) is slower than the 1e-2 run although worse, so it is off the front.
LINE = [(1e-3, 1.0), (1e-2, 2.0), (1e-1, 4.0), (5e-2, 1.5)]


def one(frame: pd.DataFrame, **where) -> pd.Series:
    mask = np.logical_and.reduce([np.isclose(frame[k], v) if isinstance(v, float) else frame[k] == v
                                  for k, v in where.items()])
    assert mask.sum() == 1, where
    return frame[mask].iloc[0]


def test_speedup_at_equal_error_is_log_log_linear_on_the_front() -> None:
    df = pd.DataFrame(runs("a", "mean_rel_err", LINE) + runs("b", "mean_rel_err", [(2e-3, 1.2), (2e-2, 1.8)]))
    got = eq.equal_quality(df, {"mean_rel_err": (1e-3, 10 ** -2.5, 1e-2, 3e-2, 1e-1)})
    assert list(got.columns[:6]) == list(eq.COLUMNS)
    a = got[got["method"] == "a"].set_index("level")["speedup"]
    assert a[1e-3] == pytest.approx(1.0) and a[1e-2] == pytest.approx(2.0) and a[1e-1] == pytest.approx(4.0)
    assert a[10 ** -2.5] == pytest.approx(math.sqrt(2.0))
    # through the dominated (5e-2, 1.5×) run this would fall below 2×
    assert a[3e-2] == pytest.approx(2.0 * 2.0 ** math.log10(3.0))
    assert got["frame_speedup"].isna().all()  # no frame_speedup column in the results


def test_no_extrapolation_beyond_the_measured_points() -> None:
    df = pd.DataFrame(runs("a", "mean_rel_err", LINE) + runs("b", "mean_rel_err", [(2e-3, 1.2), (2e-2, 1.8)]))
    got = eq.equal_quality(df, {"mean_rel_err": (1e-4, 1e-3, 5e-2, 0.5)})
    b = got[got["method"] == "b"].set_index("level")["speedup"]
    assert b[1e-4:1e-3].isna().all() and b[0.5:].isna().all()  # better than b's best, coarser than its worst
    assert b[5e-2:0.5].isna().all() and got.set_index(["method", "level"]).loc[("a", 5e-2), "speedup"] > 2.0
    timed = eq.equal_time(df, (0.5, 1.2, 5.0))
    assert timed[timed["level"] != 1.2]["value"].isna().all()
    assert one(timed, method="b", level=1.2)["value"] == pytest.approx(2e-3)
    assert not np.isnan(one(timed, method="a", level=1.2)["value"])


def test_error_at_equal_time_inverts_the_curve() -> None:
    df = pd.DataFrame(runs("a", "mean_rel_err", LINE))
    got = eq.equal_time(df, (2.0, math.sqrt(8.0), 4.0)).set_index("level")["value"]
    assert got[2.0] == pytest.approx(1e-2) and got[4.0] == pytest.approx(1e-1)
    assert got[math.sqrt(8.0)] == pytest.approx(10 ** -1.5)


def test_jod_is_higher_is_better_and_linear() -> None:
    # 9.8 at 1×, 9.0 at 3×; 8.9 at 2× is worse and slower than 9.0 at 3×: off the front
    df = pd.DataFrame(runs("a", "jod", [(9.8, 1.0), (9.0, 3.0), (8.9, 2.0)]) + runs("b", "jod", [(9.6, 1.1)]))
    got = eq.equal_quality(df, {"jod": (9.9, 9.5, 9.0, 8.9)})
    a = got[got["method"] == "a"].set_index("level")["speedup"]
    assert a[9.5] == pytest.approx(3.0 ** ((9.8 - 9.5) / (9.8 - 9.0)))
    assert a[9.0] == pytest.approx(3.0)
    assert np.isnan(a[9.9]) and np.isnan(a[8.9])  # 8.9 is on no front: beyond the best (3×) run
    timed = eq.equal_time(df, (math.sqrt(3.0),))
    assert one(timed, method="a")["value"] == pytest.approx(9.4)
    assert "≥ 9.5 (visually lossless)" in eq.render(got, timed)


def test_frame_speedup_has_its_own_front() -> None:
    points = [(1e-3, 1.0, 1.0), (1e-2, 2.0, 0.5), (1e-1, 4.0, 2.0)]
    df = pd.DataFrame([{"scene": "s", "method": "a", "ref": "phong", "mean_rel_err": q, "speedup": s,
                        "frame_speedup": f} for q, s, f in points])
    got = eq.equal_quality(df, {"mean_rel_err": (1e-2, 10 ** -1.5)}).set_index("level")
    # per frame the 1e-2 run (0.5×) is off the front: 1e-3 → 1× and 1e-1 → 2× are joined
    assert got.loc[1e-2, "frame_speedup"] == pytest.approx(2.0 ** 0.5)
    assert got.loc[10 ** -1.5, "frame_speedup"] == pytest.approx(2.0 ** 0.75)
    assert got.loc[1e-2, "speedup"] == pytest.approx(2.0)


@pytest.mark.parametrize("jod", ["absent", "nan"])
def test_missing_jod_leaves_the_other_metrics(jod: str) -> None:
    rows = runs("a", "mean_rel_err", LINE) + runs("b", "mean_rel_err", [(2e-3, 1.2), (2e-2, 1.8)])
    df = pd.DataFrame(rows).assign(**({"jod": np.nan} if jod == "nan" else {}))
    assert eq.metrics_of(df) == ["mean_rel_err"] and eq.applicable(df)
    assert set(eq.equal_quality(df)["metric"]) == {"mean_rel_err"}
    assert set(eq.equal_time(df)["metric"]) == {"mean_rel_err"}


def test_curves_are_per_context_and_zero_errors_are_left_out() -> None:
    df = pd.DataFrame(runs("a", "mean_rel_err", LINE)
                      + runs("a", "mean_rel_err", [(1e-3, 3.0), (1e-1, 6.0)], density=64)
                      + runs("phong", "mean_rel_err", [(0.0, 1.0)]))
    got = eq.equal_quality(df, {"mean_rel_err": (1e-2,)})
    assert set(got["method"]) == {"a"}  # phong against itself: error 0, nothing to read off
    assert list(got.columns[6:]) == ["ref", "density", "n", "component"]
    assert one(got, density=16)["speedup"] == pytest.approx(2.0)
    assert one(got, density=64)["speedup"] == pytest.approx(3.0 * 2.0 ** 0.5)


def test_applicable_needs_timings_of_two_methods() -> None:
    df = pd.DataFrame(runs("a", "mean_rel_err", LINE))
    assert not eq.applicable(df)
    two = pd.DataFrame(runs("a", "mean_rel_err", LINE) + runs("b", "mean_rel_err", [(2e-3, 1.2)]))
    assert eq.applicable(two) and not eq.applicable(two.assign(speedup=np.nan))
    assert not eq.applicable(two.drop(columns="speedup"))


TINY = {
    "name": "eq",
    "image": {"width": 64, "height": 64},
    "scenes": [{"name": "sphere", "shape": "uv_sphere", "density": 12}],
    "lights": [{"type": "directional", "direction": [-1.0, -1.0, -1.0]}],
    "sweep": {"method": ["phong", "segment", "tile"], "k": [1, 2, 3], "n": [10]},
    "timing": {"warmup": 0, "repeats": 2},
}


def test_a_timed_sweep_writes_the_csvs_the_section_and_the_figure(tmp_path: Path) -> None:
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump(TINY))
    out = tmp_path / "out"
    assert cli.main(["run", str(tmp_path / "cfg.yaml"), "--out", str(out), "--no-progress"]) == 0
    got = pd.read_csv(out / "equal_quality.csv")
    assert list(got.columns[:6]) == list(eq.COLUMNS)
    assert set(got["method"]) == {"segment", "tile"}  # phong against phong has no error
    assert set(got["metric"]) == {"mean_rel_err", "flip_mean", "de2000_mean"}
    # a method's best run is on both of its fronts: at its error the method is exactly that run
    rows = load_results(out / "results.csv")
    for _method, part in rows[rows["method"] != "phong"].groupby("method"):
        best = part.loc[part["mean_rel_err"].idxmin()]
        at = eq.equal_quality(part, {"mean_rel_err": (best["mean_rel_err"],)}).iloc[0]
        assert at["speedup"] == pytest.approx(best["speedup"])
        assert at["frame_speedup"] == pytest.approx(best["frame_speedup"])
    assert list(pd.read_csv(out / "equal_time.csv").columns[:6]) == list(eq.TIME_COLUMNS)
    assert "## Equal quality and equal time" in (out / "table.md").read_text()
    assert (out / "plots" / "equal_quality_sphere.png").is_file()


def test_the_figure_marks_the_better_direction_and_draws_each_front() -> None:
    df = pd.DataFrame(runs("a", "jod", [(9.8, 1.0), (9.0, 3.0), (8.9, 2.0)])
                      + runs("b", "jod", [(9.6, 1.1), (9.4, 1.6)]))
    fig = plots.build(plots.equal_quality(df))["equal_quality_s"]
    ax = fig.axes[0]
    assert ax.get_ylabel() == plots.label("jod") and ax.get_yscale() == "linear"
    arrow = next(t for t in ax.texts if t.get_text() == "better")
    assert arrow.xy[1] > arrow.xyann[1]  # JOD: better is up
    fronts = [line for line in ax.get_lines() if len(line.get_xdata()) >= 2 and line.get_linestyle() == "-"]
    assert sorted(list(line.get_ydata()) for line in fronts) == [[9.6, 9.4], [9.8, 9.0]]
