"""Float32 accuracy against the 50-digit oracle on the *rounded* inputs: the criteria of issue 2
(``dist`` near the boundary, ``logmap0(expmap0(v))`` at ``|v| = 5, 8``) and the close-pair
cases the cancellation-free kernels exist for (``(-x) (+) y``, ``transp``, midpoints).

Bounds are a few times what the kernels reach here (``benchmarks/accuracy.py`` prints the
full table, ``docs/numerics.md`` explains it); the textbook formulas miss them by orders of
magnitude (geoopt 0.5.1: ``dist`` median 28 relative at 0.999, ``(-x) (+) y`` 29).
"""

from __future__ import annotations

import mp_oracle as O
import pytest
import torch
from torch import Tensor

from hypergeo import poincare as P

D = 3
N = 64


def _unit(n: int, seed: int) -> Tensor:
    v = torch.randn(n, D, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    return v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)


def _close_pairs(r: float, seed: int = 0) -> tuple[Tensor, Tensor]:
    """float32 pairs at radius ``r``, ``1e-3 (1 - r)`` apart."""
    x = r * _unit(N, seed)
    y = x + 1e-3 * (1 - r) * _unit(N, seed + 1)
    return x.float(), y.float()


def _rowwise_rel(out: Tensor, ref: Tensor) -> Tensor:
    out = out.double()
    if out.dim() == 1:
        return (out - ref).abs() / ref.abs()
    return torch.linalg.vector_norm(out - ref, dim=-1) / torch.linalg.vector_norm(ref, dim=-1)


@pytest.mark.parametrize(
    ("r", "median_bound"), [(0.5, 1e-6), (0.9, 2e-6), (0.99, 1e-5), (0.999, 1e-4)]
)
def test_dist_close_pairs(r: float, median_bound: float) -> None:
    """Issue 2: median relative error below 5e-3 at every radius up to 0.999 (here far below)."""
    x, y = _close_pairs(r)
    rel = _rowwise_rel(P.dist(x, y, c=1.0), O.evaluate(O.dist, x.double(), y.double(), c=1.0))
    assert float(rel.median()) < median_bound and float(rel.max()) < 10 * median_bound


@pytest.mark.parametrize("r", [0.5, 0.99, 0.999])
def test_dist_far_pairs(r: float) -> None:
    x, y = (r * _unit(N, 3)).float(), (r * _unit(N, 4)).float()
    rel = _rowwise_rel(P.dist(x, y, c=1.0), O.evaluate(O.dist, x.double(), y.double(), c=1.0))
    assert float(rel.max()) < 1e-5


@pytest.mark.parametrize(("norm", "bound"), [(1.0, 1e-6), (3.0, 1e-5), (5.0, 2e-3), (8.0, 0.1)])
def test_logmap0_expmap0_round_trip(norm: float, bound: float) -> None:
    """Issue 2: within 2e-3 at ``|v| = 5`` and 0.1 at ``|v| = 8`` (clipping peers lose 38%)."""
    v = (norm * _unit(N, 5)).float()
    rel = _rowwise_rel(P.logmap0(P.expmap0(v, c=1.0), c=1.0), v.double())
    assert float(rel.max()) < bound


@pytest.mark.parametrize(("r", "bound"), [(0.9, 5e-6), (0.99, 5e-5), (0.999, 5e-4)])
def test_mobius_subtraction_close_pairs(r: float, bound: float) -> None:
    """``(-x) (+) y`` for close points: the denominator no longer cancels to ``depth^2``."""
    x, y = _close_pairs(r, seed=6)
    ref = O.evaluate(O.mobius_add, -x.double(), y.double(), c=1.0)
    assert float(_rowwise_rel(P.mobius_add(-x, y, c=1.0), ref).max()) < bound


@pytest.mark.parametrize(("r", "bound"), [(0.9, 5e-6), (0.99, 5e-5), (0.999, 5e-4)])
def test_transport_between_close_points(r: float, bound: float) -> None:
    x, y = _close_pairs(r, seed=8)
    v = _unit(N, 10).float()
    ref = O.evaluate(O.transp, x.double(), y.double(), v.double(), c=1.0)
    assert float(_rowwise_rel(P.transp(x, y, v, c=1.0), ref).max()) < bound


@pytest.mark.parametrize("r", [0.9, 0.99, 0.999])
@pytest.mark.parametrize("spread", [0.0, 1e-3])
def test_midpoint_of_a_tight_cluster(r: float, spread: float) -> None:
    """Identical / close points near the boundary: the midpoint is right to a few ulps.

    (``1/2 (x) k`` through ``1 - c|k|^2`` squares the depth: 760 ulps off at 0.999.)
    """
    x = (r * _unit(N, 11)).float()
    y = (r * _unit(N, 11) + spread * (1 - r) * _unit(N, 12)).float()
    pts = torch.stack([x, y, x], dim=-2)
    w = torch.tensor([1.0, 2.0, 0.5])
    ref = torch.tensor(
        [
            [
                float(t)
                for t in O.einstein_midpoint(
                    [O.vec(p) for p in row.double()], [O.mpf(float(t)) for t in w], O.mpf(1.0)
                )
            ]
            for row in pts
        ],
        dtype=torch.float64,
    )
    out = P.einstein_midpoint(pts, w, c=1.0)
    ulps = torch.linalg.vector_norm(out.double() - ref, dim=-1) / torch.finfo(torch.float32).eps
    assert float(ulps.max()) < 16
