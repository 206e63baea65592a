"""``shadelab bench``: kernel timings of every method against its baselines and its memory roofline.

Every comparison is timed in one process on one G-buffer already in memory, interleaved
(A B A B …, :func:`shadelib.measure.timing.compare`): a method's time is the median over repeats of
the summed Dr.Jit kernel ``execution_time`` of one call (its JIT kernels and the memsets it
launches), after warm-up; the NumPy baseline, which launches no kernels, is timed by the
wall clock. ``speedup = time_ms_phong / time_ms`` in the same group, ``x_roofline = time_ms
/ roofline_ms`` with the roofline of :mod:`shadelib.measure.roofline` timed in the same group.

Sections (``--sections``): ``lights`` (every method and baseline against the light count),
``k`` (segment length), ``paper`` (the paper's diffuse-only table), ``design`` (a thread per
pixel against a thread per segment, and floors: the powers and gathers alone),
``resolution`` and ``triangles`` (scaling, and where the combined methods stop paying off),
``compiles`` (a sweep over n, k_d, k_s and lights compiles each kernel once); ``shadows``,
``crossover`` and ``terminator`` (shadow rays, :mod:`experiments.bench.shadows`).

Outputs in ``--out`` (``results/bench``): ``bench.csv``, ``compiles.csv``, ``terminator.csv``,
``bench.md``, ``manifest.json`` and ``plots/``. ``--report-only`` writes ``bench.md`` again from
the first three and the manifest, timing nothing: for its prose (``findings.md``, ``cpus.md``);
its numbers are then those of ``bench.csv`` (written to 6 digits), a last digit may differ.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .measure import Bench
from .plan import COLUMNS, FULL, QUICK, SECTIONS, Plan
from .plots import write_plots
from .report import markdown

log = logging.getLogger(__name__)

__all__ = ["FULL", "QUICK", "Plan", "add_parser", "cmd_bench", "run_bench"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``bench`` subcommand."""
    p = sub.add_parser("bench", help="time every method against phong, NumPy and the memory roofline",
                       description="Kernel timings of every method against per-pixel Phong, a NumPy Phong and "
                                   "the memory roofline; writes bench.csv, bench.md and plots.")
    p.add_argument("--quick", action="store_true",
                   help="a reduced plan (fewer lights, k, sizes and meshes)")
    p.add_argument("--out", default="results/bench", help="output folder (default results/bench/)")
    p.add_argument("--sections", help=f"comma-separated subset of {','.join(SECTIONS)}")
    p.add_argument("--width", type=int, help="target resolution (square); caps the resolution sweep")
    p.add_argument("--repeats", type=int, help="timed rounds per group")
    p.add_argument("--warmup", type=int, help="untimed rounds per group")
    p.add_argument("--no-numpy", action="store_true", help="leave out the NumPy baseline")
    p.add_argument("--backend", help="llvm_ad_rgb (default) or cuda_ad_rgb")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="a progress bar (default: only when stdout and stderr are terminals, and not with -q)")
    p.add_argument("--report-only", action="store_true",
                   help="write OUT/bench.md again from OUT's bench.csv, compiles.csv and manifest.json (times nothing)")
    p.set_defaults(func=cmd_bench)


def make_plan(args: argparse.Namespace) -> Plan:
    from ..exits import UsageError

    plan = QUICK if args.quick else FULL
    if args.sections:
        sections = tuple(s for s in args.sections.split(",") if s)
        bad = [s for s in sections if s not in SECTIONS]
        if bad or not sections:
            raise UsageError(f"--sections {args.sections!r}: allowed: {', '.join(SECTIONS)}")
        plan = replace(plan, sections=sections)
    if args.width is not None:
        if not 16 <= args.width <= 8192:
            raise UsageError(f"--width must be in [16, 8192], got {args.width}")
        plan = replace(plan, width=args.width,
                       resolutions=tuple(r for r in plan.resolutions if r < args.width) + (args.width,))
    if args.repeats is not None:
        if args.repeats < 1:
            raise UsageError(f"--repeats must be >= 1, got {args.repeats}")
        plan = replace(plan, repeats=args.repeats)
    if args.warmup is not None:
        if args.warmup < 0:
            raise UsageError(f"--warmup must be >= 0, got {args.warmup}")
        plan = replace(plan, warmup=args.warmup)
    if args.no_numpy:
        plan = replace(plan, numpy=False)
    return plan


