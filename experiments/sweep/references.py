"""Reference images of one G-buffer group: per-pixel Phong on the same mesh, and the
physically based ground truth of the smooth surface (cached on disk)."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import shadelib as sl
from shadelib.render import gbuffer, reference
from shadelib.measure import regions, timing
from shadelib.measure.prepared import PreparedReference
from shadelib import visibility

from ..outputs.images import ReferenceFiles

#: The references a config can name, and what each is.
REFERENCES = {
    "phong": "per-pixel Phong on the same mesh (the paper's view: the error a method adds)",
    "ground_truth": "Mitsuba render of the smooth surface, one sample at each pixel centre",
    "ground_truth_aa": "Mitsuba render of the smooth surface, pixel-integrated (ground_truth.spp samples)",
}
#: Truth and model on the same smooth surface differ only where Mitsuba sees effects the
#: model lacks (cast shadows); beyond this relative difference a pixel is outside the model.
OUTSIDE_MODEL_TOL = 1e-3
#: Bumped whenever what the ground-truth cache holds changes (2: the truth's hit points; 3: its
#: cast shadows and the model with them).
CACHE_FORMAT = 3


@dataclass
class Reference:
    """A reference image and the regions errors against it are measured on
    (:func:`shadelib.measure.regions.region_masks`); with shadows, ``shadow_px`` counts the measured
    pixels (covered in both) that the reference shadows from some light (None without shadows)."""

    image: np.ndarray
    interior: np.ndarray
    silhouette: np.ndarray
    mismatch: np.ndarray
    shadow_edge: np.ndarray
    outside_model_px: int
    description: str
    shadow_px: int | None = None
    _prepared: dict[tuple[float, float], PreparedReference] = field(default_factory=dict, repr=False,
                                                                     compare=False)
    _files: dict[tuple[int, float], ReferenceFiles] = field(default_factory=dict, repr=False, compare=False)

    def prepared(self, threshold: float, exposure: float, *, perceptual: bool) -> PreparedReference:
        """The image and its regions prepared once for the metrics (at the relative error's
        ``threshold``, FLIP's ``exposure``; with ``perceptual``, FLIP's, SSIM's and ΔE2000's share
        too), all of it when first asked for: every run of the group compares with it."""
        key = (threshold, exposure)
        if key not in self._prepared:
            masks = {"interior": self.interior, "silhouette": self.silhouette, "shadow_edge": self.shadow_edge}
            self._prepared[key] = PreparedReference(self.image, masks, threshold=threshold, exposure=exposure).ready(
                tuple(name for name, mask in masks.items() if mask.any()), "interior" if perceptual else None)
        return self._prepared[key]

    def files(self, max_size: int, exposure: float) -> ReferenceFiles:
        """The part of every run's image files against this reference that is its own (its PNG at
        ``max_size`` and ``exposure``, its masks as EXR channels), one for the group's life."""
        key = (max_size, exposure)
        if key not in self._files:
            self._files[key] = ReferenceFiles(self.image, self.interior, silhouette=self.silhouette,
                                                 mismatch=self.mismatch, shadow_edge=self.shadow_edge,
                                                 max_size=max_size, exposure=exposure)
        return self._files[key]


def _mesh_key(mesh: sl.TriangleMesh) -> object:
    """What a truth of ``mesh`` depends on: its smooth surface (shared by all its densities), or the mesh
    itself (its own truth; a merge whose parts list theirs: the parts without one are in it)."""
    if mesh.surface and mesh.surface[0] != "parts":
        return mesh.surface
    digest = hashlib.sha1(mesh.positions.tobytes() + mesh.normals.tobytes() + mesh.faces.tobytes()).hexdigest()
    return [mesh.surface, digest] if mesh.surface else digest


