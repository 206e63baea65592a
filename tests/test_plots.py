"""Plots, strips, saved images and timing spread on a small finished sweep: what a figure shows
(ticks, titles, legends, error bars), which metrics and options are accepted, and the one-line
errors for bad ones."""

from __future__ import annotations

from io import BytesIO

import logging
import re
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import OpenEXR
import pandas as pd
import pytest
from PIL import Image
import yaml

from experiments import cli

from experiments.outputs import plots
from experiments.config import ConfigError, load_config
from experiments.outputs.images import ReferenceFiles, _half, save_error_images, warn_clipping
from experiments.outputs.tables import load_results, render
from shadelib.measure import io

#: 2 densities x (flat, phong + 2 k x (segment, dichotomy)) = 12 runs; a light bright enough to clip.
TINY = {
    "name": "plots",
    "image": {"width": 32, "height": 32},
    "scenes": [{"name": "sphere", "shape": "uv_sphere", "density": [8, 12]}],
    "lights": [{"type": "directional", "direction": [-1.0, -1.0, -1.0], "intensity": 3.0}],
    "sweep": {"method": ["flat", "phong", "segment", "dichotomy"], "k": [1, 2], "n": [10]},
    "timing": {"warmup": 0, "repeats": 3},
    "images": {"select": [{"density": 8, "k": 2}, {"density": 8, "method": "phong"}]},
}


def main(*argv: str) -> int:
    try:
        return cli.main(list(argv))
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1


def sweep(folder: Path, config: dict) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cfg.yaml").write_text(yaml.safe_dump(config))
    assert cli.main(["run", str(folder / "cfg.yaml"), "--out", str(folder / "out"), "--no-progress"]) == 0
    return folder / "out"


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    return sweep(tmp_path_factory.mktemp("plots"), TINY)


@pytest.fixture(scope="module")
def df(out: Path) -> pd.DataFrame:
    return load_results(out / "results.csv")


# --- metrics and options -----------------------------------------------------------------

@pytest.mark.parametrize("metric", ["flip_mean", "ssim", "de2000_mean", "psnr", "rmse"])
def test_any_numeric_metric(out: Path, tmp_path: Path, metric: str, capsys) -> None:
    assert main("plot", str(out / "results.csv"), "--kind", "pareto,k", "--metric", metric,
                "--out", str(tmp_path)) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["error_vs_k_phong_both_n10.png", "pareto_phong_both_n10.png"]
    assert sorted(Path(p).name for p in capsys.readouterr().out.split()) == names


@pytest.mark.parametrize("metric", ["method", "bogus", "method_stats"])
def test_bad_metric_is_one_line_listing_numeric_columns(out: Path, tmp_path: Path, metric: str, capsys) -> None:
    assert main("plot", str(out / "results.csv"), "--metric", metric, "--out", str(tmp_path / "p")) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"error: --metric {metric!r}: not a numeric column of the results; allowed: ")
    allowed = line.split("allowed: ")[1].split(", ")
    assert {"mean_rel_err", "ssim", "flip_mean", "de2000_mean", "time_ms"} <= set(allowed)
    assert "method" not in allowed and "scene" not in allowed
    assert not (tmp_path / "p").exists()


def test_strip_with_out_and_exposure(out: Path, tmp_path: Path, capsys, caplog) -> None:
    shown = {}
    for exposure in ("1", "0.05"):
        folder = tmp_path / exposure
        caplog.clear()
        assert main("plot", str(out / "results.csv"), "--kind", "strip", "--out", str(folder),
                    "--exposure", exposure) == 0
        (png,) = folder.iterdir()
        assert png.name == "strip_sphere_d8_n10_both_phong.png"
        shown[exposure] = matplotlib.image.imread(png)[..., :3]
        warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
        # The light clips at exposure 1 (one warning with its fraction), not at 0.05.
        assert (len(warnings), bool(re.search(r"up to \d+\.\d% of lit pixels", " ".join(warnings)))) == \
            ((1, True) if exposure == "1" else (0, False))
    assert shown["0.05"].mean() < shown["1"].mean() - 0.05  # white margins alike, the sphere darker


