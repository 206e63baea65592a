"""The physically based ground truth: the Mitsuba BSDF plugin, the tie between Mitsuba's
render and shadelib's shading, the dense torus, region masks, and sweeps against it."""

from __future__ import annotations

import csv
from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest
import yaml
from scipy.ndimage import binary_erosion

import shadelib
import shadelib as sl
from experiments import cli
from experiments.sweep.references import GroupReferences
from shadelib.measure import metrics, regions, timing
from shadelib.render import reference

CAMERA = sl.Camera(width=96, height=96)
LIGHTS = (sl.DirectionalLight((-1.0, -1.0, -1.0)), sl.PointLight((2.0, 1.5, 3.0), intensity=(6.0, 5.0, 4.0)))
MATERIAL = sl.Material(kd=(0.7, 0.6, 0.5), ks=0.3, n=25, ka=0.02)


def interior_of(valid: np.ndarray, image: np.ndarray, threshold: float = 1e-3) -> np.ndarray:
    """Covered pixels away from the outline, with every channel above the threshold."""
    return binary_erosion(valid, iterations=2) & (image.min(axis=-1) > threshold)


def max_rel(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    return float((np.abs(a - b)[mask] / b[mask]).max())


def test_bsdf_eval_is_the_shading_model() -> None:
    bsdf = mi.load_dict({"type": reference.BSDF_NAME, "kd": mi.ScalarColor3f(0.7, 0.6, 0.5),
                         "ks": mi.ScalarColor3f(0.3), "n": 25.0, "component": "both"})
    rng = np.random.default_rng(1)
    wi, wo = (rng.normal(size=(64, 3)) for _ in range(2))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), wo[:, 2]  # viewer above; light on either side
    wi, wo = (v / np.linalg.norm(v, axis=1, keepdims=True) for v in (wi, wo))
    si = dr.zeros(mi.SurfaceInteraction3f, 64)
    si.wi = mi.Vector3f(*wi.T)
    got = np.array(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(*wo.T))).T
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=1, keepdims=True)
    cos = wo[:, 2:3]
    want = np.where(cos > 0, np.array([0.7, 0.6, 0.5]) * cos + 0.3 * np.maximum(h[:, 2:3], 0) ** 25, 0.0)
    assert np.allclose(got, want, rtol=1e-5, atol=1e-7)
    assert (cos <= 0).any() and (cos > 0).any()


@pytest.mark.parametrize("component", ["diffuse", "specular", "both"])
@pytest.mark.parametrize("lobe", ["blinn_phong", "ggx"])
def test_phong_on_the_smooth_sphere_equals_mitsuba(component: str, lobe: str) -> None:
    """Same model, units and conventions in both worlds: to 1e-4 relative on interior pixels."""
    mesh = sl.uv_sphere(16)
    material = MATERIAL if lobe == "blinn_phong" else sl.Material(kd=0.6, ks=0.05, model="ggx", roughness=0.3)
    truth = reference.render_ground_truth(mesh, CAMERA, LIGHTS, material, component)
    model = reference.phong_on_smooth_surface(mesh, CAMERA, LIGHTS, material, component)
    inside = interior_of(truth.valid, truth.image)
    assert inside.sum() > 2000
    assert max_rel(model, truth.image, inside) < 1e-4
    assert truth.surface == "analytic sphere"


def test_phong_on_the_dense_torus_equals_mitsuba() -> None:
    """Seen orthographically along the light, every visible point is lit (no cast shadow)."""
    camera = sl.Camera(width=96, height=96, origin=(0.0, 1.5, 3.5), projection="orthographic", ortho_scale=1.6)
    lights = (sl.DirectionalLight((0.0, -1.5, -3.5)),)
    truth = reference.render_ground_truth(sl.torus(12), camera, lights, MATERIAL, torus_segments=256)
    model = reference.phong_on_smooth_surface(sl.torus(12), camera, lights, MATERIAL, torus_segments=256)
    inside = interior_of(truth.valid, truth.image)
    assert inside.sum() > 1500
    assert max_rel(model, truth.image, inside) < 1e-4
    assert "65536 triangles" in truth.surface


