"""Shadows against the truth: the truth's cast shadows, the regions they give (shadow edges
reported apart, shadowed pixels measured), and the shadows axis of a sweep."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy.ndimage import binary_erosion
from test_validation import one_problem

import shadelib as sl
from experiments import cli
from experiments.config import load_config, validate_config
from experiments.outputs.tables import load_results, tables
from experiments.sweep.grid import expand
from experiments.sweep.runkey import RunHasher
from experiments.sweep.runs import matches, select_runs
from experiments.sweep.store import columns
from shadelib.measure import io, regions
from shadelib.render import reference
from shadelib.methods import registry

CAMERA = sl.Camera(width=96, height=96, origin=(0.0, 2.5, 5.0), target=(0.0, -0.5, 0.0), fov=45.0)
#: From above and to the side: the sphere's shadows fall on the ground in view.
LIGHTS = (sl.DirectionalLight((0.4, -1.0, -0.3)), sl.PointLight((-2.0, 3.0, 2.0), intensity=8.0))
MATERIAL = sl.Material(kd=(0.7, 0.6, 0.5), ks=0.3, n=25, ka=0.05)


def ground(y: float = -1.0, half: float = 4.0) -> sl.TriangleMesh:
    """A square facing up under the unit sphere: a plane is its own smooth surface."""
    corners = np.array([[-half, y, -half], [half, y, -half], [half, y, half], [-half, y, half]])
    return sl.TriangleMesh("ground", corners, np.tile([0.0, 1.0, 0.0], (4, 1)), np.array([[0, 2, 1], [0, 3, 2]]))


@pytest.fixture(scope="module")
def sphere_truth() -> reference.GroundTruth:
    return reference.render_ground_truth(sl.merge_meshes([sl.uv_sphere(16), ground()]), CAMERA, LIGHTS, MATERIAL)


# --- the truth's cast shadows ---------------------------------------------------------------


def test_the_truth_of_a_sphere_over_a_plane_is_the_analytic_sphere_casting_its_shadows(sphere_truth) -> None:
    """The model on the same smooth surface, lights masked by the truth's shadows, is Mitsuba's
    render everywhere (shadows included); without the mask the two differ exactly in the shadows."""
    mesh = sl.merge_meshes([sl.uv_sphere(16), ground()])
    assert sphere_truth.surface.startswith("analytic sphere + ")
    shadowed = sphere_truth.shadowed
    assert shadowed.shape == (96, 96, 2) and (shadowed.sum(axis=(0, 1)) > 150).all()
    assert not (shadowed & ~sphere_truth.valid[..., None]).any()
    inside = binary_erosion(sphere_truth.valid, iterations=2) & (sphere_truth.image.min(axis=-1) > 1e-3)
    model = reference.phong_on_smooth_surface(mesh, CAMERA, LIGHTS, MATERIAL, shadowed=shadowed)
    rel = np.abs(model - sphere_truth.image).max(axis=-1) / sphere_truth.image.max(axis=-1).clip(1e-3)
    assert (inside & shadowed.any(axis=-1)).sum() > 300 and rel[inside].max() < 1e-4
    unshadowed = reference.phong_on_smooth_surface(mesh, CAMERA, LIGHTS, MATERIAL)
    differs = np.abs(unshadowed - sphere_truth.image).max(axis=-1) > 1e-3 * sphere_truth.image.max(axis=-1)
    assert np.array_equal(differs & inside, shadowed.any(axis=-1) & inside)


def test_a_lone_sphere_casts_no_shadow_and_a_torus_shadows_itself() -> None:
    """A point facing away from the light is dark, not shadowed: a convex surface's terminator
    is no shadow edge; the torus' far rim falls into the shadow of its near side."""
    light = (sl.DirectionalLight((1.0, -0.3, 0.0)),)
    camera = sl.Camera(width=64, height=64, origin=(0.0, 2.0, 3.0))
    sphere = reference.render_ground_truth(sl.uv_sphere(16), camera, light, MATERIAL)
    assert sphere.valid.sum() > 500 and not sphere.shadowed.any()
    ring = reference.render_ground_truth(sl.torus(12), camera, light, MATERIAL, torus_segments=128)
    assert ring.shadowed[..., 0].sum() > 50
    assert np.allclose(ring.image[ring.shadowed[..., 0]], MATERIAL.ka)  # the ambient term alone


# --- shadow edges and the regions ------------------------------------------------------------


