"""Quality-versus-speed plots from a ``results.csv``: each function returns its figures by file stem as
plans (:data:`Plan`: called, one builds its matplotlib Figure; :func:`build` builds them all), so that
:func:`write_plots` can build and save them as PNG in two processes."""

from __future__ import annotations

import functools
import logging
import zlib
from collections.abc import Callable
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

from . import equal_quality as eq
from .drawing import save_figures
from .tables import AXIS_DEFAULTS, method_order

log = logging.getLogger(__name__)

#: A figure still to be built: called, it draws nothing yet and returns the laid-out Figure.
Plan = Callable[[], Figure]

KINDS = ("pareto", "k", "density", "strip", "equal_quality")
METRIC_LABELS = {
    "mean_rel_err": "mean relative error",
    "p99_rel_err": "99th-percentile relative error",
    "max_rel_err": "max relative error",
    "rmse": "RMSE",
    "psnr": "PSNR (dB)",
    "de2000_mean": "mean CIEDE2000 ΔE",
    "flip_mean": "mean FLIP",
    "ssim": "SSIM",
    "jod": "JOD (ColorVideoVDP)",
}
#: Metrics where a larger value is the better image (all other columns: smaller is better).
HIGHER_IS_BETTER = frozenset({"psnr", "ssim"}) | eq.HIGHER_IS_BETTER
MARKERS = "osD^vP*Xhp"
#: Method colours: tab20's ten strong hues (tab10) first, then its ten light ones. Any two of the
#: first 14 are at least 15 CIEDE2000 apart (tab10's own closest pair: 16), all 20 at least 12.
PALETTE = matplotlib.colormaps["tab20"].colors[0::2] + matplotlib.colormaps["tab20"].colors[1::2]
#: The variants of one method (``dichotomy linear`` / ``quadratic``), which share its colour.
LINESTYLES = ("-", "--", ":", "-.")
DPI = 110


#: Inches: tick and axis labels at the left (and between panels with their own y label) and below;
#: between panels that share their y axis; around everything.
LABELS_LEFT, LABELS_BELOW, GAP, PAD = 0.8, 0.6, 0.25, 0.1


def build(plans: dict[str, Plan]) -> dict[str, Figure]:
    """Each plan's Figure, by file stem."""
    return {stem: plan() for stem, plan in plans.items()}


def fixed_layout(fig: Figure) -> Figure:
    """``fig`` with its panels placed in a row, in inches: fixed room for tick and axis labels, room
    for the titles from their lines, and at the right the figure legend's measured width.

    It measures the legend alone, where a constrained layout measures every tick label of every
    panel, several draws' worth (0.7 s a figure with log axes); and it is done once, here, not by a
    layout engine, for which ``savefig`` would draw the whole figure twice.
    """
    axes = fig.axes
    if not axes:
        return fig
    width, height = fig.get_size_inches()
    labelled = any(ax.axison for ax in axes)
    left = LABELS_LEFT if labelled else PAD
    gap = LABELS_LEFT if any(ax.get_ylabel() for ax in axes[1:]) else GAP if labelled else PAD
    bottom = LABELS_BELOW if labelled else PAD
    top = PAD + max(_text_height(ax.title) for ax in axes) + _text_height(fig._suptitle)
    renderer = FigureCanvasAgg(fig).get_renderer()
    legend = max((leg.get_window_extent(renderer).width / fig.dpi + PAD for leg in fig.legends), default=0)
    panel = (width - left - legend - PAD - gap * (len(axes) - 1)) / len(axes)
    for i, ax in enumerate(axes):
        ax.set_position(((left + i * (panel + gap)) / width, bottom / height, panel / width,
                         (height - bottom - top) / height))
    return fig


def _text_height(text) -> float:
    """Inches a title takes: its lines at its font size (0 for none)."""
    lines = len(text.get_text().splitlines()) if text is not None else 0
    return lines * text.get_fontsize() * 1.5 / 72 if lines else 0.0


def numeric_columns(df: pd.DataFrame) -> list[str]:
    """The columns of ``df`` that hold numbers (and at least one value)."""
    return [c for c in df.columns if pd.api.types.is_numeric_dtype(df[c]) and df[c].notna().any()]


def check_metric(df: pd.DataFrame, metric: str) -> str:
    """``metric`` if it is a numeric column of ``df``, else a one-line ValueError listing those."""
    allowed = numeric_columns(df)
    if metric not in allowed:
        raise ValueError(f"--metric {metric!r}: not a numeric column of the results; allowed: {', '.join(allowed)}")
    return metric


