"""Object meshes: closed, outward, right volume, signed distances agreeing with the mesh."""

from __future__ import annotations

import numpy as np
import pytest

from examples.dhanet.shapes import (
    CATEGORIES,
    make_shape,
    random_shape,
    revolve,
    sample_surface,
    signed_volume,
)


def _winding_number(v: np.ndarray, f: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Generalised winding number (Jacobson et al. 2013): 1 inside a closed mesh, 0 outside."""
    a, b, c = (v[f[:, k]][None] - q[:, None] for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    det = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
    dot = lambda x, y: np.einsum("nfi,nfi->nf", x, y)  # noqa: E731
    den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb
    return np.arctan2(det, den).sum(1) / (2 * np.pi)


EXACT_VOLUME = {
    "sphere": (dict(r=0.03), lambda p: 4 / 3 * np.pi * p["r"] ** 3),
    "box": (dict(sx=0.04, sy=0.05, sz=0.1), lambda p: p["sx"] * p["sy"] * p["sz"]),
    "torus": (dict(R=0.04, r=0.012), lambda p: 2 * np.pi**2 * p["R"] * p["r"] ** 2),
    "ellipsoid": (dict(a=0.02, b=0.03, c=0.05), lambda p: 4 / 3 * np.pi * p["a"] * p["b"] * p["c"]),
    "capsule": (
        dict(r=0.02, h=0.06),
        lambda p: np.pi * p["r"] ** 2 * p["h"] + 4 / 3 * np.pi * p["r"] ** 3,
    ),
}


@pytest.mark.parametrize("category", CATEGORIES)
class TestShapes:
    def test_closed_and_outward(self, category: str) -> None:
        s = random_shape(category, np.random.default_rng(0))
        f = s.faces
        edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        # Closed and consistently oriented: every directed edge appears once, reversed once.
        directed = {tuple(e) for e in edges.tolist()}
        assert len(directed) == len(edges)
        assert all((b, a) in directed for a, b in directed)
        assert signed_volume(s.verts, f) > 0
        assert s.verts.dtype == np.float32 and f.dtype == np.int64

    def test_sdf_sign_matches_winding_number(self, category: str) -> None:
        rng = np.random.default_rng(1)
        s = random_shape(category, rng)
        lo, hi = s.verts.min(0) - 0.01, s.verts.max(0) + 0.01
        q = rng.uniform(lo, hi, size=(400, 3))
        d = s.sdf(q)
        far = np.abs(d) > 1e-3  # beyond the faceting error
        inside = _winding_number(s.verts.astype(np.float64), s.faces, q[far]) > 0.5
        np.testing.assert_array_equal(d[far] < 0, inside)
        assert far.mean() > 0.8

    def test_sdf_vanishes_on_the_surface(self, category: str) -> None:
        rng = np.random.default_rng(2)
        s = random_shape(category, rng)
        pts = sample_surface(s.verts, s.faces, 500, rng)
        assert np.abs(s.sdf(pts)).max() < 5e-4  # 0.5 mm: faceting of the curved surfaces

    def test_proportions_are_random_and_seeded(self, category: str) -> None:
        a = random_shape(category, np.random.default_rng(5))
        b = random_shape(category, np.random.default_rng(5))
        c = random_shape(category, np.random.default_rng(6))
        np.testing.assert_array_equal(a.verts, b.verts)
        assert a.params != c.params
        ext = np.ptp(a.verts, axis=0)
        assert 0.02 < ext.max() < 0.25  # hand-sized, metres


@pytest.mark.parametrize("category", sorted(EXACT_VOLUME))
def test_volume_matches_closed_form(category: str) -> None:
    params, volume = EXACT_VOLUME[category]
    s = make_shape(category, **params)
    assert signed_volume(s.verts, s.faces) == pytest.approx(volume(params), rel=0.02)


def test_sample_surface_is_area_weighted() -> None:
    # A 1 x 1 x 4 box: the four long faces hold 16/18 of the area.
    s = make_shape("box", sx=0.01, sy=0.01, sz=0.04)
    pts = sample_surface(s.verts, s.faces, 4000, np.random.default_rng(0))
    on_caps = np.isclose(np.abs(pts[:, 2]), 0.02, atol=1e-6).mean()
    assert on_caps == pytest.approx(2 / 18, abs=0.02)


def test_invalid_arguments() -> None:
    with pytest.raises(ValueError, match="category"):
        make_shape("teapot")
    with pytest.raises(ValueError, match="category"):
        random_shape("teapot", np.random.default_rng(0))
    with pytest.raises(ValueError, match="profile"):
        revolve(np.array([[0.1, 0.0], [0.1, 1.0], [0.0, 2.0]]))
    with pytest.raises(ValueError, match="n: expected"):
        sample_surface(np.zeros((3, 3)), np.array([[0, 1, 2]]), 10, np.random.default_rng(0))