def test_strip_errors(out: Path, tmp_path: Path, capsys) -> None:
    assert main("plot", str(out / "results.csv"), "--kind", "strip", "--exposure", "0",
                "--out", str(tmp_path / "a")) == 2
    assert capsys.readouterr().err.strip() == "error: --exposure 0: must be > 0"
    lonely = tmp_path / "lonely"
    lonely.mkdir()
    (lonely / "results.csv").write_bytes((out / "results.csv").read_bytes())  # no images/ beside it
    assert main("plot", str(lonely / "results.csv"), "--kind", "strip", "--out", str(tmp_path / "b")) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "--kind strip:" in line and "no saved images" in line and "images.select" in line
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    assert main("plot", str(lonely / "results.csv"), "--out", str(tmp_path / "c")) == 0  # all: strips skipped
    assert not any(p.name.startswith("strip_") for p in (tmp_path / "c").iterdir())


def test_importing_plots_and_report_leaves_the_backend_alone() -> None:
    code = ("import matplotlib, sys; matplotlib.use('svg'); "
            "import experiments.outputs.plots, experiments.outputs.report; "
            "print(matplotlib.get_backend(), 'matplotlib.pyplot' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.split() == ["svg", "False"]


# --- what the figures show ------------------------------------------------------------------

def test_pareto_figure(df: pd.DataFrame) -> None:
    (fig,) = plots.build(plots.pareto(df)).values()
    fig.draw_without_rendering()
    (ax,) = fig.axes
    ticks = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
    assert ticks and all(re.fullmatch(r"\d+(\.\d+)?×", t) for t in ticks), ticks
    assert "marker = mesh density" in ax.get_title() and "numbers = k" in ax.get_title()
    assert [t.get_text() for t in ax.texts if t.get_text() == "better"] == ["better"]
    # Error bars from the timing spread: one bar per point, of positive length for some.
    bars = [c for c in ax.containers if c.has_xerr]
    assert sum(len(c.lines[0].get_xdata()) for c in bars) == len(df[(df.method != "phong")])
    segments = [s for c in bars for s in c.lines[2][0].get_segments()]
    assert any(s[1, 0] > s[0, 0] for s in segments)
    (legend,) = fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert {"segment", "dichotomy linear", "flat", "density 8", "density 12"} <= set(labels)
    # The legend sits right of the panel, the figure ends just after it (no empty band).
    box, panel, width = legend.get_window_extent(), ax.get_window_extent(), fig.bbox.width
    assert box.x0 >= panel.x1 and width - box.x1 < 0.05 * width


def test_pareto_better_arrow_points_up_for_similarity(df: pd.DataFrame) -> None:
    (low,) = plots.build(plots.pareto(df, "mean_rel_err")).values()
    (high,) = plots.build(plots.pareto(df, "ssim")).values()
    arrow = {name: next(t for t in fig.axes[0].texts if t.get_text() == "better")
             for name, fig in (("low", low), ("high", high))}
    assert arrow["low"].xy[1] < arrow["low"].xyann[1] and arrow["high"].xy[1] > arrow["high"].xyann[1]
    assert all(a.xy[0] > a.xyann[0] for a in arrow.values())


def test_error_vs_k_integer_ticks_and_scene_labels(df: pd.DataFrame) -> None:
    (fig,) = plots.build(plots.error_vs_k(df)).values()
    fig.draw_without_rendering()
    ax = fig.axes[0]
    ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
    assert ticks == [1.0, 2.0]
    labels = sorted(t.get_text() for t in fig.legends[0].get_texts())
    assert labels == ["sphere d=12: dichotomy linear", "sphere d=12: segment",
                      "sphere d=8: dichotomy linear", "sphere d=8: segment"]


def test_error_vs_density_only_for_swept_densities(df: pd.DataFrame) -> None:
    assert list(plots.error_vs_density(df)) == ["error_vs_density_sphere_phong_both_n10"]
    assert plots.error_vs_density(df[df["density"] == 8]) == {}
    # A second scene at one density gets no plot of its own.
    other = df[df["density"] == 8].assign(scene="single")
    assert list(plots.error_vs_density(pd.concat([df, other]))) == ["error_vs_density_sphere_phong_both_n10"]


def _legend_colours(fig) -> dict[str, tuple[float, float, float]]:
    """Legend label -> its line's colour (the density markers and front styles left out)."""
    (legend,) = fig.legends
    return {text.get_text(): matplotlib.colors.to_rgb(handle.get_color())
            for text, handle in zip(legend.get_texts(), legend.legend_handles)
            if not text.get_text().startswith("density") and text.get_text() not in ("amortized", "per frame")}


def test_a_method_keeps_its_colour_in_every_plot(df: pd.DataFrame) -> None:
    """The issue's case: against the ground truth phong is a method, against phong it is not: the
    others' colours must not move between the two reference's figures, nor between plot kinds."""
    method_of = {plots.variant(row): row["method"] for _, row in df.iterrows()} | {m: m for m in df["method"]}
    both = pd.concat([df, df.assign(ref="truth")], ignore_index=True)
    figures = plots.build(plots.pareto(both))
    against_phong, against_truth = (_legend_colours(figures[f"pareto_{ref}_both_n10"]) for ref in ("phong", "truth"))
    assert "phong" in against_truth and "phong" not in against_phong
    assert {v: c for v, c in against_truth.items() if v != "phong"} == against_phong
    assert len(set(against_truth.values())) == len(against_truth)  # flat, phong, segment, dichotomy: four colours
    lines = {**against_truth, **{label.split(": ")[1]: colour for fig in plots.build(plots.error_vs_k(df)).values()
                                 for label, colour in _legend_colours(fig).items()}}
    for fig in [*plots.build(plots.error_vs_density(df)).values(), *plots.build(plots.equal_quality(df)).values()]:
        lines |= {label.split(" k=")[0]: colour for label, colour in _legend_colours(fig).items()}
    assert {v: matplotlib.colors.to_rgb(plots.method_colour(method_of[v])) for v in lines} == lines


def test_the_palette_keeps_every_registered_method_apart() -> None:
    from skimage.color import deltaE_ciede2000, rgb2lab
    from shadelib.methods import methods

    names = list(methods())
    assert len(names) >= 14
    lab = rgb2lab(np.array([[plots.method_colour(name) for name in names]]))[0]
    apart = deltaE_ciede2000(lab[:, None, :], lab[None, :, :])[~np.eye(len(names), dtype=bool)]
    assert apart.min() >= 10  # a just-noticeable difference is about 1; tab10's closest pair is 16
    assert plots.method_colour("not-registered") == plots.method_colour("not-registered")


# --- tables: timing spread ---------------------------------------------------------------------

def test_table_shows_time_spread(df: pd.DataFrame) -> None:
    md = render(df, by=[])
    cells = re.findall(r"\| ([\d.e+-]+) \(([\d.e+-]+)–([\d.e+-]+)\)", md)
    assert "time_ms (min–max)" in md and len(cells) == len(df)
    assert all(float(lo) <= float(mid) <= float(hi) for mid, lo, hi in cells)
    header = render(df, by=[], fmt="csv").splitlines()[1].split(",")
    assert header[header.index("time_ms"):header.index("time_ms") + 3] == ["time_ms", "time_ms_min", "time_ms_max"]


# --- saved images ---------------------------------------------------------------------------------

def test_clipped_fraction_and_exposure(tmp_path: Path) -> None:
    image = np.zeros((4, 4, 3))
    image[0] = 0.5
    image[1] = [2.0, 0.1, 0.1]  # 8 lit pixels, 4 above 1 in one channel
    assert io.clipped_fraction(image) == 0.5
    assert io.write_png(tmp_path / "a.png", image) == 0.5
    assert io.write_png(tmp_path / "b.png", image, exposure=0.4) == 0.0
    assert io.clipped_fraction(np.zeros((2, 2, 3))) == 0.0
    with pytest.raises(ValueError, match=r"a linear \(H, W, 3\) image, not one of shape \(4, 4\)"):
        io.write_png(tmp_path / "c.png", np.ones((4, 4)))
    assert not (tmp_path / "c.png").exists()
    with pytest.raises(ValueError, match=r"\(H, W, 3\) or \(H, W, 4\) uint8 image, not float64 \(4, 4, 3\)"):
        io.png_bytes(np.ones((4, 4, 3)))
    a, b = (matplotlib.image.imread(tmp_path / f"{n}.png") for n in "ab")
    assert a[1, 0, 0] == 1.0 and b[1, 0, 0] < 1.0 and b[0, 0, 0] < a[0, 0, 0]


def test_sweep_warns_once_when_pngs_clip(df: pd.DataFrame, caplog) -> None:
    ran = df.drop_duplicates("run_id")
    assert (ran["png_clipped"].notna().sum(), (ran["png_clipped"] > 0).any()) == (3, True)
    message = warn_clipping(df)
    assert [r.getMessage() for r in caplog.records] == [message]
    assert re.search(r"3 saved PNGs clip, up to \d+\.\d% of lit pixels", message)
    assert warn_clipping(df.assign(png_clipped=0.0)) is None


def test_config_exposure_darkens_pngs_and_stops_clipping(out: Path, tmp_path: Path) -> None:
    config = {**TINY, "scenes": [{"name": "sphere", "shape": "uv_sphere", "density": 8}],
              "sweep": {"method": ["phong"], "n": [10]},
              "images": {"select": [{"method": "phong"}], "exposure": 0.2}}
    dark = sweep(tmp_path, config)
    rows = load_results(dark / "results.csv")
    assert rows["png_clipped"].tolist() == [0.0]
    name = "sphere_d8_32x32_phong_n10_both.png"
    dim, bright = (matplotlib.image.imread(folder / "images" / name)[..., :3] for folder in (dark, out))
    assert dim.max() < 1.0 and bright.max() == 1.0 and dim.mean() < bright.mean()


@pytest.mark.parametrize(("key", "value"), [("exposure", 0), ("exposure", -1.0), ("error_max", 0.0),
                                             ("error_max", "big")])
def test_bad_image_options(tmp_path: Path, key: str, value) -> None:
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump({**TINY, "images": {key: value}}))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert any(f"images.{key}" in p for p in info.value.problems)


