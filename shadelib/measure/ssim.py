"""SSIM maps on Dr.Jit arrays, as scikit-image's ``structural_similarity`` computes them by default.

Z. Wang, A. C. Bovik, H. R. Sheikh, E. P. Simoncelli, *Image quality assessment: from error
visibility to structural similarity*, IEEE Transactions on Image Processing 13(4):600–612, 2004,
Eq. (13) with the constants of Eqs. (7) and (9); the local statistics are scikit-image's defaults
(``gaussian_weights=False``, ``use_sample_covariance=True``, ``win_size=7``; the paper itself used
an 11×11 Gaussian window of σ = 1.5 and population moments), whose windows at the border reach
into the image mirrored by scipy.ndimage's ``mode='reflect'`` (``d c b a | a b c d | d c b a``).

Two kernels per call, whatever the size (sizes and constants are opaque, so one compiled pair
serves every image): horizontal window sums, then vertical sums and the SSIM formula.
"""

from __future__ import annotations

import math
import drjit as dr
import mitsuba as mi
import numpy as np
from numpy.typing import NDArray

from .checks import Image, checked_image, checked_pixels

__all__ = ["K1", "K2", "WINDOW", "ssim_at", "ssim_map", "ssim_values"]

#: Side of the uniform window.
WINDOW = 7
#: SSIM's stabilising constants, ``C1 = (K1 L)^2`` and ``C2 = (K2 L)^2`` (Wang et al., Eqs. 7, 9).
K1, K2 = 0.01, 0.03
_R = WINDOW // 2
_N = WINDOW * WINDOW


def _reflect(j: mi.Int32, n: mi.Int32) -> mi.Int32:
    """scipy.ndimage's ``reflect`` border for offsets up to ``n``: -1 -> 0, n -> n - 1."""
    return dr.select(j < 0, -j - 1, dr.select(j >= n, 2 * n - j - 1, j))


def _floor_div(i: mi.Int32, reciprocal: mi.Float64) -> mi.Int32:
    """``i // d`` for ``0 <= i < 2^31``, given ``1 / d``.

    An integer division by a non-literal is scalarised on CPUs; ``(i + 0.5) / d`` lies at least
    ``0.5 / d`` from an integer, far more than the product's rounding error, so the floor is exact.
    """
    return mi.Int32(dr.floor((mi.Float64(i) + 0.5) * reciprocal))


def _window_sums(x: mi.Float64, y: mi.Float64, shape: tuple[int, int, int]) -> list[mi.Float64]:
    """Sums along each row of the 7 reflected neighbours of ``p = x + y``, ``m = x - y``, ``p^2``, ``m^2``.

    Sums and differences instead of ``x, y, x^2, y^2, xy``: one quantity fewer to gather in the
    vertical pass, and ``m = 0`` exactly where the images agree.
    """
    height, width, channels = shape
    row = dr.opaque(mi.Int32, width * channels)
    i = dr.arange(mi.Int32, height * width * channels)
    col = i - _floor_div(i, dr.opaque(mi.Float64, 1.0 / (width * channels))) * row
    px = _floor_div(col, dr.opaque(mi.Float64, 1.0 / channels))
    ch = dr.opaque(mi.Int32, channels)
    sums = [mi.Float64(0.0)] * 4
    for d in range(-_R, _R + 1):
        j = i + ch * (_reflect(px + d, dr.opaque(mi.Int32, width)) - px)
        a, b = dr.gather(mi.Float64, x, j), dr.gather(mi.Float64, y, j)
        p, m = a + b, a - b
        sums = [s + v for s, v in zip(sums, (p, m, p * p, m * m))]
    dr.eval(*sums)
    return sums


