"""Float32 accuracy of the hyperboloid against the 50-digit oracle on the *rounded* inputs:
regression guards of the cancellation-free kernels (``benchmarks/accuracy_lorentz.py`` prints
the full table beside the ball and geoopt; ``docs/numerics.md`` explains it).

Bounds are a few times what the kernels reach here; the textbook forms (geoopt 0.5.1) miss
them by orders of magnitude: ``dist`` of close pairs 100% relative from radius 3, ``logmap``
900x at radius 7.6, the centroid ``z / sqrt(-<z, z>)`` 0.06 geodesic at 7.6.
"""

from __future__ import annotations

import math

import mp_oracle as O
import pytest
import torch
from torch import Tensor

from hypergeo import lorentz as L

D = 3
N = 32


def _unit(n: int, seed: int) -> Tensor:
    v = torch.randn(n, D, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    return v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)


def _at(r: float, dirs: Tensor) -> Tensor:
    return torch.cat(
        [torch.full((dirs.shape[0], 1), math.cosh(r), dtype=torch.float64), math.sinh(r) * dirs], -1
    )


def _close(r: float, seed: int = 0, sep: float = 1e-3) -> tuple[Tensor, Tensor]:
    """float64 pairs at geodesic radius ``r``, ``sep`` apart (random directions)."""
    x = _at(r, _unit(N, seed))
    t = L.random_tangent(x, c=1.0, generator=torch.Generator().manual_seed(seed + 1))
    return x, L.expmap(x, t / L.norm(x, t, c=1.0, keepdim=True) * sep, c=1.0)


def _wide(x32: Tensor) -> Tensor:
    return L.project(x32.double(), c=1.0)


def _rel(out: Tensor, ref: Tensor) -> Tensor:
    out = out.double()
    if out.dim() == 1:
        return (out - ref).abs() / ref.abs()
    return torch.linalg.vector_norm(out - ref, dim=-1) / torch.linalg.vector_norm(ref, dim=-1)


@pytest.mark.parametrize(("r", "median_bound"), [(2.94, 3e-7), (7.6, 5e-6), (10.0, 5e-5)])
def test_dist_close_pairs(r: float, median_bound: float) -> None:
    """Far below the input-rounding floor (6e-5, 6e-3, 8e-2 at these radii)."""
    x, y = (t.float() for t in _close(r))
    rel = _rel(L.dist(x, y, c=1.0), O.evaluate(O.lorentz_dist, _wide(x), _wide(y), c=1.0))
    assert float(rel.median()) < median_bound and float(rel.max()) < 30 * median_bound


@pytest.mark.parametrize("r", [5.3, 10.0, 38.0])
def test_dist_far_pairs(r: float) -> None:
    """Independent directions: the output's own rounding (~eps/2) only, out to radius 38."""
    x, y = _at(r, _unit(N, 3)).float(), _at(r, _unit(N, 4)).float()
    rel = _rel(L.dist(x, y, c=1.0), O.evaluate(O.lorentz_dist, _wide(x), _wide(y), c=1.0))
    assert float(rel.max()) < 2.5e-7
    rel = _rel(
        L.cdist(x, y, c=1.0).diagonal(), O.evaluate(O.lorentz_dist, _wide(x), _wide(y), c=1.0)
    )
    assert float(rel.max()) < 2.5e-7


@pytest.mark.parametrize("length", [10.0, 20.0, 38.0])
def test_logmap0_expmap0_round_trip(length: float) -> None:
    """Where the ball's round trip has lost 4.6e-5, 0.17 and 0.56 (its float32 range ends)."""
    u = torch.cat([torch.zeros(N, 1, dtype=torch.float64), length * _unit(N, 5)], -1).float()
    back = L.logmap0(L.expmap0(u, c=1.0), c=1.0)
    assert float(_rel(back, u.double()).max()) < 3e-7


def test_logmap_and_transp_close_pairs() -> None:
    x, y = (t.float() for t in _close(7.6, seed=6))
    xw, yw = _wide(x), _wide(y)
    rel = _rel(L.logmap(x, y, c=1.0)[:, 1:], O.evaluate(O.lorentz_logmap, xw, yw, c=1.0)[:, 1:])
    assert float(rel.max()) < 1e-6  # geoopt: 9e2 median
    v = L.random_tangent(xw, c=1.0, generator=torch.Generator().manual_seed(7)).float()
    ref = O.evaluate(O.lorentz_transp, xw, yw, v.double(), c=1.0)
    rel = _rel(L.transp(x, y, v, c=1.0)[:, 1:], ref[:, 1:])
    assert float(rel.median()) < 2e-7 and float(rel.max()) < 3e-5  # floor 1.6e-5 median


@pytest.mark.parametrize(("r", "bound"), [(5.3, 2e-5), (7.6, 1e-4)])
def test_centroid_of_a_tight_cluster(r: float, bound: float) -> None:
    """8 points within 1e-3: the centroid to about its own float32 rounding (the textbook
    ``z / sqrt(-<z, z>_L)`` misses by 8e-6 and 0.06)."""
    for seed in range(3):
        x = _at(r, _unit(1, seed)).expand(8, -1)
        t = L.random_tangent(x, c=1.0, generator=torch.Generator().manual_seed(seed))
        cl = L.expmap(x, t * 5e-4, c=1.0).float()
        ref = O.lorentz_centroid([O.vec(p) for p in _wide(cl)], [O.mpf(1)] * 8, O.mpf(1))
        m = O.vec(_wide(L.centroid(cl, c=1.0)))
        assert float(O.mpmath.acosh(max(-O.minkowski(ref, m), O.mpf(1)))) < bound
