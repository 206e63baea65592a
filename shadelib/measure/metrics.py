"""Error metrics between a test image and a reference image.

Every function takes a test ``image`` and a ``reference`` as float arrays of
shape (H, W, 3) holding linear RGB with sRGB primaries, plus a (H, W) bool
``mask`` of the pixels to measure. Pure numpy; FLIP, SSIM and CIEDE2000 run on
Dr.Jit (:mod:`shadelib.measure.flip`, :mod:`shadelib.measure.ssim`, :mod:`shadelib.measure.ciede2000`).

Spatial metrics (FLIP, SSIM) are computed on the whole image and only their
per-pixel maps are averaged over the mask, so unmasked pixels next to the mask
still influence the result through the filter footprints.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import mitsuba as mi
import numpy as np
from numpy.typing import NDArray

from ..backend import require_variant
from .ciede2000 import delta_e_2000, lab_at
from .flip import Filtered, flip_map, prepare_reference
from .io import srgb_encode
from .ssim import ssim_at

__all__ = [
    "ciede2000",
    "error_metrics",
    "flip",
    "flip_reference",
    "relative_error_map",
    "ssim",
]


def _validate_images(
    image: NDArray[np.floating],
    reference: NDArray[np.floating],
    mask: NDArray[np.bool_],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Check the common arguments and return them as float64 / bool arrays."""
    arrays = {name: _validate_rgb(name, value) for name, value in (("image", image), ("reference", reference))}
    image_f, reference_f = arrays["image"], arrays["reference"]
    if image_f.shape != reference_f.shape:
        raise ValueError(
            f"image and reference must have the same shape, "
            f"got image {image_f.shape} and reference {reference_f.shape}"
        )

    return image_f, reference_f, _validate_mask(mask, image_f.shape[:2])


def _validate_mask(mask: NDArray[np.bool_], shape: tuple[int, ...], name: str = "mask") -> NDArray[np.bool_]:
    """``mask`` checked: a bool array of ``shape`` (H, W) that selects a pixel, or a ValueError naming ``name``."""
    mask_b = np.asarray(mask)
    # An int 0/1 mask would silently act as fancy indices, so demand bool.
    if mask_b.dtype != np.bool_:
        raise ValueError(f"{name} must be a bool array, got dtype {mask_b.dtype}")
    if mask_b.shape != shape:
        raise ValueError(f"{name} must have shape (H, W) = {shape}, got {mask_b.shape}")
    if not mask_b.any():
        raise ValueError(f"{name} must select at least one pixel, got an all-False mask")
    return mask_b


def _validate_rgb(name: str, value: NDArray[np.floating]) -> NDArray[np.float64]:
    """``value`` as a float64 (H, W, 3) array of finite linear RGB, or a ValueError naming ``name``."""
    return _checked_rgb(name, value).astype(np.float64, copy=False)


def _checked_rgb(name: str, value: NDArray[np.floating]) -> NDArray[np.floating]:
    """``value`` as an (H, W, 3) array of finite linear RGB in its own float type, or a ValueError naming ``name``."""
    array = np.asarray(value)
    # Integer arrays usually mean 8-bit display-encoded data, not linear RGB.
    if not np.issubdtype(array.dtype, np.floating):
        raise ValueError(
            f"{name} must be a floating-point array of linear RGB, "
            f"got dtype {array.dtype}"
        )
    if array.ndim != 3 or array.shape[-1] != 3:
        raise ValueError(
            f"{name} must have shape (H, W, 3), got {array.shape}"
        )
    if not np.isfinite(array).all():
        raise ValueError(
            f"{name} must contain only finite values (no NaN or inf), "
            f"found {int(np.count_nonzero(~np.isfinite(array)))} non-finite entries"
        )
    return array


def _masked(array: NDArray, mask: NDArray[np.bool_]) -> NDArray:
    """``array[mask]`` for an (H, W) or (H, W, C) array and an (H, W) mask: the same elements in the
    same order, by ``np.compress`` (ten times faster than boolean indexing here)."""
    return np.compress(mask.ravel(), array.reshape(mask.size, -1) if array.ndim == 3 else array.ravel(), axis=0)


def _check_option(name: str, value: float, *, allow_zero: bool) -> None:
    """Raise unless ``value`` is finite and > 0 (or >= 0 with ``allow_zero``)."""
    bound_ok = value >= 0.0 if allow_zero else value > 0.0
    if not (math.isfinite(value) and bound_ok):
        allowed = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {allowed}, got {value!r}")