def test_error_maps_share_one_scale(tmp_path: Path) -> None:
    """Two runs that differ in one pixel's error: with a scale fixed per sweep, every other pixel
    of their heat maps has the same colour (with a per-map top, every colour would move)."""
    reference = np.full((16, 16, 3), 0.5)
    mask = np.ones((16, 16), bool)
    maps = {}
    for name, worst in (("a", 0.02), ("b", 0.9)):
        image = reference * (1 + np.linspace(0.0, 0.01, 256).reshape(16, 16, 1))
        image[3, 3] = reference[3, 3] * (1 + worst)
        save_error_images(tmp_path / name, "run", image, reference, mask, silhouette=~mask, threshold=1e-3,
                          max_size=64, error_max=1.0)
        maps[name] = matplotlib.image.imread(tmp_path / name / "run_error.png")
    assert maps["a"].shape == maps["b"].shape
    differs = np.any(maps["a"] != maps["b"], axis=-1)
    assert 0 < differs.mean() < 0.02


def test_exr_headers_carry_run_parameters(out: Path, df: pd.DataFrame) -> None:
    row = df[(df["method"] == "segment") & df["image"].notna()].iloc[0]
    header = io.read_exr_header(out / "images" / f"{row['image']}.exr")
    assert (header["method"], header["k"], header["n"], header["ref"], header["sweep"]) == \
        ("segment", 2, 10.0, "phong", "plots")
    assert header["scene"] == "sphere" and header["density"] == 8 and "approx" not in header


