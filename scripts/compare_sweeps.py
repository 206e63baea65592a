"""Compare two sweeps' ``results.csv`` column by column: did a change keep the numbers?

    python scripts/compare_sweeps.py OLD/results.csv NEW/results.csv [--tol 1e-3]

Rows are matched by ``run_id`` and ``ref``; both files must hold the same rows. Then, per column:

- timings and where the sweep ran (:data:`VARIABLE`) are not compared: they differ between
  two runs of the same code;
- the perceptual metrics (:data:`CLOSE`: FLIP, SSIM, CIEDE2000, JOD) may differ by ``--tol``
  (absolute), since they may come from another implementation of the same formula;
- every other column (the error and count columns, the run's fields, ``run_hash``) must be
  equal: numbers to the last digit written (NaN equals NaN), text exactly.

Prints one line per column that differs (and a summary); exit status 0 when everything
agrees, 1 when a column differs, 2 for files that cannot be compared.

    python scripts/compare_sweeps.py A/results.csv B/results.csv --timings

also prints, per method, how far the timings moved from the first sweep to the second (B / A
for each run: median, smallest, largest), e.g. for two sweeps of one config on one machine:
how far its speed-ups can be trusted there. Timings never change the exit status.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

#: Columns that change between two runs of the same code on one machine.
VARIABLE = frozenset({
    "time_ms", "time_ms_min", "time_ms_max", "wall_ms", "compile_ms", "time_ms_phong", "speedup",
    "frame_ms", "frame_speedup", "session", "host", "device",
})
#: Columns compared to an absolute tolerance (``--tol``).
CLOSE = frozenset({"flip_mean", "worst_flip_mean", "ssim", "de2000_mean", "de2000_p95", "de2000_max", "jod"})
KEY = ["run_id", "ref"]
#: Timing columns whose movement ``--timings`` reports.
SPREAD = ("speedup", "frame_speedup", "time_ms")


def read(path: Path) -> pd.DataFrame:
    """``path``'s rows indexed by run and reference (every cell as text: nothing is parsed twice)."""
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    missing = [c for c in KEY if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: no column {', '.join(missing)}: not a shadelab results.csv")
    if df.duplicated(KEY).any():
        raise ValueError(f"{path}: a run_id and ref appear twice")
    if "method_stats" in df:
        df["method_stats"] = df["method_stats"].map(_untimed)
    return df.set_index(KEY).sort_index()


def _untimed(stats: str) -> str:
    """A ``method_stats`` cell (a run's, or a list of a camera path's frames') without its wall
    times (keys ending in ``_ms``, timings like ``time_ms``)."""
    return json.dumps(_without_ms(json.loads(stats)), sort_keys=True) if stats else stats


def _without_ms(value: object) -> object:
    if isinstance(value, dict):
        return {k: _without_ms(v) for k, v in value.items() if not k.endswith("_ms")}
    if isinstance(value, list):
        return [_without_ms(v) for v in value]
    return value


def numbers(column: pd.Series) -> np.ndarray | None:
    """The column as floats (empty cells NaN), or None where a cell is not a number."""
    values = pd.to_numeric(column.replace("", np.nan), errors="coerce")
    return None if (values.isna() & (column != "")).any() else values.to_numpy(dtype=float)


def differs(name: str, old: pd.Series, new: pd.Series, tol: float) -> str | None:
    """What differs in one column (None when it agrees)."""
    a, b = numbers(old), numbers(new)
    if a is None or b is None:
        bad = old != new
        return f"{int(bad.sum())} rows differ, e.g. {old[bad].iloc[0]!r} -> {new[bad].iloc[0]!r}" if bad.any() else None
    same = (a == b) | (np.isnan(a) & np.isnan(b))  # inf == inf: an exact image's psnr
    with np.errstate(invalid="ignore"):
        gap = np.where(same, 0.0, np.abs(a - b))
    gap = np.where(np.isnan(gap), np.inf, gap)  # a number against an empty cell
    allowed = tol if name in CLOSE else 0.0
    bad = gap > allowed
    if not bad.any():
        return None
    where = int(np.argmax(gap))
    return (f"{int(bad.sum())} rows differ (allowed {allowed:g}), largest {gap[where]:.3g}: "
            f"{a[where]:.9g} -> {b[where]:.9g} at {' '.join(old.index[where])}")


def compare(old: pd.DataFrame, new: pd.DataFrame, tol: float) -> list[str]:
    """One line per difference: rows or columns only one side has, then each column that differs."""
    problems = []
    for label, rows in (("only in the first", old.index.difference(new.index)),
                        ("only in the second", new.index.difference(old.index))):
        if len(rows):
            problems.append(f"rows {label}: {len(rows)}, e.g. {' '.join(rows[0])}")
    for label, cols in (("only in the first", old.columns.difference(new.columns)),
                        ("only in the second", new.columns.difference(old.columns))):
        if len(cols):
            problems.append(f"columns {label}: {', '.join(cols)}")
    rows = old.index.intersection(new.index)
    for name in old.columns.intersection(new.columns, sort=False):
        if name not in VARIABLE and (problem := differs(name, old.loc[rows, name], new.loc[rows, name], tol)):
            problems.append(f"{name}: {problem}")
    return problems


def timing_spread(old: pd.DataFrame, new: pd.DataFrame) -> pd.DataFrame:
    """Per method (rows) and timing column of :data:`SPREAD` (columns: its median, smallest and
    largest NEW / OLD ratio), over the runs both sweeps have, each run once (a run's timings
    repeat on its rows for each reference); ``runs``: how many."""
    rows = old.index.intersection(new.index)
    rows = rows[~rows.get_level_values("run_id").duplicated()]
    if not len(rows) or "method" not in old:
        return pd.DataFrame()
    methods = old.loc[rows, "method"].to_numpy()
    ratios = {}
    for name in SPREAD:
        a = numbers(old.loc[rows, name]) if name in old else None
        b = numbers(new.loc[rows, name]) if name in new else None
        if a is not None and b is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                ratios[name] = pd.Series(b / a, index=methods)
    if not ratios:
        return pd.DataFrame()
    table = pd.concat({name: r.groupby(level=0).agg(["median", "min", "max"]) for name, r in ratios.items()}, axis=1)
    table[("runs", "")] = next(iter(ratios.values())).notna().groupby(level=0).sum()
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--tol", type=float, default=1e-3, help="absolute tolerance of " + ", ".join(sorted(CLOSE)))
    parser.add_argument("--timings", action="store_true",
                        help="also print how far each method's timings moved (NEW / OLD per run)")
    args = parser.parse_args(argv)
    try:
        old, new = read(args.old), read(args.new)
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    problems = compare(old, new, args.tol)
    for line in problems:
        print(line)
    # columns a newer sweep adds (a later feature's) are listed, not counted as differences
    problems = [line for line in problems if not line.startswith("columns only in the second")]
    compared = len(old.columns.intersection(new.columns).difference(VARIABLE))
    print(f"{len(old.index.intersection(new.index))} rows, {compared} columns compared: "
          + (f"{len(problems)} differences" if problems else "the same"))
    if args.timings:
        spread = timing_spread(old, new)
        print("timings, NEW / OLD per run:" if len(spread)
              else "timings: nothing to compare (no common runs, no method column or no timing column in both)")
        if len(spread):
            print(spread.to_string(float_format="{:.2f}".format))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