def relative_error(
    image: NDArray[np.floating],
    reference: NDArray[np.floating],
    threshold: float,
    mask: NDArray[np.bool_] | bool = True,
) -> NDArray[np.floating]:
    """Per-pixel relative error of arrays of shape ``(..., C)`` (RGB: C = 3), unvalidated:

    ``rel(p) = max_{c : R_c(p) > threshold} |I_c(p) - R_c(p)| / R_c(p)``

    NaN outside ``mask`` (shape ``(...)``, or True for every pixel) and where
    every reference channel is <= ``threshold``; in the inputs' float type.
    :func:`relative_error_map` checks its arguments and calls it.
    """
    # Per channel the same IEEE quotient as a masked division, then -inf where the channel is dark,
    # and the channel max by np.maximum channel after channel (a max along a short last axis is ten
    # times slower).
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # dark channels: replaced below
        per_channel = np.abs(image - reference) / reference
    per_channel = np.where(reference > threshold, per_channel, -np.inf)
    rel = functools.reduce(np.maximum, np.moveaxis(per_channel, -1, 0))
    return np.where(mask & (rel != -np.inf), rel, np.nan)


def relative_error_map(
    image: NDArray[np.floating],
    reference: NDArray[np.floating],
    mask: NDArray[np.bool_],
    *,
    threshold: float = 1e-3,
) -> NDArray[np.float64]:
    """Per-pixel relative error.

    ``rel(p) = max_{c : R_c(p) > threshold} |I_c(p) - R_c(p)| / R_c(p)``

    Args:
        image: Test image, (H, W, 3) linear RGB.
        reference: Reference image, (H, W, 3) linear RGB.
        mask: (H, W) bool, pixels to measure.
        threshold: Reference channels at or below this value are ignored, since
            the relative error of a near-black channel is dominated by noise.

    Returns:
        (H, W) float64 map; NaN outside ``mask`` and where every reference
        channel is <= ``threshold``.

    Raises:
        ValueError: On bad shapes/dtypes, an empty mask, non-finite values or a
            negative ``threshold``.
    """
    image_f, reference_f, mask_b = _validate_images(image, reference, mask)
    _check_option("threshold", threshold, allow_zero=True)
    return relative_error(image_f, reference_f, threshold, mask_b)


def _max_mean_p99(values: NDArray[np.float64]) -> tuple[float, float, float]:
    """The largest, mean and 99th percentile of ``values``; NaN for none."""
    if not values.size:
        return math.nan, math.nan, math.nan
    return float(values.max()), float(values.mean()), float(np.percentile(values, 99))


def error_metrics(
    image: NDArray[np.floating],
    reference: NDArray[np.floating],
    mask: NDArray[np.bool_],
    *,
    threshold: float = 1e-3,
) -> dict[str, float]:
    """Scalar error statistics over the masked pixels.

    With ``d = I - R`` over the N masked pixels and 3 channels:
    ``rmse = sqrt(mean(d**2))``, ``psnr = 20 * log10(max(R) / rmse)``,
    ``max_abs_err = max|d|``; the ``*_rel_err`` keys summarise
    :func:`relative_error_map` over its non-NaN pixels.

    Args:
        image: Test image, (H, W, 3) linear RGB.
        reference: Reference image, (H, W, 3) linear RGB.
        mask: (H, W) bool, pixels to measure.
        threshold: See :func:`relative_error_map`.

    Returns:
        ``max_rel_err``, ``mean_rel_err``, ``p99_rel_err`` (NaN if no pixel has
        a reference channel above ``threshold``), ``max_abs_err``, ``rmse``,
        ``psnr`` (inf if ``rmse == 0``; -inf if the masked reference is black
        but the image is not), ``n_pixels`` (masked count) and
        ``n_rel_excluded`` (masked pixels left out of the relative error).

    Raises:
        ValueError: As for :func:`relative_error_map`.
    """
    image_f, reference_f, mask_b = _validate_images(image, reference, mask)
    _check_option("threshold", threshold, allow_zero=True)
    image_m, reference_m = _masked(image_f, mask_b), _masked(reference_f, mask_b)
    return _error_stats(image_m, reference_m, relative_error(image_m, reference_m, threshold))