def test_exr_attribute_types(tmp_path: Path) -> None:
    io.write_exr(tmp_path / "a.exr", np.zeros((2, 2, 3)),
                 attributes={"i": np.int64(3), "f": 0.5, "s": "x", "b": True, "none": None, "l": [1, 2]})
    header = io.read_exr_header(tmp_path / "a.exr")
    assert [header[k] for k in "ifsbl"] == [3, 0.5, "x", "True", "[1, 2]"] and "none" not in header
    assert isinstance(header["i"], int)


def test_exr_masks_are_half_and_read_back_as_float32(tmp_path: Path) -> None:
    """A mask of more pixels than float16 counts (65504) stores as HALF and sums exactly once read."""
    mask = np.ones((300, 300), dtype=bool)
    mask[0, :7] = False
    rgb = np.random.default_rng(2).random((300, 300, 3))
    io.write_exr(tmp_path / "m.exr", rgb, extra={"interior": mask.astype(np.float16), "rel_err": rgb[..., 0]})
    with OpenEXR.File(str(tmp_path / "m.exr"), separate_channels=True) as f:
        stored = {name: ch.pixels.dtype for name, ch in f.channels().items()}
    assert stored == {"R": np.float32, "G": np.float32, "B": np.float32, "interior": np.float16,
                      "rel_err": np.float32}
    channels = io.read_exr(tmp_path / "m.exr")
    assert all(c.dtype == np.float32 for c in channels.values())
    assert channels["interior"].sum() == 300 * 300 - 7
    assert np.array_equal(channels["R"], rgb[..., 0].astype(np.float32))


