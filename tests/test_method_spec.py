"""Adding a method is one module: a method registered only here, with a parameter no other
method has, runs through a config, a sweep, its table and its plots, and its bad values are
refused at config validation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from experiments import cli
from experiments.outputs.plots import build, pareto, variant
from experiments.outputs.tables import load_results
from shadelib.methods import MethodSpec, Param, ShadingResult, methods, register, registry
from shadelib.methods.baseline import phong


def dimmed(gb, spans, *, lights, material, component, sigma=0.5) -> ShadingResult:
    """Phong times sigma (a method only this test knows)."""
    result = phong(gb, spans, lights=lights, material=material, component=component)
    return ShadingResult(result.image * sigma, result.exact_evals, result.covered)


SIGMA = Param("sigma", float, 0.5, "the factor on Phong", gt=0, le=1, label="σ={:g}")


@pytest.fixture
def mine(monkeypatch):
    """The registry with ``mine`` added for this test only."""
    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))
    register(MethodSpec("mine", dimmed, (SIGMA,), order=2.5))


def config(folder: Path, sigma: list) -> Path:
    data = {
        "name": "mine",
        "image": {"width": 32, "height": 32},
        "scenes": [{"name": "sphere", "shape": "uv_sphere", "density": 8}],
        "lights": [{"type": "directional", "direction": [-1.0, -1.0, -1.0]}],
        "sweep": {"method": ["phong", "mine", "segment"], "sigma": sigma, "k": [1]},
        "metrics": {"perceptual": False},
        "timing": {"warmup": 0, "repeats": 1},
    }
    path = folder / "mine.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_a_method_registered_in_a_test_runs_through_sweep_table_and_plot(tmp_path: Path, mine) -> None:
    out = tmp_path / "out"
    assert cli.main(["run", str(config(tmp_path, [0.5, 1.0])), "--out", str(out), "--no-progress"]) == 0
    rows = pd.read_csv(out / "results.csv")
    assert "sigma" in list(rows.columns[rows.columns.get_loc("method") + 1:rows.columns.get_loc("n")])
    by_method = {m: part for m, part in rows.groupby("method")}
    # sigma is mine's alone: phong and segment run once, not once per sigma, with no sigma.
    assert len(by_method["phong"]) == len(by_method["segment"]) == 1
    assert by_method["phong"]["sigma"].isna().all() and by_method["segment"]["sigma"].isna().all()
    dim = by_method["mine"].set_index("sigma")
    assert sorted(dim.index) == [0.5, 1.0] and dim["k"].isna().all()
    # Against the phong reference: sigma times phong is off by exactly 1 - sigma, relatively.
    assert dim.loc[1.0, "max_rel_err"] == 0
    assert np.isclose(dim.loc[0.5, "mean_rel_err"], 0.5) and np.isclose(dim.loc[0.5, "max_rel_err"], 0.5)
    # Its table lists it in its spec's order (after phong, before segment), its plots by its label.
    table = (out / "table.md").read_text()
    assert table.index("| phong") < table.index("| mine") < table.index("| segment")
    assert "sigma" in table.splitlines()[next(i for i, l in enumerate(table.splitlines()) if "| method" in l)]
    assert variant(dim.reset_index().iloc[0]) == "mine σ=0.5"
    (figure,) = build(pareto(load_results(out / "results.csv"))).values()
    legend = {t.get_text() for t in figure.legends[0].get_texts()}
    assert {"mine σ=0.5", "mine σ=1", "segment"} <= legend
    assert (out / "plots" / "pareto_phong_both_n20.png").is_file()


@pytest.mark.parametrize("sigma, problem", [
    ([0.5, 0], "sweep.sigma[1]: Input should be greater than 0"),
    ([2.0], "sweep.sigma[0]: Input should be less than or equal to 1"),
    (["a"], "sweep.sigma[0]: Input should be a valid number"),
])
def test_a_bad_value_of_its_parameter_is_refused_with_its_key(tmp_path: Path, capsys, mine, sigma: list,
                                                             problem: str) -> None:
    out = tmp_path / "out"
    assert cli.main(["run", str(config(tmp_path, sigma)), "--out", str(out), "--no-progress"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert problem in line and "mine.yaml" in line
    assert not out.exists()


def test_the_parameter_exists_only_while_its_method_is_registered(tmp_path: Path, capsys) -> None:
    assert "mine" not in methods()
    assert cli.main(["run", str(config(tmp_path, [0.5])), "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "sweep.method[1]: unknown method 'mine'" in err and "sweep.sigma: unknown key" in err


def test_a_shared_parameter_keeps_one_type_and_range(monkeypatch) -> None:
    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))
    with pytest.raises(ValueError, match="parameter 'k' is declared twice"):
        register(MethodSpec("wider", dimmed, (Param("k", int, 2, ge=0, le=20),)))


def test_a_method_refuses_a_choice_of_a_shared_parameter_it_does_not_take(tmp_path: Path, capsys) -> None:
    path = config(tmp_path, [0.5])
    data = yaml.safe_load(path.read_text())
    data["sweep"] = {"method": ["dichotomy"], "end": ["extrapolate", "clamp"]}
    path.write_text(yaml.safe_dump(data))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "sweep.end: end 'clamp' does not apply to dichotomy (allowed: dichotomy: extrapolate)" in err


def test_register_method_by_parameter_names_takes_the_shared_parameters(monkeypatch) -> None:
    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))
    registry.register_method("named", dimmed, params=("k", "max_angle"), summary="by names")
    spec = methods()["named"]
    assert spec.params == ("k", "max_angle") and spec.param("k").fits_width and spec.summary == "by names"
    with pytest.raises(ValueError, match="parameter 'sigma2' is declared by no registered method"):
        registry.register_method("unnamed", dimmed, params=("sigma2",))


@pytest.mark.parametrize("method, params, match", [
    ("adaptive", {"tau": 1.0}, r"tau must be a number in \(0, 1\), got 1.0"),
    ("adaptive", {"tau": True}, r"tau must be a number in \(0, 1\), got True"),
    ("rowseg", {"max_angle": 181.0}, r"max_angle must be a number in \[0, 180\], got 181.0"),
    ("tile", {"max_depth": -0.1}, "max_depth must be a number >= 0, got -0.1"),
    ("vrs", {"max_depth": float("nan")}, "max_depth must be a number >= 0, got nan"),
])
def test_kernels_check_their_numbers_by_their_specs(sphere, method: str, params: dict, match: str) -> None:
    from conftest import LIGHTS, MATERIAL

    import shadelib as sl

    with pytest.raises(ValueError, match=match):
        sl.shade_image(sphere.gb, sphere.spans, method, lights=LIGHTS, material=MATERIAL, **params)


def test_rooflines_write_what_each_spec_carries_per_end_point(sphere) -> None:
    import shadelib as sl
    from shadelib.measure import roofline as rl
    from shadelib.methods import get_method

    lights = (sl.DirectionalLight((-1.0, -1.0, -1.0)), sl.DirectionalLight((1.0, 0.0, -1.0)),
              sl.PointLight((2.0, 2.0, 3.0), 10.0))
    # dichotomy: z, then N·L and N·H per light, and one falloff per point light; segment: RGB.
    assert get_method("dichotomy").carries.floats(lights) == 1 + 2 * 3 + 1
    assert get_method("dichotomy").carries.gathers(lights) == 1 + 2 * (2 * 3 + 1)
    for method, floats in (("dichotomy", 8), ("segment", 3)):
        assert rl.roofline(method, sphere.gb, sphere.spans, lights, k=2).part("end").writes == floats
    # Grey colours: segment carries one channel (gathered at both ends), dichotomy the same floats.
    assert get_method("segment").carries.gathers(lights, grey=True) == 2
    assert get_method("dichotomy").carries.gathers(lights, grey=True) == get_method("dichotomy").carries.gathers(lights)


def test_a_method_registered_in_a_test_gets_the_roofline_its_spec_names(sphere, monkeypatch) -> None:
    from conftest import LIGHTS

    from shadelib.measure import roofline as rl
    from shadelib.methods import EndPoints

    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))
    assert not rl.has_roofline("mine")
    register(MethodSpec("mine", dimmed, (SIGMA,), roofline="pixel"))
    register(MethodSpec("ends", dimmed, (), carries=EndPoints(5), roofline="end_points"))
    assert rl.roofline("mine", sphere.gb, sphere.spans, LIGHTS).bytes == \
        rl.roofline("phong", sphere.gb, sphere.spans, LIGHTS).bytes
    assert rl.roofline("ends", sphere.gb, sphere.spans, LIGHTS, k=2).part("end").writes == 5
    with pytest.raises(ValueError, match="no roofline for method 'blockseg'; methods with one: .*phong"):
        rl.roofline("blockseg", sphere.gb, sphere.spans, LIGHTS)
    with pytest.raises(ValueError, match="roofline 'rows' is unknown; allowed: pixel, vertex, triangle, end_points"):
        MethodSpec("bad", dimmed, roofline="rows")
    with pytest.raises(ValueError, match="roofline 'end_points' needs carries"):
        MethodSpec("bad", dimmed, roofline="end_points")


def test_every_access_pattern_has_a_roofline_model() -> None:
    from shadelib.measure import roofline as rl

    assert set(rl.MODELS) == set(registry.ROOFLINES)


def test_the_bench_splits_and_counts_what_the_specs_declare(monkeypatch) -> None:
    from experiments.bench import plan, report
    from shadelib.methods import EndPoints

    assert [m for m in methods() if plan.combined(m)] == ["segment", "dichotomy"]
    assert not plan.combined("numpy") and not plan.Variant("power_floor").combined
    # the bench's lights are grey: segment gathers one channel at both ends, three with RGB lights
    assert (report.gathers_per_pixel("segment", 4), report.gathers_per_pixel("segment", 4, rgb=True)) == (2, 6)
    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))
    register(MethodSpec("ends", dimmed, (), carries=EndPoints(2, per_light=1), roofline="end_points"))
    assert plan.Variant("ends").combined and report.gathers_per_pixel("ends", 4) == 2 * (2 + 4)