def label(metric: str) -> str:
    return METRIC_LABELS.get(metric, metric)


def variant(row: pd.Series) -> str:
    """``segment``, ``dichotomy linear``, ``adaptive τ=0.01``: a method's label with the
    parameters its spec shows in legends (:attr:`shadelib.methods.Param.label`)."""
    from shadelib.methods import methods

    spec = methods().get(row["method"])
    if spec is None:
        return str(row["method"])
    parts = [spec.label]
    for p in spec.parameters:
        value = row.get(p.name)
        if p.label and value is not None and not (isinstance(value, float) and pd.isna(value)) \
                and (p.label_default or value != p.default):
            parts.append(p.label.format(value))
    return " ".join(parts)


def method_colour(method: str) -> tuple[float, float, float]:
    """A method's colour in every plot of every sweep: its place among the registered methods (in
    their table order), not among the methods one panel shows; a method not registered here (an
    older results.csv), one picked by its name."""
    from shadelib.methods import methods

    names = sorted(methods(), key=lambda name: (method_order(name), name))
    index = names.index(method) if method in names else zlib.crc32(method.encode())
    return PALETTE[index % len(PALETTE)]


def _line_styles(rows: pd.DataFrame, column: str) -> dict[str, dict]:
    """Each value of ``column`` (a variant, a line of a plot) in ``rows``: its method's colour and,
    among the values of the same method, a line style of its own."""
    styles = {}
    for method, sub in rows.groupby("method", sort=True):
        for i, value in enumerate(sorted(sub[column].unique())):
            styles[value] = {"color": method_colour(method), "ls": LINESTYLES[i % len(LINESTYLES)]}
    return styles


def _prepare(df: pd.DataFrame) -> pd.DataFrame:
    df = df.copy()
    df["variant"] = [variant(row) for _, row in df.iterrows()]
    return df


def _with_axes(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with the later axes' columns (their defaults where a frame of older results has none)."""
    return df.assign(**{c: v for c, v in AXIS_DEFAULTS.items() if c not in df})


def visibility_label(shadows: bool, terminator: str) -> tuple[str, str]:
    """The title and file-name suffixes of runs with ``shadows`` and ``terminator`` (none without shadows)."""
    if not shadows:
        return "", ""
    moved = "" if terminator == AXIS_DEFAULTS["terminator"] else f" {terminator}"
    return f", shadows{moved}", "_shadows" + moved.replace(" ", "_")


def _slices(df: pd.DataFrame):
    df = _with_axes(df[df["method"] != df["ref"]])  # a reference against itself has no error to plot
    keys = ["ref", "component", "n", "shadows", "terminator"]
    for (ref, component, n, shadows, terminator), part in df.groupby(keys, sort=True):
        title, suffix = visibility_label(shadows, terminator)
        yield f"ref={ref}, {component}, n={n:g}{title}", f"{ref}_{component}_n{n:g}{suffix}", part


def _value_scale(values: pd.Series) -> str:
    """Log where the values are positive and span a decade or more (errors), else linear (SSIM)."""
    values = values.dropna()
    if len(values) and (values > 0).all() and values.max() >= 10 * values.min():
        return "log"
    return "linear"


def _finish(fig: Figure, ax, title: str, xlabel: str, metric: str, values: pd.Series) -> Figure:
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(label(metric))
    ax.set_yscale(_value_scale(values))
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(fontsize=7, loc="outside right upper")
    return fixed_layout(fig)


def _speedup_spread(rows: pd.DataFrame) -> np.ndarray | None:
    """Error bars of the speed-up: Phong's median time over the run's max and min time (the run's
    spread over its repeats; Phong's own spread is not in the results)."""
    if not {"time_ms_min", "time_ms_max", "time_ms_phong"} <= set(rows.columns):
        return None
    low = rows["speedup"] - rows["time_ms_phong"] / rows["time_ms_max"]
    high = rows["time_ms_phong"] / rows["time_ms_min"] - rows["speedup"]
    return np.nan_to_num(np.clip(np.vstack([low, high]), 0.0, None))


def _speedup_axis(ax) -> None:
    """Log axis with plain ``2×`` labels at 1, 2, 3 and 5 times powers of ten."""
    ax.set_xscale("log")
    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 3.0, 5.0)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}×"))
    ax.xaxis.set_minor_formatter(NullFormatter())


def _mark_better(ax, metric: str) -> None:
    """An arrow towards the better corner: faster (right), and lower error or higher similarity."""
    up = metric in HIGHER_IS_BETTER
    ax.annotate("better", xy=(0.97, 0.93 if up else 0.07), xytext=(0.78, 0.74 if up else 0.26),
                xycoords="axes fraction", fontsize=8, color="0.3", ha="center", va="center",
                arrowprops={"arrowstyle": "->", "color": "0.3", "lw": 1.2})


