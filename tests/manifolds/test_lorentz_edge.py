"""Edges of the hyperboloid's domain: finite forward and backward passes at the origin, for
coincident points, for huge tangent vectors and at the largest representable radius; exact
gradients and identity Jacobians where the maps are smooth; the representable range.

Every op of ``hypergeo.lorentz`` runs in float32 and float64 with gradients taken with respect
to every input and a tensor curvature.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
import torch
from torch import Tensor

import hypergeo
from hypergeo import lorentz as L
from hypergeo.manifolds import validation as V

D = 3

#: name -> f(x, y, u, u0, a, c): x, y points, u tangent at x, u0 tangent at the origin, a an
#: ambient vector (a gradient) of a size whose projection at x is representable.
OPS: dict[str, Callable[..., Tensor]] = {
    "dist": lambda x, y, u, u0, a, c: L.dist(x, y, c=c),
    "dist0": lambda x, y, u, u0, a, c: L.dist0(x, c=c),
    "cdist": lambda x, y, u, u0, a, c: L.cdist(x, y, c=c),
    "expmap": lambda x, y, u, u0, a, c: L.expmap(x, u, c=c),
    "logmap": lambda x, y, u, u0, a, c: L.logmap(x, y, c=c),
    "expmap0": lambda x, y, u, u0, a, c: L.expmap0(u0, c=c),
    "logmap0": lambda x, y, u, u0, a, c: L.logmap0(x, c=c),
    "inner": lambda x, y, u, u0, a, c: L.inner(x, u, u, c=c),
    "norm": lambda x, y, u, u0, a, c: L.norm(x, u, c=c),
    "transp": lambda x, y, u, u0, a, c: L.transp(x, y, u, c=c),
    "transp0": lambda x, y, u, u0, a, c: L.transp0(y, u0, c=c),
    "transp0back": lambda x, y, u, u0, a, c: L.transp0back(x, u, c=c),
    "proju": lambda x, y, u, u0, a, c: L.proju(x, a, c=c),
    "egrad2rgrad": lambda x, y, u, u0, a, c: L.egrad2rgrad(x, a, c=c),
    "project": lambda x, y, u, u0, a, c: L.project(x + u, c=c),
    "centroid": lambda x, y, u, u0, a, c: L.centroid(torch.stack([x, y], -2), c=c),
    "to_ball": lambda x, y, u, u0, a, c: L.lorentz_to_poincare(x, c=c),
}


def _points(where: str, c: float, dtype: torch.dtype) -> tuple[Tensor, ...]:
    """``(x, y, u, u0, a)`` for one edge case, 4 rows each."""
    s = math.sqrt(c)
    o = L.origin(4, D + 1, c=c, dtype=dtype)
    gen = torch.Generator().manual_seed(0)
    g = torch.randn(4, D + 1, generator=gen, dtype=torch.float64)
    g[:, 0] = 0
    a = torch.randn(4, D + 1, generator=gen, dtype=torch.float64)
    if where == "origin":
        return o, o.clone(), torch.zeros_like(o), torch.zeros_like(o), a.to(dtype)
    if where == "coincident":
        x = L.random_normal(4, D + 1, c=c, std=2.0 / s, generator=gen, dtype=torch.float64)
        zero = torch.zeros_like(o)
        return x.to(dtype), x.to(dtype), zero, zero, a.to(dtype)
    if where == "huge tangents":
        x = L.random_normal(4, D + 1, c=c, generator=gen, dtype=torch.float64)
        u = L.transp0(x, 1e4 / s * g, c=c)
        return x.to(dtype), o, u.to(dtype), (1e4 / s * g).to(dtype), (1e4 * a).to(dtype)
    # the largest representable radius of the dtype, and the origin
    rmax = float(L._max_rho(torch.tensor(s, dtype=torch.float64), dtype)) * 0.999
    v = g / g.norm(dim=-1, keepdim=True) * rmax / s
    x = L.expmap0(v, c=c).to(dtype)
    # proju is linear with norm ~ cosh^2(rho): a gradient-sized vector there is ~ 1 / cosh^2
    xw = L.project(x.double(), c=c)
    C = L.dist0(xw, c=c).mul(s).cosh().unsqueeze(-1)
    u = L.logmap(xw, L.origin(4, D + 1, c=c, dtype=torch.float64), c=c)  # length rho
    return x, o, u.to(dtype), (v / 2).to(dtype), (a / C**2).to(dtype)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["f32", "f64"])
@pytest.mark.parametrize("where", ["origin", "coincident", "huge tangents", "largest radius"])
@pytest.mark.parametrize("name", list(OPS))
def test_finite_forward_and_backward(name: str, where: str, dtype: torch.dtype) -> None:
    c = 0.7
    cc = torch.tensor(c, dtype=dtype, requires_grad=True)
    leaves = [t.clone().requires_grad_() for t in _points(where, c, dtype)]
    out = OPS[name](*leaves, cc)
    assert bool(torch.isfinite(out).all()), f"{name} forward at {where}"
    grads = torch.autograd.grad(out.sum(), [*leaves, cc], allow_unused=True)
    for g in grads:
        assert g is None or bool(torch.isfinite(g).all()), f"{name} backward at {where}"


def test_distance_gradients_are_exact_at_the_origin_and_zero_for_coincident_points() -> None:
    c = 0.7
    y = L.random_normal(3, D + 1, c=c, std=2.0, dtype=torch.float64)
    x = L.origin(3, D + 1, c=c, dtype=torch.float64).requires_grad_()
    L.dist(x, y, c=c).sum().backward()
    ys = y[:, 1:]
    torch.testing.assert_close(x.grad[:, 1:], -ys / ys.norm(dim=-1, keepdim=True))
    assert float(x.grad[:, 0].abs().max()) == 0.0  # x0 is read from the spatial part
    z = y.clone().requires_grad_()
    d = L.dist(z, y, c=c)
    d.sum().backward()
    assert float(d.detach().abs().max()) == 0.0 and float(z.grad.abs().max()) == 0.0
    for dtype in (torch.float32, torch.float64):
        o = L.origin(2, D + 1, c=c, dtype=dtype)
        a, b = o.clone().requires_grad_(), o.clone().requires_grad_()
        L.dist(a, b, c=c).sum().backward()
        assert float(a.grad.abs().max()) == 0.0 and float(b.grad.abs().max()) == 0.0


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_identity_jacobians(dtype: torch.dtype) -> None:
    """``exp_o``, ``log_o`` at the origin, ``exp_x`` at ``u = 0`` and ``log_x`` at ``y = x`` have
    the identity Jacobian on the spatial coordinates (the tangent space in the spatial chart)."""
    c = torch.tensor(0.7, dtype=dtype)
    eye = torch.eye(D, dtype=dtype)
    zero = torch.zeros(D, dtype=dtype)
    pad = lambda v: torch.cat([torch.zeros(1, dtype=dtype), v])  # noqa: E731
    J = torch.autograd.functional.jacobian(lambda v: L._expmap0(pad(v), c)[1:], zero)
    torch.testing.assert_close(J, eye, rtol=0, atol=0)
    on = lambda v: L._project(pad(v), c)  # noqa: E731
    J = torch.autograd.functional.jacobian(lambda v: L._logmap0(on(v), c)[1:], zero)
    torch.testing.assert_close(J, eye, rtol=0, atol=0)
    x = L.random_normal(D + 1, c=0.7, std=2.0, dtype=torch.float64).to(dtype)
    x = L._project(x, c)
    J = torch.autograd.functional.jacobian(
        lambda us: L._expmap(x, L._tangent_at(x[1:], x[:1], us), c)[1:], zero
    )
    torch.testing.assert_close(J, eye, rtol=0, atol=0)
    J = torch.autograd.functional.jacobian(
        lambda ys: L._logmap(x, L._project(torch.cat([x[:1], ys]), c), c)[1:], x[1:]
    )
    torch.testing.assert_close(J, eye, rtol=0, atol=0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_huge_inputs_give_points_on_the_hyperboloid(dtype: torch.dtype) -> None:
    H = hypergeo.Lorentz(c=1.0)
    big = 1e30 if dtype == torch.float32 else 1e200
    u = torch.tensor(
        [[0.0, big, 0.0, 0.0], [0.0, big, -big, 3.0], [0.0, 1e4, 0.0, 0.0]], dtype=dtype
    )
    x = H.expmap0(u)
    H.check_point(x)  # finite, on the hyperboloid, in the representable range
    rmax = float(L._max_rho(torch.tensor(1.0, dtype=torch.float64), dtype))
    torch.testing.assert_close(H.dist0(x).double(), torch.full((3,), rmax, dtype=torch.float64))
    torch.testing.assert_close(x[1, 1], -x[1, 2])  # the direction survives
    H.check_point(H.project(u))
    y = H.random_normal(3, D + 1, std=3.0, dtype=dtype)
    H.check_point(H.expmap(y, H.transp0(y, u)))  # a 1e30 tangent anywhere: the largest radius


def test_the_representable_range_is_refused_beyond_and_clamped_by_project() -> None:
    H = hypergeo.Lorentz(c=1.0)
    K = V.spatial_limit(torch.float32)
    inside = L.project(torch.tensor([0.0, 0.9 * K, 0.0]), c=1.0)
    H.check_point(inside)
    beyond = torch.tensor([3 * K, 3 * K, 0.0])
    with pytest.raises(ValueError, match=r"^x lies beyond the largest hyperboloid radius"):
        H.dist0(beyond)
    clamped = H.project(beyond)
    H.check_point(clamped)
    assert math.isclose(float(clamped[1:].norm()), K, rel_tol=1e-6)
    # c < 1: the limit is on |x_1:| itself (its square overflows first), K whatever R = 1/s
    small = hypergeo.Lorentz(c=1e-6)
    small.check_point(small.project(torch.tensor([0.0, 1e20, 0.0])))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_points_below_the_norm_floor(dtype: torch.dtype) -> None:
    """``|x_1:|`` below ``sqrt(finfo.tiny)`` (1e-19 / 1e-154): the radial split is skipped, not
    taken along a clamped, non-unit direction (a hypothesis case: |log_x y|_x off by 1e-6)."""
    tiny, tol = (1e-21, 1e-6) if dtype == torch.float32 else (2e-157, 1e-13)
    x = torch.tensor([[1.0, tiny, 0.0]], dtype=torch.float64)
    y = L.expmap0(torch.tensor([[0.0, 0.02, 0.01]], dtype=torch.float64), c=1.0)
    x, y = L.project(x, c=1.0).to(dtype), y.to(dtype)
    u = L.logmap(x, y, c=1.0)
    torch.testing.assert_close(L.norm(x, u, c=1.0), L.dist(x, y, c=1.0), rtol=tol, atol=0.0)
    torch.testing.assert_close(L.expmap(x, u, c=1.0), y, rtol=tol, atol=tol)
    v = L.random_tangent(x, c=1.0, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(
        L.inner(x, v, v, c=1.0), L.norm(x, v, c=1.0) ** 2, rtol=tol, atol=0.0
    )