def cmd_bench(args: argparse.Namespace) -> int:
    from ..exits import EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE

    if args.report_only:
        rewrite_report(Path(args.out))
        return EXIT_OK
    plan = make_plan(args)
    import shadelib as sl

    try:
        sl.set_backend(args.backend)
    except (ValueError, sl.BackendError) as exc:
        import sys

        print(f"error: --backend: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        run_bench(plan, Path(args.out), progress=bool(args.progress), quick=args.quick)
    except KeyboardInterrupt:
        import sys

        print("\ninterrupted: nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK


def run_bench(plan: Plan, out: Path, *, progress: bool = True, quick: bool = False) -> pd.DataFrame:
    """Run ``plan`` and write the reports into ``out``; returns the rows."""
    from ..sweep import manifest

    started, t0 = manifest.now(), time.perf_counter()
    bench = Bench(plan, progress=progress)
    bench.run()
    wall_s = time.perf_counter() - t0
    df = pd.DataFrame(bench.rows)
    for column in COLUMNS:
        if column not in df:
            df[column] = np.nan
    df = df[list(COLUMNS)]
    compiles = pd.DataFrame(bench.compile_rows)
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "bench.csv", index=False, float_format="%.6g")
    if len(compiles):
        compiles.to_csv(out / "compiles.csv", index=False, float_format="%.6g")
    if bench.terminator_rows:  # untimed: the terminator section's curve, apart from the timings
        pd.DataFrame(bench.terminator_rows).to_csv(out / "terminator.csv", index=False, float_format="%.6g")
    machine = manifest.machine()
    plots = write_plots(df, out / "plots") if len(df) else []
    (out / "bench.md").write_text(markdown(df, compiles, plan, machine, wall_s, quick) if len(df) else
                                  "# shadelab bench\n\nNo timing sections were run.\n")
    (out / "manifest.json").write_text(json.dumps({
        "command": "bench", "quick": quick, "plan": asdict(plan), "started": started, "ended": manifest.now(),
        "wall_s": wall_s, "rows": len(df), "compiles": bench.counter.compiles, "kernels": bench.counter.kernels,
        "machine": machine, "plots": [p.name for p in plots],
    }, indent=2, default=str) + "\n")
    log.info(f"bench: {len(df)} rows in {wall_s:.0f} s -> {out / 'bench.md'}")
    return df


def rewrite_report(out: Path) -> Path:
    """``out/bench.md`` written again from the run's files in ``out`` (see ``--report-only``)."""
    from ..exits import UsageError

    files = {name: out / name for name in ("bench.csv", "manifest.json")}
    missing = [str(path) for path in files.values() if not path.is_file()]
    if missing:
        raise UsageError(f"--report-only: {', '.join(missing)} not found (a `shadelab bench --out {out}` writes them)")
    try:
        run = json.loads(files["manifest.json"].read_text())
        plan = Plan(**{key: _tuples(value) for key, value in run["plan"].items()})
        df = pd.read_csv(files["bench.csv"])
        compiles = pd.read_csv(out / "compiles.csv") if (out / "compiles.csv").is_file() else pd.DataFrame()
        text = markdown(df, compiles, plan, run["machine"], run["wall_s"], run["quick"])
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"--report-only: {out}: not a bench run's files ({type(exc).__name__}: {exc})") from None
    (out / "bench.md").write_text(text)
    log.info(f"bench: {out / 'bench.md'} written again from {files['bench.csv']}")
    return out / "bench.md"


def _tuples(value):
    """JSON's lists as the plan's tuples."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value
