"""Per-run image files: the shaded image (PNG and raw EXR), the reference it is measured against
(PNG), an error heat map on a log scale and a FLIP map, each on a scale fixed for the whole sweep."""

from __future__ import annotations

import functools
import logging
import textwrap
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from shadelib.measure import io
from shadelib.measure.metrics import flip, relative_error_map

log = logging.getLogger(__name__)

#: Bottom of the error heat maps' log scale: the interior of a good method sits near 1e-4.
ERROR_MIN = 1e-5


def _downsample(image: np.ndarray, max_size: int) -> np.ndarray:
    step = max(1, int(np.ceil(max(image.shape[:2]) / max_size)))
    return image[::step, ::step]


def save_png(path: Path, image: np.ndarray, *, max_size: int, exposure: float = 1.0) -> float:
    """The shaded image times ``exposure`` as an sRGB PNG, downsampled to at most ``max_size``
    pixels a side. Returns the fraction of the saved lit pixels that clipped (:func:`png_clipped`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return io.write_png(path, _downsample(image, max_size), exposure=exposure)


def png_clipped(image: np.ndarray, *, max_size: int, exposure: float = 1.0) -> float:
    """The fraction of lit pixels that clip in :func:`save_png`'s file, without writing it."""
    return io.clipped_fraction(_downsample(image, max_size) * exposure)


class HeatMap:
    """One heat-map figure (the map, its colour bar, a title) laid out once and redrawn for each
    run: only the map, its outline and the title change. The layout is fixed in inches, so a figure costs one
    draw (a constrained layout or a tight bounding box would cost several)."""

    SIZE = (4.3, 4.0)  # inches
    # room for the title (up to 4 lines) above, the colour bar and its labels at the right, and below
    # for the bar's label, longer than the bar
    LEFT, BOTTOM, TOP, RIGHT = 0.1, 0.25, 0.62, 1.05

    def __init__(self, cmap: matplotlib.colors.Colormap, norm: matplotlib.colors.Normalize, label: str,
                 extend: str) -> None:
        self.fig = Figure(figsize=self.SIZE, dpi=100)
        FigureCanvasAgg(self.fig)
        width, height = self.SIZE
        self.box = (self.LEFT, self.BOTTOM, width - self.LEFT - self.RIGHT, height - self.BOTTOM - self.TOP)
        self.ax = self.fig.add_axes((0.0, 0.0, 1.0, 1.0))
        self.ax.set_axis_off()
        # the colour bar as tall as the map's box, whatever the map's aspect: its label needs the length
        self.cax = self.fig.add_axes(((self.box[0] + self.box[2] + 0.2) / width, self.BOTTOM / height,
                                      0.15 / width, self.box[3] / height))
        self.image = self.ax.imshow(np.zeros((2, 2)), cmap=cmap, norm=norm)
        self.fig.colorbar(self.image, cax=self.cax, label=label, extend=extend)
        self.title = self.ax.set_title("", fontsize=7)
        self._shape: tuple[int, ...] = ()
        self._background = None  # the figure drawn without map and title, for the map's box now
        self._lock = threading.Lock()  # one map drawn at a time (a process's groups share the figure)

    def _place(self, shape: tuple[int, ...]) -> None:
        """The map's box for an image of ``shape``: its aspect kept, at the top of the room left."""
        x, y, box_w, box_h = self.box
        scale = min(box_w / shape[1], box_h / shape[0])
        w, h = shape[1] * scale, shape[0] * scale
        width, height = self.SIZE
        self.ax.set_position(((x + (box_w - w) / 2) / width, (y + box_h - h) / height, w / width, h / height))
        self.image.set_extent((-0.5, shape[1] - 0.5, shape[0] - 0.5, -0.5))
        # the map's pixels and nothing else: an outline's contour may not move the limits (it did
        # before they were fixed, and what a figure drew before changed its next maps)
        self.ax.set_xlim(-0.5, shape[1] - 0.5)
        self.ax.set_ylim(shape[0] - 0.5, -0.5)
        self.ax.set_autoscale_on(False)
        self._shape = shape
        self._background = None

    def _draw(self, contour) -> None:
        """The figure on its canvas, as a full draw makes it: the colour bar and the rest are drawn
        once, and per map only the map, its outline's ``contour`` and the title over a copy of them
        (blitting: two thirds of a full draw's time)."""
        canvas = self.fig.canvas
        if self._background is None:
            # the title stays visible, empty: the draw places it where a full draw with text would
            text = self.title.get_text()
            self.image.set_visible(False)
            if contour is not None:
                contour.set_visible(False)
            self.title.set_text("")
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.fig.bbox)
            self.image.set_visible(True)
            if contour is not None:
                contour.set_visible(True)
            self.title.set_text(text)
        canvas.restore_region(self._background)
        for artist in (self.image, contour, self.title):
            if artist is not None:
                self.ax.draw_artist(artist)

    def show(self, values: np.ndarray, title: str, outline: np.ndarray | None = None):
        """Set the figure to ``values`` under ``title``; ``outline`` (a mask of the same shape), if it
        has any pixel, as a cyan contour over the map: returned, for the caller to remove after drawing."""
        if values.shape != self._shape:
            self._place(values.shape)
        self.image.set_data(values)
        self.title.set_text(title)
        return (self.ax.contour(outline.astype(float), levels=[0.5], colors="cyan", linewidths=0.6)
                if outline is not None and outline.any() else None)

    def save(self, path: Path, values: np.ndarray, title: str, outline: np.ndarray | None = None) -> None:
        """:meth:`show` ``values`` and write the figure to ``path`` (the outline for this figure only)."""
        with self._lock:
            contour = self.show(values, title, outline)
            try:
                self._draw(contour)
                Path(path).write_bytes(io.png_bytes(np.asarray(self.fig.canvas.buffer_rgba())))
            finally:
                if contour is not None:
                    contour.remove()