def test_reference_files_channels_are_its_masks_as_half() -> None:
    rng = np.random.default_rng(4)
    interior, silhouette = rng.random((33, 20)) < 0.5, rng.random((33, 20)) < 0.1
    files = ReferenceFiles(rng.random((33, 20, 3)), interior, silhouette=silhouette[:, ::-1], max_size=17)
    channels = files.channels()
    assert list(channels) == ["interior", "silhouette", "mismatch", "shadow_edge"]
    assert all(c.dtype == np.float16 and c.shape == (33, 20) for c in channels.values())
    assert np.array_equal(channels["interior"], interior.astype(np.float16))
    assert np.array_equal(channels["silhouette"], silhouette[:, ::-1].astype(np.float16))  # a strided view
    assert not channels["mismatch"].any() and not channels["shadow_edge"].any()
    odd = np.frombuffer(bytes([0, 2, 255, 1]), dtype=bool)  # True stored as other bytes than 1
    assert np.array_equal(_half(odd), np.array([0, 1, 1, 1], dtype=np.float16))
    assert Image.open(BytesIO(files.png)).size == (10, 17)  # every other pixel: at most 17 a side


def test_image_rows(out: Path, df: pd.DataFrame) -> None:
    rows = plots.image_rows(df, out / "images")
    assert len(rows) == 3 and list(rows.columns) == list(df.columns)
    none = plots.image_rows(df.assign(image=np.nan), out / "images")  # images/ there, none of these rows'
    assert none.empty and list(none.columns) == list(df.columns)
    assert plots.strip(df.assign(image=np.nan), images=out / "images") == {}


def _inches(fig, artist) -> tuple[float, float, float, float]:
    """An artist's drawn box in inches: x0, y0, x1, y1."""
    box = artist.get_window_extent(fig.canvas.get_renderer())
    return box.x0 / fig.dpi, box.y0 / fig.dpi, box.x1 / fig.dpi, box.y1 / fig.dpi


@pytest.mark.parametrize("kind", ["pareto", "k", "density", "strip", "equal_quality"])
def test_fixed_layout_keeps_panels_inside_apart_and_left_of_the_legend(df: pd.DataFrame, out: Path, kind: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    makers = {"pareto": plots.pareto, "k": plots.error_vs_k, "density": plots.error_vs_density,
              "strip": lambda frame: plots.strip(frame, images=out / "images", warn=False),
              "equal_quality": plots.equal_quality}
    figures = plots.build(makers[kind](df))
    assert figures
    for fig in figures.values():
        assert fig.get_layout_engine() is None  # laid out once: savefig draws the figure once
        FigureCanvasAgg(fig).draw()
        width, height = fig.get_size_inches()
        panels = [ax.get_position() for ax in fig.axes]
        assert all(0 < p.x0 < p.x1 <= 1 and 0 < p.y0 < p.y1 <= 1 for p in panels)
        assert all(a.x1 < b.x0 for a, b in zip(panels, panels[1:]))  # a row, none over the next
        titles = [_inches(fig, ax.title) for ax in fig.axes if ax.get_title()]
        assert all(y1 <= height for _, _, _, y1 in titles)
        for legend in fig.legends:
            x0, _, x1, _ = _inches(fig, legend)
            assert max(p.x1 for p in panels) * width <= x0 and x1 <= width
