"""Image files: raw linear EXR and display PNG (clipped, sRGB-encoded)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image
import numpy as np
import OpenEXR


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer curve on values clipped to [0, 1]."""
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def write_exr(path: str | Path, image: np.ndarray, *, extra: dict[str, np.ndarray] | None = None) -> None:
    """Write an ``(H, W, 3)`` linear image (plus named ``(H, W)`` channels) as float32 EXR."""
    channels = {name: np.ascontiguousarray(image[..., i], dtype=np.float32) for i, name in enumerate("RGB")}
    for name, plane in (extra or {}).items():
        channels[name] = np.ascontiguousarray(plane, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, channels).write(str(path))


def read_exr(path: str | Path) -> dict[str, np.ndarray]:
    """All channels of an EXR file by name."""
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: np.array(ch.pixels) for name, ch in f.channels().items()}


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Write a linear ``(H, W, 3)`` image as an 8-bit sRGB PNG (values above 1 clip)."""
    matplotlib.image.imsave(str(path), (srgb_encode(image) * 255 + 0.5).astype(np.uint8))