class HeatMaps:
    """A sweep's two heat maps, each on its scale for every run: the relative error on a log scale
    from ``ERROR_MIN`` to ``error_max``, the FLIP map on a linear one from 0 to ``flip_max``
    (FLIP's own colour map and range when 1). Built when first drawn (a quarter of a second);
    :meth:`shared` gives every group of a process the same ones."""

    _shared: dict[tuple[float, float], HeatMaps] = {}

    def __init__(self, *, error_max: float = 1.0, flip_max: float = 1.0) -> None:
        self.error_max, self.flip_max = error_max, flip_max
        self._error: HeatMap | None = None
        self._flip: HeatMap | None = None

    @classmethod
    def shared(cls, *, error_max: float = 1.0, flip_max: float = 1.0) -> HeatMaps:
        """This process's heat maps on these scales (made on first use)."""
        key = (error_max, flip_max)
        if key not in cls._shared:
            cls._shared[key] = cls(error_max=error_max, flip_max=flip_max)
        return cls._shared[key]

    @property
    def error(self) -> HeatMap:
        if self._error is None:
            # Log scale: terminator pixels reach errors of 100 % and more, the interior 1e-4.
            self._error = HeatMap(matplotlib.colormaps["magma"].with_extremes(under="black", bad="#3050a0"),
                                  matplotlib.colors.LogNorm(vmin=ERROR_MIN, vmax=self.error_max, clip=False),
                                  f"relative error (blue: not measured; black: < {ERROR_MIN:g})", "both")
        return self._error

    @property
    def flip(self) -> HeatMap:
        if self._flip is None:
            self._flip = HeatMap(matplotlib.colormaps["magma"].with_extremes(bad="#3050a0"),
                                 matplotlib.colors.Normalize(vmin=0.0, vmax=self.flip_max, clip=True),
                                 "FLIP (blue: not measured)", "max" if self.flip_max < 1 else "neither")
        return self._flip


