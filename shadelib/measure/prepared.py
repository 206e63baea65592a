"""Many images measured against one reference, with what depends on the reference alone done once.

A sweep compares every method's image with one reference over the same regions. Each one-shot
function of :mod:`shadelib.measure.metrics` checks, converts and masks that reference again, and
uploads both images to Dr.Jit once per metric. :class:`PreparedReference` does the reference's
share once (its masked pixels, its upload, its FLIP filtering, its Lab colours, SSIM's data range);
:class:`Comparison` checks and uploads one test image once for all its metrics. The values are bit
for bit the one-shot functions' (the same kernels and NumPy reductions on the same arrays, in the
same order); FLIP and SSIM run their last pass at the region's pixels only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np
from numpy.typing import NDArray

from ..backend import require_variant
from .ciede2000 import delta_e_2000, lab_at
from .flip import flip_values
from .metrics import (FlipReference, _check_option, _checked_rgb, _data_range, _delta_e_stats, _error_stats,
                      _validate_mask, flip_reference, relative_error)
from .ssim import ssim_values

__all__ = ["Comparison", "PreparedReference"]


@dataclass(frozen=True)
class _Region:
    """A region's flat pixel indices (row-major; also on Dr.Jit) and the reference's (N, 3) values there."""

    pixels: NDArray[np.intp]
    index: mi.UInt32
    reference: NDArray[np.float64]


def _rows(image: NDArray[np.floating], pixels: NDArray[np.intp]) -> NDArray[np.float64]:
    """The (N, 3) values of an (H, W, 3) image at flat ``pixels`` in float64: the elements a boolean
    mask picks (converted after the pick: the same values, a fraction of the work)."""
    return image.reshape(-1, 3).take(pixels, axis=0).astype(np.float64, copy=False)


class PreparedReference:
    """A reference image and its named regions, checked and converted once.

    Args:
        reference: (H, W, 3) linear RGB, finite.
        regions: Named (H, W) bool masks; a region is checked (and must select a pixel) when first used.
        threshold: The relative error's threshold (:func:`~.metrics.relative_error_map`).
        exposure: FLIP's display exposure (:func:`~.metrics.flip`).

    Raises:
        ValueError: As the one-shot metrics do, naming the argument (a region by its name).
    """

    def __init__(self, reference: NDArray[np.floating], regions: Mapping[str, NDArray[np.bool_]], *,
                 threshold: float = 1e-3, exposure: float = 1.0) -> None:
        self.image = np.array(_checked_rgb("reference", reference), dtype=np.float64)  # a copy, as the masks
        _check_option("threshold", threshold, allow_zero=True)
        _check_option("exposure", exposure, allow_zero=False)
        # the masks copied (a caller's later change cannot reach a region checked or cached here)
        self.masks = {name: np.array(mask, copy=True) for name, mask in regions.items()}
        self._threshold, self._exposure = threshold, exposure
        self._regions: dict[str, _Region] = {}
        self._lab: dict[str, tuple[mi.Float64, ...]] = {}
        self._range: dict[str, float] = {}
        self._flat: mi.Float64 | None = None
        self._flip: FlipReference | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.image.shape

    @property
    def threshold(self) -> float:
        return self._threshold

    @property
    def exposure(self) -> float:
        return self._exposure

    def region(self, name: str) -> _Region:
        """The region ``name``: its pixels and the reference there."""
        if name not in self._regions:
            if name not in self.masks:
                raise ValueError(f"region {name!r}: not one of {sorted(self.masks)}")
            mask = _validate_mask(self.masks[name], self.shape[:2], name)
            pixels = np.flatnonzero(mask)
            require_variant()
            self._regions[name] = _Region(pixels, mi.UInt32(pixels.astype(np.uint32)), _rows(self.image, pixels))
        return self._regions[name]

    @property
    def flat(self) -> mi.Float64:
        """The reference on Dr.Jit, flat (y, x, channel)."""
        if self._flat is None:
            require_variant()
            self._flat = mi.Float64(self.image.ravel())
        return self._flat

    @property
    def flip(self) -> FlipReference:
        """The reference filtered for FLIP at :attr:`exposure`."""
        if self._flip is None:
            self._flip = flip_reference(self.image, exposure=self.exposure)
        return self._flip

    def lab(self, name: str) -> tuple[mi.Float64, ...]:
        """The reference's CIELab at the region's pixels."""
        if name not in self._lab:
            self._lab[name] = lab_at(self.flat, self.region(name).index)
            dr.eval(self._lab[name])
        return self._lab[name]

    def ready(self, regions: tuple[str, ...], perceptual: str | None = None) -> PreparedReference:
        """Itself, with the share of each metric of ``regions`` (and of the perceptual metrics over the
        region ``perceptual``) done now rather than on first use: for a caller that times it apart."""
        for name in regions:
            self.region(name)
        if perceptual is not None:
            self.lab(perceptual)
            self.data_range(perceptual)
            dr.eval(self.flip.filtered.planes)
        return self

    def data_range(self, name: str) -> float:
        """SSIM's default ``L`` over the region (:func:`~.metrics.ssim`)."""
        if name not in self._range:
            self._range[name] = _data_range(self.region(name).reference)
        return self._range[name]