def _pareto_panel(ax, rows: pd.DataFrame, metric: str, styles: dict, densities: list) -> None:
    for (name, density), sub in rows.groupby(["variant", "density"], dropna=False, sort=True):
        marker = MARKERS[densities.index(density) % len(MARKERS)] if pd.notna(density) else "o"
        sub = sub.sort_values("k")
        ax.errorbar(sub["speedup"], sub[metric], xerr=_speedup_spread(sub), marker=marker,
                    **styles[name], ms=5, lw=1, elinewidth=0.7, capsize=2)
        for _, r in sub[sub["k"].notna()].iterrows():
            ax.annotate(f"{int(r['k'])}", (r["speedup"], r[metric]), fontsize=6, xytext=(3, 2),
                        textcoords="offset points", color=styles[name]["color"])
    ax.axvline(1.0, color="grey", lw=0.8, ls="--")
    _speedup_axis(ax)
    ax.set_yscale(_value_scale(rows[metric]))
    ax.grid(True, which="both", alpha=0.3)
    _mark_better(ax, metric)
    ax.set_xlabel("speed-up over per-pixel Phong (kernel time; bars: min–max of repeats)", fontsize=8)


def pareto(df: pd.DataFrame, metric: str = "mean_rel_err") -> dict[str, Plan]:
    """Error against speed-up over per-pixel Phong: one figure per reference, component and n,
    one panel per scene; colour = method, marker = mesh density, numbers = k (lines join the
    values of k of one method and density)."""
    plans: dict[str, Plan] = {}
    if "speedup" not in df or df["speedup"].isna().all():
        return plans
    for title, stem, part in _slices(_prepare(df)):
        part = part[part[metric].notna() & part["speedup"].notna()]
        if len(part):
            plans[f"pareto_{stem}"] = functools.partial(_pareto_figure, part, metric, title)
    return plans


def _pareto_figure(part: pd.DataFrame, metric: str, title: str) -> Figure:
    scenes = sorted(part["scene"].unique())
    variants = sorted(part["variant"].unique())
    densities = sorted(part["density"].dropna().unique())
    styles = _line_styles(part, "variant")
    fig = Figure(figsize=(4.8 * len(scenes) + 2.0, 4.4))
    axes = fig.subplots(1, len(scenes), squeeze=False, sharey=True)[0]
    for ax, scene in zip(axes, scenes):
        _pareto_panel(ax, part[part["scene"] == scene], metric, styles, densities)
        ax.set_title(f"{scene}: colour = method, marker = mesh density, numbers = k", fontsize=8)
    axes[0].set_ylabel(label(metric))
    handles = [Line2D([], [], **styles[v], lw=1, label=v) for v in variants]
    handles += [Line2D([], [], color="0.4", marker=MARKERS[i % len(MARKERS)], ls="", label=f"density {d:g}")
                for i, d in enumerate(densities)]
    fig.legend(handles=handles, loc="outside right upper", fontsize=7)
    fig.suptitle(f"error vs speed-up ({title})", fontsize=9)
    return fixed_layout(fig)


def error_vs_k(df: pd.DataFrame, metric: str = "mean_rel_err") -> dict[str, Plan]:
    """Error against segment exponent k for the combined methods, one line per scene, density and method."""
    return {f"error_vs_k_{stem}": functools.partial(_k_figure, part, metric, title)
            for title, stem, part in _slices(_prepare(df[df["k"].notna()]))}


def _k_figure(part: pd.DataFrame, metric: str, title: str) -> Figure:
    fig = Figure(figsize=(6.6, 4.5))
    ax = fig.subplots()
    styles = _line_styles(part, "variant")
    for i, ((scene, density), place) in enumerate(part.groupby(["scene", "density"], dropna=False, sort=True)):
        where = scene + (f" d={density:g}" if pd.notna(density) else "")
        for name, sub in place.groupby("variant", sort=True):  # colour: method; marker: scene and density
            sub = sub.sort_values("k")
            ax.plot(sub["k"], sub[metric], marker=MARKERS[i % len(MARKERS)], **styles[name],
                    label=f"{where}: {name}", ms=4)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    return _finish(fig, ax, f"error vs k ({title})", "k (segments of 2^k pixels)", metric, part[metric])


