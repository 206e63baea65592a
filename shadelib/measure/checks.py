"""Argument checks shared by the metric kernels: images and pixel lists, NumPy or Dr.Jit."""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np
from numpy.typing import NDArray

__all__ = ["Image", "checked_image", "checked_pixels"]

#: An ``(H, W, C)`` image: a NumPy array or a Dr.Jit tensor, of floats.
Image = NDArray[np.floating] | mi.TensorXf | mi.TensorXf64


def checked_image(name: str, value: Image, *, channels: int | None = None, min_side: int = 1) -> mi.TensorXf64:
    """``value`` as an ``(H, W, C)`` float64 tensor, or one ValueError naming ``name``.

    Floats only (integers usually mean 8-bit display-encoded data), finite, ``H, W >= min_side``,
    ``C = channels`` where given. A Dr.Jit tensor is checked where it lives (no copy to the host).
    """
    on_jit = dr.is_tensor_v(value)
    if not on_jit:
        value = np.asarray(value)
    if not (dr.is_float_v(value) if on_jit else np.issubdtype(value.dtype, np.floating)):
        raise ValueError(f"{name} must be an array of floats, got {dr.type_v(value) if on_jit else value.dtype}")
    shape = tuple(value.shape)
    wanted = "C" if channels is None else str(channels)
    if len(shape) != 3 or min(shape) < 1 or min(shape[:2]) < min_side or channels not in (None, shape[2]):
        raise ValueError(f"{name} must have shape (H, W, {wanted}) with H, W >= {min_side}, got {shape}")
    if not (bool(dr.all(dr.isfinite(value.array), axis=None)) if on_jit else np.isfinite(value).all()):
        raise ValueError(f"{name} must contain only finite values (no NaN or inf)")
    return mi.TensorXf64(value if on_jit else np.ascontiguousarray(value, dtype=np.float64))


def checked_pixels(pixels: NDArray[np.integer], shape: tuple[int, int]) -> mi.UInt32:
    """``pixels``, flat indices ``y W + x`` into an image of ``shape`` (H, W), as a Dr.Jit array, or a
    ValueError: a non-empty 1-D integer array of indices in ``[0, H W)``."""
    array = np.asarray(pixels)
    if array.ndim != 1 or not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"pixels must be a 1-D array of integer indices, got {array.dtype} {array.shape}")
    if not array.size:
        raise ValueError("pixels must name at least one pixel, got none")
    if not (0 <= int(array.min()) and int(array.max()) < shape[0] * shape[1]):
        raise ValueError(f"pixels must be flat indices y*W + x of the {shape[0]}x{shape[1]} image, "
                         f"got {int(array.min())}..{int(array.max())}")
    return mi.UInt32(array.astype(np.uint32, copy=False))
