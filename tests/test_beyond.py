"""The methods beyond the paper: tile, vrs (and their discontinuity handling)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SIZE, Frame, make_frame

import shadelib as sl
from shadelib.methods.tile import tile_layout


def phong(frame: Frame) -> np.ndarray:
    return frame.shade("phong")[0]


def square(frame: Frame, layout, t: int) -> tuple[slice, slice]:
    """The closed pixel square of tile ``t``."""
    s = layout.size
    tx, ty = t % layout.tiles_x, t // layout.tiles_x
    return slice(ty * s, ty * s + s + 1), slice(tx * s, tx * s + s + 1)


@pytest.fixture(scope="module")
def two_spheres() -> Frame:
    """Two overlapping spheres: shape edges inside the covered area."""
    a = sl.uv_sphere(24)
    b = sl.TriangleMesh("b", a.positions * 0.6 + [0.7, 0.3, 0.8], a.normals, a.faces)
    return make_frame((a, b), sl.Camera(width=SIZE, height=SIZE))


@pytest.mark.parametrize("method", ["tile", "vrs"])
def test_k0_is_phong(any_frame: Frame, method: str) -> None:
    assert np.array_equal(any_frame.shade(method, k=0)[0], phong(any_frame))


@pytest.mark.parametrize("frame_name", ["sphere", "two_spheres"])
def test_smooth_tiles_never_span_an_edge(request, frame_name: str) -> None:
    frame = request.getfixturevalue(frame_name)
    layout = tile_layout(frame.gb, frame.spans, 3, 10.0, 0.05)
    smooth = np.nonzero(np.array(layout.tile_smooth))[0]
    assert len(smooth) > 20
    shape = frame.np("shape_id")
    for t in smooth:
        ys, xs = square(frame, layout, t)
        assert frame.valid[ys, xs].all()
        assert len(np.unique(shape[ys, xs])) == 1
    if frame_name == "two_spheres":  # the shape edge forces exact pixels
        edge = np.zeros_like(frame.valid)
        edge[:, 1:] |= (shape[:, 1:] != shape[:, :-1]) & frame.valid[:, 1:] & frame.valid[:, :-1]
        smooth_px = np.array(layout.pixel_smooth).reshape(frame.valid.shape)
        assert edge.any() and not smooth_px[edge].any()


def test_tile_interpolates_bilinearly_and_is_exact_elsewhere(sphere: Frame) -> None:
    k, s = 3, 8
    image, result = sphere.shade("tile", k=k)
    exact = phong(sphere)
    layout = tile_layout(sphere.gb, sphere.spans, k, 10.0, 0.05)
    smooth_px = np.array(layout.pixel_smooth).reshape(sphere.valid.shape)
    rough = sphere.valid & ~smooth_px
    assert rough.any() and np.array_equal(image[rough], exact[rough])
    ys, xs = np.nonzero(smooth_px)
    y0, x0 = ys - ys % s, xs - xs % s
    u, v = ((xs % s) / s)[:, None], ((ys % s) / s)[:, None]
    want = ((1 - u) * (1 - v) * exact[y0, x0] + u * (1 - v) * exact[y0, x0 + s]
            + (1 - u) * v * exact[y0 + s, x0] + u * v * exact[y0 + s, x0 + s])
    assert np.allclose(image[ys, xs], want, rtol=1e-5, atol=1e-6)
    corners = (ys % s == 0) & (xs % s == 0)
    assert np.array_equal(image[ys[corners], xs[corners]], exact[ys[corners], xs[corners]])
    assert result.exact_evals_per_px < 0.3


def test_vrs_is_constant_over_each_block(sphere: Frame) -> None:
    image, _ = sphere.shade("vrs", k=2)
    layout = tile_layout(sphere.gb, sphere.spans, 2, 10.0, 0.05)
    tiles = np.array(layout.pixel_tile).reshape(sphere.valid.shape)
    smooth_px = np.array(layout.pixel_smooth).reshape(sphere.valid.shape)
    for t in np.unique(tiles[smooth_px]):
        block = image[smooth_px & (tiles == t)]
        assert (block == block[0]).all()
    exact = phong(sphere)
    rough = sphere.valid & ~smooth_px
    assert np.array_equal(image[rough], exact[rough])


def test_error_grows_with_tile_size(sphere: Frame) -> None:
    exact = phong(sphere)
    for method in ("tile", "vrs"):
        errors = [sl.error_metrics(sphere.shade(method, k=k)[0], exact, sphere.valid)["mean_rel_err"]
                  for k in (1, 2, 3)]
        assert errors[0] < errors[1] < errors[2]
    tile_err = sl.error_metrics(sphere.shade("tile", k=2)[0], exact, sphere.valid)["mean_rel_err"]
    vrs_err = sl.error_metrics(sphere.shade("vrs", k=2)[0], exact, sphere.valid)["mean_rel_err"]
    assert tile_err < vrs_err  # interpolation beats copying at the same shading rate


@pytest.mark.parametrize("params, match", [
    ({"k": 2, "max_angle": -1.0}, "max_angle"), ({"k": 2, "max_depth": "x"}, "max_depth"),
    ({"k": 9}, "k must be"), ({"k": 2, "tau": 0.1}, "no parameter tau"),
])
@pytest.mark.parametrize("method", ["tile", "vrs"])
def test_bad_parameters(sphere: Frame, method: str, params: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        sphere.shade(method, **params)


def test_rowseg_runs_never_cross_an_edge(two_spheres: Frame) -> None:
    from shadelib.methods.rowseg import smooth_runs

    runs = smooth_runs(two_spheres.gb, two_spheres.spans, 10.0, 0.05)
    start, length = np.array(runs.start), np.array(runs.length)
    shape, valid = two_spheres.np("shape_id").ravel(), two_spheres.valid.ravel()
    width = two_spheres.gb.width
    covered = np.zeros(valid.size, int)
    for s0, n in zip(start, length):  # per run (a few hundred): one shape, one row, all covered
        assert valid[s0:s0 + n].all() and len(np.unique(shape[s0:s0 + n])) == 1
        assert s0 // width == (s0 + n - 1) // width
        covered[s0:s0 + n] += 1
    assert np.array_equal(covered, valid.astype(int))
    assert len(start) < two_spheres.spans.count  # runs do cross triangle borders


def test_rowseg_is_exact_next_to_edges(two_spheres: Frame) -> None:
    image, result = two_spheres.shade("rowseg", k=3)
    exact = phong(two_spheres)
    shape, valid = two_spheres.np("shape_id"), two_spheres.valid
    left_edge = np.zeros_like(valid)
    left_edge[:, 1:] = valid[:, 1:] & (~valid[:, :-1] | (shape[:, 1:] != shape[:, :-1]))
    right_edge = np.zeros_like(valid)
    right_edge[:, :-1] = valid[:, :-1] & (~valid[:, 1:] | (shape[:, 1:] != shape[:, :-1]))
    edges = left_edge | right_edge
    assert edges.sum() > 100
    assert np.array_equal(image[edges], exact[edges])  # run ends are end points
    _, span_result = two_spheres.shade("segment", k=3, end="clamp")
    assert result.exact_evals < span_result.exact_evals


def test_rowseg_with_k0_is_phong(any_frame: Frame) -> None:
    assert np.array_equal(any_frame.shade("rowseg", k=0)[0], phong(any_frame))


@pytest.fixture(scope="module")
def ortho_coarse() -> Frame:
    """Orthographic camera, coarse sphere: L and V constant along every segment."""
    return make_frame(sl.uv_sphere(16), sl.Camera(width=SIZE, height=SIZE, projection="orthographic"))


@pytest.mark.parametrize("tau", [1e-4, 1e-3, 1e-2])
def test_adaptive_keeps_the_bound_where_it_applies(ortho_coarse: Frame, tau: float) -> None:
    """Diffuse, directional light, L and V constant, every pixel of the segment lit: the error of
    linear interpolation against the normalised-sum normal of the end normals is at most
    1 − cos(ξ/2) ≤ τ (the paper's bound)."""
    from shadelib.methods.adaptive import adaptive_layout

    frame, light = ortho_coarse, np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0)
    image, result = frame.shade("adaptive", component="diffuse", tau=tau, k_max=5)
    layout, _ = adaptive_layout(frame.gb, frame.spans, tau=tau, n=20.0, component="diffuse", k_max=5)
    end_px = np.array(layout.end_y) * frame.gb.width + np.array(layout.end_x)
    left = (np.array(layout.pixel_code) >> layout.k)[frame.valid.ravel()]
    right = np.minimum(left + 1, len(end_px) - 1)
    pixels = np.nonzero(frame.valid.ravel())[0]
    t = (pixels - end_px[left]) * np.array(layout.inv_length)[left]
    n = frame.np("n_shading").reshape(-1, 3)
    n_l, n_r = n[end_px[left]], n[end_px[right]]
    n_sum = (1 - t)[:, None] * n_l + t[:, None] * n_r
    exact = 0.7 * (n_sum / np.linalg.norm(n_sum, axis=1, keepdims=True)) @ light
    lit_segment = (n_l @ light > 0) & (n_r @ light > 0) & (exact > 1e-3)  # 1e-3: float32 shading
    got = image.reshape(-1, 3)[pixels, 0]
    rel = np.abs(got - exact)[lit_segment] / exact[lit_segment]
    assert lit_segment.sum() > 5000
    assert rel.max() <= tau * (1 + 1e-3) + 1e-6
    assert result.exact_evals_per_px < (1.0 if tau >= 1e-3 else 1.0 + 1e-9)


def test_adaptive_segments_shrink_as_tau_shrinks(sphere: Frame) -> None:
    exact_diffuse = sphere.shade("phong", component="diffuse")[0]
    evals, errors = [], []
    for tau in (1e-2, 1e-3, 1e-4):
        image, result = sphere.shade("adaptive", component="diffuse", tau=tau, k_max=4)
        evals.append(result.exact_evals_per_px)
        errors.append(sl.error_metrics(image, exact_diffuse, sphere.valid)["p99_rel_err"])
        hist = result.stats["k_hist"]
        assert sum(hist.values()) > 0 and max(int(k) for k in hist) <= 4
    assert evals[0] < evals[1] < evals[2]
    assert errors[0] > errors[1] > errors[2]


def test_adaptive_bad_parameters(sphere: Frame) -> None:
    for params, match in (({"tau": 0.0}, "tau"), ({"tau": 2}, "tau"), ({"k_max": 9}, "k must be"),
                          ({"k": 2}, "no parameter k")):
        with pytest.raises(ValueError, match=match):
            sphere.shade("adaptive", **params)
