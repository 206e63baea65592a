"""CIEDE2000 colour differences of linear sRGB pixels on Dr.Jit arrays.

Linear sRGB -> CIE XYZ -> CIE 1976 L*a*b* (D65, L on 0..100) -> ΔE00, in float64, one kernel per
call whatever the pixel count (:func:`image_delta_e`; no size is compiled into it). The constants
are those colour-science uses for the same chain (``RGB_to_XYZ`` with its sRGB colourspace,
``XYZ_to_Lab`` under the CIE 1931 D65 white), so that its ``delta_E_CIE2000`` stays the oracle of
the tests.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np
from numpy.typing import NDArray

from .checks import Image, checked_image

__all__ = ["D65_XY", "SRGB_TO_XYZ", "delta_e_2000", "image_delta_e", "lab_at", "linear_srgb_to_lab"]

#: Linear sRGB -> XYZ (Y of white = 1), IEC 61966-2-1:1999, as published (4 decimals).
SRGB_TO_XYZ = ((0.4124, 0.3576, 0.1805),
               (0.2126, 0.7152, 0.0722),
               (0.0193, 0.1192, 0.9505))
#: The D65 white's CIE 1931 chromaticity (IEC 61966-2-1:1999; the sRGB white and Lab's reference white).
D65_XY = (0.3127, 0.3290)


def _lab_f(t: mi.Float64) -> mi.Float64:
    """CIE 1976 lightness function: ``t^(1/3)`` above ``(6/29)^3``, else ``t / (3 (6/29)^2) + 4/29``."""
    delta = 6.0 / 29.0
    return dr.select(t > delta**3, dr.cbrt(t), t * (1.0 / (3.0 * delta**2)) + 4.0 / 29.0)


def linear_srgb_to_lab(rgb: mi.Color3d) -> tuple[mi.Float64, mi.Float64, mi.Float64]:
    """CIE 1976 L*a*b* of linear sRGB (CIE 15:2004, *Colorimetry*, 3rd ed.), under D65:

    ``(X, Y, Z) = M · (R, G, B)`` with ``M`` = :data:`SRGB_TO_XYZ` (no decoding: the input is
    linear; no chromatic adaptation: sRGB's white is D65 too),
    ``L = 116 f(Y/Yn) - 16``, ``a = 500 (f(X/Xn) - f(Y/Yn))``, ``b = 200 (f(Y/Yn) - f(Z/Zn))``,
    ``(Xn, Yn, Zn) = (x/y, 1, (1 - x - y)/y)`` of :data:`D65_XY`. Values above 1 are not clipped
    (L > 100 there).
    """
    x_w, y_w = D65_XY
    white = (x_w / y_w, 1.0, (1.0 - x_w - y_w) / y_w)
    fx, fy, fz = (_lab_f((m[0] * rgb.x + m[1] * rgb.y + m[2] * rgb.z) * (1.0 / n))
                  for m, n in zip(SRGB_TO_XYZ, white))
    return 116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)


def lab_at(flat: mi.Float64, pixels: mi.UInt32) -> tuple[mi.Float64, mi.Float64, mi.Float64]:
    """:func:`linear_srgb_to_lab` of the pixels ``pixels`` (flat indices) of an image stored flat
    (row by row, three channels each) on Dr.Jit."""
    return linear_srgb_to_lab(dr.gather(mi.Color3d, flat, pixels))


def _chroma_hue(a_p: mi.Float64, b: mi.Float64) -> tuple[mi.Float64, mi.Float64]:
    """``C' = sqrt(a'^2 + b^2)`` and ``h' = atan2(b, a')`` in degrees on [0, 360), 0 where a' = b = 0."""
    hue = dr.atan2(b, a_p) * (180.0 / math.pi)
    hue = dr.select(hue < 0.0, hue + 360.0, hue)
    return dr.sqrt(a_p * a_p + b * b), dr.select((a_p == 0.0) & (b == 0.0), 0.0, hue)


def _pow7_ratio(c: mi.Float64) -> mi.Float64:
    """``sqrt(c^7 / (c^7 + 25^7))``."""
    c7 = c * c * c * c * c * c * c
    return dr.sqrt(c7 / (c7 + 25.0**7))


def _cos_deg(angle: mi.Float64) -> mi.Float64:
    return dr.cos(angle * (math.pi / 180.0))


