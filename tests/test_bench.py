"""The benchmark command and what it relies on: the NumPy baseline, the roofline kernels, the
two reconstruction schedules and the absence of recompiles. No timing is asserted."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import shadelib as sl
from experiments.cli import main
from shadelib.measure import machine, roofline, timing
from shadelib.methods import get_method
from shadelib.methods.layout import segment_layout
from shadelib.numpy_phong import numpy_gbuffer, shade_numpy, to_image

from conftest import Frame, make_frame

REQUIRED = ["method", "k", "approx", "lights", "width", "height", "triangles", "mean_span_px", "time_ms",
            "time_ms_min", "time_ms_max", "time_ms_phong", "speedup", "roofline_ms", "x_roofline", "compile_ms",
            "backend", "device"]
LIGHTS = (sl.DirectionalLight((-1.0, -1.0, -1.0), intensity=(1.0, 0.8, 0.6)),
          sl.DirectionalLight((1.0, 0.2, -0.5), intensity=0.5),
          sl.PointLight((2.0, 2.0, 3.0), intensity=(10.0, 12.0, 6.0)))
MATERIAL = sl.Material(kd=(0.7, 0.5, 0.3), ks=(0.2, 0.3, 0.4), n=30.0, ka=0.02)


@pytest.fixture(scope="module")
def small() -> Frame:
    """A 64x64 sphere, the size the bench's tiny mode uses."""
    return make_frame(sl.uv_sphere(32), sl.Camera(width=64, height=64))


