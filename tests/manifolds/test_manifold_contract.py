"""The Riemannian core (:class:`hypergeo.Manifold`) holds on every manifold: one contract,
after geoopt's ``tests/test_manifold_basic.py``, run on ``PoincareBall``, ``Lorentz`` (fixed and
learnable ``c``) and ``Euclidean`` through the interface only (no model-specific code), so a new
model passes it or says where it does not.
"""

from __future__ import annotations

import pytest
import torch

import hypergeo
from hypergeo import Manifold

D = 3

MANIFOLDS = {
    "ball": lambda: hypergeo.PoincareBall(0.7),
    "ball-learnable": lambda: hypergeo.PoincareBall(0.7, learnable=True).double(),
    "lorentz": lambda: hypergeo.Lorentz(0.7),
    "lorentz-learnable": lambda: hypergeo.Lorentz(0.7, learnable=True).double(),
    "euclidean": lambda: hypergeo.Euclidean(),
}
#: Ambient size of a D-dimensional manifold's points.
AMBIENT = {"lorentz": D + 1, "lorentz-learnable": D + 1}


@pytest.fixture(params=list(MANIFOLDS))
def case(request: pytest.FixtureRequest) -> tuple[Manifold, int, torch.Generator]:
    return (
        MANIFOLDS[request.param](),
        AMBIENT.get(request.param, D),
        torch.Generator().manual_seed(0),
    )


def _close(a: torch.Tensor, b: torch.Tensor, tol: float = 1e-9) -> None:
    torch.testing.assert_close(a, b, rtol=tol, atol=tol)


def test_origin_random_points_and_tangents(case) -> None:
    M, n, gen = case
    o = M.origin(5, n, dtype=torch.float64)
    M.check_point(o)
    _close(M.dist0(o), torch.zeros(5, dtype=torch.float64))
    x = M.random_normal(5, n, std=1.5, generator=gen, dtype=torch.float64)
    M.check_point(x)
    u = M.random_tangent(x, generator=gen)
    M.check_tangent(x, u)
    _close(M.dist0(x), M.dist(o, x))
    _close(M.logmap0(x), M.logmap(o, x))
    _close(M.expmap0(M.logmap0(x)), x)


def test_exp_log_dist_and_norm(case) -> None:
    M, n, gen = case
    x = M.random_normal(4, n, generator=gen, dtype=torch.float64)
    y = M.random_normal(4, n, generator=gen, dtype=torch.float64)
    u = M.logmap(x, y)
    _close(M.norm(x, u), M.dist(x, y))
    _close(M.inner(x, u, u), M.dist(x, y) ** 2)
    _close(M.expmap(x, u), y)
    _close(M.cdist(x, y).diagonal(), M.dist(x, y))
    _close(M.dist(x, y, keepdim=True).squeeze(-1), M.dist(y, x))


def test_transports_and_moves(case) -> None:
    M, n, gen = case
    x = M.random_normal(4, n, generator=gen, dtype=torch.float64)
    y = M.random_normal(4, n, generator=gen, dtype=torch.float64)
    u, v = M.random_tangent(x, generator=gen), M.random_tangent(x, generator=gen)
    pu, pv = M.transp(x, y, u), M.transp(x, y, v)
    M.check_tangent(y, pu)
    _close(M.inner(y, pu, pv), M.inner(x, u, v))
    _close(M.transp(y, x, pu), u)  # along the same geodesic back
    w = M.transp0back(x, u)
    _close(M.transp0(x, w), u)
    o = M.origin(*x.shape, dtype=torch.float64)
    _close(M.transp(o, x, w), M.transp0(x, w))
    z, pv2 = M.expmap_transp(x, u, v)
    _close(z, M.expmap(x, u))
    _close(pv2, M.transp(x, z, v))
    r, pv3 = M.retr_transp(x, 1e-3 * u, v)
    M.check_point(r)
    # a first-order retraction: retr(x, t u) = exp_x(t u) + O(t^2)
    assert float(M.dist(r, M.expmap(x, 1e-3 * u)).detach().max()) < 1e-4
    M.check_tangent(r, pv3)


def test_projections_and_riemannian_gradient(case) -> None:
    M, n, gen = case
    x = M.random_normal(4, n, generator=gen, dtype=torch.float64)
    g = torch.randn(4, n, generator=gen, dtype=torch.float64)
    _close(M.project(x), x)
    p = M.proju(x, g)
    M.check_tangent(x, p)
    _close(M.proju(x, p), p)
    # the Riemannian gradient of F(x) = <g, x> (Euclidean) gives its directional derivatives
    G = M.egrad2rgrad(x, g)
    M.check_tangent(x, G)
    u = M.random_tangent(x, generator=gen)
    _close(M.inner(x, G, u), (g * u).sum(-1))


def test_midpoint(case) -> None:
    M, n, gen = case
    x = M.random_normal(2, 5, n, generator=gen, dtype=torch.float64)
    w = torch.rand(2, 5, generator=gen, dtype=torch.float64)
    m = M.einstein_midpoint(x, w)
    M.check_point(m)
    assert m.shape == (2, n)
    _close(M.einstein_midpoint(x[:, :1].expand(2, 4, n)), x[:, 0])
    one = torch.zeros(2, 5, dtype=torch.float64)
    one[:, 2] = 1.0
    _close(M.einstein_midpoint(x, one), x[:, 2])
    _close(M.einstein_midpoint(x.transpose(0, 1), w.T, dim=0), m)


def test_gradients_are_finite_at_the_origin_and_for_coincident_points(case) -> None:
    M, n, gen = case
    o = M.origin(3, n, dtype=torch.float64).detach().requires_grad_()
    x = M.random_normal(3, n, generator=gen, dtype=torch.float64).detach().requires_grad_()
    loss = M.dist(o, x).sum() + M.dist(x, x).sum() + M.logmap0(x).sum() + M.dist0(o).sum()
    loss.backward()
    assert bool(torch.isfinite(o.grad).all()) and bool(torch.isfinite(x.grad).all())