def _error_stats(image_m: NDArray[np.float64], reference_m: NDArray[np.float64],
                 rel: NDArray[np.float64]) -> dict[str, float]:
    """:func:`error_metrics` of the masked pixels' (N, 3) values, in the image's order, and their
    :func:`relative_error` ``rel``."""
    rel_values = rel[~np.isnan(rel)]
    max_rel, mean_rel, p99_rel = _max_mean_p99(rel_values)

    diff = image_m - reference_m
    rmse = float(np.sqrt(np.mean(diff**2)))
    peak = float(reference_m.max())
    if rmse == 0.0:
        psnr = math.inf
    else:
        # peak == 0 legitimately gives log10(0) = -inf; silence its warning.
        with np.errstate(divide="ignore"):
            psnr = float(20.0 * np.log10(peak / rmse))

    n_pixels = len(image_m)
    return {
        "max_rel_err": max_rel,
        "mean_rel_err": mean_rel,
        "p99_rel_err": p99_rel,
        "max_abs_err": float(np.abs(diff).max()),
        "rmse": rmse,
        "psnr": psnr,
        "n_pixels": n_pixels,
        "n_rel_excluded": n_pixels - int(rel_values.size),
    }


def ciede2000(
    image: NDArray[np.floating],
    reference: NDArray[np.floating],
    mask: NDArray[np.bool_],
) -> dict[str, float]:
    """CIEDE2000 colour difference statistics over the masked pixels.

    ``dE(p) = DeltaE00(Lab(R(p)), Lab(I(p)))`` with linear sRGB -> XYZ -> Lab
    (D65, L on 0..100), on Dr.Jit (:mod:`shadelib.measure.ciede2000`, which colour-science's
    ``delta_E_CIE2000`` checks in the tests). Linear values above 1 are allowed
    and not clipped: they map to L > 100, so the difference stays defined for
    HDR pixels but is no longer a perceptual display-referred quantity there.

    Args:
        image: Test image, (H, W, 3) linear RGB.
        reference: Reference image, (H, W, 3) linear RGB.
        mask: (H, W) bool, pixels to measure.

    Returns:
        ``de2000_mean``, ``de2000_p95`` and ``de2000_max`` of ``dE`` over the
        masked pixels.

    Raises:
        ValueError: On bad shapes/dtypes, an empty mask or non-finite values.
    """
    image_f, reference_f, mask_b = _validate_images(image, reference, mask)
    require_variant()
    pixels = mi.UInt32(np.flatnonzero(mask_b).astype(np.uint32))
    reference_lab, image_lab = (lab_at(mi.Float64(np.ascontiguousarray(rgb).ravel()), pixels)
                                for rgb in (reference_f, image_f))
    return _delta_e_stats(delta_e_2000(reference_lab, image_lab).numpy())


def _delta_e_stats(delta_e: NDArray[np.float64]) -> dict[str, float]:
    """:func:`ciede2000`'s statistics of the masked pixels' ``dE``."""
    return {
        "de2000_mean": float(np.mean(delta_e)),
        "de2000_p95": float(np.percentile(delta_e, 95)),
        "de2000_max": float(np.max(delta_e)),
    }


def _tonemap_srgb(rgb: NDArray[np.float64], exposure: float) -> NDArray[np.float32]:
    """Fixed display mapping: ``srgb_oetf(clip(exposure * rgb, 0, 1))``."""
    encoded = srgb_encode(exposure * rgb)
    # float32 (H, W, 3) C-contiguous, as the display-referred metrics take it.
    return np.ascontiguousarray(encoded, dtype=np.float32)


class FlipReference(NamedTuple):
    """A reference as :func:`flip` shows it at ``exposure``, filtered once (:func:`flip_reference`)."""

    exposure: float
    filtered: Filtered


def _flip_display(rgb: NDArray[np.float64], exposure: float) -> NDArray[np.float32]:
    """``clip(exposure * rgb, 0, 1)``: the linear values :func:`flip` compares (its ``T`` before the encoding)."""
    return np.clip(exposure * rgb, 0.0, 1.0).astype(np.float32)


def flip_reference(reference: NDArray[np.floating], *, exposure: float = 1.0) -> FlipReference:
    """``reference`` filtered once for :func:`flip` (its ``prepared``), which then filters only
    the image it compares: for many images against one reference. Errors as :func:`flip`'s."""
    reference_f = _validate_rgb("reference", reference)
    _check_option("exposure", exposure, allow_zero=False)
    return FlipReference(exposure, prepare_reference(_flip_display(reference_f, exposure), linear=True))