def error_vs_density(df: pd.DataFrame, metric: str = "mean_rel_err") -> dict[str, Plan]:
    """Error against triangle count, one line per method (and k); only for scenes swept over
    two or more densities."""
    plans: dict[str, Plan] = {}
    df = _prepare(df)
    df["line"] = [r["variant"] + (f" k={int(r['k'])}" if pd.notna(r["k"]) else "") for _, r in df.iterrows()]
    for title, stem, part in _slices(df):
        for scene, sub_scene in part.groupby("scene", sort=True):
            if sub_scene["triangles"].nunique() >= 2:
                plans[f"error_vs_density_{scene}_{stem}"] = functools.partial(_density_figure, sub_scene, metric,
                                                                              f"{scene} ({title})")
    return plans


def _density_figure(rows: pd.DataFrame, metric: str, title: str) -> Figure:
    fig = Figure(figsize=(6.6, 4.5))
    ax = fig.subplots()
    styles = _line_styles(rows, "line")
    for name, sub in rows.groupby("line", sort=True):
        sub = sub.sort_values("triangles")
        ax.plot(sub["triangles"], sub[metric], marker="o", **styles[name], label=name, ms=4)
    ax.set_xscale("log")
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    return _finish(fig, ax, f"error vs mesh density, {title}", "triangles", metric, rows[metric])


def image_rows(df: pd.DataFrame, images: Path | None) -> pd.DataFrame:
    """The rows whose saved EXR is in the folder ``images``."""
    if images is None or "image" not in df or not images.is_dir():
        return df.iloc[:0]
    rows = df[df["image"].notna()]
    return rows[np.array([(images / f"{stem}.exr").is_file() for stem in rows["image"]], dtype=bool)]


def strip(df: pd.DataFrame, metric: str = "mean_rel_err", *, images: Path | None = None,
          exposure: float = 1.0, warn: bool = True) -> dict[str, Plan]:
    """The saved images of one scene side by side (times ``exposure``), each titled with its error.

    Reads ``<images>/<stem>.exr`` (here, not when the figures are built); one strip per reference,
    scene, density, n, component, shadows and terminator, in the methods' table order. With
    ``warn``, logs one warning if any shown image clips.
    """
    from shadelib.measure import io

    plans: dict[str, Plan] = {}
    clipped = 0.0
    df = _with_axes(_prepare(image_rows(df, images)))
    keys = ["ref", "scene", "density", "n", "component", "shadows", "terminator"]
    for key, part in df.groupby(keys, dropna=False, sort=True):
        part = part.assign(order=part["method"].map(method_order)).sort_values(["order", "k"])
        part = part.drop_duplicates("image")
        shown = []
        for stem in part["image"]:
            channels = io.read_exr(images / f"{stem}.exr")
            rgb = np.stack([channels[c] for c in "RGB"], axis=-1) * exposure
            clipped = max(clipped, io.clipped_fraction(rgb))
            shown.append(io.srgb_encode(rgb))
        ref, scene, density, n, component, shadows, terminator = key
        title, suffix = visibility_label(shadows, terminator)
        where = scene + (f" density {density:g}" if pd.notna(density) else "") + f", n={n:g}, {component}{title}"
        stem = (f"strip_{scene}" + (f"_d{density:g}" if pd.notna(density) else "") + f"_n{n:g}_{component}_{ref}"
                + suffix)
        plans[stem] = functools.partial(_strip_figure, part, shown, metric,
                                        f"{where} (errors against {ref}; exposure {exposure:g})")
    if warn and clipped > 0:
        log.warning(f"strip: up to {clipped:.1%} of lit pixels clip at exposure {exposure:g}; lower --exposure")
    return plans


def _strip_figure(rows: pd.DataFrame, shown: list[np.ndarray], metric: str, title: str) -> Figure:
    fig = Figure(figsize=(2.4 * len(rows), 3.0))
    axes = fig.subplots(1, len(rows), squeeze=False)[0]
    for ax, (_, row), image in zip(axes, rows.iterrows(), shown):
        ax.imshow(image)
        name = row["variant"] + (f" k={int(row['k'])}" if pd.notna(row["k"]) else "")
        ax.set_title(f"{name}\n{label(metric).replace('relative', 'rel.')}: {row[metric]:.3g}", fontsize=7)
        ax.set_axis_off()
    fig.suptitle(title, fontsize=8)
    return fixed_layout(fig)


