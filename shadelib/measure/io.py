"""Image files: raw linear EXR and display PNG (exposed, clipped, sRGB-encoded)."""

from __future__ import annotations

from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
import OpenEXR
from PIL import Image

#: zlib level of every PNG written: 3 makes RGB files the size of the level-6 RGBA ones matplotlib
#: wrote, in under half the time (a 430x400 heat map: 10 ms against 26 ms at 6)
PNG_LEVEL = 3


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer curve (IEC 61966-2-1) on values clipped to [0, 1], in float64:
    V = 12.92 L for L <= 0.0031308, else 1.055 L^(1/2.4) - 0.055.

    The same operations as colour-science's ``cctf_encoding(..., function="sRGB")`` (the tests'
    oracle, bit for bit), without importing colour-science, which takes 2 s (its plotting imports pyplot).
    """
    clipped = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(clipped <= 0.0031308, clipped * 12.92, 1.055 * clipped ** (1 / 2.4) - 0.055)


def clipped_fraction(linear: np.ndarray) -> float:
    """The fraction of lit pixels (some channel > 0) of an ``(H, W, 3)`` image with a channel above 1,
    i.e. the pixels a display encoding clips; 0 for an all-black image."""
    peak = np.max(linear, axis=-1)
    lit = np.count_nonzero(peak > 0)
    return float(np.count_nonzero(peak > 1.0) / lit) if lit else 0.0


def _header_value(value: Any) -> int | float | str:
    """An EXR header attribute: ints and floats keep their type, everything else is text."""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return str(value)


def write_exr(path: str | Path, image: np.ndarray, *, extra: dict[str, np.ndarray] | None = None,
              attributes: dict[str, Any] | None = None) -> None:
    """Write an ``(H, W, 3)`` linear image as float32 EXR, plus named ``(H, W)`` channels: float16
    ones as HALF (masks: 0 and 1 exact, half the bytes to compress), the others as float32.

    ``attributes`` become header attributes (e.g. the run's parameters): ints and floats as
    numbers, anything else as text; ``None`` values are left out.
    """
    channels = {name: np.ascontiguousarray(image[..., i], dtype=np.float32) for i, name in enumerate("RGB")}
    for name, plane in (extra or {}).items():
        channels[name] = np.ascontiguousarray(plane, dtype=np.float16 if plane.dtype == np.float16 else np.float32)
    header = {name: _header_value(v) for name, v in (attributes or {}).items() if v is not None}
    header.update({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage})
    OpenEXR.File(header, channels).write(str(path))


def read_exr(path: str | Path) -> dict[str, np.ndarray]:
    """All channels of an EXR file by name, HALF ones as float32 (a float16 mask's sum would stop at 65504)."""
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: np.array(ch.pixels, dtype=np.float32 if ch.pixels.dtype == np.float16 else None)
                for name, ch in f.channels().items()}


def read_exr_header(path: str | Path) -> dict[str, Any]:
    """The header attributes of an EXR file by name (the standard ones and any written by ``write_exr``)."""
    with OpenEXR.File(str(path), header_only=True) as f:
        return dict(f.header())


def png_bytes(rgb8: np.ndarray) -> bytes:
    """An ``(H, W, 3)`` or ``(H, W, 4)`` uint8 image as PNG file contents (RGB; an alpha channel is dropped)."""
    if rgb8.ndim != 3 or rgb8.shape[-1] not in (3, 4) or rgb8.dtype != np.uint8:
        raise ValueError(f"a PNG is made of an (H, W, 3) or (H, W, 4) uint8 image, not {rgb8.dtype} {rgb8.shape}")
    buffer = BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb8[..., :3])).save(buffer, format="png", compress_level=PNG_LEVEL)
    return buffer.getvalue()


def encode_png(image: np.ndarray, *, exposure: float = 1.0) -> tuple[bytes, float]:
    """A linear ``(H, W, 3)`` image times ``exposure`` as 8-bit sRGB PNG file contents (values
    above 1 clip), and the fraction of lit pixels that clipped (see :func:`clipped_fraction`)."""
    if np.ndim(image) != 3 or np.shape(image)[-1] != 3:
        raise ValueError(f"a PNG is made of a linear (H, W, 3) image, not one of shape {np.shape(image)}")
    exposed = image * exposure
    return png_bytes((srgb_encode(exposed) * 255 + 0.5).astype(np.uint8)), clipped_fraction(exposed)


def write_png(path: str | Path, image: np.ndarray, *, exposure: float = 1.0) -> float:
    """Write :func:`encode_png`'s file to ``path``; returns the fraction of lit pixels that clipped."""
    contents, clipped = encode_png(image, exposure=exposure)
    Path(path).write_bytes(contents)
    return clipped
