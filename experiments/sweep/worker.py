"""The sweep's worker: one G-buffer group computed from a :class:`GroupJob` (plain data).

:func:`iter_group` renders the group's G-buffer once, then shades, measures and times each
run on it, and yields each run's :class:`RunOutcome` (its rows, or one failed row) as the run
ends. With a camera path (``camera.path``) the group has one G-buffer (and references) per
frame; each run shades every frame in order and its rows fold the frames
(:mod:`experiments.sweep.frames`); :func:`compute_group` returns them all at once (a Dask task).
The worker writes images and the ground-truth cache under the job's output folder, and nothing else: the driver
(:mod:`experiments.sweep.driver`) alone writes ``results.csv`` and ``manifest.json``. Image files are drawn and
written on a background thread (:mod:`experiments.sweep.background`) while the next run computes; a run's
outcome is yielded once its files are written, in run order. Each outcome carries the seconds of each phase
(:mod:`experiments.sweep.phases`) spent since the one before.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import shadelib as sl
from shadelib.measure import machine, timing, vdp
from shadelib.measure.prepared import Comparison, PreparedReference
from shadelib.render import temporal
from shadelib.methods import frame_spans, get_method

from ..config import Config, SceneCfg, load_file_scene, path_cameras, scene_camera, uses_file_lights
from .frames import path_row
from .grid import Run
from ..outputs.images import HeatMaps, error_image_jobs, png_clipped, save_png
from .background import BackgroundWriter
from .memory import keep_freed_memory
from .phases import PhaseClock
from .references import GroupReferences, Reference
from .runs import matches, run_fields, run_file_stem, run_from_fields, run_job_fields, run_label


@dataclass(frozen=True)
class GroupJob:
    """One G-buffer group's work, as plain data (it pickles, and :meth:`to_json` round-trips).

    Attributes:
        config: the validated config, ``Config.model_dump(mode="json")``.
        config_dir: mesh and scene files are read relative to it.
        out_dir: images and the ground-truth cache (``out_dir/cache``) go under it.
        group: ``(scene, density, width, height)``, the G-buffer the runs share.
        runs: the group's runs to compute, in order.
    """

    config: dict[str, Any]
    config_dir: str
    out_dir: str
    group: tuple[str, int | None, int, int]
    runs: tuple[Run, ...]

    def to_json(self) -> str:
        return json.dumps({**dataclasses.asdict(self), "runs": [run_job_fields(r) for r in self.runs]})

    @classmethod
    def from_json(cls, text: str) -> GroupJob:
        data = json.loads(text)
        return cls(data["config"], data["config_dir"], data["out_dir"], tuple(data["group"]),
                   tuple(run_from_fields(r) for r in data["runs"]))


@dataclass
class RunOutcome:
    """What one run produced: its rows (one per reference, or one failed row), its error, what
    its references show and the kernels it (and, for a group's first run, the group) compiled and launched."""

    run: Run
    rows: list[dict[str, Any]]
    error: str | None = None  # None: the run succeeded
    references: dict[str, str] = field(default_factory=dict)  # ref -> what it shows, for run.scene
    compiles: int = 0
    kernels: int = 0
    phases: dict[str, float] = field(default_factory=dict)  # seconds per phase since the outcome before


@dataclass(frozen=True)
class Status:
    """What a worker starts computing next (the progress bar's text)."""

    text: str


@functools.cache
def device_name(variant: str) -> str:
    """The device a variant computes on here: the CPU model, or the GPU's name for CUDA."""
    if variant.startswith("cuda"):
        return machine.gpu_model() or "CUDA GPU"
    return machine.cpu_facts()["cpu"]


def make_meshes(scene: SceneCfg, density: int | None, base: Path) -> tuple[sl.TriangleMesh, ...]:
    """The mesh of a scene not from a Mitsuba file (:func:`make_scene` reads those)."""
    if scene.shape == "mesh":
        return (sl.load_mesh(base / scene.file),)
    if scene.shape == "model":  # density: target triangles, 0 = the full model
        from shadelib.scenes import models
        return (models.load_model(scene.model or base / scene.file, triangles=density or None),)
    return ({"uv_sphere": sl.uv_sphere, "icosphere": sl.icosphere, "torus": sl.torus}[scene.shape](density),)


def make_truth_mesh(scene: SceneCfg, base: Path) -> sl.TriangleMesh | None:
    """The mesh a ground truth renders when it is not the smooth surface of the scene's mesh:
    a scanned model's full-resolution model (no analytic surface exists). A Mitsuba scene's truth
    is each of its shapes' own: an analytic shape itself, a mesh itself (no smoother surface is known)."""
    if scene.shape != "model":
        return None
    from shadelib.scenes import models
    return models.full_model(scene.model or base / scene.file)


def make_lights(cfg: Config) -> tuple[sl.scenes.scene.Light, ...]:
    return tuple(
        sl.DirectionalLight(light.direction, light.intensity) if light.type == "directional"
        else sl.PointLight(light.position, light.intensity)
        for light in cfg.lights or ()
    )


def make_material(cfg: Config) -> sl.Material:
    m = cfg.material
    return sl.Material(kd=m.kd, ks=m.ks, n=m.n, ka=m.ka, model=m.model, roughness=m.roughness)


def make_scene(cfg: Config, scene: SceneCfg, density: int | None, base: Path
               ) -> tuple[tuple[sl.TriangleMesh, ...], tuple[sl.scene.Light, ...], sl.Material, dict[str, str]]:
    """The scene's meshes, the lights and material its runs shade with, and its row fields: a
    Mitsuba file's meshes (analytic shapes at ``density``), with ``lights: file`` its emitters
    (unless the config has lights), with ``materials: file`` each shape's k_d from its BSDF
    (:mod:`experiments.config.mitsuba`); any other scene's mesh, the config's lights and material."""
    lights, material = make_lights(cfg), make_material(cfg)
    if scene.shape != "mitsuba":
        return make_meshes(scene, density, base), lights, material, {}
    loaded = load_file_scene(cfg, scene, base, density)
    if uses_file_lights(cfg, scene):
        lights = loaded.file_lights()
    if scene.materials == "file":
        material = loaded.material(material)
    return loaded.meshes, lights, material, {"materials": scene.materials or "config"}


def make_camera(cfg: Config, width: int, height: int, scene: SceneCfg, base: Path) -> sl.Camera:
    """The config's camera; without one, a Mitsuba scene's own (its horizontal fov kept) or the default."""
    return scene_camera(cfg, scene, base, width, height)


def iter_group(job: GroupJob) -> Iterator[RunOutcome | Status]:
    """Each run's outcome as soon as it is known, with a :class:`Status` before each step.

    A failing run (or scene) is a failed outcome, so this ends normally unless interrupted.
    """
    yield from GroupWorker(job).outcomes()


def compute_group(job: GroupJob) -> list[RunOutcome]:
    """Every run's outcome of ``job``, in order, in whatever process calls it (a Dask worker, say)."""
    return [item for item in iter_group(job) if isinstance(item, RunOutcome)]


def failed_outcomes(job: GroupJob, message: str, extra: dict[str, Any] | None = None) -> list[RunOutcome]:
    """Each of ``job``'s runs failed with ``message``: one row each, with the error (retried by ``--resume``)."""
    refs = ",".join(job.config["ref"])
    return [RunOutcome(run, [{**run_fields(run), **(extra or {}), "ref": refs, "status": "failed",
                              "error": message.replace("\n", " "), "run_id": run.key}], message)
            for run in job.runs]


@dataclass
class Frame:
    """One frame of a group: its G-buffer, spans, references and the row fields they give."""

    gb: sl.GBuffer
    spans: Any
    references: GroupReferences
    context: dict[str, Any]


#: Runs whose files may wait to be written while the next runs compute: each holds its images in
#: memory until then (at 4096² some 0.5 GB), so a writer that cannot keep up makes the sweep wait.
MAX_PENDING = 2
#: Frames per second of a camera path's video (ColorVideoVDP's temporal channels need a rate).
PATH_FPS = 30.0


class GroupWorker:
    """The state one group's computation needs: the config, its lights and material, a kernel counter."""

    def __init__(self, job: GroupJob) -> None:
        self.job = job
        self.cfg = Config.model_validate(job.config)
        sl.set_backend(self.cfg.backend)
        keep_freed_memory()  # in whichever process runs the group (this one, or a Dask worker)
        self.config_dir, self.out_dir = Path(job.config_dir), Path(job.out_dir)
        self.counter = timing.KernelCounter()
        self._reported = (0, 0)  # the counter's totals when the last outcome was yielded
        self.clock = PhaseClock()
        self.machine_fields = {"host": socket.gethostname(), "device": device_name(sl.describe()["variant"])}
        self.writer: BackgroundWriter | None = None  # set while outcomes() runs
        self.maps = HeatMaps.shared(error_max=self.cfg.images.error_max, flip_max=self.cfg.images.flip_max)
        # the scene's (a Mitsuba file's lights or materials), set when the group is made
        self.lights, self.material = make_lights(self.cfg), make_material(self.cfg)

    def outcomes(self) -> Iterator[RunOutcome | Status]:
        """See :func:`iter_group`. A broken scene fails its runs, not the sweep.

        A run's outcome waits for its image files (written in the background; at most
        :data:`MAX_PENDING` runs wait) and comes out in run order; the group ends only when every
        file is written. Interrupted inside a run, the outcomes already computed are yielded (their
        files written) before the interruption goes on.
        """
        scene_name, density, width, height = self.job.group
        yield Status(f"{scene_name} d={density} {width}x{height}: G-buffer")
        with BackgroundWriter() as self.writer:
            try:
                with self.clock("gbuffers"):
                    frames = self._group(self.machine_fields)
            except Exception as exc:  # a broken scene fails its runs, not the sweep
                for outcome in failed_outcomes(self.job, f"scene: {exc}", self.machine_fields):
                    yield self._counted(outcome)
                return
            pending: list[RunOutcome] = []  # computed, files maybe not written yet
            try:
                for run in self.job.runs:
                    yield Status(run_label(run))
                    pending.append(self._outcome(run, frames))
                    while pending and (self.writer.done(pending[0].run.key) or len(pending) > MAX_PENDING):
                        outcome = self._written(pending[0])
                        del pending[0]  # only once written: an interruption while waiting keeps it pending
                        yield self._counted(outcome)
            except KeyboardInterrupt:
                for outcome in pending:
                    yield self._counted(self._written(outcome))
                raise
            for outcome in pending:
                yield self._counted(self._written(outcome))

    def _outcome(self, run: Run, frames: list[Frame]) -> RunOutcome:
        """One run's outcome (a failed one if it raised); its files may still be being written."""
        try:
            rows = self._run_one(run, frames)
        except Exception as exc:
            (outcome,) = failed_outcomes(dataclasses.replace(self.job, runs=(run,)),
                                         f"{type(exc).__name__}: {exc}", self.machine_fields)
            return outcome
        with self.clock("references"):
            references = {name: frames[0].references.get(name, run.n, run.component, run.shadows,
                                                          run.terminator).description
                          for name in self.cfg.ref}
        return RunOutcome(run, rows, references=references)

    def _written(self, outcome: RunOutcome) -> RunOutcome:
        """``outcome`` once its files are written; failed if one of them could not be."""
        with self.clock("images"):
            error, seconds = self.writer.finish(outcome.run.key)
        outcome.phases["images_background"] = outcome.phases.get("images_background", 0.0) + seconds
        if error is None or outcome.error is not None:
            return outcome
        (failed,) = failed_outcomes(dataclasses.replace(self.job, runs=(outcome.run,)),
                                    f"images: {type(error).__name__}: {error}", self.machine_fields)
        return failed

    def _counted(self, outcome: RunOutcome) -> RunOutcome:
        """``outcome`` with the kernels counted and the phases' seconds since the last one (the
        group's first carries the G-buffer's)."""
        outcome.compiles = self.counter.compiles - self._reported[0]
        outcome.kernels = self.counter.kernels - self._reported[1]
        self._reported = (self.counter.compiles, self.counter.kernels)
        for name, seconds in self.clock.since_reported().items():
            outcome.phases[name] = outcome.phases.get(name, 0.0) + seconds
        return outcome

    @contextlib.contextmanager
    def _quiet(self) -> Iterator[None]:
        """Kernel timing: no file is written meanwhile (waiting for the one being written counts as images)."""
        with contextlib.ExitStack() as stack:
            with self.clock("images"):
                stack.enter_context(self.writer.paused())
            yield

    def _group(self, machine_fields: dict[str, Any]) -> list[Frame]:
        """The group's frames: one per camera of the path (one without a path), each with its
        G-buffer, spans, references and the row fields they give."""
        scene_name, density, width, height = self.job.group
        scene_cfg = next(s for s in self.cfg.scenes if s.name == scene_name)
        meshes, self.lights, self.material, scene_fields = make_scene(self.cfg, scene_cfg, density, self.config_dir)
        truth_mesh = make_truth_mesh(scene_cfg, self.config_dir) if any(r != "phong" for r in self.cfg.ref) else None
        frames = []
        for camera in path_cameras(self.cfg, scene_cfg, self.config_dir, width, height):
            gb = sl.render_gbuffer(sl.Scene(meshes, camera))
            spans = sl.find_spans(gb)
            context = {
                "triangles": gb.triangles, "covered_px": gb.covered, "repaired_px": gb.repaired_px,
                "mean_span_px": float(np.mean(spans.lengths())), "lights": len(self.lights), **scene_fields,
                "backend": sl.describe()["variant"], **machine_fields,
            }
            references = GroupReferences(
                mesh=meshes[0] if len(meshes) == 1 else meshes, camera=gb.camera, lights=self.lights, gb=gb,
                spans=spans, material=self.material, spp=self.cfg.ground_truth.spp,
                torus_segments=self.cfg.ground_truth.torus_segments, cache_dir=self.out_dir / "cache",
                counter=self.counter, truth_mesh=truth_mesh)
            frames.append(Frame(gb, spans, references, context))
        return frames

    def _shader(self, gb, spans, method: str, run: Run, params: dict, frame: bool = False) -> Callable:
        """Shade as ``run`` (its n, component, shadows, terminator) with ``spans`` and what is cached on them;
        ``frame``: build all in the call."""
        material = dataclasses.replace(self.material, n=run.n)
        return lambda: sl.shade_image(gb, frame_spans(gb, spans, method) if frame else spans, method,
                                      lights=self.lights, material=material, component=run.component,
                                      shadows=run.shadows, terminator=run.terminator, **params)

    def _prepared(self, ref: Reference) -> PreparedReference:
        """``ref`` prepared for :meth:`_errors` (done once per reference: when the run that builds it asks)."""
        return ref.prepared(self.cfg.threshold, self.cfg.metrics.flip_exposure, perceptual=self.cfg.metrics.perceptual)

    def _errors(self, image: np.ndarray, ref: Reference, *, jod: bool = True) -> tuple[dict, Comparison]:
        """Error columns against one reference: interior pixels, silhouette separately; the
        mismatch pixels (the two show different parts of the surface) are counted only; with
        shadows, the shadowed pixels are counted and the shadow edges measured apart. With them the
        comparison, which holds the FLIP values ``flip_mean`` averages for the saved map."""
        compared = Comparison(image, self._prepared(ref))
        errors = compared.errors("interior")
        out = {k: v for k, v in errors.items() if k != "n_pixels"}
        out.update(interior_px=errors["n_pixels"], silhouette_px=int(ref.silhouette.sum()),
                   mismatch_px=int(ref.mismatch.sum()), outside_model_px=ref.outside_model_px)
        if ref.silhouette.any():
            sil = compared.errors("silhouette")
            out.update(sil_mean_rel_err=sil["mean_rel_err"], sil_max_abs_err=sil["max_abs_err"], sil_rmse=sil["rmse"])
        if ref.shadow_px is not None:
            out.update(shadow_px=ref.shadow_px, shadow_edge_px=int(ref.shadow_edge.sum()))
        if ref.shadow_edge.any():
            edge = compared.errors("shadow_edge")
            out.update(shadow_edge_mean_rel_err=edge["mean_rel_err"], shadow_edge_max_abs_err=edge["max_abs_err"])
        if self.cfg.metrics.perceptual:
            out.update(compared.ciede2000("interior"))
            out["flip_mean"] = compared.flip("interior")
            out["ssim"] = compared.ssim("interior")
        if self.cfg.metrics.jod and jod:
            out["jod"] = vdp.jod(image, ref.image, ref.interior, display=self.cfg.metrics.display,
                                 exposure=self.cfg.metrics.flip_exposure)
        return out, compared

    def _timings(self, run: Run, gb, spans, shade: Callable, params: dict) -> dict[str, float]:
        """Time columns: the run's shading with spans cached (amortized) and built in the call (per frame),
        each against per-pixel Phong."""
        t = self.cfg.timing
        frame = self._shader(gb, spans, run.method, run, params, frame=True)
        phong = self._shader(gb, spans, "phong", run, {})
        fns = {"run": shade, "frame": frame} | ({} if run.method == "phong" else {"phong": phong})
        stats = timing.compare(fns, warmup=t.warmup, repeats=t.repeats, counter=self.counter)
        base = stats.get("phong", stats["run"])
        return dict(time_ms=stats["run"].median_ms, time_ms_min=stats["run"].min_ms,
                    time_ms_max=stats["run"].max_ms, wall_ms=stats["run"].wall_ms,
                    time_ms_phong=base.median_ms, speedup=base.median_ms / stats["run"].median_ms,
                    frame_ms=stats["frame"].median_ms, frame_speedup=base.median_ms / stats["frame"].median_ms)

    def _run_one(self, run: Run, frames: list[Frame]) -> list[dict]:
        """One run's rows, one per reference: a single frame's, or a path's frames folded into one
        (:mod:`experiments.sweep.frames`). On a path a method that takes ``previous`` gets its own image of
        the frame before (and ``previous_gbuffer`` that frame's G-buffer, if it takes it); on the
        first frame it gets None: its documented stand-in (lumvrs, cas: Phong of that frame, an
        oracle that stats["previous"] names)."""
        takes = get_method(run.method).inputs
        per_frame, images = [], []
        for i, frame in enumerate(frames):
            before = {"previous": images[-1] if images else None,
                      "previous_gbuffer": frames[i - 1].gb if images else None}
            params = {**run.params, **{k: v for k, v in before.items() if k in takes}}
            rows, image = self._frame_rows(run, frame, params, i if len(frames) > 1 else None)
            per_frame.append(rows)
            images.append(image)
        if len(frames) == 1:
            return per_frame[0]
        out = []
        for j, name in enumerate(self.cfg.ref):
            with self.clock("references"):
                refs = [frame.references.get(name, run.n, run.component, run.shadows, run.terminator)
                        for frame in frames]
            with self.clock("metrics"):
                value = temporal.flicker(images, [r.image for r in refs], [r.interior for r in refs])
                row = path_row([rows[j] for rows in per_frame], value)
                if self.cfg.metrics.jod:  # the path as a video (its frames' own JODs are not computed)
                    row["jod"] = vdp.jod_video(images, [r.image for r in refs], PATH_FPS, self.cfg.metrics.display,
                                               masks=[r.interior for r in refs],
                                               exposure=self.cfg.metrics.flip_exposure)
            out.append(row)
        return out

    def _frame_rows(self, run: Run, frame: Frame, params: dict, index: int | None) -> tuple[list[dict], np.ndarray]:
        """One frame's rows, one per reference (and its images, where ``images.select`` picks it;
        ``index``: the frame's number on a path, which names its files), and its image."""
        gb, spans = frame.gb, frame.spans
        with self.clock("references"):  # each reference built, and prepared for the metrics, once
            refs = {name: frame.references.get(name, run.n, run.component, run.shadows, run.terminator)
                    for name in self.cfg.ref}
            for ref in refs.values():
                self._prepared(ref)
        shade = self._shader(gb, spans, run.method, run, params)
        with self._quiet(), self.clock("shading"):
            result, first = timing.measure(shade, counter=self.counter)
            image = result.to_numpy(gb)
            row_base = {
                **run_fields(run), **frame.context,
                "exact_evals_per_px": result.exact_evals_per_px,
                "method_stats": json.dumps(result.stats, sort_keys=True) if result.stats else "",
                "compile_ms": first.compile_ms, "kernels": first.kernels, "status": "ok", "error": "",
                "run_id": run.key,
            }
            if self.cfg.timing.enabled:
                row_base.update(self._timings(run, gb, spans, shade, params))
        selected = any(matches(run, s) for s in self.cfg.images.select)
        stem = run_file_stem(run) + ("" if index is None else f"_f{index:03d}")
        if selected:
            with self.clock("images"):
                row_base["png_clipped"] = png_clipped(image, max_size=self.cfg.images.max_size,
                                                      exposure=self.cfg.images.exposure)
                self.writer.submit(run.key, save_png, self.out_dir / "images" / f"{stem}.png", image,
                                   max_size=self.cfg.images.max_size, exposure=self.cfg.images.exposure)
        rows = []
        for name, ref in refs.items():
            with self.clock("metrics"):
                errors, compared = self._errors(image, ref, jod=index is None)
            row = {**row_base, "ref": name, **errors}
            if selected:
                row["image"] = f"{stem}_vs_{name}"
                self._save_images(run, name, row["image"], image, ref, compared)
            rows.append(row)
        return rows, image

    def _save_images(self, run: Run, name: str, stem: str, image: np.ndarray, ref: Reference,
                     compared: Comparison) -> None:
        """Hand the run's error images against ``ref`` to the background writer (its relative error
        and FLIP maps from ``compared``, the FLIP values computed here when the metrics did not: the
        writer runs no Dr.Jit kernel)."""
        images = self.cfg.images
        with self.clock("images"):
            measured = ("interior", "shadow_edge") if ref.shadow_edge.any() else ("interior",)
            jobs = error_image_jobs(self.out_dir / "images", stem, image, ref.files(images.max_size, images.exposure),
                                    rel=compared.relative_error_map(measured), max_size=images.max_size,
                                    flip_map=compared.flip_map("interior"), maps=self.maps,
                                    attributes={**run_fields(run), "ref": name, "sweep": self.cfg.name})
            for job in jobs:  # one at a time: a timing waits for the file being written only
                self.writer.submit(run.key, job)
