"""The learning-rate rule of thumb of docs/optim.md, measured: one step at the origin of the
ball (metric factor lambda_0 = 2) against the same step in flat space.

``python -m pytest tests/optim/test_lr_rule.py -q -s`` prints the measured ratios.
"""

from __future__ import annotations

import math

import pytest
import torch

import hypergeo
from hypergeo.optim import ManifoldParameter, RiemannianAdam, RiemannianSGD

F64 = torch.float64
D = 4


def _one_step(opt_cls, manifold, lr: float, grad: torch.Tensor) -> torch.Tensor:
    x = ManifoldParameter(torch.zeros(D, dtype=F64), manifold)
    opt = opt_cls([x], lr=lr)
    x.grad = grad.clone()
    opt.step()
    return x.detach()


@pytest.mark.parametrize("c", [1.0, 0.3])
def test_sgd_step_at_the_origin_is_a_quarter_in_coordinates_half_in_distance(c: float) -> None:
    g = torch.tensor([0.3, -1.2, 0.5, 2.0], dtype=F64)
    lr = 1e-4
    ball = hypergeo.PoincareBall(c)
    flat = _one_step(RiemannianSGD, hypergeo.Euclidean(), lr, g)
    curved = _one_step(RiemannianSGD, ball, lr, g)
    coord = float(curved.norm() / flat.norm())
    dist = float(ball.dist(curved, torch.zeros(D, dtype=F64)) / flat.norm())
    print(
        f"\nRiemannianSGD at the origin, c={c}: coordinate step / flat step = {coord:.6f}, "
        f"geodesic step / flat step = {dist:.6f}"
    )
    assert coord == pytest.approx(0.25, rel=1e-6)  # grad_R = g / lambda_0^2 = g / 4
    assert dist == pytest.approx(0.5, rel=1e-6)  # d = lambda_0 |dx| = 2 |dx|


@pytest.mark.parametrize("c", [1.0, 0.3])
def test_adam_first_step_is_lr_in_riemannian_length_per_point(c: float) -> None:
    g = torch.tensor([0.3, -1.2, 0.5, 2.0], dtype=F64)
    lr = 1e-3
    ball = hypergeo.PoincareBall(c)
    flat = _one_step(RiemannianAdam, hypergeo.Euclidean(), lr, g)
    curved = _one_step(RiemannianAdam, ball, lr, g)
    dist = float(ball.dist(curved, torch.zeros(D, dtype=F64)))
    print(
        f"\nRiemannianAdam first step at the origin, c={c}: geodesic length / lr = "
        f"{dist / lr:.6f}; flat Adam: |dx| / lr = {float(flat.norm()) / lr:.6f} "
        f"(sqrt(D) = {math.sqrt(D):.6f}); coordinate step ratio flat / ball = "
        f"{float(flat.norm() / curved.norm()):.6f}"
    )
    assert dist == pytest.approx(lr, rel=1e-4)  # |u|_x = lr |r|_x / (|r|_x + eps)
    assert float(flat.norm()) == pytest.approx(lr * math.sqrt(D), rel=1e-4)  # lr per coordinate
    assert float(flat.norm() / curved.norm()) == pytest.approx(2 * math.sqrt(D), rel=1e-3)