def test_bench_command_writes_its_reports(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    code = main(["bench", "--quick", "--width", "64", "--repeats", "1", "--warmup", "0", "--out", str(out),
                 "--no-progress"])
    assert code == 0
    everything = pd.read_csv(out / "bench.csv")
    assert set(REQUIRED) <= set(everything.columns)
    rays = everything["section"].isin(["shadows", "crossover"])
    _check_shadow_sections(everything[rays], out)
    df = everything[~rays]  # the sections without shadow rays
    assert {"flat", "gouraud", "phong", "numpy", "segment", "dichotomy"} <= set(df["method"])
    assert {"lights", "k", "paper", "design", "resolution", "triangles"} <= set(df["section"])
    assert df["backend"].eq("llvm_ad_rgb").all() and df["device"].notna().all()
    timed = df[df["method"].isin(["phong", "segment", "dichotomy"])]
    assert (timed["time_ms"] > 0).all() and timed["roofline_ms"].notna().all()
    own_phong = (df["variant"] == "phong") & ~df["section"].str.startswith("paper")
    assert (df.loc[own_phong, "speedup"] == 1.0).all()
    assert set(df["regime"]) == {"frame", "amortized"}
    lights = df[df["section"] == "lights"]
    every = {"phong", "flat", "gouraud", "segment", "dichotomy", "adaptive", "rowseg", "tile", "vrs", "blockseg"}
    for regime in ("frame", "amortized"):
        assert every <= set(lights.loc[lights["regime"] == regime, "method"])
    assert (df.loc[df["section"] != "lights", "regime"] == "amortized").all()
    framed = lights[lights["regime"] == "frame"]
    assert framed.loc[framed["method"].isin(["segment", "dichotomy", "phong"]), "x_roofline"].notna().all()
    assert lights["mean_rel_err"].notna().sum() >= len(every)
    assert df[df["section"] == "triangles"]["triangles"].nunique() == 3
    compiles = pd.read_csv(out / "compiles.csv")
    assert (compiles["compiles_later_calls"] == 0).all()
    text = (out / "bench.md").read_text()
    assert "## Targets" in text and "no GPU results" in text and "per frame: segment k=3" in text
    assert (out / "plots" / "speedup_vs_lights.png").is_file()
    recorded = json.loads((out / "manifest.json").read_text())["machine"]
    facts = machine.machine_facts()
    assert {key: recorded[key] for key in facts} == facts
    # bench.md names the CPU, ISA and packet width its figures hold on, and what moves with them.
    assert f"on **{machine.machine_line(facts)}**" in text and f"{facts['llvm_vector_width']} floats per packet" in text
    assert "## On another CPU" in text and "blockseg" in text.split("## On another CPU")[1].split("## Targets")[0]
    # --report-only writes bench.md again from the run's files, timing nothing: the same report
    # (a number may differ in its last digit: bench.csv holds 6)
    (out / "bench.md").unlink()
    assert main(["bench", "--report-only", "--out", str(out)]) == 0
    again = (out / "bench.md").read_text()
    headings = [line for line in text.splitlines() if line.startswith("#")]
    assert [line for line in again.splitlines() if line.startswith("#")] == headings
    assert len(again.splitlines()) == len(text.splitlines()) and "## Targets" in again


def test_report_only_without_a_runs_files_is_one_line(tmp_path: Path, capsys) -> None:
    assert main(["bench", "--report-only", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"--report-only: {tmp_path / 'bench.csv'}, {tmp_path / 'manifest.json'} not found" in err
    (tmp_path / "bench.csv").write_text("method\nphong\n")
    (tmp_path / "manifest.json").write_text("{}")
    assert main(["bench", "--report-only", "--out", str(tmp_path)]) == 2
    assert "not a bench run's files (KeyError: 'plan')" in capsys.readouterr().err
    assert not (tmp_path / "bench.md").exists()


@pytest.mark.parametrize(("flags", "bar"), [([], False), (["--progress"], True)], ids=["default", "forced"])
def test_bench_draws_no_bar_into_a_log(tmp_path: Path, capsys, flags: list[str], bar: bool) -> None:
    """capsys' stdout and stderr are no terminals, as in ``shadelab bench > log 2>&1``: no bar
    unless ``--progress`` asks (as ``shadelab run``)."""
    assert main(["bench", "--quick", "--sections", "paper", "--width", "32", "--repeats", "1", "--warmup", "0",
                 "--no-numpy", "--out", str(tmp_path / "bench"), *flags]) == 0
    captured = capsys.readouterr()
    assert ("100%|" in captured.err) is bar  # tqdm's "bench: 100%|██████████| 2/2 [...]"
    assert f"-> {tmp_path / 'bench' / 'bench.md'}" in captured.out  # the one-line summary either way


def _check_shadow_sections(df: pd.DataFrame, out: Path) -> None:
    """The quick plan's shadows, crossover and terminator sections (experiments.bench.shadows)."""
    shadows = df[df["section"] == "shadows"]
    assert set(shadows["scene"]) == {"sphere", "torus"} and set(shadows["lights"]) == {1, 4}
    every = {"flat", "gouraud", "phong", "segment", "dichotomy", "blockseg", "shadowseg", "adaptive", "rowseg",
             "tile", "vrs"}
    for regime in ("frame", "amortized"):
        assert every == set(shadows.loc[shadows["shadows"] & (shadows["regime"] == regime), "method"])
    plain = shadows[~shadows["shadows"]]
    assert set(plain["method"]) == {"phong", "segment", "blockseg", "shadowseg"}
    assert all(pd.notna(r.roofline_ms) == roofline.has_roofline(r.method) for r in plain.itertuples())
    assert (shadows.loc[shadows["shadows"], "roofline_ms"].isna()).all()  # a roofline reads memory, casts no ray
    own = shadows[shadows["variant"] == "phong"]
    assert (own["speedup"] == 1.0).all() and (df["time_ms"] > 0).all() and df["wall_ms"].notna().all()
    crossover = df[df["section"] == "crossover"]
    assert set(crossover["regime"]) == {"frame"} and set(crossover["model"]) == {"blinn_phong", "ggx"}
    assert set(crossover["shadows"]) == {True, False} and set(crossover["lights"]) == {1, 4, 16}
    terminator = pd.read_csv(out / "terminator.csv")
    assert set(terminator["terminator"]) == {"offset", "hanika"} and set(terminator["density"]) == {8, 32, 128}
    assert (terminator["darkened_px"] <= terminator["band_px"]).all()
    text = (out / "bench.md").read_text()
    assert text.count("| per frame, shadows: ") == 4 and text.count("| amortized, shadows: ") == 2
    assert "## Shadow rays: every method" in text and "## Crossover: per-frame speed-up" in text
    assert (out / "plots" / "crossover_vs_lights.png").is_file()
    assert text.count("- Per frame with shadow rays, ") == 2  # one finding per light count, from this run


def test_shadow_findings_split_each_time_into_own_work_and_rays() -> None:
    """Phong's rays are its time with them less without; a method's own work is its time without rays."""
    from experiments.bench.shadow_report import shadow_findings

    rows = [("phong", True, 40.0, 1.0), ("phong", False, 10.0, 1.0), ("segment k=3", True, 36.0, 0.156),
            ("segment k=3", False, 30.0, 0.156), ("blockseg k=3", True, 20.0, 0.25)]  # blockseg: no row without
    df = pd.DataFrame([{"section": "shadows", "regime": "frame", "scene": "sphere", "lights": 1, "variant": v,
                        "shadows": on, "time_ms": t, "exact_evals_per_px": e} for v, on, t, e in rows])
    (line,) = shadow_findings(df)
    assert "Phong 40.0 ms, of which its rays 30.0 ms" in line
    assert "segment k=3 36.0 ms = 30.0 ms of its own work (3.0× Phong's without rays) + 6.0 ms of rays" in line
    assert "blockseg" not in line and "under 40.0 ms / x" in line
    assert shadow_findings(df[df["variant"] != "phong"]) == []


@pytest.mark.parametrize("args", [["--sections", "lights,bogus"], ["--repeats", "0"], ["--width", "4"],
                                  ["--warmup", "-1"]])
def test_bench_rejects_bad_arguments(tmp_path: Path, args: list[str]) -> None:
    assert main(["bench", "--out", str(tmp_path / "x"), *args]) == 2
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("component", ["both", "diffuse", "specular"])
def test_numpy_phong_equals_drjit_phong(small: Frame, component: str) -> None:
    g = numpy_gbuffer(small.gb)
    image = to_image(g, shade_numpy(g, LIGHTS, MATERIAL, component))
    phong, _ = small.shade("phong", lights=LIGHTS, material=MATERIAL, component=component)
    assert image.dtype == np.float32
    assert np.allclose(image, phong, rtol=1e-5, atol=1e-5)
    assert np.all(image[~small.valid] == 0)


@pytest.mark.parametrize("method", [m for m in sl.methods() if roofline.has_roofline(m)])
def test_roofline_kernels_run(small: Frame, method: str) -> None:
    roof = roofline.roofline(method, small.gb, small.spans, LIGHTS, k=3)
    _, m = timing.measure(roof.run)
    assert m.kernels == len(roof.parts)
    pixels = small.gb.pixels
    assert roof.part("pixel").size == pixels
    # At least the output image is written; Phong also reads coverage, N, V and p.
    assert roof.bytes >= 12 * pixels
    if method == "phong":
        assert roof.bytes == pixels * (1 + 3 * 12 + 12)


def test_floor_kernels_run(small: Frame) -> None:
    layout = segment_layout(small.gb, small.spans, 3, "extrapolate")
    for fn in (roofline.power_floor(small.gb, 3), roofline.gather_floor(small.gb, layout, 5)):
        _, m = timing.measure(fn)
        assert m.kernels == 1


@pytest.mark.parametrize("method, params", [("segment", {"k": 3}), ("segment", {"k": 2, "end": "clamp"}),
                                            ("dichotomy", {"k": 3}), ("dichotomy", {"k": 2, "approx": "exact"})])
def test_thread_per_segment_gives_the_same_image(small: Frame, method: str, params: dict) -> None:
    fn = get_method(method).fn
    images = [np.array(fn(small.gb, small.spans, lights=LIGHTS, material=MATERIAL, component="both",
                          threads=threads, **params).image) for threads in ("pixel", "segment")]
    assert np.array_equal(*images)
    with pytest.raises(ValueError, match="threads 'warp' is unknown"):
        fn(small.gb, small.spans, lights=LIGHTS, material=MATERIAL, component="both", threads="warp", **params)


@pytest.mark.parametrize("method, params", [("flat", {}), ("gouraud", {}), ("phong", {}), ("segment", {"k": 3}),
                                            ("dichotomy", {"k": 3}), ("dichotomy", {"k": 2, "approx": "quadratic"})])
def test_a_sweep_over_scalars_compiles_once(small: Frame, method: str, params: dict) -> None:
    """Twenty values of n (and of k_d, k_s, light directions and intensities): the first call
    may compile; the other nineteen reuse its kernels."""
    counter = timing.KernelCounter()
    for i, n in enumerate(np.linspace(1.0, 200.0, 20)):
        material = sl.Material(kd=0.2 + 0.03 * i, ks=0.5 - 0.02 * i, n=float(n))
        lights = (sl.DirectionalLight((-1.0, -1.0 + 0.1 * i, -1.0), intensity=1.0 + i),
                  sl.PointLight((2.0, 2.0 - 0.1 * i, 3.0), intensity=10.0 + i))
        shade = functools.partial(sl.shade_image, small.gb, small.spans, method, lights=lights,
                                  material=material, **params)
        _, m = timing.measure(shade, counter=counter)
        if i == 0:
            first = counter.compiles
            assert m.kernels >= 1
    assert counter.compiles == first


def test_grey_colours_carry_one_channel(small: Frame, monkeypatch) -> None:
    """Grey material and lights: segment carries one channel, with the same image as three."""
    from shadelib.methods import segment

    grey = (sl.DirectionalLight((-1.0, -1.0, -1.0), intensity=0.8), sl.PointLight((2.0, 2.0, 3.0), intensity=9.0))
    material = sl.Material(kd=0.6, ks=0.4, n=25.0, ka=0.05)
    assert segment.is_grey(grey, material) and not segment.is_grey(LIGHTS, MATERIAL)
    one, _ = small.shade("segment", lights=grey, material=material, k=3)
    monkeypatch.setattr(segment, "is_grey", lambda lights, material: False)
    three, _ = small.shade("segment", lights=grey, material=material, k=3)
    assert np.array_equal(one, three)
