"""``hypergeo.poincare.cdist`` and the ``cdist`` methods of the manifolds.

Against the float64 ``arcosh`` oracle (float64 inputs) and against the pairwise
:func:`hypergeo.poincare.dist` kernel (float32), in the regimes of the kNN tests; zero
diagonal with a zero gradient; gradcheck; exceptions.
"""

from __future__ import annotations

import graph_oracle as O
import pytest
import torch

from hypergeo import Euclidean, Manifold, PoincareBall
from hypergeo import poincare as P

REGIMES = {
    "random": lambda g, s, c: O.in_ball(g, s, c, 0.0, 0.95),
    "boundary": lambda g, s, c: O.in_ball(g, s, c, 0.99, 0.999),
    "clusters": lambda g, s, c: O.clusters(g, s[:-2], 6, 20, s[-1], c, offset=1e-5),
}


@pytest.mark.parametrize("regime", list(REGIMES))
@pytest.mark.parametrize("c", [0.25, 1.0, 3.0])
@pytest.mark.parametrize("dim", [3, 64])
def test_matches_oracle_and_pairwise_dist(regime: str, c: float, dim: int) -> None:
    gen = torch.Generator().manual_seed(dim)
    x = REGIMES[regime](gen, (2, 120, dim), c)
    y = REGIMES[regime](gen, (2, 120, dim), c)[:, :70]
    d64 = P.cdist(x, y, c=c)
    assert d64.shape == (2, 120, 70)
    torch.testing.assert_close(d64, O.dist_matrix(x, y, c), rtol=1e-10, atol=1e-14)
    xf, yf = x.float(), y.float()
    pair = P.dist(xf.unsqueeze(-2), yf.unsqueeze(-3), c=c)
    torch.testing.assert_close(P.cdist(xf, yf, c=c), pair, rtol=1e-5, atol=1e-9)
    torch.testing.assert_close(PoincareBall(c).cdist(xf, yf), pair, rtol=1e-5, atol=1e-9)
    flat = torch.linalg.vector_norm(xf.unsqueeze(-2) - yf.unsqueeze(-3), dim=-1)
    torch.testing.assert_close(Euclidean().cdist(xf, yf), flat, rtol=1e-5, atol=1e-9)


def test_broadcast_batch_and_tensor_curvature() -> None:
    gen = torch.Generator().manual_seed(1)
    x = O.in_ball(gen, (3, 1, 10, 4), 0.5, 0, 0.9)
    y = O.in_ball(gen, (2, 7, 4), 0.5, 0, 0.9)
    out = P.cdist(x, y, c=torch.tensor(0.5, dtype=torch.float64))
    assert out.shape == (3, 2, 10, 7)
    torch.testing.assert_close(out, O.dist_matrix(x, y, 0.5), rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("manifold", [PoincareBall(1.0), Euclidean()])
def test_zero_diagonal_with_zero_gradient(manifold: Manifold) -> None:
    gen = torch.Generator().manual_seed(2)
    x = O.in_ball(gen, (30, 3), 1.0, 0.0, 0.999).float().requires_grad_()
    d = manifold.cdist(x, x)
    assert float(d.detach().diagonal().abs().max()) < 1e-15
    d.sum().backward()
    assert bool(torch.isfinite(x.grad).all())
    # the gradient of sum_ij d_ij is that of the off-diagonal terms only
    x2 = x.detach().double().requires_grad_()
    ref = (manifold.dist(x2.unsqueeze(-2), x2.unsqueeze(-3)) * (1 - torch.eye(30))).sum()
    ref.backward()
    torch.testing.assert_close(x.grad.double(), x2.grad, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("manifold", [PoincareBall(0.8), Euclidean()])
def test_gradcheck(manifold: Manifold) -> None:
    gen = torch.Generator().manual_seed(3)
    x = O.in_ball(gen, (2, 5, 3), 0.8, 0.1, 0.9).requires_grad_()
    y = O.in_ball(gen, (2, 4, 3), 0.8, 0.1, 0.9).requires_grad_()
    assert torch.autograd.gradcheck(manifold.cdist, (x, y))


def test_gradcheck_curvature() -> None:
    gen = torch.Generator().manual_seed(4)
    x = O.in_ball(gen, (5, 3), 1.0, 0.1, 0.6)
    y = O.in_ball(gen, (4, 3), 1.0, 0.1, 0.6)
    c = torch.tensor(1.3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda cc: P.cdist(x, y, c=cc), (c,))


def test_exceptions() -> None:
    with pytest.raises(ValueError, match=r"share the last.*\(4, 2\).*\(5, 3\)"):
        P.cdist(torch.zeros(4, 2), torch.zeros(5, 3), c=1.0)
    with pytest.raises(ValueError, match=r"broadcastable batch shapes.*\(2, 4, 2\).*\(3, 5, 2\)"):
        P.cdist(torch.zeros(2, 4, 2), torch.zeros(3, 5, 2), c=1.0)
    with pytest.raises(ValueError, match=r"points axis, got \(2,\)"):
        P.cdist(torch.zeros(2), torch.zeros(5, 2), c=1.0)
    with pytest.raises(ValueError, match="c must be finite and > 0"):
        P.cdist(torch.zeros(4, 2), torch.zeros(5, 2), c=-1.0)
    with pytest.raises(ValueError, match=r"share the last"):
        Euclidean().cdist(torch.zeros(4, 2), torch.zeros(5, 3))
    assert "cdist" in P.__all__