def flip(
    image: NDArray[np.floating],
    reference: NDArray[np.floating],
    mask: NDArray[np.bool_],
    *,
    exposure: float = 1.0,
    prepared: FlipReference | None = None,
) -> tuple[float, NDArray[np.float64]]:
    """LDR-FLIP error over the masked pixels (Andersson et al. 2020, see :mod:`shadelib.measure.flip`).

    Both images go through the same fixed mapping
    ``T(x) = srgb_oetf(clip(exposure * x, 0, 1))`` (IEC 61966-2-1 piecewise
    sRGB encoding), so every image compared with one reference is judged on
    the same display. LDR-FLIP takes sRGB-encoded input and linearises it
    first; that decoding undoes T's encoding, so the clipped linear values go
    to :func:`shadelib.measure.flip.flip_map` directly (``linear=True``), computed on
    the active Dr.Jit backend. Values the exposure pushes above 1 are clipped,
    i.e. highlights saturate.

    ``flip = mean_{p in mask} FLIP(T(R), T(I))(p)``

    Args:
        image: Test image, (H, W, 3) linear RGB.
        reference: Reference image, (H, W, 3) linear RGB.
        mask: (H, W) bool, pixels to average over.
        exposure: Linear scale applied before clipping; must be > 0.
        prepared: ``flip_reference(reference, exposure=exposure)``, to filter a reference
            compared with many images once (else it is filtered here).

    Returns:
        The masked mean FLIP and the full (H, W) float64 FLIP map in [0, 1].

    Raises:
        ValueError: On bad shapes/dtypes, an empty mask, non-finite values, a
            non-positive ``exposure`` or a ``prepared`` at another exposure.
    """
    image_f, reference_f, mask_b = _validate_images(image, reference, mask)
    _check_option("exposure", exposure, allow_zero=False)
    if prepared is not None and prepared.exposure != exposure:
        raise ValueError(f"prepared: a reference at exposure {prepared.exposure:g}, not {exposure:g}")
    shown = prepared.filtered if prepared is not None else _flip_display(reference_f, exposure)
    error_map = flip_map(shown, _flip_display(image_f, exposure), linear=True).astype(np.float64)
    return float(_masked(error_map, mask_b).mean()), error_map


def ssim(
    image: NDArray[np.floating],
    reference: NDArray[np.floating],
    mask: NDArray[np.bool_],
    *,
    data_range: float | None = None,
) -> float:
    """Mean SSIM over the masked pixels.

    ``ssim = mean_{p in mask, c} S(R, I)(p, c)`` with ``S`` the full SSIM map
    of ``skimage.metrics.structural_similarity`` (7x7 uniform window, computed
    per channel), computed on Dr.Jit by :func:`shadelib.measure.ssim.ssim_at` at the masked pixels. Unlike
    skimage's own scalar, border pixels are not cropped: the mask alone decides
    which pixels count.

    Args:
        image: Test image, (H, W, 3) linear RGB, at least 7x7.
        reference: Reference image, (H, W, 3) linear RGB.
        mask: (H, W) bool, pixels to average over.
        data_range: Dynamic range ``L`` in SSIM's constants ``(k L)^2``.
            Defaults to ``max(R) - min(R)`` over the masked pixels; always
            passed explicitly so skimage never guesses it from the dtype.

    Returns:
        The masked mean SSIM (1 for identical images).

    Raises:
        ValueError: On bad shapes/dtypes, images smaller than 7x7, an empty
            mask, non-finite values or a non-positive ``data_range`` (including
            a default one from a reference that is constant over the mask).
    """
    image_f, reference_f, mask_b = _validate_images(image, reference, mask)
    if data_range is None:
        data_range = _data_range(_masked(reference_f, mask_b))
    _check_option("data_range", data_range, allow_zero=False)
    require_variant()
    return float(ssim_at(reference_f, image_f, data_range, np.flatnonzero(mask_b)).numpy().mean())


def _data_range(masked_reference: NDArray[np.float64]) -> float:
    """:func:`ssim`'s default ``L``: max - min of the reference's masked values, or a ValueError if 0."""
    data_range = float(masked_reference.max() - masked_reference.min())
    if data_range == 0.0:
        raise ValueError(
            "data_range must be > 0, but the reference is constant over "
            "the mask so the default max - min is 0; pass data_range (metrics.ssim)"
        )
    return data_range