def test_dense_torus_is_dense_enough() -> None:
    """Doubling the stand-in torus changes the image far less than the error being measured."""
    camera = sl.Camera(width=128, height=128, origin=(0.0, 1.2, 3.6))
    lights, material = (sl.DirectionalLight((-1.0, -1.0, -1.0)),), sl.Material(n=30)
    half, full = (reference.render_ground_truth(sl.torus(12), camera, lights, material, torus_segments=s)
                  for s in (reference.TORUS_SEGMENTS // 2, reference.TORUS_SEGMENTS))
    both = half.valid & full.valid
    change = metrics.error_metrics(half.image, full.image, both)["mean_rel_err"]
    gb = sl.render_gbuffer(sl.Scene(sl.torus(96), camera))  # the densest torus the shipped configs use
    phong = sl.shade_image(gb, sl.find_spans(gb), "phong", lights=lights, material=material).to_numpy(gb)
    interior = regions.region_masks(gb.to_numpy("valid"), full.valid).interior
    measured = metrics.error_metrics(phong, full.image, interior)["mean_rel_err"]
    assert change < 0.1 * measured


def test_pixel_centre_render_is_deterministic_and_supersampling_smooths_the_outline() -> None:
    mesh = sl.uv_sphere(16)
    a, b = (reference.render_ground_truth(mesh, CAMERA, LIGHTS, MATERIAL) for _ in range(2))
    assert np.array_equal(a.image, b.image)
    aa = reference.render_ground_truth(mesh, CAMERA, LIGHTS, MATERIAL, spp=64)
    inside = interior_of(a.valid, a.image)
    assert np.abs(aa.image - a.image)[inside].mean() < 0.01
    outline = a.valid & ~binary_erosion(a.valid)
    lum, lum_aa = a.image.mean(axis=-1), aa.image.mean(axis=-1)
    assert (lum_aa[outline] < lum[outline]).mean() > 0.5  # partly covered pixels get darker


def test_ground_truth_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="spp"):
        reference.render_ground_truth(sl.uv_sphere(8), CAMERA, LIGHTS, MATERIAL, spp=0)
    with pytest.raises(ValueError, match="component"):
        reference.render_ground_truth(sl.uv_sphere(8), CAMERA, LIGHTS, MATERIAL, "glossy")
    with pytest.raises(ValueError, match="lights"):
        reference.render_ground_truth(sl.uv_sphere(8), CAMERA, [], MATERIAL)


def test_region_masks_split_the_pixels_covered_in_both() -> None:
    test = np.zeros((9, 9), bool)
    test[2:7, 2:7] = True
    ref = np.zeros_like(test)
    ref[2:7, 3:8] = True
    shadow = np.zeros_like(test)
    shadow[4, 4] = True
    apart = np.zeros_like(test)
    apart[3, 4] = apart[2, 3] = apart[0, 0] = True  # interior, silhouette, uncovered
    interior, silhouette, mismatch, _ = regions.region_masks(test, ref, outside_model=shadow, apart=apart)
    both = test & ref
    assert not (interior & silhouette).any() and not (interior & mismatch).any() and not (silhouette & mismatch).any()
    assert ((interior | silhouette | mismatch | shadow) & both).sum() == both.sum()
    assert silhouette[2:7, 3].all() and silhouette[2:7, 6].all()  # next to the columns covered once
    assert np.argwhere(mismatch).tolist() == [[3, 4]]  # silhouette first; never an uncovered pixel
    assert interior[3, 5] and not interior[4, 4] and not interior[3, 4]
    assert not regions.region_masks(test, ref).mismatch.any()
    with pytest.raises(ValueError, match="differ in shape"):
        regions.region_masks(test, ref[:8])
    with pytest.raises(ValueError, match="apart must be a 2-D boolean mask"):
        regions.region_masks(test, ref, apart=apart.astype(float))


def test_hits_apart() -> None:
    a = np.zeros((2, 3, 3))
    b = a.copy()
    b[0, 1] = [0.3, 0.4, 0.0]  # 0.5 away
    tolerance = np.full((2, 3), 0.5)
    assert not regions.hits_apart(a, b, tolerance).any()  # at the tolerance: the same surface
    tolerance[0, 1] = 0.49
    assert np.argwhere(regions.hits_apart(a, b, tolerance)).tolist() == [[0, 1]]
    with pytest.raises(ValueError, match="test_p and reference_p"):
        regions.hits_apart(a, b[:1], tolerance)


def test_ground_truth_hit_points_lie_on_the_smooth_surface() -> None:
    gt = reference.render_ground_truth(sl.uv_sphere(8), CAMERA, LIGHTS, MATERIAL)
    radius = np.linalg.norm(gt.p, axis=-1)
    assert gt.valid.any() and np.abs(radius[gt.valid] - 1.0).max() < 1e-5 and not radius[~gt.valid].any()


def group_references(mesh: sl.TriangleMesh, camera: sl.Camera) -> GroupReferences:
    """The sweep's references of one G-buffer (no disk cache)."""
    gb = sl.render_gbuffer(sl.Scene(mesh, camera))
    spans = sl.find_spans(gb)
    lights = (sl.DirectionalLight((-1.0, -1.0, -1.0)),)
    return GroupReferences(mesh=mesh, camera=camera, lights=lights, gb=gb, spans=spans, material=sl.Material(),
                           spp=4, torus_segments=256, cache_dir=None, counter=timing.KernelCounter())


def test_torus_pixels_that_show_another_part_of_the_surface_are_a_region_of_their_own() -> None:
    """At the torus' inner occlusion boundaries the coarse mesh and the smooth torus show
    different parts of the surface at some pixels covered by both: those are ``mismatch``,
    neither interior nor silhouette, and decided by where the two hits lie."""
    camera = sl.Camera(width=96, height=96, origin=(0.0, 1.2, 3.6))
    refs = group_references(sl.torus(24), camera)
    ref, gb = refs.get("ground_truth", 30.0, "both"), refs.gb
    truth = reference.render_ground_truth(refs.mesh, camera, refs.lights, sl.Material(n=30.0), torus_segments=256)
    both = gb.to_numpy("valid") & truth.valid
    assert ref.mismatch.any() and not (ref.mismatch & ~both).any()
    assert not (ref.mismatch & (ref.interior | ref.silhouette)).any() and not (ref.interior & ref.silhouette).any()
    # Where the hits lie, computed here from the mesh: farther apart than the triangle's longest edge.
    corners = refs.mesh.positions[refs.mesh.faces[gb.to_numpy("prim_id")]]
    longest = np.linalg.norm(corners - np.roll(corners, 1, axis=-2), axis=-1).max(axis=-1)
    apart = np.linalg.norm(gb.to_numpy("p") - truth.p, axis=-1) > longest
    assert np.array_equal(ref.mismatch, both & apart & ~ref.silhouette)
    assert not (ref.interior & apart).any()
    # Another part of the surface: its normal differs more than anywhere in the interior.
    normals = reference.smooth_hits(*reference._scene([reference.smooth_surface(refs.mesh, torus_segments=256)[0]]),
                                    camera)[2]
    cos = np.einsum("...i,...i->...", np.array(normals).T.reshape(96, 96, 3), gb.to_numpy("n_shading"))
    assert cos[ref.mismatch].max() < cos[ref.interior].min()
    assert not refs.get("phong", 30.0, "both").mismatch.any()


def test_a_convex_surface_has_no_mismatch_pixels() -> None:
    """The mesh's vertices lie on a sphere: along any ray both hits are on the same part."""
    for density in (8, 16):
        ref = group_references(sl.uv_sphere(density), sl.Camera(width=96, height=96)).get("ground_truth", 30.0, "both")
        assert ref.interior.any() and not ref.mismatch.any()


def sweep_config(folder: Path) -> Path:
    config = {
        "name": "truth",
        "image": {"width": 64, "height": 64},
        "camera": {"origin": [0.0, 1.2, 3.6]},
        "scenes": [{"name": "torus", "shape": "torus", "density": 12}],
        "lights": [{"type": "directional", "direction": [-1.0, -1.0, -1.0]}],
        "sweep": {"method": ["phong", "segment"], "k": [2]},
        "ref": ["phong", "ground_truth", "ground_truth_aa"],
        "ground_truth": {"spp": 4, "torus_segments": 128},
        "timing": {"enabled": False},
        "images": {"select": [{"method": "segment"}]},
    }
    path = folder / "truth.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def test_sweep_against_ground_truth(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = sweep_config(tmp_path)
    out = tmp_path / "out"
    assert cli.main(["run", str(config), "--out", str(out), "--no-progress"]) == 0
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert sorted(r["ref"] for r in rows) == sorted(["phong", "ground_truth", "ground_truth_aa"] * 2)
    truth = [r for r in rows if r["ref"] == "ground_truth"]
    assert all(float(r["mean_rel_err"]) > 0 for r in truth)  # a 144-triangle torus is not the torus
    assert all(int(r["silhouette_px"]) > 0 and int(r["outside_model_px"]) > 0 for r in truth)  # shadows
    assert all(r["de2000_mean"] and r["flip_mean"] and r["ssim"] for r in rows)
    phong = [r for r in rows if r["ref"] == "phong" and r["method"] == "phong"]
    assert float(phong[0]["mean_rel_err"]) == 0 and float(phong[0]["de2000_mean"]) == 0
    channels = shadelib.measure.io.read_exr(out / "images" / f"{truth[0]['image'] or truth[1]['image']}.exr")
    assert {"interior", "silhouette", "mismatch", "rel_err"} <= set(channels)
    shown = next(r for r in truth if r["image"])
    assert int(channels["mismatch"].sum()) == int(shown["mismatch_px"]) > 0  # the coarse torus' inner boundary
    assert all(int(r["mismatch_px"]) == 0 for r in rows if r["ref"] == "phong")
    assert all(int(r["repaired_px"]) >= 0 for r in rows)
    assert list((out / "cache").glob("truth_*.npz"))

    def no_render(*args, **kwargs):
        raise AssertionError("the cached ground truth should have been used")

    monkeypatch.setattr(reference, "render_ground_truth", no_render)
    assert cli.main(["run", str(config), "--out", str(out), "--no-progress"]) == 0


def test_unknown_reference_is_a_config_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    config = yaml.safe_load(sweep_config(tmp_path).read_text())
    config["ref"] = ["phong", "truth"]
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(config))
    assert cli.main(["run", str(tmp_path / "bad.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert "ref[1]" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