class ReferenceFiles:
    """What the files of every run measured against one reference share: the reference ``image``,
    its four masks (``interior`` for the FLIP map, ``shadow_edge`` outlined in the error map) and its
    PNG file (downsampled to ``max_size``, at ``exposure``), made once when first used (on the
    thread that writes the files)."""

    def __init__(self, image: np.ndarray, interior: np.ndarray, *, silhouette: np.ndarray, max_size: int,
                 exposure: float = 1.0, mismatch: np.ndarray | None = None,
                 shadow_edge: np.ndarray | None = None) -> None:
        self.image, self.interior, self.max_size, self.exposure = image, interior, max_size, exposure
        self.shadow_edge = np.zeros_like(interior) if shadow_edge is None else shadow_edge
        self._masks = {"interior": interior, "silhouette": silhouette,
                       "mismatch": np.zeros_like(interior) if mismatch is None else mismatch,
                       "shadow_edge": self.shadow_edge}

    @functools.cached_property
    def png(self) -> bytes:
        return io.encode_png(_downsample(self.image, self.max_size), exposure=self.exposure)[0]

    def channels(self) -> dict[str, np.ndarray]:
        """The masks as the EXR's HALF channels (made for each file: kept, they would hold memory
        for the group's life)."""
        return {name: _half(mask) for name, mask in self._masks.items()}


_HALF_ONE = np.float16(1.0).view(np.uint16)


def _half(mask: np.ndarray) -> np.ndarray:
    """A boolean mask as float16 0 and 1, by the bits of 1.0: the same values as ``astype``, which
    goes through float and takes 40 times longer (31 ms at 2048²)."""
    ones = np.asarray(mask, dtype=bool).view(np.uint8).astype(np.uint16)
    np.minimum(ones, 1, out=ones)  # a bool array viewed from other bytes may hold 2..255 for True
    return (ones * _HALF_ONE).view(np.float16)


def error_image_jobs(folder: Path, stem: str, image: np.ndarray, reference: ReferenceFiles, *, rel: np.ndarray,
                     max_size: int, flip_map: np.ndarray, maps: HeatMaps,
                     attributes: dict[str, Any] | None = None) -> list[Callable[[], None]]:
    """The files of :func:`save_error_images` as jobs of one or two files each, to run in any
    order; each makes ``folder`` if it is not there. ``rel`` and ``flip_map``: the (H, W) relative
    error (:func:`~shadelib.measure.metrics.relative_error_map` over the interior and shadow-edge
    pixels) and FLIP maps the run's errors came from."""
    title = "\n".join(textwrap.wrap(stem.replace("_", " "), 48))
    return [functools.partial(_write_reference, folder / f"{stem}_reference.png", reference),
            functools.partial(_save_error, folder, stem, image, reference, rel=rel, max_size=max_size,
                              title=title, maps=maps, attributes=attributes),
            functools.partial(save_flip_map, folder / f"{stem}_flip.png", flip_map, reference.interior, title=title,
                              flip_max=maps.flip_max, max_size=max_size, maps=maps)]


def _write_reference(path: Path, reference: ReferenceFiles) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(reference.png)


def _save_error(folder: Path, stem: str, image: np.ndarray, reference: ReferenceFiles, *, rel: np.ndarray,
                max_size: int, title: str, maps: HeatMaps, attributes: dict[str, Any] | None) -> None:
    """``stem.exr`` and ``stem_error.png``, which share the relative error ``rel``."""
    folder.mkdir(parents=True, exist_ok=True)
    io.write_exr(folder / f"{stem}.exr", image, extra={**reference.channels(), "rel_err": np.nan_to_num(rel, nan=0.0)},
                 attributes=attributes)
    shown = _downsample(rel, max_size)
    shown = np.where(np.isnan(shown), np.nan, np.maximum(shown, ERROR_MIN / 2))  # exact pixels: under, not "bad"
    edges = "\n(cyan: shadow edges, measured apart)" if reference.shadow_edge.any() else ""
    maps.error.save(folder / f"{stem}_error.png", shown, f"relative error vs reference{edges}\n{title}",
                    outline=_downsample(reference.shadow_edge, max_size))


