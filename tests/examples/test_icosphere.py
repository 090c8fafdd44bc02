"""Icosphere object template."""

from __future__ import annotations

import numpy as np
import pytest

from examples.dhanet.geometry import is_watertight
from examples.dhanet.icosphere import icosphere


@pytest.mark.parametrize("s", [0, 1, 3])
def test_counts_unit_norm_watertight_outward(s):
    v, f = icosphere(s)
    assert v.shape == (10 * 4**s + 2, 3) and f.shape == (20 * 4**s, 3)
    assert v.dtype == np.float32 and f.dtype == np.int64
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-6)
    assert is_watertight(f)
    a, b, c = (v[f[:, k]].astype(np.float64) for k in range(3))
    n = np.cross(b - a, c - a)
    assert (np.einsum("ij,ij->i", n, a + b + c) > 0).all()  # every face points outwards
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
    assert 0.6 * 4 / 3 * np.pi < vol < 4 / 3 * np.pi


def test_level_three_is_the_baseline_template():
    v, f = icosphere()
    assert v.shape == (642, 3) and f.shape == (1280, 3)
    assert len(np.unique(np.round(v, 6), axis=0)) == 642  # no duplicated vertices
    edges = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1)
    assert edges.max() / edges.min() < 1.3  # near-uniform triangles


@pytest.mark.parametrize("bad", [-1, 1.5, True])
def test_errors(bad):
    with pytest.raises(ValueError, match="subdivisions"):
        icosphere(bad)