def test_shadow_edges_are_the_covered_pixels_next_to_a_change_of_visibility() -> None:
    covered = np.ones((6, 7), bool)
    covered[:, 6] = False
    shadowed = np.zeros((6, 7, 2), bool)
    shadowed[:, 3:, 0] = True  # light 0: a vertical edge between columns 2 and 3
    shadowed[0, 0, 1] = True  # light 1: one dark corner pixel
    edge = regions.shadow_edges(shadowed, covered)
    want = np.zeros_like(covered)
    want[:, 2:4] = True
    want[:2, :2] = True
    assert np.array_equal(edge, want)  # column 6 is uncovered: neither an edge nor a change
    assert not regions.shadow_edges(np.ones((6, 7, 1), bool), covered).any()
    with pytest.raises(ValueError, match="shadowed must be an"):
        regions.shadow_edges(shadowed[..., 0], covered)
    with pytest.raises(ValueError, match="shadowed must be an"):
        regions.shadow_edges(shadowed.astype(float), covered)


def test_region_masks_put_shadow_edges_after_silhouette_and_mismatch() -> None:
    test = np.zeros((9, 9), bool)
    test[2:7, 2:7] = True
    ref = test.copy()
    ref[2:7, 7] = True  # column 7 covered once: columns 6 and 7 are silhouette
    apart = np.zeros_like(test)
    apart[3, 3] = True
    edge = np.zeros_like(test)
    edge[2:7, 3] = edge[2:7, 6] = True
    got = regions.region_masks(test, ref, apart=apart, shadow_edge=edge, outside_model=edge)
    both = test & ref
    parts = (got.interior, got.silhouette, got.mismatch, got.shadow_edge)
    assert sum(p.astype(int) for p in parts).max() == 1 and np.array_equal(np.logical_or.reduce(parts), both)
    assert np.argwhere(got.shadow_edge)[:, 1].tolist() == [3] * 4 and not got.shadow_edge[3, 3]
    assert not regions.region_masks(test, ref).shadow_edge.any()
    with pytest.raises(ValueError, match="shadow_edge must be a 2-D boolean mask"):
        regions.region_masks(test, ref, shadow_edge=edge.astype(int))


# --- the mesh's shadows against the truth's --------------------------------------------------


def mesh_shadows(gb: sl.GBuffer, lights: tuple, terminator: str = "offset") -> np.ndarray:
    """Each light's shadow at each pixel as per-pixel Phong with shadows tests it."""
    from shadelib.shading import light_terms
    from shadelib.visibility import shadows_of

    terms = light_terms(gb.n_shading, gb.p, gb.v, lights, prim=gb.prim_id, shadows=shadows_of(gb, terminator))
    return np.stack([np.array(v == 0.0).reshape(gb.height, gb.width) for v in terms.visibility], axis=-1)


def test_phong_with_shadows_agrees_with_the_truth_inside_the_shadows(sphere_truth) -> None:
    """On the plane the mesh is the surface itself: where mesh and truth both shadow a light,
    away from the shadow's edge, per-pixel Phong with shadows is the truth (the ambient term and
    the other light); without shadows it is far off there."""
    gb = sl.render_gbuffer(sl.Scene((sl.uv_sphere(64), ground()), CAMERA))
    spans = sl.find_spans(gb)
    image = sl.shade_image(gb, spans, "phong", lights=LIGHTS, material=MATERIAL, shadows=True).to_numpy(gb)
    truth = reference.render_ground_truth(sl.merge_meshes([sl.uv_sphere(64), ground()]), CAMERA, LIGHTS, MATERIAL)
    valid = gb.to_numpy("valid") & truth.valid
    shadowed = mesh_shadows(gb, LIGHTS)
    agree = valid & (shadowed == truth.shadowed).all(axis=-1)
    assert (valid & ~agree).sum() < 0.02 * truth.shadowed.any(axis=-1).sum()  # a dense sphere's outline
    inside = agree & truth.shadowed.any(axis=-1) & ~regions.shadow_edges(truth.shadowed, truth.valid)
    assert inside.sum() > 300
    def rel(a: np.ndarray) -> np.ndarray:
        return (np.abs(a - truth.image).max(axis=-1) / truth.image.max(axis=-1).clip(1e-3))[inside]

    assert rel(image).max() < 1e-4
    plain = sl.shade_image(gb, spans, "phong", lights=LIGHTS, material=MATERIAL).to_numpy(gb)
    assert rel(plain).min() > 1e-2


# --- the shadows axis of a sweep -------------------------------------------------------------

ROOT = Path(__file__).resolve().parent.parent
#: The still life (cast shadows on its ground) at 96x72: shadows off and on, three methods, both references.
STILL: dict[str, Any] = {
    "name": "still",
    "image": {"width": 96, "height": 72},
    "scenes": [{"name": "still_life", "shape": "mitsuba", "file": str(ROOT / "configs/scenes/still_life.xml")}],
    "lights": [{"type": "directional", "direction": [-1.0, -1.0, -1.0], "intensity": 0.8},
               {"type": "point", "position": [1.5, 2.5, 2.5], "intensity": 5.0}],
    "material": {"kd": 0.7, "ks": 0.3, "n": 30},
    "sweep": {"method": ["phong", "segment", "shadowseg"], "k": [2], "shadows": [False, True],
              "terminator": ["offset", "hanika"]},
    "ref": ["phong", "ground_truth"],
    "timing": {"enabled": False},
    "metrics": {"perceptual": False},
    "images": {"select": [{"method": "segment"}]},
}
SHADOW_COLUMNS = ("shadow_px", "shadow_edge_px", "shadow_edge_mean_rel_err", "shadow_edge_max_abs_err")


