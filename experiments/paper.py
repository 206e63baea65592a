"""``shadelab paper``: the paper's figures and claims, reproduced and checked one by one.

One command writes ``results/paper/`` (or ``--out DIR``):

* ``fig2_abs_error.png``, ``fig3_rel_error_diffuse.png``, ``fig4_rel_error_specular.png``,
  ``fig4_heatmap.png``: the paper's Figs. 2-4 redrawn from its formulas;
* ``measured_*.png``: the same quantities measured per segment on real renders (spheres and
  tori, several densities, resolutions, views, lights, k and n), against the curves;
  ``segments_summary.csv`` (one row per render, light, method, k and component),
  ``segments_sample.csv.gz`` (a random sample of segments, and of those above the curve);
* ``approximations.csv``: errors of the paper's polynomials for 1/sqrt(2+z) and refits;
* ``speedups.csv``: kernel times of every method against per-pixel Phong, one process,
  one G-buffer, interleaved (:func:`shadelib.timing.compare`);
* ``claims.csv`` and ``claims.md``: one row per claim with a verdict, and the tables and
  explanations behind them; ``readme_section.md``: the README's "Does the paper hold?";
* ``manifest.json``: settings, machine, versions, wall time.

``--quick`` runs a small version of everything (tiny renders, few repeats) for development
and tests. The measurement itself lives in :mod:`shadelib.segment_stats`.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import io
import json
import math
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: The paper's speed-ups of the dichotomy method for the diffuse term, by (k, approximation).
PAPER_SPEEDUPS: dict[tuple[int, str], float] = {(2, "exact"): 1.3, (2, "linear"): 1.8,
                                                 (3, "exact"): 1.48, (3, "linear"): 2.09}
#: Claim ids every claims.csv has (more may follow).
REQUIRED_CLAIMS = (
    "k1_midpoint_mean", "diffuse_rel_bound", "specular_rel_bound", "specular_4pct_n100_xi4",
    "approx_linear_abs", "approx_linear_rel", "approx_quadratic_abs", "approx_quadratic_rel",
    "speedup_k2_exact", "speedup_k2_linear", "speedup_k3_exact", "speedup_k3_linear", "phong_vs_gouraud_50x",
)
VERDICTS = ("reproduced", "holds_narrower", "differs")
CLAIM_COLUMNS = ("claim_id", "statement", "paper_value", "measured_value", "unit", "conditions", "verdict")
APPROX_COLUMNS = ("poly", "source", "xi_max_deg", "z_min", "coefficients", "max_abs_err", "max_rel_err",
                  "meets_claimed_abs", "meets_claimed_rel")
#: ξ ranges of the approximation table (degrees): z runs over [2 cos ξ_max, 2].
XI_RANGES_DEG = (5.0, 10.0, 20.0, 30.0, 45.0)
#: ξ range over which the approximation claims are evaluated (the paper states none).
CLAIM_XI_DEG = 30.0
#: Relative tolerance of a measured speed-up against the paper's to count as reproduced.
SPEEDUP_TOLERANCE = 0.15

# Histogram grids of the measured figures: log10 of ξ in degrees, of errors in %, of err/bound.
XI_EDGES = np.linspace(-1.0, 2.0, 91)
ERR_EDGES = np.linspace(-5.0, 3.5, 128)
RATIO_EDGES = np.linspace(-4.0, 5.0, 451)
#: Bands of the smallest N·L on a segment (its distance to the terminator), upper edges.
NL_BANDS = (0.05, 0.2, 0.5)
NL_BAND_LABELS = ("N·L < 0.05", "0.05 ≤ N·L < 0.2", "0.2 ≤ N·L < 0.5", "N·L ≥ 0.5")
CAUSE_COLOURS = {"terminator": "tab:red", "off_centre": "tab:orange", "varying_lv": "tab:purple",
                 "normal_blend": "tab:blue"}
CAUSE_LABELS = {"terminator": "terminator (clamped term)", "off_centre": "highlight off-centre",
                "varying_lv": "L or V varies (point light / perspective)",
                "normal_blend": "Phong's normal ≠ normalised sum"}


# --- settings ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Settings:
    """What ``shadelab paper`` renders, measures and times."""

    label: str
    meshes: tuple[tuple[str, int], ...]
    resolutions: tuple[int, ...]
    views: tuple[str, ...]
    lights: tuple[str, ...]
    ks: tuple[int, ...]
    exponents: tuple[float, ...]
    dichotomy_approx: tuple[str, ...]
    dichotomy_exponents: tuple[float, ...]
    timing_size: int
    timing_mesh: tuple[str, int]
    timing_ks: tuple[int, ...]
    timing_lights: tuple[int, ...]
    timing_scaling_ks: tuple[int, ...]
    warmup: int
    repeats: int
    threshold: float = 1e-3
    float_eps: float = 1e-6
    ratio_min_bound: float = 1e-4
    sample_above: int = 6
    sample_any: int = 3
    seed: int = 0


FULL = Settings(
    label="full",
    meshes=(("uv_sphere", 16), ("uv_sphere", 32), ("uv_sphere", 64), ("torus", 24), ("torus", 48)),
    resolutions=(256, 512), views=("ortho_front", "persp_front", "persp_near"),
    lights=("dir_front", "dir_side", "point"), ks=(1, 2, 3, 4), exponents=(1.0, 10.0, 50.0, 100.0, 200.0),
    dichotomy_approx=("exact", "linear"), dichotomy_exponents=(50.0,),
    timing_size=1024, timing_mesh=("uv_sphere", 16), timing_ks=(1, 2, 3, 4, 5), timing_lights=(1, 4, 16),
    timing_scaling_ks=(2, 3), warmup=3, repeats=31,
)
QUICK = Settings(
    label="quick",
    meshes=(("uv_sphere", 16), ("torus", 24)), resolutions=(96,), views=("ortho_front", "persp_front"),
    lights=("dir_front", "point"), ks=(1, 3), exponents=(10.0, 100.0),
    dichotomy_approx=("linear",), dichotomy_exponents=(),
    timing_size=128, timing_mesh=("uv_sphere", 16), timing_ks=(1, 2, 3), timing_lights=(1, 4),
    timing_scaling_ks=(3,), warmup=1, repeats=3,
)


def make_mesh(shape: str, density: int):
    import shadelib as sl

    return {"uv_sphere": sl.uv_sphere, "torus": sl.torus, "icosphere": sl.icosphere}[shape](density)


def make_camera(view: str, shape: str, width: int):
    """The camera of a named view, framed for the shape (the torus is seen from above)."""
    import shadelib as sl

    axis = np.array([0.0, 0.0, 1.0]) if shape != "torus" else np.array([0.0, 2.5, 3.5]) / math.hypot(2.5, 3.5)
    scale = 1.2 if shape != "torus" else 1.55
    if view == "ortho_front":
        return sl.Camera(width=width, height=width, origin=tuple(4.0 * axis), projection="orthographic",
                         ortho_scale=scale)
    if view == "persp_front":
        return sl.Camera(width=width, height=width, origin=tuple(4.3 * axis), fov=35.0 if shape != "torus" else 42.0)
    if view == "persp_near":
        return sl.Camera(width=width, height=width, origin=tuple(2.3 * axis), fov=64.0 if shape != "torus" else 80.0)
    raise ValueError(f"unknown view {view!r}")


def make_light(name: str):
    """Named single lights: two directional ones and a point light (irradiance ~1 near the shape)."""
    import shadelib as sl

    return {
        "dir_front": lambda: sl.DirectionalLight((0.3, -0.2, -1.0)),
        "dir_side": lambda: sl.DirectionalLight((-1.0, -1.0, -1.0)),
        "point": lambda: sl.PointLight((1.5, 1.5, 2.5), intensity=9.0),
    }[name]()


def spread_lights(count: int) -> tuple:
    """``count`` directional lights spread over the hemisphere facing the camera, total irradiance 1."""
    import shadelib as sl

    golden = math.pi * (3.0 - math.sqrt(5.0))
    out = []
    for i in range(count):
        z = 1.0 - 0.7 * (i + 0.5) / count
        r = math.sqrt(1.0 - z * z)
        out.append(sl.DirectionalLight((-r * math.cos(golden * i), -r * math.sin(golden * i), -z),
                                       intensity=1.0 / count))
    return tuple(out)


# --- approximations of 1/sqrt(2 + z) ------------------------------------------------------


def approximation_rows(xi_ranges: Iterable[float] = XI_RANGES_DEG) -> list[dict[str, Any]]:
    """approximations.csv: the paper's polynomials and refits over each ξ range."""
    from shadelib import analysis as an

    rows = []
    for xi_deg in xi_ranges:
        z_min, z_max = an.z_range(math.radians(xi_deg))
        for poly, degree in (("linear", 1), ("quadratic", 2)):
            claimed_abs, claimed_rel = an.PAPER_CLAIMED_ERRORS[poly]
            fits = (("paper", an.PAPER_APPROXIMATIONS[poly]), ("refit_lsq", an.refit_lsq(degree, z_min, z_max)),
                    ("refit_minimax", an.refit_minimax(degree, z_min, z_max)))
            for source, coeffs in fits:
                e_abs, e_rel = an.approximation_errors(coeffs, z_min, z_max)
                rows.append({
                    "poly": poly, "source": source, "xi_max_deg": xi_deg, "z_min": z_min,
                    "coefficients": " ".join(f"{c:.12g}" for c in coeffs),
                    "max_abs_err": e_abs, "max_rel_err": e_rel,
                    "meets_claimed_abs": e_abs <= claimed_abs, "meets_claimed_rel": e_rel <= claimed_rel,
                })
    return rows


def widest_rows() -> list[dict[str, Any]]:
    """For each paper polynomial and claimed bound: the widest ξ_max over which it holds.

    Also for the minimax refit of the same degree (best possible), for comparison.
    """
    from shadelib import analysis as an

    out = []
    for poly, degree in (("linear", 1), ("quadratic", 2)):
        claimed_abs, claimed_rel = an.PAPER_CLAIMED_ERRORS[poly]
        for bound, kwargs in (("abs", {"max_abs": claimed_abs}), ("rel", {"max_rel": claimed_rel}),
                              ("both", {"max_abs": claimed_abs, "max_rel": claimed_rel})):
            xi = an.widest_xi_for_bound(an.PAPER_APPROXIMATIONS[poly], **kwargs)
            out.append({"poly": poly, "source": "paper", "bound": bound, "claimed_abs": kwargs.get("max_abs"),
                        "claimed_rel": kwargs.get("max_rel"), "widest_xi_deg": math.degrees(xi),
                        "z_min": 2.0 * math.cos(xi)})
        # the best polynomial of that degree: widest range its minimax fit meets both bounds
        lo, hi = 0.0, 90.0
        for _ in range(20):  # 90 deg / 2^20: ~1e-4 deg
            mid = 0.5 * (lo + hi)
            z_min = 2.0 * math.cos(math.radians(mid))
            c = an.refit_minimax(degree, z_min)
            e_abs, e_rel = an.approximation_errors(c, z_min)
            lo, hi = (mid, hi) if (e_abs <= claimed_abs and e_rel <= claimed_rel) else (lo, mid)
        out.append({"poly": poly, "source": "refit_minimax", "bound": "both", "claimed_abs": claimed_abs,
                    "claimed_rel": claimed_rel, "widest_xi_deg": lo, "z_min": 2.0 * math.cos(math.radians(lo))})
    return out


