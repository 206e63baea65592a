"""Where errors are measured: disjoint pixel regions of a test image and its reference."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

__all__ = ["Regions", "hits_apart", "region_masks", "shadow_edges"]


class Regions(NamedTuple):
    """Disjoint pixel regions errors are measured on (``(H, W)`` bool masks)."""

    interior: NDArray[np.bool_]
    silhouette: NDArray[np.bool_]
    mismatch: NDArray[np.bool_]
    shadow_edge: NDArray[np.bool_]


#: A pixel and its 8 neighbours: "within one pixel".
_NEIGHBOURS = np.ones((3, 3), dtype=bool)


def shadow_edges(shadowed: NDArray[np.bool_], covered: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Covered pixels within one pixel (8-neighbourhood) of a change of visibility: a covered
    neighbour that some light shadows where this pixel is lit, or the other way round.

    Args:
        shadowed: ``(H, W, L)`` bool, light ``l`` casts a shadow at the pixel.
        covered: ``(H, W)`` bool; uncovered pixels neither change visibility nor are edges.
    """
    shadowed, covered = np.asarray(shadowed), np.asarray(covered)
    if shadowed.dtype != np.bool_ or shadowed.ndim != 3 or shadowed.shape[:2] != covered.shape:
        raise ValueError(f"shadowed must be an (H, W, L) boolean array over covered's {covered.shape}, got "
                         f"{shadowed.dtype} {shadowed.shape}")
    edge = np.zeros_like(covered, dtype=bool)
    for light in np.moveaxis(shadowed, -1, 0):
        dark, lit = light & covered, ~light & covered
        edge |= (dark & ndimage.binary_dilation(lit, _NEIGHBOURS)) | (lit & ndimage.binary_dilation(dark, _NEIGHBOURS))
    return edge


def hits_apart(test_p: NDArray[np.floating], reference_p: NDArray[np.floating],
               tolerance: NDArray[np.floating] | float) -> NDArray[np.bool_]:
    """Pixels whose two hit points (``(H, W, 3)``) lie more than ``tolerance`` apart: the two
    images show different parts of the surface there (e.g. at an occlusion boundary inside
    the outline, where the mesh's polygonal silhouette hides or uncovers another part)."""
    test_p, reference_p = np.asarray(test_p, dtype=np.float64), np.asarray(reference_p, dtype=np.float64)
    if test_p.shape != reference_p.shape or test_p.ndim != 3 or test_p.shape[-1] != 3:
        raise ValueError(f"test_p and reference_p must be (H, W, 3) arrays of one shape, got {test_p.shape} "
                         f"and {reference_p.shape}")
    return np.linalg.norm(test_p - reference_p, axis=-1) > tolerance


def region_masks(test_valid: NDArray[np.bool_], reference_valid: NDArray[np.bool_], *,
                 outside_model: NDArray[np.bool_] | None = None,
                 apart: NDArray[np.bool_] | None = None,
                 shadow_edge: NDArray[np.bool_] | None = None) -> Regions:
    """Where errors are measured: the pixels covered in both, split into disjoint regions.

    Silhouette pixels are covered in both images and either differ in coverage from, or
    touch (8-neighbourhood), a pixel covered in only one. Mismatch pixels are the other
    pixels covered in both that are ``apart`` (:func:`hits_apart`: the two images show
    different parts of the surface). Shadow-edge pixels are the others in ``shadow_edge``
    (:func:`shadow_edges`). Interior pixels are the rest of the pixels covered in both, less
    ``outside_model`` (e.g. cast shadows, which the reference has and the tested model cannot).
    """
    masks = {"test_valid": test_valid, "reference_valid": reference_valid, "outside_model": outside_model,
             "apart": apart, "shadow_edge": shadow_edge}
    for name, mask in masks.items():
        if mask is None:
            continue
        if mask.dtype != np.bool_ or mask.ndim != 2:
            raise ValueError(f"{name} must be a 2-D boolean mask")
        if mask.shape != test_valid.shape:
            raise ValueError(f"test_valid and {name} differ in shape: {test_valid.shape} vs {mask.shape}")
    both = test_valid & reference_valid
    none = np.zeros_like(both)
    # within one pixel (8-neighbourhood) of a coverage difference; outside the image counts as none
    near = ndimage.binary_dilation(test_valid ^ reference_valid, structure=_NEIGHBOURS)
    silhouette = both & near
    mismatch = both & ~silhouette & (none if apart is None else apart)
    edge = both & ~silhouette & ~mismatch & (none if shadow_edge is None else shadow_edge)
    interior = both & ~silhouette & ~mismatch & ~edge
    if outside_model is not None:
        interior &= ~outside_model
    return Regions(interior, silhouette, mismatch, edge)
