"""Riemannian optimisers on hyperboloid parameters (``ManifoldParameter`` on ``Lorentz``)."""

from __future__ import annotations

import pytest
import torch

import hypergeo
from hypergeo.optim import ManifoldParameter, RiemannianAdam, RiemannianSGD


def _points(L: hypergeo.Lorentz, n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    u = torch.cat([torch.zeros(n, 1), 0.5 * torch.randn(n, 3, generator=g)], -1)
    return L.expmap0(u.double())


@pytest.mark.parametrize("opt", [RiemannianAdam, RiemannianSGD])
@pytest.mark.parametrize("update", ["expmap", "retr"])
def test_lorentz_parameters_converge_on_the_hyperboloid(opt, update: str) -> None:
    L = hypergeo.Lorentz(c=0.7)
    start, target = _points(L, 6, 0), _points(L, 6, 1)
    p = ManifoldParameter(start.clone(), L)
    o = opt([p], lr=0.05, update=update)
    for _ in range(150):
        o.zero_grad()
        L.dist(p, target).square().sum().backward()
        o.step()
    assert float(L.dist(p.detach(), target).max()) < 0.05
    L.check_point(p.detach())  # still on the upper sheet, to rounding


def test_lorentz_parameter_refuses_points_off_the_hyperboloid() -> None:
    L = hypergeo.Lorentz()
    with pytest.raises(ValueError, match="data"):
        ManifoldParameter(torch.tensor([[1.0, 1.0, 0.0]]), L)  # -x0^2 + |x|^2 = 0, not -1
