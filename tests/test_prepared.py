"""shadelib.measure.prepared: many images against one reference give, bit for bit, what the one-shot
metrics give each pair; the pixel-subset kernels (FLIP's and SSIM's last pass) give the full maps'
values there; bad input is one ValueError naming it. Renders: a sphere and the still life (several
shapes: silhouettes inside the frame), each against per-pixel Phong."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import make_frame

import shadelib as sl
from shadelib.measure import metrics, regions
from shadelib.measure.flip import flip_map, prepare_reference
from shadelib.measure.prepared import Comparison, PreparedReference
from shadelib.measure.ssim import ssim_at, ssim_map

STILL_LIFE = Path(__file__).resolve().parent.parent / "configs" / "scenes" / "still_life.xml"


def _still_life():
    scene = sl.load_mitsuba_scene(STILL_LIFE).scene(width=160, height=120)
    return scene.meshes, scene.camera


SCENES = {
    "sphere 96x80": lambda: (sl.uv_sphere(12), sl.Camera(width=96, height=80)),
    "still life 160x120": _still_life,
}


@pytest.fixture(scope="module", params=list(SCENES))
def renders(request) -> dict:
    """Phong (the reference), and gouraud and segment (k = 2) images of one frame, with its regions:
    the covered pixels less a border band as the interior, the band as a silhouette, and a sparse
    scatter of pixels as a third region."""
    frame = make_frame(*SCENES[request.param]())
    reference = frame.shade("phong")[0]
    covered = frame.gb.to_numpy("valid")
    eroded = covered & ~regions.region_masks(covered, np.roll(covered, 2, axis=1)).silhouette
    sparse = covered & (np.arange(covered.size).reshape(covered.shape) % 7 == 0)
    return {"reference": reference, "images": [frame.shade("gouraud")[0], frame.shade("segment", k=2)[0]],
            "regions": {"interior": eroded, "silhouette": covered & ~eroded, "sparse": sparse}}


def _one_shot(image, reference, mask, threshold, exposure) -> dict:
    return {**metrics.error_metrics(image, reference, mask, threshold=threshold),
            **metrics.ciede2000(image, reference, mask),
            "flip": metrics.flip(image, reference, mask, exposure=exposure)[0],
            "ssim": metrics.ssim(image, reference, mask)}


@pytest.mark.parametrize(("threshold", "exposure"), [(1e-3, 1.0), (0.05, 2.5)])
def test_a_prepared_reference_gives_the_one_shot_values_for_every_image_and_region(renders, threshold,
                                                                                  exposure) -> None:
    prepared = PreparedReference(renders["reference"], renders["regions"], threshold=threshold, exposure=exposure)
    for image in renders["images"]:
        compared = Comparison(image.astype(np.float32), prepared)
        for name, mask in renders["regions"].items():
            got = {**compared.errors(name), **compared.ciede2000(name), "flip": compared.flip(name),
                   "ssim": compared.ssim(name)}
            assert got == _one_shot(image.astype(np.float32), renders["reference"], mask, threshold, exposure), name


def test_the_flip_map_is_the_one_shot_map_inside_the_region_and_nan_outside(renders) -> None:
    image, mask = renders["images"][1], renders["regions"]["interior"]
    prepared = PreparedReference(renders["reference"], renders["regions"])
    got = Comparison(image, prepared).flip_map("interior")
    full = metrics.flip(image, renders["reference"], mask)[1]
    assert np.array_equal(got[mask], full[mask]) and np.isnan(got[~mask]).all()


@pytest.mark.parametrize("measured", [("interior",), ("interior", "sparse"), ("sparse", "silhouette")])
def test_the_relative_error_map_is_the_one_shot_map_over_its_regions(renders, measured) -> None:
    """Before or after the errors (which measure the same values), over one region or a union."""
    image = renders["images"][1].astype(np.float32)
    union = np.logical_or.reduce([renders["regions"][name] for name in measured])
    expected = metrics.relative_error_map(image, renders["reference"], union, threshold=0.01)
    prepared = PreparedReference(renders["reference"], renders["regions"], threshold=0.01)
    fresh, measured_first = Comparison(image, prepared), Comparison(image, prepared)
    for name in measured:
        measured_first.errors(name)
    for compared in (fresh, measured_first):
        assert np.array_equal(compared.relative_error_map(measured), expected, equal_nan=True)


def test_pixel_subsets_give_the_full_maps_values(renders) -> None:
    reference, image = renders["reference"], renders["images"][0]
    pixels = np.flatnonzero(renders["regions"]["sparse"])[::-1].copy()  # any order, not only row-major
    shown = [np.clip(a, 0.0, 1.0).astype(np.float32) for a in (reference, image)]
    full = flip_map(prepare_reference(shown[0], linear=True), shown[1], linear=True)
    assert np.array_equal(flip_map(shown[0], shown[1], linear=True, pixels=pixels), full.ravel()[pixels])
    entries = ssim_map(reference, image, 0.8).numpy().reshape(-1, 3)[pixels].ravel()
    assert np.array_equal(ssim_at(reference, image, 0.8, pixels).numpy(), entries)


def _prepared(renders, **kwargs) -> PreparedReference:
    return PreparedReference(renders["reference"], renders["regions"], **kwargs)


@pytest.mark.parametrize(("make", "says"), [
    (lambda r: PreparedReference(r["reference"][..., :2], r["regions"]), r"reference must have shape \(H, W, 3\)"),
    (lambda r: PreparedReference(np.where(r["reference"] > 0.3, np.nan, r["reference"]), r["regions"]),
     "reference must contain only finite values"),
    (lambda r: _prepared(r, threshold=-1.0), "threshold must be finite and >= 0"),
    (lambda r: _prepared(r, exposure=0.0), "exposure must be finite and > 0"),
    (lambda r: Comparison(r["images"][0][:-1], _prepared(r)), "image and reference must have the same shape"),
    (lambda r: Comparison(r["images"][0].astype(int), _prepared(r)), "image must be a floating-point array"),
    (lambda r: Comparison(r["images"][0], _prepared(r)).errors("edges"), "region 'edges': not one of"),
    (lambda r: Comparison(r["images"][0], PreparedReference(r["reference"], {"none": np.zeros(
        r["reference"].shape[:2], bool)})).ssim("none"), "none must select at least one pixel"),
    (lambda r: Comparison(r["images"][0], PreparedReference(r["reference"], {"ints": r["regions"]["sparse"].astype(
        int)})).flip("ints"), "ints must be a bool array"),
    (lambda r: flip_map(r["reference"].clip(0, 1), r["images"][0].clip(0, 1), pixels=np.array([-1, 3])),
     "pixels must be flat indices"),
    (lambda r: ssim_at(r["reference"], r["images"][0], 1.0, np.array([[1, 2]])),
     "pixels must be a 1-D array of integer indices"),
    (lambda r: ssim_at(r["reference"], r["images"][0], 1.0, np.array([], int)), "pixels must name at least one"),
    (lambda r: flip_map(r["reference"].clip(0, 1), r["images"][0].clip(0, 1), pixels=np.array([], int)),
     "pixels must name at least one"),
])
def test_bad_input_is_one_value_error_naming_it(renders, make, says: str) -> None:
    with pytest.raises(ValueError, match=says):
        make(renders)


def test_what_a_caller_changes_afterwards_does_not_reach_a_prepared_reference(renders) -> None:
    reference, regions = renders["reference"].copy(), {k: v.copy() for k, v in renders["regions"].items()}
    prepared = PreparedReference(reference, regions)
    expected = Comparison(renders["images"][0], prepared).errors("interior")
    reference *= 2.0
    regions["interior"][:] = False
    assert Comparison(renders["images"][0], prepared).errors("interior") == expected
    with pytest.raises(AttributeError):
        prepared.exposure = 2.0  # FLIP's filtered reference belongs to its exposure