@pytest.fixture(scope="module")
def still_sweep(tmp_path_factory) -> tuple[pd.DataFrame, Path]:
    out = tmp_path_factory.mktemp("still") / "out"
    config = out.parent / "still.yaml"
    config.write_text(yaml.safe_dump(STILL, sort_keys=False))
    assert cli.main(["run", str(config), "--out", str(out), "--no-progress"]) == 0
    return pd.read_csv(out / "results.csv"), out


def _row(rows: pd.DataFrame, method: str, shadows: bool, ref: str, terminator: str = "offset") -> pd.Series:
    (i,) = rows.index[(rows.method == method) & (rows.shadows == shadows) & (rows.ref == ref)
                      & (rows.terminator == terminator)]
    return rows.loc[i]


def test_a_sweep_with_shadows_off_and_on_reports_them_apart(still_sweep) -> None:
    rows, _ = still_sweep
    assert list(rows.columns) == list(columns()) and (rows.status == "ok").all() and len(rows) == 18
    off, on = rows[~rows.shadows], rows[rows.shadows]
    assert off[list(SHADOW_COLUMNS)].isna().all().all()  # without shadows nothing of them is measured
    assert (on.shadow_px > 0).all() and (on.shadow_edge_px > 0).all() and on.shadow_edge_max_abs_err.notna().all()
    # with shadows, the truth's cast shadows are inside the model: what is left outside is a small rest
    for method in ("phong", "segment", "shadowseg"):
        plain, shadowed = _row(rows, method, False, "ground_truth"), _row(rows, method, True, "ground_truth")
        assert plain.outside_model_px > shadowed.shadow_px / 2  # without shadows, the cast shadows are outside
        assert shadowed.outside_model_px < plain.outside_model_px / 4
        assert shadowed.interior_px + shadowed.shadow_edge_px > plain.interior_px  # more is measured
    assert _row(rows, "phong", True, "phong").shadow_edge_max_abs_err == 0.0  # the reference itself
    # shadowseg shades exactly where a segment's end points disagree on visibility: better at the edges, dearer
    seg, vis = _row(rows, "segment", True, "phong"), _row(rows, "shadowseg", True, "phong")
    assert vis.shadow_edge_mean_rel_err < seg.shadow_edge_mean_rel_err
    assert vis.exact_evals_per_px > seg.exact_evals_per_px
    # without shadows shadowseg is segment
    assert _row(rows, "shadowseg", False, "phong").mean_rel_err == _row(rows, "segment", False, "phong").mean_rel_err


def test_the_error_images_carry_the_shadow_edges(still_sweep) -> None:
    rows, out = still_sweep
    row = _row(rows, "segment", True, "ground_truth")
    channels = io.read_exr(out / "images" / f"{row.image}.exr")
    assert channels["shadow_edge"].sum() == row.shadow_edge_px
    assert not (channels["shadow_edge"] * channels["interior"]).any()
    assert not io.read_exr(out / "images" / f"{_row(rows, 'segment', False, 'ground_truth').image}.exr")[
        "shadow_edge"].any()


def test_shadows_off_by_default_keeps_every_run_key() -> None:
    """The committed results' run hashes are those of their configs with the axis in place."""
    for name in ("quick", "mitsuba"):
        cfg, _ = load_config(ROOT / "configs" / f"{name}.yaml")
        hasher = RunHasher(cfg, ROOT / "configs")
        with (ROOT / "results" / name / "results.csv").open(newline="") as f:
            committed = {r["run_hash"] for r in csv.DictReader(f)}
        assert cfg.sweep.shadows == [False]
        assert {hasher.row_hash(run, ref) for run in expand(cfg) for ref in cfg.ref} == committed
    on = [run for run in expand(validate_config(STILL)) if run.shadows]
    assert {run.key.split("|shadows=True")[1] for run in on} == {"", "|terminator=hanika"}  # offset: the default


def _config(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "ok.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.mark.parametrize("shadows, says", [
    ([1], "sweep.shadows[0]"), (["yes"], "sweep.shadows[0]"), ([], "sweep.shadows"), (True, "sweep.shadows"),
])
def test_shadows_must_be_a_list_of_booleans(tmp_path: Path, shadows: Any, says: str) -> None:
    msg = one_problem(tmp_path, {**STILL, "sweep": {**STILL["sweep"], "shadows": shadows}})
    assert f": {says}: " in msg