class GroupReferences:
    """Builds each reference once per (name, n, component) and keeps it for the group.

    ``mesh`` is the group's mesh or meshes (each its own smooth surface), ``gb`` and ``spans`` its
    G-buffer and spans (per-pixel Phong shades them), ``material`` the scene's (each reference takes
    its own ``n``); kernels are counted on ``counter``.
    """

    def __init__(self, *, mesh: sl.TriangleMesh | tuple[sl.TriangleMesh, ...], camera: sl.Camera, lights: tuple,
                 gb: sl.GBuffer, spans: sl.Spans, material: sl.Material, spp: int, torus_segments: int,
                 cache_dir: Path | None, counter: timing.KernelCounter,
                 truth_mesh: sl.TriangleMesh | None = None) -> None:
        self.mesh, self.camera, self.lights, self.gb, self.spans = mesh, camera, lights, gb, spans
        self.truth_mesh = truth_mesh  # the full model of a decimated one; None: mesh's smooth surface
        self.material = material
        self.spp, self.torus_segments, self.cache_dir, self.counter = spp, torus_segments, cache_dir, counter
        self.mask = gb.to_numpy("valid")
        self._cache: dict[tuple, Reference] = {}

    def get(self, name: str, n: float, component: str, shadows: bool = False, terminator: str = "offset") -> Reference:
        """Reference ``name`` at exponent ``n``; ``shadows``: the mesh shaded with shadow rays
        leaving it as ``terminator`` says (``phong``), the truth's shadowed pixels inside the
        model (the truths)."""
        key = (name, n, component, shadows, terminator)
        if key not in self._cache:
            self._cache[key] = (self._phong(n, component, shadows, terminator) if name == "phong"
                                else self._truth(name, n, component, shadows, terminator))
        return self._cache[key]

    @functools.cache  # noqa: B019 (one instance per G-buffer group, dropped with it)
    def mesh_shadowed(self, terminator: str) -> np.ndarray:
        """``(H, W, L)``: where per-pixel Phong with shadows finds each light blocked on the mesh."""
        return visibility.pixel_shadows(self.gb, self.lights, terminator)

    def _phong(self, n: float, component: str, shadows: bool, terminator: str) -> Reference:
        material = dataclasses.replace(self.material, n=n)
        result, _ = timing.measure(lambda: sl.shade_image(self.gb, self.spans, "phong", lights=self.lights,
                                                          material=material, component=component, shadows=shadows,
                                                          terminator=terminator), counter=self.counter)
        if not shadows:
            return Reference(result.to_numpy(self.gb), *regions.region_masks(self.mask, self.mask), 0,
                             REFERENCES["phong"])
        shadowed = self.mesh_shadowed(terminator)
        edge = regions.shadow_edges(shadowed, self.mask)
        return Reference(result.to_numpy(self.gb), *regions.region_masks(self.mask, self.mask, shadow_edge=edge), 0,
                         REFERENCES["phong"] + f", with shadow rays ({terminator})",
                         int((shadowed.any(axis=-1) & self.mask).sum()))

    def _truth(self, name: str, n: float, component: str, shadows: bool, terminator: str) -> Reference:
        """The truth and its regions. Outside the model: where Mitsuba's render differs from the
        model on the same smooth surface (without shadows: the cast shadows; with them, the
        model takes the truth's visibility, so only what still differs), and with shadows also
        where the mesh's shadow test disagrees with the truth's (a shadow a coarse mesh casts
        elsewhere, its terminator artefact): no shading method can be right there."""
        centre = self._render(n, component, spp=1)
        truth = centre if name == "ground_truth" else self._render(n, component, spp=self.spp)
        model = centre["model_shadowed" if shadows else "model"]
        outside = (np.abs(centre["image"] - model).max(axis=-1)
                   > OUTSIDE_MODEL_TOL * np.maximum(centre["image"].max(axis=-1), 1e-3)) & centre["valid"]
        edge = None
        if shadows:
            outside |= (self.mesh_shadowed(terminator) != centre["shadowed"]).any(axis=-1) & centre["valid"]
            edge = regions.shadow_edges(centre["shadowed"], centre["valid"])
        apart = regions.hits_apart(self.gb.to_numpy("p"), centre["p"], gbuffer.same_surface_tolerance(self.gb))
        found = regions.region_masks(self.mask, centre["valid"], outside_model=outside & self.mask, apart=apart,
                                 shadow_edge=edge)
        shadow_px = int((centre["shadowed"].any(axis=-1) & self.mask & centre["valid"]).sum()) if shadows else None
        return Reference(truth["image"], *found, int((outside & self.mask).sum()),
                         f"{REFERENCES[name]}: {truth['surface']}", shadow_px)

    def _render(self, n: float, component: str, *, spp: int) -> dict:
        """Pixel-centre or supersampled truth, with the model's shading of the same surface."""
        material = dataclasses.replace(self.material, n=n)
        path = self._cache_path(material, component, spp)
        if path is not None and path.is_file():
            with np.load(path) as data:
                out = {k: data[k] for k in data.files}
            return out | {"surface": str(out["surface"])}
        gt = reference.render_ground_truth(self.mesh, self.camera, self.lights, material, component, spp=spp,
                                           torus_segments=self.torus_segments, truth_mesh=self.truth_mesh)
        def model(shadowed: np.ndarray | None) -> np.ndarray:
            return reference.phong_on_smooth_surface(self.mesh, self.camera, self.lights, material, component,
                                                     torus_segments=self.torus_segments, truth_mesh=self.truth_mesh,
                                                     shadowed=shadowed)

        plain = model(None)
        # where the truth shadows nothing (a lone convex shape), the model with its visibility is the same image
        shadowed = model(gt.shadowed) if gt.shadowed.any() else plain
        out = {"image": gt.image, "valid": gt.valid, "p": gt.p, "shadowed": gt.shadowed, "model": plain,
               "model_shadowed": shadowed, "surface": np.array(gt.surface)}
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            # A unique name: workers of a Dask sweep may write the same entry at once.
            tmp = path.with_name(f".{path.stem}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp.npz")
            np.savez_compressed(tmp, **out)
            tmp.replace(path)
        return out | {"surface": gt.surface}

    def _cache_path(self, material: sl.Material, component: str, spp: int) -> Path | None:
        if self.cache_dir is None:
            return None
        truth = self.truth_mesh or self.mesh  # a decimated model's truth is shared by all its densities
        key = json.dumps({
            "mesh": [_mesh_key(m) for m in truth] if isinstance(truth, tuple) else _mesh_key(truth),
            "camera": self.camera.__dict__, "lights": [repr(light) for light in self.lights],
            "material": repr(material), "component": component, "spp": spp,
            "torus_segments": self.torus_segments, "mitsuba": sl.describe()["mitsuba"], "format": CACHE_FORMAT,
        }, sort_keys=True, default=str)
        return self.cache_dir / f"truth_{hashlib.sha1(key.encode()).hexdigest()[:16]}.npz"