def design_range_hypothesis(xi_deg: float = 45.0) -> list[dict[str, Any]]:
    """What reference [6] probably fitted: the best (minimax) polynomials over ξ ≤ ``xi_deg``.

    For each degree: the unrounded minimax coefficients over z in [2 cos ξ, 2], their errors,
    the same coefficients rounded to as many decimals as the paper prints (2 for the linear, 3
    for the quadratic), whether that rounding gives the printed polynomial, and the errors of
    the printed polynomial over the same range.
    """
    from shadelib import analysis as an

    z_min = 2.0 * math.cos(math.radians(xi_deg))
    out = []
    for poly, degree, decimals in (("linear", 1, 2), ("quadratic", 2, 3)):
        c = an.refit_minimax(degree, z_min)
        e_abs, e_rel = an.approximation_errors(c, z_min)
        rounded = tuple(round(v, decimals) for v in c)
        printed = an.PAPER_APPROXIMATIONS[poly]
        p_abs, p_rel = an.approximation_errors(printed, z_min)
        claimed_abs, claimed_rel = an.PAPER_CLAIMED_ERRORS[poly]
        out.append({"poly": poly, "xi_max_deg": xi_deg, "z_min": z_min, "minimax_coefficients": list(c),
                    "minimax_max_abs_err": e_abs, "minimax_max_rel_err": e_rel, "claimed_abs": claimed_abs,
                    "claimed_rel": claimed_rel, "decimals": decimals, "rounded": list(rounded),
                    "rounded_is_printed": all(abs(a - b) < 1e-12 for a, b in zip(rounded, printed)),
                    "printed_max_abs_err": p_abs, "printed_max_rel_err": p_rel})
    return out


# --- segment measurements -------------------------------------------------------------------


class Aggregate:
    """Per-segment statistics summed over runs, by key (method, component, n, projection,
    light type, mesh, clamped, tail); quantiles come from fine histograms of log10(err/bound)."""

    FIELDS = ("segments", "above", "above10", "ratio_n", "model_above", "model_n", "abs_above", "abs_n",
              *(f"cause_{c}" for c in ("terminator", "off_centre", "varying_lv", "normal_blend")))
    MAXES = ("ratio_max", "err_max", "model_ratio_max", "abs_mid_ratio_max", "abs_seg_ratio_max", "xi_max",
             "err_max_xi4", "pred_phong_dev_max", "param_shift_max", "model_abs_mid_ratio_max",
             "model_abs_seg_ratio_max")

    def __init__(self) -> None:
        self.data: dict[tuple, dict[str, Any]] = {}

    def entry(self, key: tuple) -> dict[str, Any]:
        if key not in self.data:
            self.data[key] = {**{f: 0 for f in self.FIELDS}, **{m: -np.inf for m in self.MAXES},
                              "ratio_hist": np.zeros(len(RATIO_EDGES) - 1, dtype=np.int64)}
        return self.data[key]

    def select(self, **match: Any) -> dict[str, Any]:
        """Sum of the entries whose key fields equal ``match`` (a value may be a tuple of allowed ones)."""
        names = ("method", "component", "n", "projection", "light_type", "mesh", "clamped", "tail", "nl_band")
        out = {**{f: 0 for f in self.FIELDS}, **{m: -np.inf for m in self.MAXES},
               "ratio_hist": np.zeros(len(RATIO_EDGES) - 1, dtype=np.int64)}
        for key, e in self.data.items():
            fields = dict(zip(names, key))
            if all(fields[k] in (v if isinstance(v, tuple) else (v,)) for k, v in match.items()):
                for f in self.FIELDS:
                    out[f] += e[f]
                for m in self.MAXES:
                    out[m] = max(out[m], e[m])
                out["ratio_hist"] += e["ratio_hist"]
        return out


def ratio_quantile(hist: np.ndarray, q: float) -> float:
    """Quantile of err/bound from a log10 histogram (bin upper edge; NaN when empty)."""
    total = hist.sum()
    if total == 0:
        return float("nan")
    idx = int(np.searchsorted(np.cumsum(hist), q * total))
    return float(10.0 ** RATIO_EDGES[min(idx + 1, len(RATIO_EDGES) - 1)])


def _q(entry: dict[str, Any], q: float) -> float:
    """Quantile of err/bound of an aggregate entry (histogram bin edge, capped at the exact maximum)."""
    return min(ratio_quantile(entry["ratio_hist"], q), entry["ratio_max"])


@dataclass
class SegmentResults:
    rows: list[dict[str, Any]] = field(default_factory=list)
    sample: list[dict[str, Any]] = field(default_factory=list)
    agg: Aggregate = field(default_factory=Aggregate)
    hists: dict[tuple, np.ndarray] = field(default_factory=dict)
    midpoint_dev_max: float = 0.0
    midpoint_segments: int = 0
    renders: int = 0

    def add_hist(self, key: tuple, xi_deg: np.ndarray, err: np.ndarray) -> None:
        ok = np.isfinite(err) & (xi_deg > 0)
        # values beyond the grid are drawn in its first or last bin
        x = np.clip(np.log10(xi_deg[ok]), XI_EDGES[0], XI_EDGES[-1] - 1e-9)
        y = np.clip(np.log10(np.maximum(err[ok] * 100.0, 1e-12)), ERR_EDGES[0], ERR_EDGES[-1] - 1e-9)
        h, _, _ = np.histogram2d(x, y, bins=(XI_EDGES, ERR_EDGES))
        self.hists[key] = self.hists.get(key, 0) + h


def _update(entry: dict[str, Any], sel: np.ndarray, *, above, above10, ratio, ratio_ok, err, xi_deg,
            cause=None, model_above=None, model_ratio=None, abs_ratio_mid=None, abs_ratio_seg=None,
            model_abs_ratio_mid=None, model_abs_ratio_seg=None, pred_dev=None, param_shift=None,
            component="diffuse") -> None:
    def mx(name: str, values: np.ndarray, where: np.ndarray) -> None:
        v = values[where & np.isfinite(values)]
        if v.size:
            entry[name] = max(entry[name], float(v.max()))

    entry["segments"] += int(sel.sum())
    entry["above"] += int((above & sel).sum())
    entry["above10"] += int((above10 & sel).sum())
    r_sel = sel & ratio_ok
    entry["ratio_n"] += int(r_sel.sum())
    entry["ratio_hist"] += np.histogram(np.log10(np.clip(ratio[r_sel], 1e-4, 1e5)), bins=RATIO_EDGES)[0]
    mx("ratio_max", ratio, r_sel)
    mx("err_max", err, sel)
    mx("xi_max", xi_deg, sel)
    mx("err_max_xi4", err, sel & (xi_deg < 4.0))
    if cause is not None:
        for i, name in enumerate(("terminator", "off_centre", "varying_lv", "normal_blend")):
            entry[f"cause_{name}"] += int(((cause == i) & sel).sum())
    if model_above is not None:
        entry["model_above"] += int((model_above & sel).sum())
        entry["model_n"] += int(sel.sum())
        mx("model_ratio_max", model_ratio, r_sel)
    if abs_ratio_mid is not None:
        ok = sel & np.isfinite(abs_ratio_mid)
        entry["abs_n"] += int(ok.sum())
        entry["abs_above"] += int((ok & (abs_ratio_mid > 1.0)).sum())
        mx("abs_mid_ratio_max", abs_ratio_mid, ok)
        mx("abs_seg_ratio_max", abs_ratio_seg, ok)
        mx("model_abs_mid_ratio_max", model_abs_ratio_mid, ok)
        mx("model_abs_seg_ratio_max", model_abs_ratio_seg, ok)
    if pred_dev is not None:
        mx("pred_phong_dev_max", pred_dev, sel)
    if param_shift is not None:
        mx("param_shift_max", param_shift, sel)


def measure_segments(s: Settings, *, log: Callable[[str], None] = print) -> SegmentResults:
    """Render every (mesh, resolution, view), light it with each light, shade with the segment
    (and dichotomy) method for every k and component, and measure every segment."""
    import shadelib as sl
    from shadelib import segment_stats as st

    rng = np.random.default_rng(s.seed)
    res = SegmentResults()
    material = sl.Material(kd=1.0, ks=1.0, ka=0.0, n=1.0)
    components = [("diffuse", 1.0)] + [("specular", float(n)) for n in s.exponents]
    dich_components = [("diffuse", 1.0)] + [("specular", float(n)) for n in s.dichotomy_exponents]
    t_start = time.perf_counter()
    for shape, density in s.meshes:
        mesh = make_mesh(shape, density)
        mesh_label = f"{shape}_{density}"
        for width in s.resolutions:
            for view in s.views:
                cam = make_camera(view, shape, width)
                gb = sl.render_gbuffer(sl.Scene(mesh, cam))
                spans = sl.find_spans(gb)
                res.renders += 1
                geoms = {k: st.segment_geometry(gb, spans, k) for k in s.ks}
                for light_name in s.lights:
                    light = make_light(light_name)
                    light_type = "point" if isinstance(light, sl.PointLight) else "directional"
                    refs: dict[tuple, np.ndarray] = {}

                    def ref_of(comp: str, n: float) -> np.ndarray:
                        if (comp, n) not in refs:
                            refs[(comp, n)] = sl.shade_image(
                                gb, spans, "phong", lights=[light], material=_with_n(material, n),
                                component=comp).to_numpy(gb)
                        return refs[(comp, n)]

                    for k in s.ks:
                        g = geoms[k]
                        if g.count == 0:
                            continue
                        lg = st.light_geometry(g, light)
                        ctx = {"shape": shape, "density": density, "mesh": mesh_label, "triangles": gb.triangles,
                               "width": width, "view": view, "projection": cam.projection, "light": light_name,
                               "light_type": light_type, "k": k}
                        for comp, n in components:
                            mat = _with_n(material, n)
                            img = sl.shade_image(gb, spans, "segment", lights=[light], material=mat,
                                                 component=comp, k=k).to_numpy(gb)
                            _record(res, s, rng, st, g, lg, img, ref_of(comp, n), ctx, comp, n, "segment",
                                    light=light, material=mat)
                            if k == 1:
                                i_l, i_r = st.end_values(gb, spans, g, [light], mat, comp)
                                has = g.mid >= 0
                                mid_px = g.pixel[g.mid[has]]
                                dev = np.abs(img.reshape(-1, 3)[mid_px] - 0.5 * (i_l[has] + i_r[has]))
                                scale = max(float(np.abs(i_l).max()), 1e-30)
                                if dev.size:
                                    res.midpoint_dev_max = max(res.midpoint_dev_max, float(dev.max()) / scale)
                                res.midpoint_segments += int(has.sum())
                        for approx in s.dichotomy_approx:
                            for comp, n in dich_components:
                                mat = _with_n(material, n)
                                img = sl.shade_image(gb, spans, "dichotomy", lights=[light], material=mat,
                                                     component=comp, k=k, approx=approx).to_numpy(gb)
                                _record(res, s, rng, st, g, lg, img, ref_of(comp, n), ctx, comp, n,
                                        f"dichotomy_{approx}", light=light, material=mat)
                log(f"  {mesh_label:>12} {width:>4}px {view:<11}: {sum(x.count for x in geoms.values()):>7} "
                    f"segments x {len(s.lights)} lights  [{time.perf_counter() - t_start:6.1f} s]")
    return res