class Comparison:
    """One test image against a :class:`PreparedReference`: checked and uploaded once.

    Each method is the one-shot metric of :mod:`shadelib.measure.metrics` of the same name over a
    region of the reference, with the same result. The image is read, not copied (a copy of a 2048²
    image per run would cost more than its error statistics): do not change it while comparing.
    """

    def __init__(self, image: NDArray[np.floating], reference: PreparedReference) -> None:
        self.image = _checked_rgb("image", image)  # in its own float type: rows are converted once picked
        if self.image.shape != reference.shape:
            raise ValueError(f"image and reference must have the same shape, "
                             f"got image {self.image.shape} and reference {reference.shape}")
        self.reference = reference
        self._flat: mi.Float64 | None = None
        self._flip: dict[str, NDArray[np.float32]] = {}
        self._rel: dict[str, NDArray[np.float64]] = {}

    @property
    def flat(self) -> mi.Float64:
        """The image on Dr.Jit, flat, in float64 (uploaded as it is, converted there)."""
        if self._flat is None:
            require_variant()
            flat = self.image.ravel()
            self._flat = mi.Float64(mi.Float(flat) if flat.dtype == np.float32 else np.asarray(flat, np.float64))
        return self._flat

    def _tensor(self, flat: mi.Float64) -> mi.TensorXf64:
        return mi.TensorXf64(flat, self.image.shape)

    def errors(self, region: str) -> dict[str, float]:
        """:func:`~.metrics.error_metrics` over ``region``."""
        r = self.reference.region(region)
        rows = _rows(self.image, r.pixels)
        return _error_stats(rows, r.reference, self._relative(region, rows))

    def _relative(self, region: str, rows: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """The region's :func:`~.metrics.relative_error` (computed once; ``rows``: the image there)."""
        if region not in self._rel:
            r = self.reference.region(region)
            rows = _rows(self.image, r.pixels) if rows is None else rows
            self._rel[region] = relative_error(rows, r.reference, self.reference.threshold)
        return self._rel[region]

    def relative_error_map(self, regions: tuple[str, ...]) -> NDArray[np.float64]:
        """:func:`~.metrics.relative_error_map`'s (H, W) map over the union of ``regions`` (the values
        :meth:`errors` measured), NaN elsewhere."""
        out = np.full(self.image.shape[0] * self.image.shape[1], np.nan)
        for region in regions:
            out[self.reference.region(region).pixels] = self._relative(region)
        return out.reshape(self.image.shape[:2])

    def ciede2000(self, region: str) -> dict[str, float]:
        """:func:`~.metrics.ciede2000` over ``region``."""
        lab = lab_at(self.flat, self.reference.region(region).index)
        return _delta_e_stats(delta_e_2000(self.reference.lab(region), lab).numpy())

    def flip_values(self, region: str) -> NDArray[np.float32]:
        """The FLIP map of :func:`~.metrics.flip` at the region's pixels (computed once; the clipped
        image in [0, 1] by construction, so :func:`~.flip.flip_values` checks nothing again)."""
        if region not in self._flip:
            shown = mi.TensorXf(mi.Float(dr.clip(self.flat * self.reference.exposure, 0.0, 1.0)), self.image.shape)
            self._flip[region] = flip_values(self.reference.flip.filtered, shown,
                                             self.reference.region(region).index).numpy()
        return self._flip[region]

    def flip(self, region: str) -> float:
        """:func:`~.metrics.flip`'s masked mean over ``region``."""
        return float(self.flip_values(region).astype(np.float64).mean())

    def flip_map(self, region: str) -> NDArray[np.float64]:
        """:func:`~.metrics.flip`'s (H, W) map inside ``region``, NaN outside it."""
        out = np.full(self.image.shape[0] * self.image.shape[1], np.nan)
        out[self.reference.region(region).pixels] = self.flip_values(region)
        return out.reshape(self.image.shape[:2])

    def ssim(self, region: str) -> float:
        """:func:`~.metrics.ssim` over ``region`` (its default data range; both images checked once)."""
        values = ssim_values(self._tensor(self.reference.flat), self._tensor(self.flat),
                             self.reference.data_range(region), self.reference.region(region).index)
        return float(values.numpy().mean())
