"""Tests for shadelib.measure.metrics on small synthetic images."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import colour
import flip_evaluator
import numpy as np
import pytest
from numpy.typing import NDArray
from skimage.metrics import structural_similarity

from shadelib.measure.metrics import ciede2000, error_metrics, flip, relative_error, relative_error_map, ssim

H, W = 32, 32


def _reference(seed: int = 0) -> NDArray[np.float64]:
    """Random linear RGB in [0.2, 1], away from the relative-error threshold."""
    return np.random.default_rng(seed).uniform(0.2, 1.0, size=(H, W, 3))


def _full_mask() -> NDArray[np.bool_]:
    return np.ones((H, W), dtype=bool)


def _half_mask() -> NDArray[np.bool_]:
    mask = np.zeros((H, W), dtype=bool)
    mask[:, : W // 2] = True
    return mask


def _uniform(rgb: tuple[float, float, float]) -> NDArray[np.float64]:
    return np.broadcast_to(np.asarray(rgb, dtype=np.float64), (H, W, 3)).copy()


def _lab_to_linear_srgb(lab: tuple[float, float, float]) -> tuple[float, float, float]:
    xyz = colour.Lab_to_XYZ(np.asarray(lab, dtype=np.float64))
    # colour's sRGB stores the rounded IEC 61966-2-1 matrices, whose XYZ->RGB
    # is not the exact inverse of RGB->XYZ (~1e-5); invert the forward one so
    # the round trip is exact.
    rgb = np.linalg.solve(colour.RGB_COLOURSPACES["sRGB"].matrix_RGB_to_XYZ, xyz)
    assert np.all(rgb >= 0.0), "test colour must lie inside the sRGB gamut"
    return tuple(float(v) for v in rgb)


# --- identical images -------------------------------------------------------


def test_identical_images_have_zero_error() -> None:
    ref = _reference()
    mask = _full_mask()

    metrics = error_metrics(ref.copy(), ref, mask)
    assert metrics["max_rel_err"] == 0.0
    assert metrics["mean_rel_err"] == 0.0
    assert metrics["p99_rel_err"] == 0.0
    assert metrics["max_abs_err"] == 0.0
    assert metrics["rmse"] == 0.0
    assert metrics["psnr"] == math.inf
    assert metrics["n_pixels"] == H * W
    assert metrics["n_rel_excluded"] == 0

    de = ciede2000(ref.copy(), ref, mask)
    assert de == {"de2000_mean": 0.0, "de2000_p95": 0.0, "de2000_max": 0.0}

    mean_flip, flip_map = flip(ref.copy(), ref, mask)
    assert mean_flip == 0.0
    assert flip_map.shape == (H, W)
    assert np.all(flip_map == 0.0)

    assert ssim(ref.copy(), ref, mask) == pytest.approx(1.0, abs=1e-12)


# --- relative / absolute errors ---------------------------------------------


def test_uniform_relative_shift() -> None:
    ref = _reference()
    mask = _half_mask()
    image = 1.1 * ref
    # Garbage outside the mask must not leak into any statistic.
    image[~mask] = 100.0

    rel = relative_error_map(image, ref, mask)
    assert rel.shape == (H, W)
    assert np.all(np.isnan(rel[~mask]))
    np.testing.assert_allclose(rel[mask], 0.1, rtol=1e-12)

    metrics = error_metrics(image, ref, mask)
    masked_ref = ref[mask]
    expected_rmse = 0.1 * math.sqrt(float(np.mean(masked_ref**2)))
    expected_psnr = 20.0 * math.log10(float(masked_ref.max()) / expected_rmse)
    assert metrics["max_rel_err"] == pytest.approx(0.1, rel=1e-12)
    assert metrics["mean_rel_err"] == pytest.approx(0.1, rel=1e-12)
    assert metrics["p99_rel_err"] == pytest.approx(0.1, rel=1e-12)
    assert metrics["max_abs_err"] == pytest.approx(0.1 * masked_ref.max(), rel=1e-12)
    assert metrics["rmse"] == pytest.approx(expected_rmse, rel=1e-12)
    assert metrics["psnr"] == pytest.approx(expected_psnr, rel=1e-12)
    assert metrics["n_pixels"] == H * W // 2
    assert metrics["n_rel_excluded"] == 0
    assert set(metrics) == {
        "max_rel_err",
        "mean_rel_err",
        "p99_rel_err",
        "max_abs_err",
        "rmse",
        "psnr",
        "n_pixels",
        "n_rel_excluded",
    }


def test_relative_error_takes_max_over_channels() -> None:
    ref = _uniform((0.5, 0.5, 0.5))
    image = ref * np.array([1.0, 1.2, 0.95])
    rel = relative_error_map(image, ref, _full_mask())
    np.testing.assert_allclose(rel, 0.2, rtol=1e-12)


def test_threshold_exclusion() -> None:
    ref = _reference()
    image = 1.1 * ref
    mask = _half_mask()

    # Two masked pixels fully below threshold -> excluded.
    ref[0, 0] = 0.0
    ref[1, 0] = 5e-4
    # Unmasked dark pixel: NaN anyway, must not be counted as excluded.
    ref[0, W - 1] = 0.0
    # Masked pixel with one dark channel: kept, the dark channel is ignored
    # even though its absolute error is huge.
    ref[2, 0] = (0.0, 0.5, 0.5)
    image[2, 0] = (10.0, 0.55, 0.5)
    # Exactly at threshold counts as "below" (strict > threshold is usable).
    ref[3, 0] = 1e-3
    image[3, 0] = 1.0

    rel = relative_error_map(image, ref, mask, threshold=1e-3)
    assert np.isnan(rel[0, 0]) and np.isnan(rel[1, 0]) and np.isnan(rel[3, 0])
    assert rel[2, 0] == pytest.approx(0.1, rel=1e-12)

    metrics = error_metrics(image, ref, mask, threshold=1e-3)
    assert metrics["n_pixels"] == H * W // 2
    assert metrics["n_rel_excluded"] == 3
    assert metrics["max_rel_err"] == pytest.approx(0.1, rel=1e-12)
    # The dark pixels still count for the absolute metrics.
    assert metrics["max_abs_err"] == pytest.approx(10.0)

    # Lowering the threshold re-admits the 5e-4 and 1e-3 pixels.
    relaxed = error_metrics(image, ref, mask, threshold=1e-4)
    assert relaxed["n_rel_excluded"] == 1


def test_all_pixels_excluded_gives_nan_relative_stats() -> None:
    ref = _uniform((1e-4, 1e-4, 1e-4))
    image = 2.0 * ref
    metrics = error_metrics(image, ref, _full_mask())
    assert math.isnan(metrics["max_rel_err"])
    assert math.isnan(metrics["mean_rel_err"])
    assert math.isnan(metrics["p99_rel_err"])
    assert metrics["n_rel_excluded"] == H * W
    assert metrics["rmse"] == pytest.approx(1e-4)
    assert metrics["psnr"] == pytest.approx(0.0, abs=1e-9)


def test_black_reference_gives_minus_inf_psnr() -> None:
    ref = np.zeros((H, W, 3))
    metrics = error_metrics(ref + 0.1, ref, _full_mask())
    assert metrics["psnr"] == -math.inf


# --- CIEDE2000 ----------------------------------------------------------------


def test_ciede2000_matches_direct_pair() -> None:
    # Pair 17 of Sharma, Wu & Dalal (2005): published DeltaE00 = 27.1492.
    lab_ref = (50.0, 2.5, 0.0)
    lab_img = (73.0, 25.0, -18.0)
    ref = _uniform(_lab_to_linear_srgb(lab_ref))
    image = _uniform(_lab_to_linear_srgb(lab_img))

    direct = float(
        colour.difference.delta_E_CIE2000(np.asarray(lab_ref), np.asarray(lab_img))
    )
    assert direct == pytest.approx(27.1492, abs=1e-4)

    de = ciede2000(image, ref, _full_mask())
    for key in ("de2000_mean", "de2000_p95", "de2000_max"):
        assert de[key] == pytest.approx(direct, abs=1e-6)


def test_ciede2000_statistics_follow_mask() -> None:
    ref_rgb = _lab_to_linear_srgb((50.0, 2.5, 0.0))
    ref = _uniform(ref_rgb)
    image = ref.copy()
    near = _lab_to_linear_srgb((52.0, 2.5, 0.0))
    image[:4] = near  # 4 of 32 rows differ slightly
    image[:, W // 2 :] = 1.0  # unmasked half: large difference, must be ignored

    direct = float(
        colour.difference.delta_E_CIE2000(
            np.array([50.0, 2.5, 0.0]), np.array([52.0, 2.5, 0.0])
        )
    )
    de = ciede2000(image, ref, _half_mask())
    assert de["de2000_max"] == pytest.approx(direct, abs=1e-6)
    assert de["de2000_mean"] == pytest.approx(direct * 4 / 32, abs=1e-6)
    # 12.5 % of masked pixels differ, so the 95th percentile is one of them.
    assert de["de2000_p95"] == pytest.approx(direct, abs=1e-6)


def test_ciede2000_does_not_clip_above_one() -> None:
    # If either image were clipped to 1 the two would be identical.
    bright, white = _uniform((2.0, 2.0, 2.0)), _uniform((1.0, 1.0, 1.0))
    assert ciede2000(bright, white, _full_mask())["de2000_mean"] > 1.0
    assert ciede2000(white, bright, _full_mask())["de2000_mean"] > 1.0


# --- FLIP ------------------------------------------------------------------


def _noisy_pair() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    rng = np.random.default_rng(1)
    ref = rng.uniform(0.0, 1.0, size=(H, W, 3))
    image = np.clip(ref + 0.05 * rng.standard_normal(ref.shape), 0.0, 1.0)
    return image, ref


def test_flip_matches_flip_on_linear_input() -> None:
    # FLIP with linear input and inputsRGB=False skips its own sRGB decode, so
    # it must agree with our sRGB-encode + inputsRGB=True path.
    image, ref = _noisy_pair()
    expected_map, expected_mean, _ = flip_evaluator.evaluate(
        ref.astype(np.float32),
        image.astype(np.float32),
        "LDR",
        inputsRGB=False,
        applyMagma=False,
    )
    mean_flip, flip_map = flip(image, ref, _full_mask())
    assert flip_map.shape == (H, W)
    assert flip_map.dtype == np.float64
    assert mean_flip > 0.01
    assert mean_flip == pytest.approx(expected_mean, abs=1e-5)
    np.testing.assert_allclose(flip_map, expected_map[..., 0], atol=1e-4)


def test_flip_mean_uses_mask_only() -> None:
    image, ref = _noisy_pair()
    mask = _half_mask()
    mean_flip, flip_map = flip(image, ref, mask)
    assert mean_flip == pytest.approx(float(flip_map[mask].mean()), rel=1e-12)
    assert mean_flip != pytest.approx(float(flip_map.mean()), rel=1e-6)


def test_flip_exposure_and_clipping() -> None:
    image, ref = _noisy_pair()
    base, _ = flip(image, ref, _full_mask())
    scaled, _ = flip(4.0 * image, 4.0 * ref, _full_mask(), exposure=0.25)
    assert scaled == pytest.approx(base, abs=1e-6)

    # Both saturate to white after clipping -> no visible difference.
    saturated, _ = flip(
        _uniform((3.0, 3.0, 3.0)), _uniform((5.0, 5.0, 5.0)), _full_mask()
    )
    assert saturated == 0.0


# --- SSIM --------------------------------------------------------------------


def test_ssim_masked_mean_with_default_data_range() -> None:
    image, ref = _noisy_pair()
    mask = _half_mask()
    data_range = float(ref[mask].max() - ref[mask].min())
    _, expected_map = structural_similarity(
        ref, image, data_range=data_range, channel_axis=-1, full=True
    )
    value = ssim(image, ref, mask)
    assert 0.0 < value < 0.99
    assert value == pytest.approx(float(expected_map[mask].mean()), rel=1e-12)


def test_ssim_explicit_data_range_is_used() -> None:
    image, ref = _noisy_pair()
    mask = _full_mask()
    # A larger range enlarges the stabilising constants, pushing SSIM towards 1.
    assert ssim(image, ref, mask, data_range=100.0) > ssim(image, ref, mask)


# --- validation ------------------------------------------------------------

_ALL_METRICS: list[Callable[..., object]] = [
    relative_error_map,
    error_metrics,
    ciede2000,
    flip,
    ssim,
]


@pytest.mark.parametrize("metric", _ALL_METRICS)
def test_shape_mismatch_raises(metric: Callable[..., object]) -> None:
    ref = _reference()
    with pytest.raises(ValueError, match="same shape"):
        metric(ref[:-1], ref, _full_mask())
    with pytest.raises(ValueError, match="same shape"):
        metric(ref, ref[:, :-1], _full_mask())


@pytest.mark.parametrize("metric", _ALL_METRICS)
def test_wrong_channel_count_raises(metric: Callable[..., object]) -> None:
    ref = _reference()
    with pytest.raises(ValueError, match=r"image must have shape \(H, W, 3\)"):
        metric(ref[..., :2], ref, _full_mask())
    with pytest.raises(ValueError, match=r"reference must have shape \(H, W, 3\)"):
        metric(ref, ref[..., 0], _full_mask())


@pytest.mark.parametrize("metric", _ALL_METRICS)
def test_bad_mask_raises(metric: Callable[..., object]) -> None:
    ref = _reference()
    with pytest.raises(ValueError, match="mask must have shape"):
        metric(ref, ref, np.ones((H, W - 1), dtype=bool))
    with pytest.raises(ValueError, match="mask must be a bool array"):
        metric(ref, ref, np.ones((H, W), dtype=np.uint8))


@pytest.mark.parametrize("metric", _ALL_METRICS)
def test_empty_mask_raises(metric: Callable[..., object]) -> None:
    ref = _reference()
    with pytest.raises(ValueError, match="mask must select at least one pixel"):
        metric(ref, ref, np.zeros((H, W), dtype=bool))


@pytest.mark.parametrize("metric", _ALL_METRICS)
@pytest.mark.parametrize("bad_value", [math.nan, math.inf])
def test_non_finite_raises(metric: Callable[..., object], bad_value: float) -> None:
    ref = _reference()
    bad = ref.copy()
    # Outside the mask on purpose: a NaN anywhere poisons the spatial filters.
    bad[0, 0, 1] = bad_value
    mask = np.zeros((H, W), dtype=bool)
    mask[H // 2 :] = True
    with pytest.raises(ValueError, match="image must contain only finite values"):
        metric(bad, ref, mask)
    with pytest.raises(ValueError, match="reference must contain only finite values"):
        metric(ref, bad, mask)


@pytest.mark.parametrize("metric", _ALL_METRICS)
def test_integer_image_raises(metric: Callable[..., object]) -> None:
    ref = _reference()
    with pytest.raises(ValueError, match="image must be a floating-point array"):
        metric((ref * 255).astype(np.uint8), ref, _full_mask())


@pytest.mark.parametrize("metric", [relative_error_map, error_metrics])
@pytest.mark.parametrize("threshold", [-1e-3, math.nan, math.inf])
def test_bad_threshold_raises(metric: Callable[..., object], threshold: float) -> None:
    ref = _reference()
    with pytest.raises(ValueError, match="threshold must be finite and >= 0"):
        metric(ref, ref, _full_mask(), threshold=threshold)


@pytest.mark.parametrize("exposure", [0.0, -1.0, math.nan])
def test_bad_exposure_raises(exposure: float) -> None:
    ref = _reference()
    with pytest.raises(ValueError, match="exposure must be finite and > 0"):
        flip(ref, ref, _full_mask(), exposure=exposure)


@pytest.mark.parametrize("data_range", [0.0, -1.0, math.nan])
def test_bad_data_range_raises(data_range: float) -> None:
    ref = _reference()
    with pytest.raises(ValueError, match="data_range must be finite and > 0"):
        ssim(ref, ref, _full_mask(), data_range=data_range)


def test_constant_reference_needs_explicit_data_range() -> None:
    ref = _uniform((0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="reference is constant over the mask"):
        ssim(ref, ref, _full_mask())
    assert ssim(ref, ref, _full_mask(), data_range=1.0) == pytest.approx(1.0)


def test_options_are_keyword_only() -> None:
    ref = _reference()
    with pytest.raises(TypeError):
        error_metrics(ref, ref, _full_mask(), 1e-3)  # type: ignore[misc]
    with pytest.raises(TypeError):
        flip(ref, ref, _full_mask(), 1.0)  # type: ignore[misc]


def test_srgb_encode_is_colour_sciences_curve_bit_for_bit() -> None:
    from shadelib.measure.io import srgb_encode

    rng = np.random.default_rng(7)
    edges = [0.0, 0.0031308, np.nextafter(0.0031308, 1.0), 1.0, -1.0, 2.0, 0.5, 0.25, 0.75, 0.1]
    linear = np.concatenate([rng.uniform(-0.5, 1.5, 10_000), rng.uniform(0.0, 0.01, 10_000), edges]).reshape(-1, 2, 3)
    with colour.domain_range_scale("reference"):
        expected = colour.cctf_encoding(np.clip(linear, 0.0, 1.0), function="sRGB")
    got = srgb_encode(linear.astype(np.float32))
    assert got.dtype == np.float64 and np.array_equal(got, srgb_encode(linear.astype(np.float32).astype(np.float64)))
    assert np.array_equal(srgb_encode(linear), expected)


def test_masked_pixels_are_boolean_indexings_elements_in_its_order() -> None:
    from shadelib.measure.metrics import _masked

    rng = np.random.default_rng(3)
    rgb, mask = rng.random((37, 53, 3)), rng.random((37, 53)) < 0.4
    for array in (rgb, rgb[:, ::-1], rgb[..., 1], rgb.astype(np.float32)):
        assert np.array_equal(_masked(array, mask), array[mask])


@pytest.mark.parametrize("channels", [1, 3, 5])
def test_relative_error_is_the_largest_usable_channels_quotient(channels: int) -> None:
    rng = np.random.default_rng(channels)
    image, reference = rng.random((2, 40, 30, channels))
    reference[reference < 0.3] = 0.0  # dark channels, and pixels with no usable channel
    mask = rng.random((40, 30)) < 0.8
    got = relative_error(image, reference, 0.1, mask)
    for (y, x), value in np.ndenumerate(got):
        usable = [abs(image[y, x, c] - reference[y, x, c]) / reference[y, x, c]
                  for c in range(channels) if reference[y, x, c] > 0.1]
        expected = max(usable) if mask[y, x] and usable else np.nan
        assert value == expected or (np.isnan(value) and np.isnan(expected))


def test_relative_error_of_tiny_dark_channels_warns_of_nothing() -> None:
    reference = np.array([[[1e-310, 0.5, 0.0]]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert relative_error(np.full((1, 1, 3), 0.25), reference, 1e-3)[0, 0] == 0.5