def save_error_images(folder: Path, stem: str, image: np.ndarray, reference: np.ndarray, mask: np.ndarray, *,
                      silhouette: np.ndarray, threshold: float, max_size: int, exposure: float = 1.0,
                      error_max: float = 1.0, attributes: dict[str, Any] | None = None,
                      mismatch: np.ndarray | None = None, flip_max: float = 1.0, flip_exposure: float = 1.0,
                      flip_map: np.ndarray | None = None, maps: HeatMaps | None = None,
                      shadow_edge: np.ndarray | None = None) -> None:
    """Write ``stem.exr`` (RGB; the ``interior``, ``silhouette``, ``mismatch`` and ``shadow_edge``
    masks the errors against this reference are measured on, as HALF 0/1; the relative error;
    ``attributes`` in its header), ``stem_reference.png`` (the reference, at ``exposure``),
    ``stem_error.png`` (the relative error on a log scale from ``ERROR_MIN`` to ``error_max``, the
    same for every run; the shadow-edge pixels, measured apart, outlined in cyan) and
    ``stem_flip.png`` (the FLIP map at ``flip_exposure``, see :func:`save_flip_map`).

    ``flip_map``: the FLIP map the run's ``flip_mean`` came from (else computed here); ``maps``:
    the sweep's heat maps, whose scales replace ``error_max`` and ``flip_max`` (else built for this
    call). A sweep makes the reference's part once (:class:`ReferenceFiles`) and writes the files
    in the background (:func:`error_image_jobs`).
    """
    maps = maps or HeatMaps(error_max=error_max, flip_max=flip_max)
    if flip_map is None:
        flip_map = flip(image, reference, mask, exposure=flip_exposure)[1]
    files = ReferenceFiles(reference, mask, silhouette=silhouette, mismatch=mismatch, shadow_edge=shadow_edge,
                           max_size=max_size, exposure=exposure)
    rel = relative_error_map(image, reference, mask | files.shadow_edge, threshold=threshold)
    for job in error_image_jobs(folder, stem, image, files, rel=rel, max_size=max_size,
                                flip_map=flip_map, maps=maps, attributes=attributes):
        job()


def save_flip_map(path: Path, flip_map: np.ndarray, mask: np.ndarray, *, title: str, flip_max: float,
                  max_size: int, maps: HeatMaps | None = None) -> None:
    """The per-pixel FLIP map on a linear magma scale from 0 to ``flip_max`` (FLIP's own colour map
    and range when 1), the same for every run of a sweep; pixels outside ``mask`` (not averaged
    into ``flip_mean``) in blue. ``maps``: the sweep's heat maps (else built for this call)."""
    maps = maps or HeatMaps(flip_max=flip_max)
    path.parent.mkdir(parents=True, exist_ok=True)
    maps.flip.save(path, np.where(_downsample(mask, max_size), _downsample(flip_map, max_size), np.nan),
                   f"FLIP vs reference\n{title}")


def warn_clipping(df: pd.DataFrame) -> str | None:
    """One warning (logged, and returned) when saved PNGs of a sweep clip: how many, and the
    largest clipped fraction of lit pixels; None when nothing clipped."""
    if "png_clipped" not in df or not (df["png_clipped"] > 0).any():
        return None
    clipped = df.drop_duplicates("run_id")["png_clipped"]
    worst = df.loc[df["png_clipped"].idxmax()]
    message = (f"images: {int((clipped > 0).sum())} of {int(clipped.notna().sum())} saved PNGs clip, up to "
               f"{clipped.max():.1%} of lit pixels ({worst['image']}); lower images.exposure to see them")
    log.warning(message)
    return message