def test_shadows_on_a_scene_lit_only_from_behind_are_refused(tmp_path: Path) -> None:
    # the file's camera looks from (0, 1.5, 4.2) at (0, 0.45, 0): these lights are straight behind the scene
    behind = [{"type": "directional", "direction": [0.0, 0.25, 1.0]},
              {"type": "point", "position": [0.0, -9.0, -37.8], "intensity": 5.0}]
    msg = one_problem(tmp_path, {**STILL, "lights": behind})
    assert ": sweep.shadows: " in msg and "behind scene 'still_life'" in msg
    load_config(_config(tmp_path, {**STILL, "lights": behind,
                                   "sweep": {**STILL["sweep"], "shadows": [False], "terminator": ["offset"]}}))
    load_config(_config(tmp_path, {**STILL, "lights": [behind[0], STILL["lights"][0]]}))  # one light in front


def test_shadows_need_methods_that_test_visibility(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))
    registry.register_method("blind", lambda gb, spans, lights, material, component, **_: None, summary="no shadows")
    msg = one_problem(tmp_path, {**STILL, "sweep": {**STILL["sweep"], "method": ["phong", "blind"]}})
    assert ": sweep.shadows: " in msg and "blind cannot" in msg
    load_config(_config(tmp_path, {**STILL, "sweep": {"method": ["phong", "blind"], "shadows": [False]}}))


def test_tables_and_plots_keep_shadows_off_and_on_apart(still_sweep) -> None:
    rows, out = still_sweep
    table = (out / "table.md").read_text()
    assert "| shadows" in table.splitlines()[2] and table.count("| True ") == 2 * table.count("| False ")
    plots = {p.name for p in (out / "plots").iterdir()}
    for stem in ("error_vs_k_phong_both_n30", "strip_still_life_n30_both_ground_truth"):
        assert {f"{stem}.png", f"{stem}_shadows.png"} <= plots


@pytest.mark.parametrize("old", ["no column", "empty cells"])
def test_results_from_before_the_axis_read_as_without_shadows(tmp_path: Path, old: str) -> None:
    """A results file written before the axis (or rows --resume kept from one) ran without shadows."""
    committed = pd.read_csv(ROOT / "results" / "quick" / "results.csv")
    before = committed.drop(columns=["shadows"], errors="ignore")
    if old == "empty cells":
        before["shadows"] = np.nan
    before.to_csv(tmp_path / "results.csv", index=False)
    df = load_results(tmp_path / "results.csv")
    assert len(df) == (committed["status"] == "ok").sum()
    assert df["shadows"].dtype == bool and not df["shadows"].any()
    assert all("shadows" not in table.columns for _, table in tables(df))  # a flag never set is no column


def test_only_and_image_selectors_name_shadows() -> None:
    runs = expand(validate_config(STILL))
    assert len(runs) == 9 and sum(r.shadows for r in runs) == 6  # without shadows, no terminator
    for text, want in (("true", True), ("True", True), ("false", False)):
        picked = select_runs(runs, {"shadows": [text], "method": ["segment"], "terminator": ["offset"]})
        assert len(picked) == 1 and picked[0].shadows is want
    assert [r.terminator for r in runs if matches(r, {"method": "phong", "shadows": True})] == ["offset", "hanika"]


def test_the_terminator_moves_the_mesh_shadow_rays_only(still_sweep) -> None:
    rows, _ = still_sweep
    assert (rows[~rows.shadows].terminator == "offset").all()  # no rays, no terminator: one run each
    for method in ("phong", "segment", "shadowseg"):
        offset, hanika = (_row(rows, method, True, "ground_truth", t) for t in ("offset", "hanika"))
        assert (offset.shadow_px, offset.shadow_edge_px) == (hanika.shadow_px, hanika.shadow_edge_px)  # the truth's
        assert offset.outside_model_px != hanika.outside_model_px  # where the mesh's rays disagree with the truth's
    mesh = [_row(rows, "phong", True, "phong", t) for t in ("offset", "hanika")]
    assert mesh[0].shadow_px != mesh[1].shadow_px and mesh[0].shadow_edge_px != mesh[1].shadow_edge_px


@pytest.mark.parametrize("sweep, key, says", [
    ({"shadows": [False], "terminator": ["hanika"]}, "sweep.terminator", "casts none"),
    ({"terminator": ["bogus"]}, "sweep.terminator[0]", "allowed: offset, hanika"),
    ({"terminator": []}, "sweep.terminator", "at least 1"),
])
def test_terminators_are_checked(tmp_path: Path, sweep: dict, key: str, says: str) -> None:
    msg = one_problem(tmp_path, {**STILL, "sweep": {**STILL["sweep"], **sweep}})
    assert f": {key}: " in msg and says in msg