def _with_n(material, n: float):
    import shadelib as sl

    return sl.Material(kd=material.kd, ks=material.ks, ka=material.ka, n=float(n))


def _record(res: SegmentResults, s: Settings, rng, st, g, lg, img, ref, ctx, comp, n, method, *, light, material):
    e = st.segment_errors(img, ref, g, s.threshold, eps=s.float_eps)
    measured = np.isfinite(e.max_rel)
    bound = st.diffuse_bound(g.xi) if comp == "diffuse" else st.specular_bound(g.xi, n)
    err = e.max_rel
    # above the curve: by more than float32 rounding of the intensities can explain
    above = measured & (e.max_rel_floor > bound)
    above10 = measured & (e.max_rel_floor > 1.1 * bound)
    ratio_ok = measured & (bound >= s.ratio_min_bound)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(bound > 0, np.maximum(e.max_rel_floor, 0.0) / bound, np.nan)
    clamped = lg.clamped
    tail = g.is_tail
    xi_deg = g.xi_deg
    extra: dict[str, Any] = {}
    cause = None
    if method == "segment":
        img_px = img.reshape(-1, 3)[g.pixel]
        em = st.segment_errors(img_px, st.model_reference(g, [light], material, comp), g, s.threshold,
                               eps=s.float_eps)
        mask = np.isfinite(e.pixel_rel)
        pred = st.predicted_errors(g, lg, comp, n, mask)
        pred_phong = st.predicted_errors(g, lg, comp, n, mask, parameter="phong")
        model_above = np.isfinite(em.max_rel) & (em.max_rel_floor > bound)
        # the closed form is float64 from float32-unit end normals (|N| - 1 ~ 1e-7)
        cause = st.classify(above, clamped, pred > bound * (1.0 + 1e-3) + 2e-7, model_above)
        with np.errstate(divide="ignore", invalid="ignore"):
            model_ratio = np.where(bound > 0, np.maximum(em.max_rel_floor, 0.0) / bound, np.nan)
        extra = dict(cause=cause, model_above=model_above, model_ratio=model_ratio, param_shift=g.param_shift)
        const_lv = (ctx["projection"] == "orthographic") & (ctx["light_type"] == "directional")
        if const_lv:
            extra["pred_dev"] = np.abs(err - pred_phong)
        if comp == "diffuse":
            kd = float(material.kd[0])
            q_d = kd * (lg.e_l * np.maximum(lg.nl_l, 0.0) + lg.e_r * np.maximum(lg.nl_r, 0.0))
            delta = q_d * (1.0 / (2.0 * np.cos(g.xi / 2.0)) - 0.5)
            with np.errstate(divide="ignore", invalid="ignore"):
                # absolute errors less the float32 allowance, where Delta_max is well above it
                ok = (delta >= s.ratio_min_bound * np.maximum(q_d, 1e-30)) & (delta >= 10.0 * s.float_eps) & ~clamped
                less = lambda x: np.maximum(x - s.float_eps, 0.0) / delta  # noqa: E731
                extra["abs_ratio_mid"] = np.where(ok, less(e.mid_abs), np.nan)
                extra["abs_ratio_seg"] = np.where(ok, less(e.max_abs), np.nan)
                extra["model_abs_ratio_mid"] = np.where(ok, less(em.mid_abs), np.nan)
                extra["model_abs_ratio_seg"] = np.where(ok, less(em.max_abs), np.nan)
            res.add_hist(("abs", ctx["projection"], ctx["light_type"]), xi_deg,
                         np.where((q_d > 0) & ~clamped, e.max_abs / np.where(q_d > 0, q_d, 1.0), np.nan))
        res.add_hist(("model", comp, n, ctx["projection"], ctx["light_type"]), xi_deg,
                     np.where(clamped, np.nan, em.max_rel))
    res.add_hist((method, comp, n, ctx["projection"], ctx["light_type"]), xi_deg, err)
    band = np.searchsorted(np.asarray(NL_BANDS), lg.nl_min, side="right")
    for c_flag in (False, True):
        for t_flag in (False, True):
            for b in range(len(NL_BANDS) + 1):
                sel = measured & (clamped == c_flag) & (tail == t_flag) & (band == b)
                if not sel.any():
                    continue
                key = (method, comp, n, ctx["projection"], ctx["light_type"], ctx["mesh"], c_flag, t_flag, b)
                _update(res.agg.entry(key), sel, above=above, above10=above10, ratio=ratio, ratio_ok=ratio_ok,
                        err=err, xi_deg=xi_deg, component=comp, **extra)
    n_meas = int(measured.sum())
    row = {**ctx, "method": method, "component": comp, "n": n if comp == "specular" else "",
           "segments": g.count, "measured": n_meas, "above": int(above.sum()),
           "share_above": (above.sum() / n_meas) if n_meas else float("nan"),
           "share_above_10pct": (above10.sum() / n_meas) if n_meas else float("nan"),
           "ratio_p50": _nanq(ratio[ratio_ok], 50), "ratio_p99": _nanq(ratio[ratio_ok], 99),
           "ratio_max": _nanq(ratio[ratio_ok], 100), "max_rel_err": _nanq(err[measured], 100),
           "xi_p50_deg": _nanq(xi_deg, 50), "xi_max_deg": _nanq(xi_deg, 100),
           "clamped_segments": int(clamped.sum()), "tail_segments": int(tail.sum())}
    if cause is not None:
        counts = np.bincount(cause[cause >= 0], minlength=4)
        row.update({f"above_{c}": int(v) for c, v in zip(st.CAUSES, counts)})
    res.rows.append(row)
    # a sample of segments for scatter plots: some at random, some of those above the bound
    idx_all = np.flatnonzero(measured)
    idx_above = np.flatnonzero(above)
    pick = np.union1d(rng.choice(idx_all, min(s.sample_any, idx_all.size), replace=False) if idx_all.size else [],
                      rng.choice(idx_above, min(s.sample_above, idx_above.size), replace=False)
                      if idx_above.size else []).astype(np.int64)
    r5 = lambda v: float(f"{float(v):.5g}")  # noqa: E731
    for i in pick:
        res.sample.append({
            **{k: ctx[k] for k in ("mesh", "width", "view", "projection", "light", "light_type", "k")},
            "method": method, "component": comp, "n": n if comp == "specular" else "",
            "xi_deg": r5(xi_deg[i]), "max_rel_err": r5(err[i]), "bound": r5(bound[i]),
            "above": bool(above[i]),
            "cause": (st.CAUSES[cause[i]] if cause is not None and cause[i] >= 0 else ""),
            "clamped": bool(clamped[i]), "tail": bool(tail[i]), "nl_min": r5(lg.nl_min[i]),
            "nh_l": r5(lg.nh_l[i]), "nh_r": r5(lg.nh_r[i]),
            "angle_l_deg": r5(np.degrees(lg.angle_l[i])), "angle_v_deg": r5(np.degrees(lg.angle_v[i])),
            "len_l": r5(g.len_l[i]), "len_r": r5(g.len_r[i]), "param_shift": r5(g.param_shift[i]),
        })


def _nanq(values: np.ndarray, q: float) -> float:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(np.percentile(v, q)) if v.size else float("nan")


# --- speed-ups ----------------------------------------------------------------------------------


def op_count(fn: Callable[[], Any]) -> tuple[int, int]:
    """Dr.Jit IR operations executed by one call (sum over JIT kernels of size x ops), and kernels."""
    import drjit as dr

    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.sync_thread()
    dr.kernel_history()
    fn()
    dr.sync_thread()
    hist = [h for h in dr.kernel_history() if h.get("type") == dr.KernelType.JIT]
    return int(sum(h.get("size", 0) * h.get("operation_count", 0) for h in hist)), len(hist)