def _ssim(sums: list[mi.Float64], shape: tuple[int, int, int], data_range: float, i: mi.Int32) -> mi.Float64:
    r"""The SSIM map from the row sums of :func:`_window_sums` (Wang et al. 2004, Eq. 13):

    ``S = (2 μx μy + C1)(2 σxy + C2) / ((μx² + μy² + C1)(σx² + σy² + C2))``,
    ``C1 = (K1 L)², C2 = (K2 L)²``, with μ the window means and σ the sample (co)variances
    ``N / (N - 1) · (mean(uv) - μu μv)`` over the N = 49 pixels of the 7×7 window; at the flat
    entries ``i`` (``(y W + x) C + c``) of the map. From the
    moments of ``p = x + y`` and ``m = x - y``: ``2 μx μy = (μp² - μm²) / 2``,
    ``μx² + μy² = (μp² + μm²) / 2``, ``2 σxy = (σp² - σm²) / 2``, ``σx² + σy² = (σp² + σm²) / 2``.
    """
    height, width, channels = shape
    row = dr.opaque(mi.Int32, width * channels)
    py = _floor_div(i, dr.opaque(mi.Float64, 1.0 / (width * channels)))
    totals = [mi.Float64(0.0)] * 4
    for d in range(-_R, _R + 1):
        j = i + row * (_reflect(py + d, dr.opaque(mi.Int32, height)) - py)
        totals = [t + dr.gather(mi.Float64, s, j) for t, s in zip(totals, sums)]
    mean_p, mean_m, mean_pp, mean_mm = (t * (1.0 / _N) for t in totals)
    var_p = (_N / (_N - 1)) * (mean_pp - mean_p * mean_p)
    var_m = (_N / (_N - 1)) * (mean_mm - mean_m * mean_m)
    c1 = dr.opaque(mi.Float64, (K1 * data_range) ** 2)
    c2 = dr.opaque(mi.Float64, (K2 * data_range) ** 2)
    mp2, mm2 = mean_p * mean_p, mean_m * mean_m
    ssim = (((mp2 - mm2) * 0.5 + c1) * ((var_p - var_m) * 0.5 + c2)
            / (((mp2 + mm2) * 0.5 + c1) * ((var_p + var_m) * 0.5 + c2)))
    dr.eval(ssim)
    return ssim


def _checked_pair(reference: Image, image: Image, data_range: float) -> tuple[mi.TensorXf64, mi.TensorXf64]:
    x = checked_image("reference", reference, min_side=WINDOW)
    y = checked_image("image", image, min_side=WINDOW)
    if x.shape != y.shape:
        raise ValueError(f"reference and image must have one shape, got {x.shape} and {y.shape}")
    if not (math.isfinite(data_range) and data_range > 0.0):
        raise ValueError(f"data_range must be finite and > 0, got {data_range!r}")
    return x, y


def ssim_map(reference: Image, image: Image, data_range: float) -> mi.TensorXf64:
    """Per-pixel, per-channel SSIM of two ``(H, W, C)`` images; see the module's docstring.

    Args:
        reference: The reference image ``x``, at least 7×7.
        image: The test image ``y``, of the same shape.
        data_range: ``L`` in SSIM's constants, finite and > 0.

    Returns:
        The ``(H, W, C)`` map, 1 where the windows of the two images agree.

    Raises:
        ValueError: On non-float or non-finite values, shapes that differ, are not
            ``(H, W, C)`` or are smaller than 7×7, or a bad ``data_range``.
    """
    x, y = _checked_pair(reference, image, data_range)
    sums = _window_sums(x.array, y.array, x.shape)
    return mi.TensorXf64(_ssim(sums, x.shape, data_range, dr.arange(mi.Int32, dr.width(x.array))), x.shape)


def ssim_at(reference: Image, image: Image, data_range: float, pixels: NDArray[np.integer]) -> mi.Float64:
    """:func:`ssim_map` at the flat pixel indices ``pixels`` (``y W + x``) alone: their ``C`` channels
    each, pixel by pixel, bit for bit the map's entries there (the vertical pass runs at these pixels
    only). Errors as :func:`ssim_map`'s, and bad ``pixels`` (:func:`~.checks.checked_pixels`)."""
    x, y = _checked_pair(reference, image, data_range)
    return ssim_values(x, y, data_range, checked_pixels(pixels, x.shape[:2]))


def ssim_values(x: mi.TensorXf64, y: mi.TensorXf64, data_range: float, pixels: mi.UInt32) -> mi.Float64:
    """:func:`ssim_at` with its arguments unchecked: for a caller that has checked them once."""
    channels = x.shape[2]
    entry = dr.arange(mi.Int32, dr.width(pixels) * channels)
    k = _floor_div(entry, dr.opaque(mi.Float64, 1.0 / channels))
    i = dr.gather(mi.Int32, mi.Int32(pixels), k) * channels + (entry - k * channels)
    return _ssim(_window_sums(x.array, y.array, x.shape), x.shape, data_range, i)