def _front_panel(ax, rows: pd.DataFrame, metric: str, colours: dict) -> None:
    """A method's runs (points) and its Pareto fronts (amortized solid, per frame dashed); the levels dotted."""
    for method, sub in rows.groupby("method", sort=True):
        quality = eq.to_axis(sub[metric], metric)
        ax.scatter(sub["speedup"], sub[metric], s=10, color=colours[method], alpha=0.4)
        for column, style in zip(eq.SPEED_COLUMNS, ("-", "--")):
            q, s = eq.front(quality, sub[column] if column in sub else np.full(len(sub), np.nan))
            ax.plot(np.exp(s), eq.from_axis(q, metric), style, marker="o", ms=3, lw=1, color=colours[method])
    for level in eq.LEVELS.get(metric, ()):
        ax.axhline(level, color="0.6", lw=0.7, ls=":")
    ax.axvline(1.0, color="grey", lw=0.8, ls="--")
    _speedup_axis(ax)
    ax.set_yscale("linear" if eq.METRICS.get(metric) == "linear" else "log")
    ax.grid(True, which="both", alpha=0.3)
    _mark_better(ax, metric)
    ax.set_xlabel("speed-up over per-pixel Phong", fontsize=8)
    ax.set_ylabel(label(metric), fontsize=8)


def equal_quality(df: pd.DataFrame) -> dict[str, Plan]:
    """Every method's quality/speed curve on one figure per scene and context (the context columns
    that vary in the sweep), one panel per quality metric: the curves that ``equal_quality.csv``
    is read off (see :mod:`experiments.outputs.equal_quality`), the levels dotted."""
    plans: dict[str, Plan] = {}
    if not eq.applicable(df):
        return plans
    df = df[pd.to_numeric(df["speedup"], errors="coerce") > 0]
    metrics = eq.metrics_of(df)
    context = [c for c in eq.context_of(df) if df[c].nunique(dropna=False) > 1]
    methods = eq.method_order(df["method"].unique())
    for key, part in df.groupby(["scene", *context], sort=True, dropna=False):
        key = key if isinstance(key, tuple) else (key,)
        where = ", ".join(f"{a}={v:g}" if isinstance(v, float) else f"{a}={v}" for a, v in zip(context, key[1:]))
        stem = "_".join([key[0], *(f"{a}{v:g}" if isinstance(v, float) else f"{a}{v}"
                                   for a, v in zip(context, key[1:]))])
        plans[f"equal_quality_{stem}"] = functools.partial(
            _fronts_figure, part, metrics, methods,
            f"{key[0]}: quality vs speed-up, Pareto fronts{f' ({where})' if where else ''}")
    return plans


def _fronts_figure(part: pd.DataFrame, metrics: list[str], methods: list[str], title: str) -> Figure:
    colours = {m: method_colour(m) for m in methods}
    fig = Figure(figsize=(4.2 * len(metrics) + 1.8, 4.0))
    for ax, metric in zip(fig.subplots(1, len(metrics), squeeze=False)[0], metrics):
        _front_panel(ax, part[part[metric].notna()], metric, colours)
    drawn = {m for m, sub in part.groupby("method")
             if any(np.isfinite(eq.to_axis(sub[c], c)).any() for c in metrics)}
    handles = [Line2D([], [], color=colours[m], lw=1, label=m) for m in methods if m in drawn]
    handles += [Line2D([], [], color="0.4", ls=ls, label=name) for ls, name in (("-", "amortized"),
                                                                             ("--", "per frame"))]
    fig.legend(handles=handles, loc="outside right upper", fontsize=7)
    fig.suptitle(title, fontsize=9)
    return fixed_layout(fig)


def write_plots(df: pd.DataFrame, out: Path, *, kinds: tuple[str, ...] = KINDS, metric: str = "mean_rel_err",
                images: Path | None = None, exposure: float = 1.0, warn: bool = True) -> list[Path]:
    """All requested plot kinds as PNGs into ``out``; returns the files written. ``images`` is the
    folder of the saved run images (strips need it), ``exposure`` the strips' factor, ``warn``
    whether strips warn when they clip (off where the sweep has warned about the same images)."""
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        raise ValueError(f"--kind {','.join(bad)}: unknown; allowed: {', '.join(KINDS)}")
    check_metric(df, metric)
    if not exposure > 0:
        raise ValueError(f"--exposure {exposure:g}: must be > 0")
    makers = {"pareto": pareto, "k": error_vs_k, "density": error_vs_density,
              "equal_quality": lambda frame, _metric: equal_quality(frame)}
    plans: dict[str, Plan] = {}
    for kind in kinds:
        plans.update(strip(df, metric, images=images, exposure=exposure, warn=warn) if kind == "strip"
                     else makers[kind](df, metric))
    out.mkdir(parents=True, exist_ok=True)
    return save_figures(plans, out, dpi=DPI)
