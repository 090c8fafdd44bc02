"""Finite forward and backward passes at the edges of the domain, identity Jacobians at 0.

Every op of ``hypergeo.poincare`` is run at the origin, exactly on the boundary, with
``1e4``-sized tangent vectors, and on coincident points, in float32 and float64, with
gradients taken with respect to every input and a tensor curvature.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
import torch
from torch import Tensor

from hypergeo import poincare as P

D = 3

#: name -> f(x, y, u, M, c) using every relevant input.
OPS: dict[str, Callable[..., Tensor]] = {
    "mobius_add": lambda x, y, u, M, c: P.mobius_add(x, y, c=c),
    "mobius_scalar_mul": lambda x, y, u, M, c: P.mobius_scalar_mul(0.7, x, c=c),
    "mobius_matvec": lambda x, y, u, M, c: P.mobius_matvec(M, x, c=c),
    "expmap": lambda x, y, u, M, c: P.expmap(x, u, c=c),
    "logmap": lambda x, y, u, M, c: P.logmap(x, y, c=c),
    "expmap0": lambda x, y, u, M, c: P.expmap0(u, c=c),
    "logmap0": lambda x, y, u, M, c: P.logmap0(x, c=c),
    "dist": lambda x, y, u, M, c: P.dist(x, y, c=c),
    "project": lambda x, y, u, M, c: P.project(x + u, c=c),
    "lambda_x": lambda x, y, u, M, c: P.lambda_x(x, c=c),
    "inner": lambda x, y, u, M, c: P.inner(x, u, u, c=c),
    "norm": lambda x, y, u, M, c: P.norm(x, u, c=c),
    "gyration": lambda x, y, u, M, c: P.gyration(x, y, u, c=c),
    "transp": lambda x, y, u, M, c: P.transp(x, y, u, c=c),
    "transp0": lambda x, y, u, M, c: P.transp0(y, u, c=c),
    "egrad2rgrad": lambda x, y, u, M, c: P.egrad2rgrad(x, u, c=c),
    "einstein_midpoint": lambda x, y, u, M, c: P.einstein_midpoint(torch.stack([x, y], -2), c=c),
    "poincare_to_klein": lambda x, y, u, M, c: P.poincare_to_klein(x, c=c),
    "klein_to_poincare": lambda x, y, u, M, c: P.klein_to_poincare(x, c=c),
}


def _unit(dtype: torch.dtype, seed: int = 0) -> Tensor:
    v = torch.randn(4, D, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    return (v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)).to(dtype)


def _edge_inputs(where: str, c: float, dtype: torch.dtype) -> tuple[Tensor, Tensor, Tensor]:
    """``(x, y, u)`` for one edge case; rows mix exact and rounded boundary points."""
    radius = 1.0 / math.sqrt(c)
    zero = torch.zeros(4, D, dtype=dtype)
    e1 = torch.zeros(4, D, dtype=dtype)
    e1[:, 0] = radius
    if where == "origin":
        return zero, zero.clone(), zero.clone()
    if where == "boundary":
        # Exactly |x| = R along an axis, and R times rounded unit vectors (on it to rounding).
        x = torch.cat([e1[:2], radius * _unit(dtype)[:2]])
        y = torch.cat([-e1[:1], radius * _unit(dtype, 1)[:3]])
        return x, y, radius * _unit(dtype, 2)
    if where == "huge_tangent":
        return 0.5 * radius * _unit(dtype), 0.3 * radius * _unit(dtype, 1), 1e4 * _unit(dtype, 2)
    if where == "coincident":
        x = torch.cat([zero[:1], 0.5 * e1[:1], radius * _unit(dtype)[:2]])
        x[1:3] = radius * (1 - 1e-3) * _unit(dtype, 3)[1:3]
        return x, x.clone(), 0.1 * radius * _unit(dtype, 2)
    raise AssertionError(where)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["f32", "f64"])
@pytest.mark.parametrize("c", [1.0, 4.0, 1e-3])
@pytest.mark.parametrize("where", ["origin", "boundary", "huge_tangent", "coincident"])
@pytest.mark.parametrize("op", sorted(OPS))
def test_finite_forward_and_backward(op: str, where: str, c: float, dtype: torch.dtype) -> None:
    x, y, u = (t.requires_grad_() for t in _edge_inputs(where, c, dtype))
    M = torch.randn(2, D, generator=torch.Generator().manual_seed(4), dtype=dtype)
    M.requires_grad_()
    ct = torch.tensor(c, dtype=dtype, requires_grad=True)
    out = OPS[op](x, y, u, M, ct)
    assert bool(torch.isfinite(out).all()), f"{op} forward at {where}: {out}"
    out.sum().backward()
    for name, t in (("x", x), ("y", y), ("u", u), ("M", M), ("c", ct)):
        if t.grad is not None:
            assert bool(torch.isfinite(t.grad).all()), f"{op} d/d{name} at {where}: {t.grad}"


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["f32", "f64"])
@pytest.mark.parametrize("c", [1e-6, 1.0, 1e2])
def test_dist_of_a_point_to_itself(c: float, dtype: torch.dtype) -> None:
    """``d(x, x) = 0`` exactly, with finite gradients, up to the boundary."""
    radius = 1.0 / math.sqrt(c)
    fr = torch.tensor([0.0, 1e-6, 0.5, 0.999, 1.0], dtype=dtype)[:, None]
    x = (radius * fr * _unit(dtype).repeat(2, 1)[:5]).requires_grad_()
    ct = torch.tensor(c, dtype=dtype, requires_grad=True)
    d = P.dist(x, x, c=ct)
    assert bool((d == 0).all()), d
    d.sum().backward()
    assert bool(torch.isfinite(x.grad).all() and torch.isfinite(ct.grad).all())


def _jacobian(f: Callable[[Tensor], Tensor], at: Tensor) -> Tensor:
    return torch.autograd.functional.jacobian(f, at)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["f32", "f64"])
@pytest.mark.parametrize("c", [1e-6, 1.0, 1e2])
def test_identity_jacobians_at_the_origin(c: float, dtype: torch.dtype) -> None:
    """``d exp_0 / du`` at 0, ``d log_0 / dy`` at 0: the identity (geoopt's is zero there)."""
    eye = torch.eye(D, dtype=dtype)
    zero = torch.zeros(D, dtype=dtype)
    torch.testing.assert_close(_jacobian(lambda u: P.expmap0(u, c=c), zero), eye)
    torch.testing.assert_close(_jacobian(lambda y: P.logmap0(y, c=c), zero), eye)


@pytest.mark.parametrize("c", [1e-3, 1.0, 30.0])
def test_identity_jacobians_at_the_base_point(c: float) -> None:
    """``d exp_x / du`` at ``u = 0`` and ``d log_x / dy`` at ``y = x`` are the identity."""
    eye = torch.eye(D, dtype=torch.float64)
    for frac in (0.0, 0.5, 0.99):
        x = frac / math.sqrt(c) * _unit(torch.float64)[0]
        torch.testing.assert_close(_jacobian(lambda u, x=x: P.expmap(x, u, c=c), 0 * x), eye)
        torch.testing.assert_close(_jacobian(lambda y, x=x: P.logmap(x, y, c=c), x.clone()), eye)


def test_huge_tangent_vectors_land_inside() -> None:
    """``exp_0`` and ``exp_x`` of ``|u| = 1e4`` stay on the open ball, in the right direction."""
    for dtype in (torch.float32, torch.float64):
        u = 1e4 * _unit(dtype, 5)
        for out in (P.expmap0(u, c=1.0), P.expmap(0.3 * _unit(dtype), u, c=1.0)):
            r = torch.linalg.vector_norm(out, dim=-1)
            assert bool((r <= 1).all() and (r > 1 - 1e-3).all())
        cos = torch.nn.functional.cosine_similarity(P.expmap0(u, c=1.0), u, dim=-1)
        torch.testing.assert_close(cos, torch.ones_like(cos))


def test_midpoint_with_all_zero_weights_is_finite() -> None:
    x = (0.5 * _unit(torch.float32)).reshape(2, 2, D).requires_grad_()
    w = torch.zeros(2, 2, requires_grad=True)
    m = P.einstein_midpoint(x, w, c=1.0)
    assert bool((m == 0).all())
    m.sum().backward()
    assert bool(torch.isfinite(x.grad).all() and torch.isfinite(w.grad).all())