def delta_e_2000(lab_1: tuple[mi.Float64, ...], lab_2: tuple[mi.Float64, ...]) -> mi.Float64:
    r"""ΔE00 from ``lab_1`` (the reference) to ``lab_2``, as G. Sharma, W. Wu, E. N. Dalal, *The
    CIEDE2000 color-difference formula: implementation notes, supplementary test data, and
    mathematical observations*, Color Res. Appl. 30(1):21–30, 2005, compute it (k_L = k_C = k_H = 1):

    1. ``C*_i = sqrt(a_i² + b_i²)``, ``G = (1 - sqrt(C̄*^7 / (C̄*^7 + 25^7))) / 2`` with C̄* their
       mean, ``a'_i = (1 + G) a_i``, ``C'_i = sqrt(a'_i² + b_i²)``, ``h'_i = atan2(b_i, a'_i)`` in
       [0°, 360°) (0 where a'_i = b_i = 0);
    2. ``ΔL' = L_2 - L_1``, ``ΔC' = C'_2 - C'_1``, ``Δh' = h'_2 - h'_1`` brought into [-180°, 180°]
       (0 where C'_1 C'_2 = 0), ``ΔH' = 2 sqrt(C'_1 C'_2) sin(Δh'/2)``;
    3. with the means L̄', C̄' and the mean hue h̄' (``(h'_1 + h'_2)/2``, ± 180° where the hues lie
       more than 180° apart: +180° if their sum is below 360°; their sum where C'_1 C'_2 = 0):
       ``T = 1 - 0.17 cos(h̄' - 30°) + 0.24 cos(2h̄') + 0.32 cos(3h̄' + 6°) - 0.20 cos(4h̄' - 63°)``,
       ``Δθ = 30° exp(-((h̄' - 275°)/25°)²)``, ``R_C = 2 sqrt(C̄'^7 / (C̄'^7 + 25^7))``,
       ``S_L = 1 + 0.015 (L̄' - 50)² / sqrt(20 + (L̄' - 50)²)``, ``S_C = 1 + 0.045 C̄'``,
       ``S_H = 1 + 0.015 C̄' T``, ``R_T = -sin(2Δθ) R_C``, and
       ``ΔE00 = sqrt((ΔL'/S_L)² + (ΔC'/S_C)² + (ΔH'/S_H)² + R_T (ΔC'/S_C)(ΔH'/S_H))``.
    """
    (l_1, a_1, b_1), (l_2, a_2, b_2) = lab_1, lab_2
    g = 0.5 * (1.0 - _pow7_ratio(0.5 * (dr.sqrt(a_1 * a_1 + b_1 * b_1) + dr.sqrt(a_2 * a_2 + b_2 * b_2))))
    a_1, a_2 = (1.0 + g) * a_1, (1.0 + g) * a_2
    (c_1, h_1), (c_2, h_2) = _chroma_hue(a_1, b_1), _chroma_hue(a_2, b_2)
    achromatic = c_1 * c_2 == 0.0
    # h'_2 - h'_1 rebuilt from the signed angle between (a'_1, b_1) and (a'_2, b_2), which is
    # exactly ±180° for opposite hues: Sharma's rules below branch at |h'_2 - h'_1| = 180°, where
    # the difference of two separately rounded atan2 results falls on either side (test pairs 10
    # and 14 sit there).
    angle = dr.atan2(a_1 * b_2 - b_1 * a_2, a_1 * a_2 + b_1 * b_2) * (180.0 / math.pi)
    raw = angle + 360.0 * dr.round((h_2 - h_1 - angle) * (1.0 / 360.0))
    apart = dr.abs(raw) > 180.0
    dh = dr.select(achromatic, 0.0, dr.select(apart, dr.select(raw > 0.0, raw - 360.0, raw + 360.0), raw))
    d_hue = 2.0 * dr.sqrt(c_1 * c_2) * dr.sin(dh * (math.pi / 360.0))
    h_sum = h_1 + h_2
    h_mean = dr.select(achromatic, h_sum, 0.5 * dr.select(apart, dr.select(h_sum < 360.0, h_sum + 360.0,
                                                                            h_sum - 360.0), h_sum))
    t = (1.0 - 0.17 * _cos_deg(h_mean - 30.0) + 0.24 * _cos_deg(2.0 * h_mean)
         + 0.32 * _cos_deg(3.0 * h_mean + 6.0) - 0.20 * _cos_deg(4.0 * h_mean - 63.0))
    d_theta = 30.0 * dr.exp(-dr.square((h_mean - 275.0) * (1.0 / 25.0)))
    c_mean = 0.5 * (c_1 + c_2)
    l_50 = dr.square(0.5 * (l_1 + l_2) - 50.0)
    s_l = 1.0 + 0.015 * l_50 / dr.sqrt(20.0 + l_50)
    s_c = 1.0 + 0.045 * c_mean
    s_h = 1.0 + 0.015 * c_mean * t
    r_t = -dr.sin(d_theta * (math.pi / 90.0)) * 2.0 * _pow7_ratio(c_mean)
    d_l, d_c, d_h = (l_2 - l_1) / s_l, (c_2 - c_1) / s_c, d_hue / s_h
    return dr.sqrt(d_l * d_l + d_c * d_c + d_h * d_h + r_t * d_c * d_h)


def image_delta_e(reference: Image, image: Image, mask: NDArray[np.bool_] | None = None) -> mi.Float64:
    """ΔE00 from ``reference`` to ``image`` (``(H, W, 3)`` linear sRGB) at each pixel, row by row.

    Args:
        reference: The reference image.
        image: The test image, of the same shape.
        mask: ``(H, W)`` bool: only its pixels are computed (and returned, in row-major order);
            None for every pixel (``H W`` values).

    Raises:
        ValueError: On non-float or non-finite values, shapes that differ or are not
            ``(H, W, 3)``, or a mask that is not an ``(H, W)`` bool array.
    """
    x = checked_image("reference", reference, channels=3)
    y = checked_image("image", image, channels=3)
    if x.shape != y.shape:
        raise ValueError(f"reference and image must have one shape, got {x.shape} and {y.shape}")
    if mask is None:
        pixels = dr.arange(mi.UInt32, x.shape[0] * x.shape[1])
    else:
        mask = np.asarray(mask)
        if mask.dtype != np.bool_ or mask.shape != x.shape[:2]:
            raise ValueError(f"mask must be a bool array of shape {x.shape[:2]}, got {mask.dtype} {mask.shape}")
        pixels = mi.UInt32(np.flatnonzero(mask).astype(np.uint32))
    delta_e = delta_e_2000(*(lab_at(v.array, pixels) for v in (x, y)))
    dr.eval(delta_e)
    return delta_e
