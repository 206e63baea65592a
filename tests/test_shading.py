"""The GGX/Cook-Torrance lobe: the formula, its use by every method that takes it, and errors."""

from __future__ import annotations

import mitsuba as mi
import numpy as np
import pytest
from conftest import Frame

import shadelib as sl
from shadelib.shading import ggx_specular

GGX = sl.Material(kd=0.5, ks=(0.04, 0.05, 0.06), model="ggx", roughness=0.25)


def ggx_numpy(nl, nh, vh, nv, f0, alpha):
    a2 = alpha**2
    d = a2 / (np.pi * (nh**2 * (a2 - 1) + 1) ** 2)
    g1 = lambda x: 2 * x / (x + np.sqrt(a2 + (1 - a2) * x**2))  # noqa: E731
    f = f0 + (1 - f0) * (1 - vh)[:, None] ** 5
    return f * (d * g1(nl) * g1(nv) / (4 * nv))[:, None]


def test_ggx_lobe_matches_an_independent_evaluation() -> None:
    rng = np.random.default_rng(3)
    nl, nh, vh, nv = (rng.uniform(0.05, 1.0, 256) for _ in range(4))
    f0 = np.array([0.04, 0.5, 0.9])
    got = np.array(ggx_specular(*(mi.Float(x) for x in (nl, nh, vh, nv)), mi.Color3f(*map(float, f0)), mi.Float(0.3))).T
    assert np.allclose(got, ggx_numpy(nl, nh, vh, nv, f0, 0.3), rtol=2e-5)


@pytest.mark.parametrize("method", ["segment", "rowseg", "tile", "vrs"])
def test_k0_with_ggx_is_phong_with_ggx(sphere: Frame, method: str) -> None:
    phong = sphere.shade("phong", material=GGX)[0]
    assert np.array_equal(sphere.shade(method, material=GGX, k=0)[0], phong)
    assert not np.array_equal(phong, sphere.shade("phong")[0])


@pytest.mark.parametrize("method, params", [("dichotomy", {"k": 2}), ("adaptive", {"tau": 0.01})])
def test_methods_that_need_blinn_phong_reject_ggx(sphere: Frame, method: str, params: dict) -> None:
    with pytest.raises(ValueError, match="allowed: blinn_phong"):
        sphere.shade(method, material=GGX, **params)


@pytest.mark.parametrize("kwargs, match", [({"model": "cook"}, "material model"), ({"roughness": 0.0}, "roughness"),
                                           ({"roughness": 2}, "roughness")])
def test_bad_material(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        sl.Material(**kwargs)