def measure_speedups(s: Settings, *, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Kernel times of every method against Phong on one G-buffer, interleaved in one process."""
    import drjit as dr
    import mitsuba as mi

    import shadelib as sl
    from shadelib import timing

    shape, density = s.timing_mesh
    cam = sl.Camera(width=s.timing_size, height=s.timing_size)
    gb = sl.render_gbuffer(sl.Scene(make_mesh(shape, density), cam))
    spans = sl.find_spans(gb)
    lengths = spans.lengths()
    span_info = {"mesh": f"{shape}_{density}", "triangles": gb.triangles, "width": s.timing_size,
                 "height": s.timing_size, "covered_px": gb.covered, "spans": int(lengths.size),
                 "median_span_px": float(np.median(lengths)),
                 "share_px_in_spans_ge_32": float(lengths[lengths >= 32].sum() / lengths.sum()),
                 "share_spans_ge_32": float(np.mean(lengths >= 32))}
    material = sl.Material(kd=0.7, ks=0.3, n=20.0)

    def shader(method: str, lights, **params) -> Callable[[], Any]:
        return lambda: sl.shade_image(gb, spans, method, lights=lights, material=material,
                                      component="diffuse", **params)

    one = (sl.DirectionalLight((-1.0, -1.0, -1.0)),)
    fns: dict[str, Callable[[], Any]] = {"phong": shader("phong", one), "gouraud": shader("gouraud", one),
                                         "flat": shader("flat", one)}
    scale = dr.opaque(mi.Float, 1.0)

    def floor() -> Any:  # read one normal, write one colour per pixel: Phong's memory traffic
        out = mi.Color3f(gb.n_shading * scale)
        dr.eval(out)
        return out

    fns["copy_floor"] = floor
    labels: dict[str, tuple] = {"phong": ("phong", None, ""), "gouraud": ("gouraud", None, ""),
                                "flat": ("flat", None, ""), "copy_floor": ("copy_floor", None, "")}
    for k in s.timing_ks:
        fns[f"segment_k{k}"] = shader("segment", one, k=k)
        labels[f"segment_k{k}"] = ("segment", k, "")
        for approx in ("exact", "linear", "quadratic"):
            fns[f"dichotomy_k{k}_{approx}"] = shader("dichotomy", one, k=k, approx=approx)
            labels[f"dichotomy_k{k}_{approx}"] = ("dichotomy", k, approx)
    log(f"  timing {len(fns)} kernels on {s.timing_size}x{s.timing_size}, {s.repeats} repeats")
    stats = timing.compare(fns, warmup=s.warmup, repeats=s.repeats)
    ops = {name: op_count(fn) for name, fn in fns.items()}
    base = stats["phong"].median_ms
    rows = []
    for name, st_ in stats.items():
        method, k, approx = labels[name]
        rows.append({"lights": 1, "method": method, "k": k if k is not None else "", "approx": approx,
                     "time_ms": st_.median_ms, "time_ms_min": st_.min_ms, "time_ms_max": st_.max_ms,
                     "time_ms_phong": base, "speedup": base / st_.median_ms,
                     "speedup_min": stats["phong"].min_ms / st_.min_ms,
                     "ops_per_px": ops[name][0] / gb.covered, "op_ratio": ops["phong"][0] / max(ops[name][0], 1),
                     "kernels": ops[name][1], "paper_speedup": PAPER_SPEEDUPS.get((k, approx), "")
                     if method == "dichotomy" else ""})
    for count in s.timing_lights:
        if count == 1:
            continue
        lights = spread_lights(count)
        fl: dict[str, Callable[[], Any]] = {"phong": shader("phong", lights)}
        lab = {"phong": ("phong", None, "")}
        for k in s.timing_scaling_ks:
            fl[f"segment_k{k}"] = shader("segment", lights, k=k)
            lab[f"segment_k{k}"] = ("segment", k, "")
            for approx in ("exact", "linear"):
                fl[f"dichotomy_k{k}_{approx}"] = shader("dichotomy", lights, k=k, approx=approx)
                lab[f"dichotomy_k{k}_{approx}"] = ("dichotomy", k, approx)
        log(f"  timing {len(fl)} kernels with {count} lights")
        sl_stats = timing.compare(fl, warmup=s.warmup, repeats=s.repeats)
        sl_ops = {name: op_count(fn) for name, fn in fl.items()}
        b = sl_stats["phong"].median_ms
        for name, st_ in sl_stats.items():
            method, k, approx = lab[name]
            rows.append({"lights": count, "method": method, "k": k if k is not None else "", "approx": approx,
                         "time_ms": st_.median_ms, "time_ms_min": st_.min_ms, "time_ms_max": st_.max_ms,
                         "time_ms_phong": b, "speedup": b / st_.median_ms,
                         "speedup_min": sl_stats["phong"].min_ms / st_.min_ms,
                         "ops_per_px": sl_ops[name][0] / gb.covered,
                         "op_ratio": sl_ops["phong"][0] / max(sl_ops[name][0], 1), "kernels": sl_ops[name][1],
                         "paper_speedup": PAPER_SPEEDUPS.get((k, approx), "") if method == "dichotomy" else ""})
    return {"rows": rows, "spans": span_info, "bytes_phong_per_px": 12 + 1 + 12}


def fit_cost_model(ks: Iterable[int], speedups: Iterable[float]) -> tuple[float, float]:
    """Least-squares c of S(k) = 2^k / (1 + (2^k − 1) c): the cost of an interpolated pixel as a
    fraction of a Phong pixel, in a count where each segment pays one exact end point.
    Returns (c, largest relative misfit)."""
    ks, sp = np.asarray(list(ks), float), np.asarray(list(speedups), float)
    m = 2.0 ** ks
    # S (1 + (m − 1) c) = m  →  c = (m / S − 1) / (m − 1), combined by least squares
    a = m - 1.0
    b = m / sp - 1.0
    c = float(np.dot(a, b) / np.dot(a, a))
    pred = m / (1.0 + a * c)
    return c, float(np.max(np.abs(pred / sp - 1.0)))


# --- claims -------------------------------------------------------------------------------------


def _fmt(v: Any, digits: int = 3) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "n/a"
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
            return f"{v:.{digits}g}"
        return f"{v:.{digits}g}" if abs(v) < 1 else f"{v:.{max(digits, 3)}g}"
    return str(v)


def build_claims(seg: SegmentResults, speed: dict[str, Any], s: Settings) -> list[dict[str, Any]]:
    """claims.csv rows (see REQUIRED_CLAIMS), each with a numeric measured_value and a verdict."""
    from shadelib import analysis as an

    claims: list[dict[str, Any]] = []

    def add(claim_id, statement, paper_value, measured_value, unit, conditions, verdict):
        assert verdict in VERDICTS, verdict
        if not math.isfinite(float(measured_value)):
            if claim_id in REQUIRED_CLAIMS:
                raise RuntimeError(f"claim {claim_id}: nothing was measured under its conditions ({conditions})")
            return  # an extra claim whose conditions this sweep does not reach
        claims.append({"claim_id": claim_id, "statement": statement, "paper_value": paper_value,
                       "measured_value": float(measured_value), "unit": unit, "conditions": conditions,
                       "verdict": verdict})

    agg = seg.agg
    tol_note = (f"'above' means |I - R| > bound R + {s.float_eps:g} at some pixel (float32 allowance); ratios use "
                f"the error less that allowance, only where the bound >= {s.ratio_min_bound:g}; relative errors only "
                f"where Phong > {s.threshold:g}")
    # k = 1: the midpoint is the mean of the ends
    add("k1_midpoint_mean", "k = 1: the interpolated midpoint of a segment equals the mean of its two end values",
        0.0, seg.midpoint_dev_max, "max |I_mid - (I_l + I_r)/2| / max I",
        f"segment method, k = 1, every render, light and component of the sweep ({seg.midpoint_segments} midpoint "
        "checks; end values "
        "shaded exactly as the method shades them)",
        "reproduced" if seg.midpoint_dev_max <= 1e-6 else "differs")

    # diffuse relative bound
    ideal = dict(method="segment", component="diffuse", projection="orthographic", light_type="directional",
                 clamped=False)
    d_ideal = agg.select(**ideal)
    d_all = agg.select(method="segment", component="diffuse")
    share_ideal = d_ideal["above"] / max(d_ideal["segments"], 1)
    model_ok = d_ideal["model_ratio_max"] <= 1.0 + 1e-3 or d_ideal["model_above"] == 0
    add("diffuse_rel_bound", "Diffuse relative error of linear interpolation on a segment <= 1 - cos(xi/2) (Fig. 3)",
        1.0, d_ideal["ratio_max"], "max measured/bound",
        f"segment method vs per-pixel Phong, orthographic camera, directional light, no clamping on the segment "
        f"(the analysis' setting), all meshes, resolutions and k; {d_ideal['segments']} segments, "
        f"{100 * share_ideal:.1f} % above the curve, all from Phong's normal being a normalised blend of "
        f"unnormalised vertex normals (param shift up to {d_ideal['param_shift_max']:.3g}); against the "
        f"normalised sum of the unit end normals (the paper's exact) the max ratio is "
        f"{d_ideal['model_ratio_max']:.4f}. All conditions: {100 * d_all['above'] / max(d_all['segments'], 1):.1f} % "
        f"above, max ratio {d_all['ratio_max']:.3g}. {tol_note}",
        "reproduced" if d_ideal["ratio_max"] <= 1.0 + 1e-3 else ("holds_narrower" if model_ok else "differs"))
    add("diffuse_rel_bound_model", "The same bound against the paper's own exact value (normalised sum of the "
        "unit end normals at each pixel, constant L)", 1.0, d_ideal["model_ratio_max"], "max measured/bound",
        "as diffuse_rel_bound, reference shaded with normalize((1 - t) N_l + t N_r)",
        "reproduced" if model_ok else "differs")

    # Fig. 2: absolute error at the midpoint
    add("diffuse_abs_bound", "Diffuse absolute error at the segment midpoint <= Q_d (1/sqrt(2(1 + cos xi)) - 1/2) "
        "(Fig. 2)", 1.0, d_ideal["abs_mid_ratio_max"], "max measured/bound",
        f"as diffuse_rel_bound, midpoint pixel, Q_d = I_dl + I_dr of the segment; "
        f"{100 * d_ideal['abs_above'] / max(d_ideal['abs_n'], 1):.1f} % of midpoints above (Phong's normal again); "
        f"against the normalised-sum reference the midpoint ratio is at most "
        f"{d_ideal['model_abs_mid_ratio_max']:.4f}, but over the whole segment it reaches "
        f"{d_ideal['model_abs_seg_ratio_max']:.3f}: Delta_max is the midpoint's error, and with unequal end values "
        f"the largest absolute error lies off the midpoint",
        "reproduced" if d_ideal["abs_mid_ratio_max"] <= 1.0 + 1e-3 else
        ("holds_narrower" if d_ideal["model_abs_mid_ratio_max"] <= 1.0 + 1e-2 else "differs"))

    # specular relative bound
    sp_ideal = agg.select(method="segment", component="specular", projection="orthographic",
                          light_type="directional", clamped=False)
    sp_all = agg.select(method="segment", component="specular")
    centred = _centred_specular_check()
    add("specular_rel_bound", "Specular relative error of linear interpolation <= 1 - cos^n(xi/2) (Fig. 4)",
        1.0, sp_ideal["ratio_max"], "max measured/bound",
        f"segment method vs Phong, orthographic, directional, unclamped, n in {list(s.exponents)}; "
        f"{100 * sp_ideal['above'] / max(sp_ideal['segments'], 1):.1f} % of {sp_ideal['segments']} segments above, "
        f"{100 * sp_ideal['cause_off_centre'] / max(sp_ideal['above'], 1):.0f} % of them because the highlight is "
        f"off-centre (N_l.H != N_r.H: the paper's 'worst case' is not the worst); with N_l.H = N_r.H (unit vectors, "
        f"xi <= 30 deg, n <= 200) the formula is exact to {centred:.1e}. All conditions: "
        f"{100 * sp_all['above'] / max(sp_all['segments'], 1):.1f} % above. {tol_note}",
        "reproduced" if sp_ideal["ratio_max"] <= 1.0 + 1e-3 else "holds_narrower")
    add("specular_rel_bound_centred", "With a centred highlight (N_l.H = N_r.H) the specular midpoint error equals "
        "1 - cos^n(xi/2)", 0.0, centred, "max |measured - formula|",
        "unit vectors at known angles, xi in 0.5..30 deg, n in 1..200, H tilted 0..60 deg out of the plane of the "
        "normals (shadelib.analysis.measured_midpoint_errors)", "reproduced" if centred < 1e-9 else "differs")

    # 4 % for n <= 100, xi < 4 deg
    corner = float(an.specular_rel_bound(math.radians(4.0), 100.0))
    xi_ok = 2.0 * math.degrees(math.acos(0.96 ** (1.0 / 100.0)))
    n_ok = math.log(0.96) / math.log(math.cos(math.radians(2.0)))
    spec_low = agg.select(method="segment", component="specular", n=tuple(float(n) for n in s.exponents if n <= 100),
                          projection="orthographic", light_type="directional", clamped=False)
    add("specular_4pct_n100_xi4", "For n <= 100, delta_max <= 4 % when xi < 4 deg", 4.0, 100.0 * corner, "%",
        f"the formula 1 - cos^n(xi/2) over n <= 100, xi < 4 deg (supremum at the corner n = 100, xi -> 4 deg); "
        f"4 % holds for xi <= {xi_ok:.2f} deg at n = 100, or for n <= {n_ok:.0f} at xi < 4 deg; on renders "
        f"(orthographic, directional, unclamped, xi < 4 deg, n <= 100) the largest measured error is "
        f"{100 * spec_low['err_max_xi4']:.3g} % (off-centre highlights)", "holds_narrower")
    add("specular_4pct_n100_xi4_render", "The same 4 % bound, measured on rendered segments", 4.0,
        100.0 * spec_low["err_max_xi4"], "%",
        "segment method vs Phong, orthographic, directional, unclamped, xi < 4 deg, n <= 100, relative error where "
        f"Phong > {s.threshold:g}", "reproduced" if spec_low["err_max_xi4"] <= 0.04 else "differs")

    # approximations
    design = {h["poly"]: h for h in design_range_hypothesis()}
    for poly in ("linear", "quadratic"):
        claimed_abs, claimed_rel = an.PAPER_CLAIMED_ERRORS[poly]
        coeffs = an.PAPER_APPROXIMATIONS[poly]
        z_min = 2.0 * math.cos(math.radians(CLAIM_XI_DEG))
        e_abs, e_rel = an.approximation_errors(coeffs, z_min)
        w_abs = math.degrees(an.widest_xi_for_bound(coeffs, max_abs=claimed_abs))
        w_rel = math.degrees(an.widest_xi_for_bound(coeffs, max_rel=claimed_rel))
        at2 = abs(float(an.poly_eval(coeffs, 2.0)) - 0.5)
        printed = " ".join(f"{c:+g} z^{i}" for i, c in enumerate(coeffs))
        for kind, claimed, value, widest in (("abs", claimed_abs, e_abs, w_abs), ("rel", claimed_rel, e_rel, w_rel)):
            verdict = "reproduced" if value <= claimed else ("holds_narrower" if widest > 0 else "differs")
            unit = "absolute" if kind == "abs" else "%"
            add(f"approx_{poly}_{kind}", f"The {poly} approximation {printed} of 1/sqrt(2 + z) has max "
                f"{'absolute' if kind == 'abs' else 'relative'} error <= "
                f"{claimed if kind == 'abs' else 100 * claimed:g}{'' if kind == 'abs' else ' %'}",
                claimed if kind == "abs" else 100 * claimed, value if kind == "abs" else 100 * value, unit,
                f"z in [2 cos {CLAIM_XI_DEG:g} deg, 2] = [{z_min:.4f}, 2] (segments with xi <= {CLAIM_XI_DEG:g} deg; "
                f"the paper states no range); "
                + (f"the bound holds for xi <= {widest:.2f} deg" if widest > 0 else
                   f"the bound fails at every xi: at z = 2 (xi -> 0) the error is already {at2:.2g} "
                   f"(relative {2 * at2:.2g})")
                + f"; the claimed values are close to the errors of the unrounded minimax {poly} over xi <= 45 deg "
                  f"({' '.join(f'{c:.5f}' for c in design[poly]['minimax_coefficients'])}: "
                  f"{design[poly]['minimax_max_abs_err']:.2g} / {100 * design[poly]['minimax_max_rel_err']:.3g} %), "
                + ("which rounds to the printed coefficients" if design[poly]["rounded_is_printed"] else
                     "which does not round to the printed coefficients"), verdict)

    # speed-ups
    rows1 = [r for r in speed["rows"] if r["lights"] == 1]
    by = {(r["method"], r["k"], r["approx"]): r for r in rows1}
    sp = speed["spans"]
    hw = f"{speed.get('cpu', 'CPU')}, {speed.get('variant', 'llvm_ad_rgb')}"
    for (k, approx), paper in PAPER_SPEEDUPS.items():
        r = by[("dichotomy", k, approx)]
        multi = [x for x in speed["rows"] if x["lights"] > 1 and x["method"] == "dichotomy" and x["k"] == k
                 and x["approx"] == approx]
        multi_txt = "; ".join(f"{x['lights']} lights: {x['speedup']:.2f}x" for x in multi)
        ok = abs(r["speedup"] / paper - 1.0) <= SPEEDUP_TOLERANCE
        add(f"speedup_k{k}_{approx}", f"Dichotomy, diffuse term, k = {k}, {approx} 1/sqrt(2+z): {paper}x faster "
            "than per-pixel Phong", paper, r["speedup"], "x (Phong time / method time)",
            f"Dr.Jit kernel time, median of {s.repeats}, interleaved with Phong in one process on one G-buffer "
            f"({sp['mesh']}, {sp['width']}x{sp['height']}, median span {sp['median_span_px']:.0f} px, "
            f"{100 * sp['share_px_in_spans_ge_32']:.0f} % of pixels in spans >= 32 px), 1 directional light, {hw}; "
            f"min-over-repeats ratio {r['speedup_min']:.2f}; Dr.Jit IR op-count ratio {r['op_ratio']:.2f}; "
            f"{multi_txt}; reproduced if within "
            f"{100 * SPEEDUP_TOLERANCE:.0f} %", "reproduced" if ok else "differs")
    g = next(x for x in rows1 if x["method"] == "gouraud")
    ratio = g["time_ms_phong"] / g["time_ms"]
    add("phong_vs_gouraud_50x", "Shading an average triangle by Phong takes over 50x longer than by Gouraud "
        "(cited from [3])", 50.0, ratio, "x (Phong time / Gouraud time)",
        f"same G-buffer and timing as the speed-ups, diffuse term, 1 light, {hw}; our Gouraud shades every vertex "
        f"and blends the three vertex colours at each pixel with the ray-cast barycentrics (a G-buffer pass, not "
        f"a scanline rasteriser); Dr.Jit IR op-count ratio Phong/Gouraud {g['op_ratio']:.2f}",
        "reproduced" if ratio >= 50.0 else "differs")
    return claims


def _centred_specular_check() -> float:
    """max |measured - formula| of the specular midpoint error with a centred highlight, real vectors."""
    from shadelib import analysis as an

    xi = np.radians(np.linspace(0.5, 30.0, 60))[:, None, None]
    n = np.array([1.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0])[None, :, None]
    tilt = np.radians(np.array([0.0, 20.0, 40.0, 60.0]))[None, None, :]
    m = an.measured_midpoint_errors(np.broadcast_to(xi, (60, 7, 4)), n=np.broadcast_to(n, (60, 7, 4)),
                                    tilt=np.broadcast_to(tilt, (60, 7, 4)))
    return float(np.max(np.abs(m.specular_rel - an.specular_rel_bound(xi, n))))


# --- writing ------------------------------------------------------------------------------------


def write_csv(path: Path, rows: list[dict[str, Any]], columns: Iterable[str] | None = None,
              *, compress: bool = False, digits: int | None = None) -> None:
    cols = list(columns) if columns is not None else (list(rows[0]) if rows else [])
    for r in rows:  # rows may carry optional fields (e.g. causes): union in first-seen order
        for c in r:
            if c not in cols:
                cols.append(c)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: (_csv_value(r.get(c, ""), digits)) for c in cols})
    if compress:
        with gzip.open(path, "wt", newline="") as f:
            f.write(buf.getvalue())
    else:
        path.write_text(buf.getvalue())


def _csv_value(v: Any, digits: int | None = None) -> Any:
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "nan" if math.isnan(v) else str(float(v))
        return repr(float(v)) if digits is None else f"{float(v):.{digits}g}"
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def md_table(rows: list[dict[str, Any]], columns: list[str], headers: list[str] | None = None) -> str:
    from tabulate import tabulate

    body = [[_fmt(r.get(c, "")) if not isinstance(r.get(c, ""), str) else r.get(c, "") for c in columns] for r in rows]
    return tabulate(body, headers=headers or columns, tablefmt="github", disable_numparse=True) + "\n"


def segment_tables(seg: SegmentResults, s: Settings) -> dict[str, list[dict[str, Any]]]:
    """The characterisation tables: share above the curve by condition, by cause, by mesh."""
    agg = seg.agg
    comps = [("diffuse", 1.0)] + [("specular", float(n)) for n in s.exponents]
    groups = [("orthographic", "directional"), ("perspective", "directional"), ("orthographic", "point"),
              ("perspective", "point")]
    by_condition = []
    for comp, n in comps:
        for proj, lt in groups:
            for clamp_label, clamp in (("unclamped", False), ("clamped", True)):
                e = agg.select(method="segment", component=comp, n=n, projection=proj, light_type=lt, clamped=clamp)
                if e["segments"] == 0:
                    continue
                above = max(e["above"], 1)
                by_condition.append({
                    "component": comp if comp == "diffuse" else f"specular n={n:g}",
                    "camera": proj, "light": lt, "terminator": clamp_label, "segments": e["segments"],
                    "above %": 100 * e["above"] / e["segments"], "above by >10 % %": 100 * e["above10"] / e["segments"],
                    "median ratio": _q(e, 0.5), "p99 ratio": _q(e, 0.99),
                    "max ratio": e["ratio_max"], "vs model above %": 100 * e["model_above"] / max(e["model_n"], 1),
                    **{f"{c} %": 100 * e[f"cause_{c}"] / above for c in CAUSE_LABELS},
                })
    by_mesh = []
    meshes = [f"{a}_{b}" for a, b in s.meshes]
    for comp, n in comps[:1] + [c for c in comps if c[1] in (10.0, 100.0)]:
        for mesh in meshes:
            e = agg.select(method="segment", component=comp, n=n, projection="orthographic",
                           light_type="directional", clamped=False, mesh=mesh)
            if e["segments"] == 0:
                continue
            by_mesh.append({"component": comp if comp == "diffuse" else f"specular n={n:g}", "mesh": mesh,
                            "segments": e["segments"], "above %": 100 * e["above"] / e["segments"],
                            "p99 ratio": _q(e, 0.99), "max ratio": e["ratio_max"],
                            "param shift max": e["param_shift_max"], "xi max (deg)": e["xi_max"]})
    tails = []
    for comp, n in comps[:1] + [c for c in comps if c[1] == 100.0]:
        for t_label, t in (("interior segment", False), ("last segment (extrapolated end)", True)):
            e = agg.select(method="segment", component=comp, n=n, projection="orthographic",
                           light_type="directional", clamped=False, tail=t)
            if e["segments"]:
                tails.append({"component": comp if comp == "diffuse" else f"specular n={n:g}", "segment": t_label,
                              "segments": e["segments"], "above %": 100 * e["above"] / e["segments"],
                              "max ratio": e["ratio_max"], "xi max (deg)": e["xi_max"]})
    by_nl = []
    for comp, n in comps[:1] + [c for c in comps if c[1] == 100.0]:
        for b, label in enumerate(NL_BAND_LABELS):
            e = agg.select(method="segment", component=comp, n=n, projection="orthographic",
                           light_type="directional", clamped=False, nl_band=b)
            if e["segments"]:
                by_nl.append({"component": comp if comp == "diffuse" else f"specular n={n:g}",
                              "smallest N·L on the segment": label, "segments": e["segments"],
                              "above %": 100 * e["above"] / e["segments"],
                              "p99 ratio": _q(e, 0.99), "max ratio": e["ratio_max"]})
    dich = []
    for method in ["segment"] + [f"dichotomy_{a}" for a in s.dichotomy_approx]:
        for comp, n in [("diffuse", 1.0)] + [("specular", float(x)) for x in s.dichotomy_exponents]:
            for proj, lt in groups[:2]:
                e = agg.select(method=method, component=comp, n=n, projection=proj, light_type=lt, clamped=False)
                if e["segments"]:
                    dich.append({"method": method, "component": comp if comp == "diffuse" else f"specular n={n:g}",
                                 "camera": proj, "light": lt, "segments": e["segments"],
                                 "above %": 100 * e["above"] / e["segments"],
                                 "median ratio": _q(e, 0.5),
                                 "max ratio": e["ratio_max"], "max err %": 100 * e["err_max"]})
    total = agg.select(method="segment")
    total_d = agg.select(method="segment", component="diffuse")
    total_s = agg.select(method="segment", component="specular")
    overall = [{"component": name, "segments": e["segments"], "above %": 100 * e["above"] / max(e["segments"], 1),
                "above by >10 % %": 100 * e["above10"] / max(e["segments"], 1),
                **{f"{c} %": 100 * e[f"cause_{c}"] / max(e["above"], 1) for c in CAUSE_LABELS}}
               for name, e in (("diffuse", total_d), ("specular (all n)", total_s), ("both", total))]
    return {"by_condition": by_condition, "by_mesh": by_mesh, "by_nl": by_nl, "tails": tails, "dichotomy": dich,
            "overall": overall}


# --- figures ------------------------------------------------------------------------------------


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def analytic_figures(out: Path, exponents: Iterable[float] = (1, 5, 10, 20, 50, 100, 200)) -> list[Path]:
    """Figs. 2, 3 and 4 of the paper, redrawn from its formulas."""
    from shadelib import analysis as an

    plt = _plt()
    paths = []
    xi_deg = np.linspace(0.0, 90.0, 901)
    xi = np.radians(xi_deg)
    fig, ax = plt.subplots(figsize=(6, 4))
    for q in (2.0, 1.0, 0.5):
        ax.plot(xi_deg, an.midpoint_abs_error(xi, q_d=q), label=f"Q_d = {q:g}")
    ax.set(xlabel="ξ, angle between the end normals (degrees)", ylabel="Δ_max (intensity units)",
           title="Fig. 2: Δ_max = Q_d (1/√(2(1+cos ξ)) − 1/2)", xlim=(0, 90), ylim=(0, None))
    ax.grid(alpha=0.3)
    ax.legend()
    paths.append(_save(fig, out / "fig2_abs_error.png"))

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(xi_deg, 100 * an.diffuse_rel_bound(xi), label="δ_max = 1 − cos(ξ/2)")
    ax.set(xlabel="ξ, angle between the end normals (degrees)", ylabel="δ_max, diffuse (%)",
           title="Fig. 3: maximum relative error, diffuse term", xlim=(0, 90), ylim=(0, None))
    ax.grid(alpha=0.3)
    ax.legend()
    paths.append(_save(fig, out / "fig3_rel_error_diffuse.png"))

    fig, ax = plt.subplots(figsize=(6, 4))
    xs = np.linspace(0.0, 20.0, 401)
    for n in exponents:
        ax.plot(xs, 100 * an.specular_rel_bound(np.radians(xs), n), label=f"n = {n:g}")
    ax.axhline(4.0, color="k", lw=0.8, ls="--")
    ax.axvline(4.0, color="k", lw=0.8, ls=":")
    ax.annotate("claim: ≤ 4 % for n ≤ 100, ξ < 4°", (4.2, 4.5), fontsize=8)
    ax.set(xlabel="ξ, angle between the end normals (degrees)", ylabel="δ_max, specular (%)",
           title="Fig. 4: δ_max = 1 − cosⁿ(ξ/2)", xlim=(0, 20), ylim=(0, 100))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    paths.append(_save(fig, out / "fig4_rel_error_specular.png"))

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    xg = np.linspace(0.0, 10.0, 201)
    ng = np.linspace(1.0, 200.0, 200)
    val = 100 * an.specular_rel_bound(np.radians(xg)[None, :], ng[:, None])
    mesh = ax.pcolormesh(xg, ng, val, shading="auto", cmap="viridis", vmin=0, vmax=60)
    cs = ax.contour(xg, ng, val, levels=[1, 4, 10, 25], colors="w", linewidths=0.8)
    ax.clabel(cs, fmt="%g %%", fontsize=8)
    ax.plot([4.0], [100.0], "r*", ms=10, label=f"ξ = 4°, n = 100: {100 * an.specular_rel_bound(math.radians(4), 100):.2f} %")
    ax.add_patch(plt.Rectangle((0, 1), 4, 99, fill=False, ec="r", ls="--", lw=1, label="claimed region: δ_max ≤ 4 %"))
    fig.colorbar(mesh, ax=ax, label="δ_max, specular (%)")
    ax.set(xlabel="ξ, angle between the end normals (degrees)", ylabel="specular exponent n",
           title="Fig. 4 as a map: δ_max(ξ, n)")
    ax.legend(fontsize=8, loc="upper right")
    paths.append(_save(fig, out / "fig4_heatmap.png"))
    return paths


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def _hist_panel(ax, h, curve_x_deg, curve_y_pct, *, title: str, sample=None, cmap="Greys",
                curve_label: str = "analytic δ_max"):
    from matplotlib.colors import LogNorm

    if h is not None and np.any(h > 0):
        x = 10.0 ** XI_EDGES
        y = 10.0 ** ERR_EDGES
        ax.pcolormesh(x, y, np.where(h.T > 0, h.T, np.nan), norm=LogNorm(vmin=1, vmax=max(h.max(), 2)),
                      cmap=cmap, shading="auto")
    ax.plot(curve_x_deg, curve_y_pct, "k-", lw=1.5, label=curve_label)
    if sample:
        for cause, colour in CAUSE_COLOURS.items():
            pts = [r for r in sample if r["cause"] == cause]
            if pts:
                ax.scatter([r["xi_deg"] for r in pts], [max(100 * r["max_rel_err"], 1e-7) for r in pts], s=7,
                           c=colour, alpha=0.6, lw=0, label=f"above: {CAUSE_LABELS[cause]}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set(xlabel="ξ of the segment (degrees)", ylabel="max relative error in the segment (%)", title=title,
           xlim=(10.0 ** XI_EDGES[0], 10.0 ** XI_EDGES[-1]), ylim=(10.0 ** ERR_EDGES[0], 10.0 ** ERR_EDGES[-1]))
    ax.grid(alpha=0.3, which="both", lw=0.3)


def _sum_hists(hists: dict, **match) -> np.ndarray | None:
    names = ("method", "component", "n", "projection", "light_type")
    total = None
    for key, h in hists.items():
        if len(key) != 5:
            continue
        fields = dict(zip(names, key))
        if all(fields[k] in (v if isinstance(v, tuple) else (v,)) for k, v in match.items()):
            total = h if total is None else total + h
    return total


def measured_figures(seg: SegmentResults, s: Settings, out: Path) -> list[Path]:
    plt = _plt()
    paths = []
    xs = np.logspace(XI_EDGES[0], XI_EDGES[-1], 400)
    d_curve = 100 * (1 - np.cos(np.radians(xs) / 2))
    samp = [r for r in seg.sample if r["method"] == "segment"]

    # Fig. 3 measured: diffuse
    fig, axes = plt.subplots(1, 3, figsize=(16, 5), sharey=True)
    _hist_panel(axes[0], _sum_hists(seg.hists, method="model", component="diffuse", projection="orthographic",
                                    light_type="directional"), xs, d_curve,
                title="vs the normalised sum of the end normals\n(the paper's exact; orthographic, directional)")
    ideal = [r for r in samp if r["component"] == "diffuse" and r["projection"] == "orthographic"
             and r["light_type"] == "directional"]
    _hist_panel(axes[1], _sum_hists(seg.hists, method="segment", component="diffuse", projection="orthographic",
                                    light_type="directional"), xs, d_curve,
                title="vs per-pixel Phong: orthographic camera, directional light", sample=ideal)
    _hist_panel(axes[2], _sum_hists(seg.hists, method="segment", component="diffuse"), xs, d_curve,
                title="vs per-pixel Phong: all views and lights",
                sample=[r for r in samp if r["component"] == "diffuse"])
    for ax in axes:
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Fig. 3 measured: diffuse term, segment method, every segment of every render "
                 "(grey: density of segments)")
    paths.append(_save(fig, out / "measured_diffuse.png"))

    # Fig. 2 measured: absolute error / Q_d
    fig, ax = plt.subplots(figsize=(6.5, 5))
    h = None
    for key, hv in seg.hists.items():
        if key[0] == "abs" and key[1] == "orthographic" and key[2] == "directional":
            h = hv if h is None else h + hv
    _hist_panel(ax, h, xs, 100 * (1 / (2 * np.cos(np.radians(xs) / 2)) - 0.5),
                title="Fig. 2 measured: max |error| / Q_d\n(orthographic, directional, unclamped segments)",
                curve_label="analytic Δ_max / Q_d = 1/(2 cos(ξ/2)) − 1/2")
    ax.set_ylabel("max absolute error in the segment / Q_d (%)")
    ax.legend(fontsize=8, loc="lower right")
    paths.append(_save(fig, out / "measured_abs.png"))

    # Fig. 4 measured: specular, one panel per n
    ns = list(s.exponents)
    cols = min(len(ns), 3)
    rows_ = math.ceil(len(ns) / cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(5.2 * cols, 4.6 * rows_), squeeze=False, sharey=True)
    for ax, n in zip(axes.flat, ns):
        _hist_panel(ax, _sum_hists(seg.hists, method="segment", component="specular", n=float(n)), xs,
                    100 * (1 - np.cos(np.radians(xs) / 2) ** n), title=f"specular, n = {n:g}, all views and lights",
                    sample=[r for r in samp if r["component"] == "specular" and r["n"] == float(n)])
        ax.legend(fontsize=6, loc="lower right")
    spare = list(axes.flat)[len(ns):]
    if spare:
        n_show = max([n for n in ns if n <= 100] or ns)
        _hist_panel(spare[0], _sum_hists(seg.hists, method="segment", component="specular", n=float(n_show),
                                         projection="orthographic", light_type="directional"), xs,
                    100 * (1 - np.cos(np.radians(xs) / 2) ** n_show),
                    title=f"specular, n = {n_show:g}, orthographic camera, directional light",
                    sample=[r for r in samp if r["component"] == "specular" and r["n"] == float(n_show)
                            and r["projection"] == "orthographic" and r["light_type"] == "directional"])
        spare[0].legend(fontsize=6, loc="lower right")
    for ax in spare[1:]:
        ax.axis("off")
    fig.suptitle("Fig. 4 measured: specular term, segment method vs per-pixel Phong")
    paths.append(_save(fig, out / "measured_specular.png"))

    # README plot: diffuse ideal + specular n = 100 (or the largest n <= 100), coloured by cause
    n_show = max([n for n in ns if n <= 100] or ns)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharey=True)
    _hist_panel(axes[0], _sum_hists(seg.hists, method="segment", component="diffuse"), xs, d_curve,
                title="diffuse: measured vs 1 − cos(ξ/2)", sample=[r for r in samp if r["component"] == "diffuse"])
    _hist_panel(axes[1], _sum_hists(seg.hists, method="segment", component="specular", n=float(n_show)), xs,
                100 * (1 - np.cos(np.radians(xs) / 2) ** n_show), title=f"specular n = {n_show:g}: measured vs 1 − cosⁿ(ξ/2)",
                sample=[r for r in samp if r["component"] == "specular" and r["n"] == float(n_show)])
    for ax in axes:
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Per-segment max relative error of the segment method against per-pixel Phong, every render")
    paths.append(_save(fig, out / "measured_vs_bound.png"))

    # dichotomy
    if s.dichotomy_approx:
        fig, axes = plt.subplots(1, len(s.dichotomy_approx), figsize=(6 * len(s.dichotomy_approx), 5),
                                 squeeze=False, sharey=True)
        for ax, approx in zip(axes.flat, s.dichotomy_approx):
            _hist_panel(ax, _sum_hists(seg.hists, method=f"dichotomy_{approx}", component="diffuse"), xs, d_curve,
                        title=f"dichotomy ({approx} 1/√(2+z)), diffuse, all renders\n(curve: the segment method's bound)")
            ax.legend(fontsize=7, loc="lower right")
        paths.append(_save(fig, out / "measured_dichotomy.png"))
    return paths


def approximation_figure(out: Path) -> Path:
    from shadelib import analysis as an

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    z = np.linspace(2 * math.cos(math.radians(40)), 2.0, 2001)
    xi_of_z = np.degrees(np.arccos(np.clip(z / 2, -1, 1)))
    f = an.inv_sqrt_two_plus_z(z)
    for poly in ("linear", "quadratic"):
        p = an.poly_eval(an.PAPER_APPROXIMATIONS[poly], z)
        axes[0].plot(xi_of_z, np.abs(p - f), label=f"paper {poly}")
        axes[1].plot(xi_of_z, 100 * np.abs(p - f) / f, label=f"paper {poly}")
    for poly, (c_abs, c_rel) in an.PAPER_CLAIMED_ERRORS.items():
        axes[0].axhline(c_abs, ls="--", lw=0.8, color="C0" if poly == "linear" else "C1", label=f"claimed, {poly}")
        axes[1].axhline(100 * c_rel, ls="--", lw=0.8, color="C0" if poly == "linear" else "C1", label=f"claimed, {poly}")
    for ax, lab in zip(axes, ("|p(z) − 1/√(2+z)|", "relative error (%)")):
        ax.set_yscale("log")
        ax.set(xlabel="ξ with z = 2 cos ξ (degrees)", ylabel=lab)
        ax.grid(alpha=0.3, which="both", lw=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("approximation error at each z (abs)")
    axes[1].set_title("approximation error at each z (relative)")
    return _save(fig, out / "approximations.png")


def speedup_figure(speed: dict[str, Any], out: Path) -> Path:
    plt = _plt()
    rows = [r for r in speed["rows"] if r["lights"] == 1]
    ks = sorted({r["k"] for r in rows if r["k"] != ""})
    fig, ax = plt.subplots(figsize=(8, 4.5))
    series = [("segment", ""), ("dichotomy", "exact"), ("dichotomy", "linear"), ("dichotomy", "quadratic")]
    width = 0.8 / (len(series) + 1)
    for i, (m, a) in enumerate(series):
        vals = [next((r["speedup"] for r in rows if r["method"] == m and r["k"] == k and r["approx"] == a), np.nan)
                for k in ks]
        ax.bar(np.arange(len(ks)) + i * width, vals, width, label=f"{m} {a}".strip() + " (measured)")
    for (k, approx), v in PAPER_SPEEDUPS.items():
        if k in ks:
            i = 1 if approx == "exact" else 2
            ax.plot(ks.index(k) + i * width, v, "k*", ms=10)
    ax.plot([], [], "k*", ms=10, label="paper (dichotomy)")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(np.arange(len(ks)) + 1.5 * width, [f"k = {k}" for k in ks])
    ax.set(ylabel="speed-up over per-pixel Phong (×)", title="Diffuse term, 1 directional light, kernel time")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, out / "speedups.png")


# --- claims.md ------------------------------------------------------------------------------------


def claims_markdown(claims, approx_rows, widest, nearest, tables, speed, seg: SegmentResults, s: Settings,
                    machine: dict[str, Any]) -> str:
    lines = ["# Does the paper hold?", "",
             "Romanyuk, Romanyuk & Malovanyi (2010), *Combining methods to accelerate shading*: every figure and "
             "quantitative claim, measured. Generated by `shadelab paper"
             + (" --quick" if s.label == "quick" else "") + "`; do not edit by hand.", "",
             f"Machine: {machine.get('cpu')} ({machine.get('cpu_count')} logical CPUs), Dr.Jit variant "
             f"`{machine.get('variant')}` (LLVM {machine.get('llvm', '?')}), Mitsuba {machine.get('mitsuba')}, "
             f"Dr.Jit {machine.get('drjit')}. Settings: `{s.label}`.", "",
             "## Claims", "",
             md_table(claims, ["claim_id", "paper_value", "measured_value", "unit", "verdict"]),
             "Verdicts: *reproduced* — the claim holds as stated where we measured it; *holds_narrower* — it holds only "
             "under narrower conditions (given in the conditions column); *differs* — it does not hold.", ""]
    for c in claims:
        lines += [f"- **{c['claim_id']}** ({c['verdict']}): {c['statement']}. Paper: {_fmt(c['paper_value'])}; "
                  f"measured: {_fmt(c['measured_value'], 4)} {c['unit']}. {c['conditions']}"]
    lines += ["", "## Figures 2-4 from the formulas", "",
              "![Fig. 2](fig2_abs_error.png) ![Fig. 3](fig3_rel_error_diffuse.png)", "",
              "![Fig. 4](fig4_rel_error_specular.png) ![Fig. 4 map](fig4_heatmap.png)", "",
              "## Figures 2-4 measured on renders", "",
              f"{seg.renders} G-buffers ({', '.join(f'{a} {b}' for a, b in s.meshes)}; "
              f"{', '.join(map(str, s.resolutions))} px; views {', '.join(s.views)}), each lit by "
              f"{', '.join(s.lights)} one at a time; segment method for k = {', '.join(map(str, s.ks))}, the diffuse "
              f"term and the specular term for n = {', '.join(f'{n:g}' for n in s.exponents)} (k_d = k_s = 1, no "
              f"ambient, the last segment of a span extrapolated as in the paper). For every segment with interior "
              f"pixels: ξ from its two end normals (exactly those the method shades), and the largest relative "
              f"error of its interior pixels against per-pixel Phong (pixels where Phong ≤ {s.threshold:g} left "
              f"out). A segment is *above the curve* when at one of its pixels |I − R| > δ_max(ξ)·R + "
              f"{s.float_eps:g} (an allowance for float32 rounding of the intensities). Causes are assigned in this order: *terminator* (N·L ≤ 0 or N·H ≤ 0 somewhere on "
              f"the segment), *highlight off-centre* (the closed-form error from the end values N_l·H, N_r·H with "
              f"constant L, H and normalised-sum normals already exceeds the bound), *L or V varies* (the error "
              f"against a reference shaded with the normalised-sum normal but each pixel's own L and V exceeds the "
              f"bound), *Phong's blend ≠ normalised sum* (the rest: within the bound against the normalised sum, "
              f"above it against Phong, whose normal normalises a blend of unnormalised vertex normals, at "
              f"perspective-correct barycentrics under perspective).", "",
              "![diffuse](measured_diffuse.png)", "", "![abs](measured_abs.png)", "",
              "![specular](measured_specular.png)", ""]
    if s.dichotomy_approx:
        lines += ["![dichotomy](measured_dichotomy.png)", ""]
    lines += ["### Share of segments above the curve", "", md_table(tables["overall"], list(tables["overall"][0])), "",
              "### By condition", "",
              "ratio = measured error / δ_max(ξ) (quantiles from a histogram, 2 % bins); *vs model above* = share "
              "above the curve against the normalised-sum reference; cause columns: share of the segments above the "
              "curve.", "", md_table(tables["by_condition"], list(tables["by_condition"][0])), "",
              "### By mesh (orthographic, directional, unclamped)", "",
              md_table(tables["by_mesh"], list(tables["by_mesh"][0])) if tables["by_mesh"] else "", "",
              "### By distance to the terminator (orthographic, directional, unclamped)", "",
              md_table(tables["by_nl"], list(tables["by_nl"][0])) if tables["by_nl"] else "", "",
              "### Last segments of spans (extrapolated end point; orthographic, directional, unclamped)", "",
              md_table(tables["tails"], list(tables["tails"][0])) if tables["tails"] else "", "",
              "### Dichotomy against the same curve (unclamped)", "",
              md_table(tables["dichotomy"], list(tables["dichotomy"][0])) if tables["dichotomy"] else "", "",
              "## Approximations of 1/√(2+z)", "",
              "z = 2 cos ξ runs over [2 cos ξ_max, 2] when a segment's end normals are at most ξ_max apart (bisection "
              "only narrows the angle). `meets_claimed_*`: within the paper's claimed bound for that degree "
              "(linear: 0.0005 and 0.12 %; quadratic: 2·10⁻⁵ and 0.004 %). Minimax refits minimise the absolute "
              "error.", "",
              md_table(approx_rows, list(APPROX_COLUMNS)), "",
              "Widest ξ_max over which each claimed bound holds:", "",
              md_table(widest, ["poly", "source", "bound", "claimed_abs", "claimed_rel", "widest_xi_deg", "z_min"]), "",
              "Where the claimed numbers come from. The paper's bounds are those of the *best* polynomials over "
              f"ξ ≤ {nearest[0]['xi_max_deg']:g}° (z ∈ [√2, 2]); the printed coefficients are those polynomials "
              "rounded to two (linear) and three (quadratic) decimals, and the rounding, not the fit, sets the real "
              "error:", "",
              md_table([{**h, "minimax_coefficients": " ".join(f"{c:.5f}" for c in h["minimax_coefficients"]),
                         "rounded": " ".join(f"{c:g}" for c in h["rounded"])} for h in nearest],
                       ["poly", "minimax_coefficients", "minimax_max_abs_err", "minimax_max_rel_err", "claimed_abs",
                        "claimed_rel", "rounded", "rounded_is_printed", "printed_max_abs_err",
                        "printed_max_rel_err"]), "",
"![approximations](approximations.png)", "",
              "## Speed-ups", ""]
    sp = speed["spans"]
    rows1 = [r for r in speed["rows"] if r["lights"] == 1]
    lines += [f"One G-buffer: {sp['mesh']} ({sp['triangles']} triangles), {sp['width']}×{sp['height']}, perspective, "
              f"{sp['covered_px']} covered pixels in {sp['spans']} spans (median {sp['median_span_px']:.0f} px; "
              f"{100 * sp['share_px_in_spans_ge_32']:.0f} % of pixels in spans ≥ 32 px). Diffuse term, one directional "
              f"light. Time = median over {s.repeats} repeats of the summed Dr.Jit kernel execution time of one call, "
              f"all methods interleaved in one process ({s.warmup} warm-up rounds compile the kernels). "
              f"`op_ratio` = Phong's Dr.Jit IR operations (kernel size × ops) / the method's. `copy_floor` reads one "
              f"normal and writes one colour per pixel: Phong's memory traffic with no shading.", "",
              md_table(rows1, ["method", "k", "approx", "time_ms", "time_ms_min", "speedup", "speedup_min",
                               "paper_speedup", "ops_per_px", "op_ratio", "kernels"]), "",
              "`speedup` compares medians, `speedup_min` the fastest of the repeats (less sensitive to other load on "
              "the machine).", ""]
    multi = [r for r in speed["rows"] if r["lights"] > 1]
    if multi:
        lines += ["With more lights (same G-buffer, diffuse, directional lights spread over the hemisphere):", "",
                  md_table(multi, ["lights", "method", "k", "approx", "time_ms", "speedup", "speedup_min", "op_ratio"]),
                  ""]
    lines += speed.get("notes", [])
    lines += ["", "![speed-ups](speedups.png)", ""]
    return "\n".join(lines) + "\n"


def speed_notes(speed: dict[str, Any]) -> list[str]:
    """Why our speed-ups differ from the paper's, from the measurements."""
    rows1 = [r for r in speed["rows"] if r["lights"] == 1]
    get = lambda m, k="", a="": next((r for r in rows1 if r["method"] == m and r["k"] == k and r["approx"] == a), None)  # noqa: E731
    phong, floor, gouraud = get("phong"), get("copy_floor"), get("gouraud")
    notes = []
    if phong and floor:
        t_p, t_f = phong["time_ms_min"], floor["time_ms_min"]
        bw = speed["bytes_phong_per_px"] * speed["spans"]["width"] * speed["spans"]["height"] / (t_p * 1e6)
        notes.append(f"- Per-pixel Phong takes {t_p:.3g} ms (fastest of the repeats); a kernel that only reads the "
                     f"normal and writes a colour takes {t_f:.3g} ms, {100 * t_f / t_p:.0f} % of Phong's time. "
                     + (f"Phong's diffuse arithmetic (normalised normal from the G-buffer, one dot product) is nearly "
                        f"free: the pass is limited by moving ~{speed['bytes_phong_per_px']} bytes per pixel "
                        f"(~{bw:.1f} GB/s here). " if t_f >= 0.8 * t_p else
                        f"Memory traffic alone (~{speed['bytes_phong_per_px']} bytes per pixel) is that share of "
                        f"Phong's time; the rest is its arithmetic. ")
                     + f"A combined method can only win by moving fewer bytes, and its per-pixel "
                     f"pass still reads a segment code and gathers two end values, while a second kernel shades the "
                     f"end points; the dichotomy pass also walks k bisection levels per pixel (its IR operations per "
                     f"pixel grow with k, see ops_per_px).")
    fits = []
    for approx in ("exact", "linear"):
        c, misfit = fit_cost_model([2, 3], [PAPER_SPEEDUPS[(2, approx)], PAPER_SPEEDUPS[(3, approx)]])
        fits.append(f"{approx}: c = {c:.3f} (misfit {100 * misfit:.1f} %, limit 1/c = {1 / c:.2f}×)")
    notes.append("- The paper does not say how its speed-ups were obtained. Its four numbers fit a per-pixel cost count "
                 "S(k) = 2^k / (1 + (2^k − 1) c), one exact end point per segment and a cost c (as a fraction of a "
                 "Phong pixel) for every other pixel: " + "; ".join(fits) + ". That is an operation-count model of a "
                 "scanline renderer in which an interpolated pixel still costs 40-70 % of a Phong pixel, not a "
                 "measurement on memory-bound hardware.")
    meas = []
    for approx in ("exact", "linear"):
        ks = [k for k in (2, 3, 4, 5) if get("dichotomy", k, approx)]
        if ks:
            c, misfit = fit_cost_model(ks, [get("dichotomy", k, approx)["speedup"] for k in ks])
            meas.append(f"{approx}: c = {c:.2f}")
    if meas:
        notes.append("- The same model fitted to our measured dichotomy times gives " + "; ".join(meas)
                     + " (c is the cost of an interpolated pixel as a fraction of a Phong pixel; c ≥ 1 means it "
                       "costs as much as or more than shading the pixel exactly).")
    if gouraud and phong:
        notes.append(f"- Gouraud: {gouraud['time_ms']:.3g} ms against Phong's {phong['time_ms']:.3g} ms "
                     f"(Phong/Gouraud = {phong['time_ms'] / gouraud['time_ms']:.2f}×). Our Gouraud blends three "
                     f"vertex colours per pixel with the G-buffer's barycentrics (gathers through the triangle's "
                     f"vertex indices), which moves more memory than Phong's single normal read. The cited '50×' "
                     f"belongs to a scanline rasteriser in which Gouraud costs one addition per pixel and channel "
                     f"and Phong a normal increment, a normalisation (square root and division) and the lighting "
                     f"model per pixel — a count of arithmetic, which a G-buffer pass on a CPU does not see.")
    multi = [r for r in speed["rows"] if r["lights"] > 1 and r["method"] != "phong"]
    if multi:
        best = max(multi, key=lambda r: r["speedup"])
        notes.append(f"- With more lights Phong's arithmetic per pixel grows while the segment method's "
                     f"interpolated pixels still blend two colours: the best measured speed-up with "
                     f"{best['lights']} lights is {best['speedup']:.2f}× ({best['method']} k = {best['k']}"
                     f"{(' ' + best['approx']) if best['approx'] else ''}). The dichotomy method carries N·L of every "
                     f"light through the bisection (as the paper's formulas do), so its per-pixel work grows with the "
                     f"lights as well. Arithmetic-bound shading is the regime in which interpolating pays off.")
    return notes


def readme_section(claims, tables, speed, s: Settings) -> str:
    short = []
    for c in claims:
        short.append({"claim": c["claim_id"], "paper": _fmt(c["paper_value"]), "measured": _fmt(c["measured_value"], 3),
                      "unit": c["unit"], "verdict": c["verdict"]})
    ov = {r["component"]: r for r in tables["overall"]}
    d, sp = ov.get("diffuse", {}), ov.get("specular (all n)", {})
    rows1 = [r for r in speed["rows"] if r["lights"] == 1]

    def best(method: str) -> dict[str, Any] | None:
        cands = [r for r in rows1 if r["method"] == method]
        return max(cands, key=lambda r: r["speedup"]) if cands else None

    b_d, b_s = best("dichotomy"), best("segment")
    by_k = {(r["k"], r["approx"]): r["speedup"] for r in rows1 if r["method"] == "dichotomy"}
    gour = next((r for r in rows1 if r["method"] == "gouraud"), None)
    verdict = {c["claim_id"]: c["verdict"] for c in claims}
    pct = lambda e, k: e.get(k, float("nan"))  # noqa: E731
    text = ["## Does the paper hold?", "",
            "`shadelab paper` (a few minutes on 2 cores; `--quick` for a smoke run) reproduces every figure and "
            "claim of the paper into `results/paper/`: Figs. 2-4 from the formulas and measured per segment on "
            "renders, the approximation table, the speed-ups, and `claims.csv` / `claims.md` with a verdict per "
            "claim (reproduced, holds_narrower, differs) and the conditions it was measured under.", "",
            md_table(short, ["claim", "paper", "measured", "unit", "verdict"]),
            "![measured error against the bound](results/paper/measured_vs_bound.png)", "",
            f"In short. The error formulas are right for the case the paper analyses (constant L and H, the "
            f"normalised sum of two unit end normals as the exact value, a centred highlight), but that case is not "
            f"the worst one. Against per-pixel Phong {pct(d, 'above %'):.0f} % of diffuse segments and "
            f"{pct(sp, 'above %'):.0f} % of specular segments measure above δ_max(ξ). Diffuse: mostly because Phong "
            f"normalises a blend of *unnormalised* vertex normals (so its normal runs along the segment at a "
            f"different rate; against the normalised sum the bound holds to float precision: "
            f"diffuse_rel_bound_model is {verdict.get('diffuse_rel_bound_model')}), with the largest excesses near the "
            f"terminator, and where a point light or perspective makes L and V vary. Specular: mostly because the "
            f"highlight is off-centre on the segment, where linear interpolation of (N·H)^n overshoots by many "
            f"times δ_max. The 4 % claim fails at its own corner (5.9 % at ξ = 4°, n = 100). The printed quadratic "
            f"for 1/√(2+z) misses its claimed accuracy at every ξ (its coefficients are a good fit rounded to "
            f"three decimals); the linear one meets its claims for ξ up to ~16°. On this CPU G-buffer per-pixel "
            f"Phong is memory-bound (a kernel that only copies its normal takes nearly as long), so interpolating "
            f"saves little arithmetic that matters"
            + (f": with one light the dichotomy method measures {by_k.get((2, 'exact'), float('nan')):.2f}× / "
               f"{by_k.get((2, 'linear'), float('nan')):.2f}× (k = 2, exact / linear) and "
               f"{by_k.get((3, 'exact'), float('nan')):.2f}× / {by_k.get((3, 'linear'), float('nan')):.2f}× (k = 3) "
               f"against the paper's 1.3× / 1.8× and 1.48× / 2.09×; the best of the segment method is "
               f"{b_s['speedup']:.2f}× (k = {b_s['k']})" if b_d and b_s else "")
            + (f"; Gouraud takes {gour['time_ms'] / gour['time_ms_phong']:.2f}× Phong's time, not 1/50"
               if gour else "")
            + ". Details and all tables: [results/paper/claims.md](results/paper/claims.md).", ""]
    return "\n".join(text)


# --- the command ----------------------------------------------------------------------------------


def run_paper(out: Path, settings: Settings, *, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Everything: returns a summary (paths, claims, wall time)."""
    import shadelib as sl

    from .manifest import machine, now

    t0 = time.perf_counter()
    started = now()
    out.mkdir(parents=True, exist_ok=True)
    log(f"shadelab paper ({settings.label}) -> {out}")
    written: list[Path] = []
    written += analytic_figures(out)
    approx_rows = approximation_rows()
    write_csv(out / "approximations.csv", approx_rows, APPROX_COLUMNS)
    widest = widest_rows()
    write_csv(out / "approximations_widest.csv", widest)
    nearest = design_range_hypothesis()
    written += [out / "approximations.csv", out / "approximations_widest.csv", approximation_figure(out)]
    log("  approximations done; measuring segments")
    t_seg = time.perf_counter()
    seg = measure_segments(settings, log=log)
    t_seg = time.perf_counter() - t_seg
    write_csv(out / "segments_summary.csv", seg.rows, digits=6)
    write_csv(out / "segments_sample.csv.gz", seg.sample, compress=True)
    tables = segment_tables(seg, settings)
    written += [out / "segments_summary.csv", out / "segments_sample.csv.gz", *measured_figures(seg, settings, out)]
    log("  timing")
    t_speed = time.perf_counter()
    speed = measure_speedups(settings, log=log)
    t_speed = time.perf_counter() - t_speed
    mach = machine()
    speed["cpu"], speed["variant"] = mach.get("cpu"), mach.get("variant")
    speed["notes"] = speed_notes(speed)
    write_csv(out / "speedups.csv", speed["rows"], digits=6)
    written += [out / "speedups.csv", speedup_figure(speed, out)]
    claims = build_claims(seg, speed, settings)
    write_csv(out / "claims.csv", claims, CLAIM_COLUMNS)
    (out / "claims.md").write_text(claims_markdown(claims, approx_rows, widest, nearest, tables, speed, seg,
                                                   settings, mach))
    (out / "readme_section.md").write_text(readme_section(claims, tables, speed, settings))
    written += [out / "claims.csv", out / "claims.md", out / "readme_section.md"]
    wall = time.perf_counter() - t0
    manifest = {"command": "shadelab paper" + (" --quick" if settings.label == "quick" else ""),
                "settings": asdict(settings), "started": started, "ended": now(), "wall_s": wall,
                "segments_s": t_seg, "timing_s": t_speed, "renders": seg.renders,
                "segment_runs": len(seg.rows), "spans_timing": speed["spans"], "machine": mach,
                "files": sorted(p.name for p in written) + ["manifest.json"], "design_range_hypothesis": nearest,
                "variant": sl.describe().get("variant")}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2, default=str) + "\n")
    log(f"  {len(claims)} claims, wall {wall:.0f} s (segments {t_seg:.0f} s, timing {t_speed:.0f} s)")
    return {"claims": claims, "wall_s": wall, "out": out, "tables": tables, "speed": speed}


def cmd_paper(args: argparse.Namespace) -> int:
    settings = QUICK if args.quick else FULL
    out = Path(args.out) if args.out else Path("results") / "paper"
    result = run_paper(out, settings)
    width = max(len(c["claim_id"]) for c in result["claims"])
    for c in result["claims"]:
        print(f"  {c['claim_id']:<{width}}  {c['verdict']:<14} paper {_fmt(c['paper_value']):>8}  "
              f"measured {_fmt(c['measured_value'], 4):>10} {c['unit']}")
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``shadelab paper``."""
    p = subparsers.add_parser("paper", help="reproduce the paper's figures and claims into results/paper/",
                              description="Reproduce every figure and claim of the paper, measured "
                                          "(see experiments/paper.py).")
    p.add_argument("--out", help="output folder (default results/paper/)")
    p.add_argument("--quick", action="store_true", help="tiny renders and few repeats (development, tests)")
    p.set_defaults(func=cmd_paper)
    return p


if __name__ == "__main__":  # pragma: no cover
    ns = argparse.Namespace(out=None, quick="--quick" in sys.argv)
    sys.exit(cmd_paper(ns))
