r"""Functional operations on the hyperboloid (Lorentz) model (``hypergeo.lorentz``).

Curvature convention: ``c > 0`` names the hyperboloid of sectional curvature ``-c``,

    ``H_c^D = {x in R^{D+1} : <x, x>_L = -1/c, x0 > 0}``,  ``<u, v>_L = -u0 v0 + <u_1:, v_1:>``,

with the **time coordinate first**, as geoopt and HGCN. (geoopt's ``Lorentz(k)`` is the
hyperboloid ``<x, x>_L = -k``, i.e. ``k = 1/c``.) Every public function takes ``c``
keyword-only, as a positive float or a tensor broadcastable to ``(..., 1)``. Points and tangent
vectors are ``(..., D+1)``, the manifold axis last; leading axes broadcast.

Notation: ``s = sqrt(c)``, ``R = 1/s``; for a point, ``x_s = x_1:`` (the spatial part),
``n_x = |x_s|``, ``S_x = s n_x = sinh(s d(o, x))``, ``C_x = sqrt(1 + S_x^2) = s x0``; the
origin is ``o = (R, 0, ..., 0)``.

**A point is read from its spatial part.** ``x0 = sqrt(1/c + |x_s|^2)`` is determined by
``x_s``; every op recomputes it (the given ``x0`` is only checked, to rounding, by the value
checks), and every point it returns has ``x0`` computed that way. Tangent vectors likewise:
``u`` is tangent at ``x`` iff ``u0 = <x_s, u_s> / x0``, and ops read ``u_s`` only. This removes
the ``cosh^2`` amplification of the rounding of ``x0`` from every Minkowski product of points
far from the origin (see ``docs/numerics.md``).

Numerics: distances come from ``sinh^2(s d / 2) = sinh^2(s (r_x - r_y) / 2) + S_x S_y
sin^2(theta / 2)`` (``r`` the distances to the origin, ``theta`` the angle between ``x_s`` and
``y_s``: the hyperbolic law of cosines written as a sum of non-negative terms), evaluated from
``<x_s - y_s, x_s + y_s> = n_x^2 - n_y^2`` and ``sqrt(n_y/n_x) x_s - sqrt(n_x/n_y) y_s``, so
close pairs have no ``arcosh(1 + tiny)`` cancellation and far pairs no ``-x0 y0 + <x_s, y_s>``
cancellation; ``logmap`` and ``transp`` reuse the same half-chord ``m = sinh(s d / 2)``; the
centroid is the Lorentzian centroid evaluated as a sum of non-negative terms. Radii are
clamped to the representable range ``max(1, s)|x_s| <= sqrt(finfo.max) / 512`` (``s d(o, x)``
up to 38.8 in float32, 348 in float64), so huge tangent vectors give finite points; every op
is finite, forward and backward, for any points in that range (no intermediate of size
``cosh^3(r)`` is formed, in the forward pass or in autograd's backward).

Each public function validates ``c``, the shapes and (when value checks are on) the values,
then calls a private kernel; :class:`~hypergeo.Lorentz` calls the kernels with its own
curvature.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from .. import validation as V
from ..ball import math as P
from ..curvature import Curvature, check_curvature
from ..numerics import BLOCK_ELEMS as _BLOCK_ELEMS
from ..numerics import full_precision_matmul as _full_precision_matmul
from ..numerics import gram_error as _gram_error
from ..numerics import norm as _norm
from ..numerics import safe_norm as _safe_norm
from ..numerics import tiny as _tiny
from ..signature import POINT, POINTS, VECTOR, Model, check_midpoint, functional, tangent

__all__ = [
    "HYPERBOLOID",
    "cdist",
    "centroid",
    "dist",
    "dist0",
    "egrad2rgrad",
    "expmap",
    "expmap0",
    "inner",
    "logmap",
    "logmap0",
    "lorentz_to_poincare",
    "minkowski_inner",
    "norm",
    "origin",
    "poincare_to_lorentz",
    "project",
    "proju",
    "random_normal",
    "random_tangent",
    "transp",
    "transp0",
    "transp0back",
]


# --------------------------------------------------------------------------------------------
# the model's checks (declared once: hypergeo.manifolds.signature)
# --------------------------------------------------------------------------------------------


class HyperboloidModel(Model):
    """The checks of the hyperboloid: points ``(..., D+1)``, ``D >= 1``, finite, on the upper
    sheet to rounding and in the representable range
    (:func:`hypergeo.manifolds.validation.check_hyperboloid`); tangent vectors ``u`` at ``x``
    with ``<x, u>_L = 0`` to rounding (:func:`~hypergeo.manifolds.validation.
    check_tangent_lorentz`)."""

    space = "the hyperboloid"
    min_size = 2

    def point(self, t: Tensor, name: str, c: Tensor | None) -> None:
        assert c is not None
        V.check_hyperboloid(t, c.detach().sqrt(), name, force=True)

    def vector(self, t: Tensor, name: str) -> None:
        V.check_finite(t, name, "ambient vectors", force=True)

    def tangent(self, x: Tensor | None, u: Tensor, name: str, at: str, c: Tensor | None) -> None:
        assert c is not None
        c = c.detach()
        if x is None:
            x, at = _origin_like(u, c.to(u.dtype).rsqrt()), "the origin"
        V.check_tangent_lorentz(x, u, c.sqrt(), name, at, force=True)


#: The hyperboloid's checks, used by these functions and by :class:`~hypergeo.Lorentz`.
HYPERBOLOID = HyperboloidModel()
_op = functional(HYPERBOLOID)


def _c(c: Curvature, like: Tensor) -> Tensor:
    """Validate ``c`` and return it as a tensor of ``like``'s dtype and device."""
    check_curvature(c, space="the hyperboloid")
    return torch.as_tensor(c, dtype=like.dtype, device=like.device)


# --------------------------------------------------------------------------------------------
# elementary pieces
# --------------------------------------------------------------------------------------------


def _vn(x: Tensor) -> Tensor:
    """``|x|`` over the last axis, keepdim, unclamped (zero subgradient at 0)."""
    return torch.linalg.vector_norm(x, dim=-1, keepdim=True)


def _dot(x: Tensor, y: Tensor) -> Tensor:
    return (x * y).sum(dim=-1, keepdim=True)


def _cosh_r(n: Tensor, s: Tensor) -> Tensor:
    """``C = sqrt(1 + (s n)^2) = s x0`` for a spatial norm ``n`` (keepdim)."""
    sn = s * n
    return torch.sqrt(1.0 + sn * sn)


def _limit(R: Tensor, dtype: torch.dtype) -> Tensor:
    """Largest spatial norm ``|x_s|`` of a representable point: ``K min(1, R)``."""
    return V.spatial_limit(dtype) * R.clamp(max=1.0)


def _max_rho(s: Tensor, dtype: torch.dtype) -> Tensor:
    """Largest ``s d(o, x)`` of a representable point: ``asinh(K min(1, s))``."""
    return torch.asinh(V.spatial_limit(dtype) * s.clamp(max=1.0))


def _with_time(xs: Tensor, R: Tensor) -> Tensor:
    """The point with spatial part ``xs`` (clamped to the representable range) and
    ``x0 = sqrt(R^2 + |xs|^2)``; ``(..., D) -> (..., D+1)``."""
    n = _safe_norm(xs)
    lim = _limit(R, xs.dtype)
    # lim / max(n, lim) is exactly 1 inside, with a zero gradient (as poincare._project)
    scale = lim / n.clamp_min(lim)
    xs = xs * scale
    return torch.cat([torch.hypot(R.expand_as(n), n * scale), xs], dim=-1)


def _clamp_backward(g: Tensor, xs: Tensor, n: Tensor, f: Tensor, lim: Tensor) -> Tensor:
    """The gradient through :func:`_with_time`'s clamp ``x_s f``, ``f = lim / max(|x_s|, lim)``
    (``n = |x_s|``): ``f g``, minus ``f <g, x_s> x_s / |x_s|^2`` where the clamp acts (the
    radial part is then constant)."""
    gx = torch.linalg.vecdot(g, xs).unsqueeze(-1)
    k = torch.where(n > lim, -f * gx / n / n, 0.0)
    return torch.addcmul(f * g, k, xs)


def _step_radius(dtype: torch.dtype) -> float:
    """``sinh(s r)`` at the optimisers' largest radius: ``1 / (4 eps)`` of ``dtype``.

    Beyond ``r``, a tangent vector's radial spatial coordinate (``cosh(s r)`` times its
    Riemannian one) rounds away more than a quarter of its perpendicular part, so Riemannian
    gradients, their norms and the transported moments are dominated by rounding. The same
    radius as the ball's largest point in its optimiser step, ``s|p| = 1 - 4 eps``: geodesic
    radius ``s r = 15.25`` in float32, ``35.35`` in float64 (the ops' range ends at 38.8 /
    348).
    """
    return 0.25 / torch.finfo(dtype).eps


def _step_bound(y: Tensor, c: Tensor) -> Tensor:
    """``y`` with ``sinh(s d(o, y)) <= _step_radius(dtype)``: spatial parts beyond it scaled
    down along their direction, ``x0`` recomputed; rows inside come back exactly."""
    ys = y[..., 1:]
    s = c.sqrt()
    lim = torch.minimum(_step_radius(y.dtype) / s, _limit(c.rsqrt(), y.dtype))
    n = _safe_norm(ys)
    return _with_time(ys * (lim / n.clamp_min(lim)), c.rsqrt())


def _tangent_at(xs: Tensor, x0: Tensor, us: Tensor) -> Tensor:
    """The tangent vector at ``(x0, xs)`` with spatial part ``us``: ``u0 = <xs / x0, us>``
    (``|xs / x0| < 1``: no overflow for large tangents at the largest radii)."""
    return torch.cat([_dot(xs / x0, us), us], dim=-1)


def _origin_like(u: Tensor, R: Tensor) -> Tensor:
    o = torch.zeros_like(u)
    o[..., :1] = R
    return o


class _Pair(NamedTuple):
    """Shared pieces of a pair of points (keepdim ``(..., 1)`` each)."""

    m: Tensor  # sinh(s d / 2), the half-chord: |x - y|_L = 2 R m
    nx: Tensor
    ny: Tensor
    Cx: Tensor  # s x0
    Cy: Tensor  # s y0
    dd: Tensor  # <x_s - y_s, x_s + y_s> = n_x^2 - n_y^2


def _pair(xs: Tensor, ys: Tensor, s: Tensor) -> _Pair:
    r"""``m = sinh(s d(x, y) / 2)`` without cancellation, from the spatial parts.

    ``m^2 = sinh^2(a / 2) + S_x S_y sin^2(theta / 2)`` with ``sinh(a) = sinh(s (r_x - r_y))
    = s (n_x^2 - n_y^2) / (n_x C_y + n_y C_x)`` and ``S_x S_y sin^2(theta/2) = (s^2/4)
    |sqrt(n_y/n_x) x_s - sqrt(n_x/n_y) y_s|^2``: two non-negative terms. ``m`` is the norm of
    ``(sinh(a/2), (s/2) |w|)``, so ``m = 0`` (coincident points) has a zero gradient, and with
    the norms floored at ``sqrt(finfo.tiny)`` the gradient at the origin is the exact one.
    Eight passes over the ``(..., D)`` data (two norms, the difference, two fused dot
    products, ``w`` in two ``addcmul``, its norm).
    """
    f = _tiny(xs.dtype)
    nx, ny = _vn(xs), _vn(ys)
    Cx, Cy = _cosh_r(nx, s), _cosh_r(ny, s)
    delta = xs - ys  # exact for close points (Sterbenz)
    # n_x^2 - n_y^2 = <delta, x_s + y_s> = |delta|^2 + 2 <delta, y_s>: no cancellation
    dd = (torch.linalg.vecdot(delta, delta) + 2.0 * torch.linalg.vecdot(delta, ys)).unsqueeze(-1)
    sh = s * dd / (nx * Cy + ny * Cx).clamp_min(f)  # sinh(s (r_x - r_y))
    t1 = sh / torch.sqrt(2.0 * (1.0 + torch.sqrt(1.0 + sh * sh)))  # sinh(s (r_x - r_y) / 2)
    # w = sqrt(n_y/n_x) x_s - sqrt(n_x/n_y) y_s. For radii within 3x of each other it is
    # evaluated as delta + (sqrt(n_y/n_x) - 1) x_s + (1 - sqrt(n_x/n_y)) y_s with the small
    # coefficients from n_y - n_x = -dd / (n_x + n_y): its rounding is then far below that of
    # x_s itself for close points. Otherwise (and at the origin) the plain coefficients, whose
    # product with the floored norms gives the exact gradient at the origin.
    rx, ry = nx.clamp_min(f).sqrt(), ny.clamp_min(f).sqrt()
    near = (ny - nx).abs() <= 0.5 * (nx + ny)
    dn = -dd / (nx + ny).clamp_min(f)  # n_y - n_x
    rs = rx + ry
    ax = torch.where(near, dn / (rx * rs), ry / rx)
    by = torch.where(near, dn / (ry * rs), -rx / ry)
    w = torch.addcmul(torch.addcmul(near.to(xs.dtype) * delta, ax, xs), by, ys)
    half = (s / 2) * _vn(w)
    t1, half = torch.broadcast_tensors(t1, half)
    m = torch.linalg.vector_norm(torch.cat([t1, half], dim=-1), dim=-1, keepdim=True)
    return _Pair(m, nx, ny, Cx, Cy, dd)


# --------------------------------------------------------------------------------------------
# kernels: ``c`` is a tensor of the inputs' dtype, already validated
# --------------------------------------------------------------------------------------------


def _minkowski_inner(u: Tensor, v: Tensor, keepdim: bool = False) -> Tensor:
    out = _dot(u[..., 1:], v[..., 1:]) - u[..., :1] * v[..., :1]
    return out if keepdim else out.squeeze(-1)


def _project(x: Tensor, c: Tensor) -> Tensor:
    return _with_time(x[..., 1:], c.rsqrt())


def _proju(x: Tensor, v: Tensor, c: Tensor) -> Tensor:
    # v + c <x, v>_L x with <x, v>_L = -x0 (v0 - <x_s / x0, v_s>): the residual of v's time
    # coordinate, exactly 0 for a vector this module made tangent (proju is idempotent)
    xs, vs = x[..., 1:], v[..., 1:]
    x0 = c.rsqrt() * _cosh_r(_vn(xs), c.sqrt())
    xn = xs / x0
    us = vs - (c * x0 * (v[..., :1] - _dot(xn, vs))) * xs
    return torch.cat([_dot(xn, us), us], dim=-1)


def _egrad2rgrad(x: Tensor, g: Tensor, c: Tensor) -> Tensor:
    # proju(x, J g), J = diag(-1, 1, ..., 1): the Minkowski gradient projected onto T_x
    xs, gs = x[..., 1:], g[..., 1:]
    x0 = c.rsqrt() * _cosh_r(_vn(xs), c.sqrt())
    xn = xs / x0
    us = gs + (c * x0 * (g[..., :1] + _dot(xn, gs))) * xs  # c <x, J g>_L x_s
    return torch.cat([_dot(xn, us), us], dim=-1)


class _RadialSplit(torch.autograd.Function):
    """``(a, u_perp)``: ``a = <u_s, xhat>``, ``u_perp = u_s - a xhat``, ``xhat = x_s / n_x``, with
    a backward written in bounded factors.

    Autograd of the plain expression sends ``a`` times the adjoint of ``u_perp`` to ``xhat``:
    for a long tangent at a far point (``a ~ |u| cosh(r)``, an adjoint ``~ e^|u|``) that is
    ``e^(3 r)``, past the range where the gradient with respect to ``x_s`` itself (``xhat``'s
    Jacobian is ``1 / n_x``) is ``e^(2 r)``. The backward applies ``1 / n_x`` first:
    ``adj_xs = ((adj_a - q) u_perp / n_x - (a / n_x)(adj_p - q xhat))``, ``q = <adj_p, xhat>``,
    ``adj_us = adj_p - q xhat + adj_a xhat``. Below the norm floor ``xhat = 0`` (the split is
    moot where ``C_x = 1``; a clamped, non-unit direction would skew ``|u|_x``) and ``x_s`` gets
    no gradient through it. The backward is made of differentiable ops (double backward works).
    """

    @staticmethod
    def forward(xs: Tensor, us: Tensor, nx: Tensor) -> tuple[Tensor, Tensor]:
        # a division, not a product with 1 / n_x: x_s along an axis gives xhat exactly
        xhat = xs / torch.where(nx >= _tiny(xs.dtype), nx, torch.full_like(nx, math.inf))
        a = _dot(us, xhat)
        return a, us - a * xhat

    @staticmethod
    def setup_context(ctx: torch.autograd.function.FunctionCtx, inputs: tuple, output: tuple):
        xs, us, nx = inputs
        a, perp = output
        ctx.save_for_backward(xs, us, nx, a, perp)

    @staticmethod
    def backward(ctx: torch.autograd.function.FunctionCtx, adj_a: Tensor, adj_p: Tensor):
        xs, us, nx, a, perp = ctx.saved_tensors
        nf = torch.where(nx >= _tiny(xs.dtype), nx, torch.full_like(nx, math.inf))
        xhat = xs / nf
        q = _dot(adj_p, xhat)
        adj_pp = adj_p - q * xhat  # the adjoint's part orthogonal to xhat
        adj_us = adj_pp + adj_a * xhat
        adj_xs = ((adj_a - q) / nf) * perp - (a / nf) * adj_pp
        # nx only selects the floor: its value enters through x_s
        return adj_xs.sum_to_size(xs.shape), adj_us.sum_to_size(us.shape), None


def _radial(
    xs: Tensor, us: Tensor, s: Tensor, nx: Tensor | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """``(a, u_perp, C_x)``: the radial coordinate ``a = <u_s, x_s/n_x>`` and the rest of a
    tangent vector; ``|u|_x^2 = |u_perp|^2 + a^2 / C_x^2`` without cancellation (``nx``:
    ``|x_s|`` if the caller has it)."""
    nx = _vn(xs) if nx is None else nx
    a, perp = _RadialSplit.apply(xs, us, nx.detach())
    return a, perp, _cosh_r(nx, s)


def _tangent_norm(x: Tensor, u: Tensor, c: Tensor, keepdim: bool = False) -> Tensor:
    a, perp, C = _radial(x[..., 1:], u[..., 1:], c.sqrt())
    a = a.expand(*perp.shape[:-1], 1)
    out = _vn(torch.cat([perp, a / C], dim=-1))
    return out if keepdim else out.squeeze(-1)


def _inner(x: Tensor, u: Tensor, v: Tensor, c: Tensor, keepdim: bool = False) -> Tensor:
    xs = x[..., 1:]
    s = c.sqrt()
    au, pu, C = _radial(xs, u[..., 1:], s)
    av, pv, _ = _radial(xs, v[..., 1:], s)
    out = _dot(pu, pv) + (au / C) * (av / C)
    return out if keepdim else out.squeeze(-1)


def _expmap0(u: Tensor, c: Tensor) -> Tensor:
    us = u[..., 1:]
    s = c.sqrt()
    rho = s * _safe_norm(us).clamp_min(_tiny(u.dtype))  # sinh(rho) / rho = 1 at 0
    rc = torch.minimum(rho, _max_rho(s, u.dtype))
    xs = (torch.sinh(rc) / rho) * us
    return torch.cat([torch.cosh(rc) / s, xs], dim=-1)


def _logmap0(y: Tensor, c: Tensor) -> Tensor:
    ys = y[..., 1:]
    S = c.sqrt() * _norm(ys)
    return torch.cat([torch.zeros_like(y[..., :1]), (torch.asinh(S) / S) * ys], dim=-1)


def _dist0(x: Tensor, c: Tensor, keepdim: bool = False) -> Tensor:
    s = c.sqrt()
    d = torch.asinh(s * _vn(x[..., 1:])) / s
    return d if keepdim else d.squeeze(-1)


def _dist(x: Tensor, y: Tensor, c: Tensor, keepdim: bool = False) -> Tensor:
    s = c.sqrt()
    d = 2.0 / s * torch.asinh(_pair(x[..., 1:], y[..., 1:], s).m)
    return d if keepdim else d.squeeze(-1)


def _expmap(x: Tensor, u: Tensor, c: Tensor) -> Tensor:
    xs, us = x[..., 1:], u[..., 1:]
    s = c.sqrt()
    nx = _vn(xs)
    a, perp, C = _radial(xs, us, s, nx)
    a = a.expand(*perp.shape[:-1], 1)
    pn = _safe_norm(perp)
    un = _safe_norm(torch.cat([pn, a / C], dim=-1)).clamp_min(_tiny(x.dtype))
    rho = s * un
    # Outward (a >= 0): y_s = cosh(rc) x_s + sinh(rc) / rho u_s, the radial terms add, and the
    # length is clamped to the representable range (the result is clamped to it anyway).
    rc = torch.minimum(rho, _max_rho(s, x.dtype))
    # Inward (a < 0) those radial terms cancel, from size e^(r + rho) to sinh(r_y) (overflowing
    # from r + rho ~ 89 in float32, 710 in float64, for valid points), and a length up to
    # r + max_rho still ends in the range: the radial coordinate of y_s is s^-1 sinh(rho) times
    # (the law of cosines in the triangle o, x, y) A = sinh(r - rho) + sinh(rho) C_x (1 + cos
    # phi), cos phi = a / (C_x |u|_x), 1 + cos phi = (|u_perp| / |u|_x)^2 / (1 + |cos phi|):
    # terms of at most twice the result; its perpendicular part is sinh(rho) / rho u_perp.
    # Both are formed as e^rho times A e^-rho and sinh(rho) e^-rho (bounded), with e^rho
    # capped where |y_s| would pass the range: y_s = F (A e^-rho / S_x x_s + ... u_perp).
    # Within sinh(s r) = 1 of the origin the textbook terms cancel at most 6x (no overflow:
    # |y_s| is about their size), and the split's 1 / n_x would meet e^rho in the backward.
    S = (s * nx).expand_as(a)
    inward = (a < 0) & (S > 1.0)
    S1 = torch.where(inward, S, torch.ones_like(S))  # 1 keeps the unused branch finite
    r = torch.asinh(S1)
    pu = pn / un
    she = -0.5 * torch.expm1(-2.0 * rho)  # sinh(rho) e^-rho
    Ae = 0.5 * torch.exp(-r) * torch.expm1(2.0 * (r - rho))  # sinh(r - rho) e^-rho
    # grouped so that no factor of size C_x meets one of size e^rho, in the backward too
    Ae = Ae + she * ((C * pu) * (pu / (1.0 + a.abs() / (C * un))))
    size = _vn(torch.cat([Ae, she * pu], dim=-1)).clamp_min(torch.finfo(x.dtype).tiny)
    cap = torch.log(_limit(c.rsqrt(), x.dtype) * s) - torch.log(size)  # size: s |y_s| e^-rho
    F = torch.exp(torch.minimum(rho, cap))
    zero = torch.zeros_like(rho)
    alpha = torch.where(inward, F * Ae / S1, torch.cosh(rc))
    ys = torch.addcmul(alpha * xs, torch.where(inward, zero, torch.sinh(rc) / rho), us)
    ys = torch.addcmul(ys, torch.where(inward, F * she / rho, zero), perp)
    return _with_time(ys, c.rsqrt())


def _logmap(x: Tensor, y: Tensor, c: Tensor) -> Tensor:
    # log_x(y) = s d / sinh(s d) (y - cosh(s d) x) with y - cosh(s d) x = (y - x) - 2 m^2 x
    # and s d / sinh(s d) = asinh(m) / (m sqrt(1 + m^2)), m = sinh(s d / 2): no cancellation
    # for close points, and the identity Jacobian (on T_x) at y = x.
    xs, ys = x[..., 1:], y[..., 1:]
    s = c.sqrt()
    pr = _pair(xs, ys, s)
    # The coefficient of x_s, 2 m^2 s d / sinh(s d) = 2 asinh(m) m / sqrt(1 + m^2), is formed
    # without m^2 (whose product with x_s overflows for far pairs: from r ~ 30 in float32), and
    # from factors of size ~1 and ~d, so that the backward forms no product of m with x_s either.
    m = pr.m
    mf = m.clamp_min(_tiny(x.dtype))
    hyp = torch.hypot(torch.ones_like(m), m)
    ash = torch.asinh(mf)
    us = torch.addcmul((ash / (mf * hyp)) * (ys - xs), -2.0 * ash * (m / hyp), xs)
    return _tangent_at(xs, pr.Cx / s, us)


def _transp(x: Tensor, y: Tensor, v: Tensor, c: Tensor) -> Tensor:
    # P(v) = v + <y, v>_L / (1/c - <x, y>_L) (x + y), with 1/c - <x, y>_L = (2/c)(1 + m^2) and
    # <y, v>_L = <w, v>_x for the tangent w = (y - x) - 2 m^2 x (the direction of log_x y),
    # evaluated from the spatial parts like inner(): no cosh^2 cancellation far from the origin.
    # Its radial part a_w = <y_s - x_s, xhat> - 2 m^2 n_x and perpendicular part (that of
    # y_s - x_s) are formed separately, so no huge radial component is subtracted.
    xs, ys, vs = x[..., 1:], y[..., 1:], v[..., 1:]
    s = c.sqrt()
    pr = _pair(xs, ys, s)
    # Everything is divided by 1 + m^2 before it meets n_x or x_s (2 m^2 n_x overflows for far
    # pairs: from r ~ 30 in float32, 236 in float64), by divisions, not by a product with
    # 1 / (1 + m^2), whose backward would form that overflowing product again.
    m2 = pr.m * pr.m
    den = 1.0 + m2
    ad, pw, C = _radial(xs, ys - xs, s)
    awq = (ad / den - (2.0 * m2 / den) * pr.nx) / C  # a_w / (C (1 + m^2))
    av, pv, _ = _radial(xs, vs, s)
    coef = (c / 2.0) * (_dot(pw, pv) / den + awq * (av / C))
    return _tangent_at(ys, pr.Cy / s, torch.addcmul(vs, coef, xs + ys))


def _transp0(y: Tensor, u: Tensor, c: Tensor) -> Tensor:
    # from o = (R, 0): P(u) = u + <y, u>_L / (R^2 + R y0) (o + y), u0 = 0
    ys, us = y[..., 1:], u[..., 1:]
    s = c.sqrt()
    Cy = _cosh_r(_vn(ys), s)
    coef = c * _dot(ys, us) / (1.0 + Cy)
    return _tangent_at(ys, Cy / s, us + coef * ys)


def _transp0back(x: Tensor, u: Tensor, c: Tensor) -> Tensor:
    # to o: P(u) = u - u0 / (R + x0) (x + o), u0 = <x_s, u_s> / x0; the time part is 0
    xs, us = x[..., 1:], u[..., 1:]
    s = c.sqrt()
    Cx = _cosh_r(_vn(xs), s)
    u0 = _dot(xs * (s / Cx), us)  # <x_s / x0, u_s>
    ps = us - (s * u0 / (1.0 + Cx)) * xs
    return torch.cat([torch.zeros_like(ps[..., :1]), ps], dim=-1)


def _to_ball(x: Tensor, c: Tensor) -> Tensor:
    xs = x[..., 1:]
    return xs / (1.0 + _cosh_r(_vn(xs), c.sqrt()))


def _from_ball(p: Tensor, c: Tensor) -> Tensor:
    # x_s = 2 p / (1 - c|p|^2) with the ball's floored, factorised conformal term
    return _with_time(2.0 * p / P._conformal(p, c.sqrt()), c.rsqrt())


def _centroid(x: Tensor, weights: Tensor | None, c: Tensor, dim: int, keepdim: bool) -> Tensor:
    # The Lorentzian centroid z / (s sqrt(-<z, z>_L)), z = sum_i w_i x_i (Law et al. 2019; the
    # same point as the ball's Einstein midpoint). With xbar_s = z_s / W and p the point with
    # spatial part xbar_s, -<z, z>_L / W^2 = 1/c + Q + e^2 with Q = sum w_i |x_i - p|_L^2 / W
    # and e = Q / (2 p0): so mu_s = xbar_s / sqrt(1 + 4 M + 4 M^2 / C_p^2), M = c Q / 4 =
    # sum w_i m_i^2 / W (m_i the half-chords to p): non-negative terms only.
    if weights is not None:
        shape = torch.broadcast_shapes(weights.shape, x.shape[:-1])
        x, weights = x.expand(*shape, x.shape[-1]), weights.expand(shape)
    if dim != -2:
        x = x.movedim(dim, -2)
        weights = None if weights is None else weights.movedim(dim + 1, -1)
    xs = x[..., 1:]
    tiny = torch.finfo(x.dtype).tiny
    s = c.sqrt()
    if weights is None:
        w = torch.full_like(xs[..., :1], 1.0 / max(xs.shape[-2], 1))  # (..., N, 1); N = 0 ok
    else:
        w = weights.unsqueeze(-1).to(x.dtype)
    W = w.sum(dim=-2, keepdim=True)
    W = torch.where(W.abs() < tiny, torch.full_like(W, tiny), W)
    with _full_precision_matmul():
        xbar = torch.matmul(w.transpose(-1, -2), xs) / W  # (..., 1, D)
    m = _pair(xs, xbar, s).m  # (..., N, 1)
    M = (w * (m * m)).sum(dim=-2, keepdim=True) / W
    Cp = _cosh_r(_vn(xbar), s)
    mu = _with_time(xbar / torch.sqrt(1.0 + 4.0 * M + 4.0 * (M / Cp) ** 2), c.rsqrt())
    if dim != -2:
        mu = mu.movedim(-2, dim)
    return mu if keepdim else mu.squeeze(dim)


#: Elements per temporary block of the exact recomputation in :func:`cdist`.


def _cdist(x: Tensor, y: Tensor, c: Tensor) -> Tensor:
    # 2 m^2 = cosh(s d) - 1 = C_x C_y - c <x_s, y_s> - 1 from one matrix product; the pairs whose
    # rounding bound g (C_x C_y + c n_x n_y) is not below sqrt(u) 2 m^2 (close pairs, points far
    # from the origin, the diagonal) are recomputed with the cancellation-free pair kernel.
    s = c.sqrt()
    xs, ys = x[..., 1:], y[..., 1:]
    nx, ny = _vn(xs), _vn(ys)
    Cx, Cy = _cosh_r(nx, s), _cosh_r(ny, s)
    xa = torch.cat([Cx, s * xs], dim=-1)
    ya = torch.cat([Cy, -s * ys], dim=-1)
    with _full_precision_matmul():
        two_m2 = torch.matmul(xa, ya.transpose(-1, -2)) - 1.0
    eps = torch.finfo(x.dtype).eps
    with torch.no_grad():
        sc = s.detach()
        g = _gram_error(x.dtype, x.shape[-1]) / math.sqrt(eps / 2)
        mag = Cx.detach() * Cy.detach().transpose(-1, -2)
        mag = mag + (sc * nx.detach()) * (sc * ny.detach()).transpose(-1, -2)
        where = (two_m2.detach() <= g * mag + eps).nonzero(as_tuple=True)
    m = (two_m2 / 2).clamp_min(torch.finfo(x.dtype).tiny).sqrt()
    if where[0].numel():
        batch = m.shape[:-2]
        xe = xs.expand(*batch, *xs.shape[-2:])
        ye = ys.expand(*batch, *ys.shape[-2:])
        se = s.expand(m.shape) if s.dim() else s
        step = max(1, _BLOCK_ELEMS // max(1, xs.shape[-1]))
        parts = []
        for b in range(0, where[0].numel(), step):
            sel = tuple(w[b : b + step] for w in where)
            sb = se[sel].unsqueeze(-1) if s.dim() else s
            pm = _pair(xe[(*sel[:-1],)], ye[(*sel[:-2], sel[-1])], sb).m
            parts.append(pm.squeeze(-1))
        m = m.index_put(where, torch.cat(parts))
    return 2.0 / s * torch.asinh(m)


def _mlr_logits(x: Tensor, p: Tensor, a: Tensor, c: Tensor) -> Tensor:
    r"""Ganea's MLR logits on the hyperboloid: ``zeta_k(x) = 2 |a_k| d_signed(x, H_k)``.

    The hyperplane through ``p_k`` with unit normal ``n_k = P_{o -> p_k}((0, a_k)) / |a_k|``
    is ``H_k = {y : <y, n_k>_L = 0}`` and ``d_signed(x, H_k) = asinh(s <x, n_k>_L) / s``
    (geodesics from ``p_k`` along ``n_k`` reach ``<x, n_k>_L = sinh(s t) / s``). The same
    gyroplane as the ball's (:func:`hypergeo.poincare.mlr_logits`) for ``p_k`` converted and
    the same normal ``a_k`` (a direction at the origin: the models' factor 2 at the origin
    cancels in ``n_k``), so the logits equal the ball's. ``<x, n_k>_L`` is one matrix product,
    in float64 for lower-precision inputs (its terms are as large as ``x0 n_k0``). ``x: (...,
    D+1)``, ``p: (K, D+1)``, ``a: (K, D)``, ``c`` 0-d ``-> (..., K)``.
    """
    wide = x.dtype if x.device.type == "mps" else torch.float64
    cw = c.to(wide)
    s = cw.sqrt()
    u = torch.cat([torch.zeros_like(a[:, :1]), a], dim=-1)
    n = _transp0(p, u, c).to(wide)  # (K, D+1), tangent at p_k, |n_k| = |a_k|
    an = torch.linalg.vector_norm(a, dim=-1).to(wide).clamp_min(torch.finfo(a.dtype).tiny)
    xs = x[..., 1:].to(wide)
    x0 = torch.sqrt(1.0 / cw + (xs * xs).sum(dim=-1, keepdim=True))  # from the spatial part
    with _full_precision_matmul():
        ip = xs @ n[:, 1:].T - x0 * n[:, 0]  # <x, n_k>_L, (..., K)
    return (2.0 * an * torch.asinh(s * ip / an) / s).to(x.dtype)


# --------------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------------


@functional(HYPERBOLOID, curved=False)(u=VECTOR, v=VECTOR)
def minkowski_inner(u: Tensor, v: Tensor, *, keepdim: bool = False) -> Tensor:
    r"""Minkowski inner product ``<u, v>_L = -u0 v0 + <u_1:, v_1:>``.

    ``u, v: (..., D+1) -> (...)`` (``(..., 1)`` with ``keepdim``); any ambient vectors (no
    curvature, no value checks beyond finiteness).
    """
    return _minkowski_inner(u, v, keepdim)


def origin(
    *size: int,
    c: Curvature,
    dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
) -> Tensor:
    r"""The origin ``o = (1/sqrt(c), 0, ..., 0)`` of shape ``size = (..., D+1)``."""
    from ..base import _size

    size = _size(size)
    if size[-1] < 2:
        raise ValueError(f"size must end with D+1 >= 2 (the time coordinate first), got {size}")
    o = torch.zeros(size, dtype=dtype, device=device)
    o[..., 0] = _c(c, o).rsqrt()
    return o


@_op(x=VECTOR)
def project(x: Tensor, *, c: Curvature) -> Tensor:
    r"""Put ambient vectors on the hyperboloid: ``x -> (sqrt(1/c + |x_1:|^2), x_1:)``.

    ``x: (..., D+1) -> (..., D+1)``, any finite vector (the spatial part is kept, ``x0``
    recomputed; spatial norms beyond the representable range are scaled down to it).
    Points of the hyperboloid come back unchanged up to the rounding of ``x0``.
    """
    return _project(x, c)


@_op(x=POINT, v=VECTOR)
def proju(x: Tensor, v: Tensor, *, c: Curvature) -> Tensor:
    r"""Project an ambient vector onto the tangent space at ``x``: ``v + c <x, v>_L x``.

    ``x, v: (..., D+1) -> (..., D+1)`` (the Minkowski-orthogonal projection; the time
    component of the result is set to ``<x_1:, u_1:> / x0``, so it is tangent to rounding).
    """
    return _proju(x, v, c)


@_op(x=POINT, g=VECTOR)
def egrad2rgrad(x: Tensor, g: Tensor, *, c: Curvature) -> Tensor:
    r"""Riemannian gradient from the Euclidean one: ``proju(x, J g)``, ``J = diag(-1, 1, ..)``.

    ``x, g: (..., D+1) -> (..., D+1)``; ``g`` is the gradient with respect to the ambient
    coordinates (``x0`` included, which hypergeo's own ops give 0). Does not modify ``g``.
    """
    return _egrad2rgrad(x, g, c)


@_op(x=POINT, u=tangent("x"), v=tangent("x"))
def inner(x: Tensor, u: Tensor, v: Tensor, *, c: Curvature, keepdim: bool = False) -> Tensor:
    r"""Riemannian inner product at ``x``: ``<u, v>_x = <u, v>_L`` for ``u, v`` in ``T_x``.

    ``x, u, v: (..., D+1) -> (...)`` (``(..., 1)`` with ``keepdim``). Evaluated from the spatial
    parts as ``<u_perp, v_perp> + a_u a_v / C_x^2`` (``a`` the radial coordinates), without the
    cancellation of ``-u0 v0 + <u_1:, v_1:>`` far from the origin.
    """
    return _inner(x, u, v, c, keepdim)


@_op(x=POINT, u=tangent("x"))
def norm(x: Tensor, u: Tensor, *, c: Curvature, keepdim: bool = False) -> Tensor:
    r"""Riemannian norm ``|u|_x = sqrt(<u, u>_L)`` of a tangent vector at ``x``.

    ``x, u: (..., D+1) -> (...)`` (``(..., 1)`` with ``keepdim``).
    """
    return _tangent_norm(x, u, c, keepdim)


@_op(u=tangent(None))
def expmap0(u: Tensor, *, c: Curvature) -> Tensor:
    r"""Exponential map at the origin ``exp_o(u) = (cosh(s|u|) / s, sinh(s|u|) u_1: / (s|u|))``.

    ``u: (..., D+1) -> (..., D+1)``, tangent at the origin (``u0 = 0``; pad Euclidean features
    ``v: (..., D)`` as ``cat([zeros, v], -1)``). Identity Jacobian at ``u = 0``; ``s|u|`` is
    clamped to the representable range, so huge ``u`` gives a finite point.
    """
    return _expmap0(u, c)


@_op(y=POINT)
def logmap0(y: Tensor, *, c: Curvature) -> Tensor:
    r"""Logarithmic map at the origin ``log_o(y) = (0, asinh(s|y_1:|) y_1: / (s|y_1:|))``.

    ``y: (..., D+1) -> (..., D+1)``; inverse of :func:`expmap0`, identity Jacobian at the
    origin, accurate at any radius (no ``arcosh``).
    """
    return _logmap0(y, c)


@_op(x=POINT, u=tangent("x"))
def expmap(x: Tensor, u: Tensor, *, c: Curvature) -> Tensor:
    r"""Exponential map ``exp_x(u) = cosh(s|u|_x) x + sinh(s|u|_x) u / (s|u|_x)``.

    ``x, u: (..., D+1) -> (..., D+1)``; ``u`` tangent at ``x``. ``|u|_x`` is evaluated without
    cancellation; the result's ``x0`` is recomputed from its spatial part. A ``u`` pointing away
    from the origin has its length ``s|u|_x`` clamped to the representable range; one pointing
    back towards it is followed for its whole length (through the origin's neighbourhood to the
    far side: ``exp_x(log_x y) = y`` for opposite far points), its radial coordinate from the
    law of cosines without the cancellation of the two terms above, and the result is clamped
    to the range only where the geodesic leaves it.
    """
    return _expmap(x, u, c)


@_op(x=POINT, y=POINT)
def logmap(x: Tensor, y: Tensor, *, c: Curvature) -> Tensor:
    r"""Logarithmic map ``log_x(y) = d (y + c <x, y>_L x) / |y + c <x, y>_L x|_L``.

    ``x, y: (..., D+1) -> (..., D+1)``, a tangent vector at ``x`` with ``|log_x y|_x = d(x, y)``.
    Computed as ``s d / sinh(s d) ((y - x) - 2 m^2 x)`` with ``m = sinh(s d / 2)`` from the
    cancellation-free distance kernel.
    """
    return _logmap(x, y, c)


@_op(x=POINT, y=POINT)
def dist(x: Tensor, y: Tensor, *, c: Curvature, keepdim: bool = False) -> Tensor:
    r"""Geodesic distance ``d(x, y) = (1/s) arcosh(-c <x, y>_L)``.

    ``x, y: (..., D+1) -> (...)`` (``(..., 1)`` with ``keepdim``). Evaluated as
    ``(2/s) asinh(m)``, ``m^2 = sinh^2(s d / 2) = sinh^2(s (r_x - r_y) / 2) + S_x S_y
    sin^2(theta / 2)`` (a sum of non-negative terms from the spatial parts), accurate for close
    pairs (where ``arcosh(1 + tiny)`` cancels) and far from the origin; ``d(x, x) = 0`` with a
    zero gradient.
    """
    return _dist(x, y, c, keepdim)


@_op(x=POINT)
def dist0(x: Tensor, *, c: Curvature, keepdim: bool = False) -> Tensor:
    r"""Distance to the origin ``d(o, x) = asinh(s|x_1:|) / s``.

    ``x: (..., D+1) -> (...)`` (``(..., 1)`` with ``keepdim``).
    """
    return _dist0(x, c, keepdim)


@_op(x=POINTS, y=POINTS)
def cdist(x: Tensor, y: Tensor, *, c: Curvature) -> Tensor:
    r"""Pairwise geodesic distances ``D_ij = d(x_i, y_j)``.

    ``x: (..., N, D+1)``, ``y: (..., M, D+1)`` (batch axes broadcast) ``-> (..., N, M)``; ``c``
    a float or a tensor broadcastable to the batch shape ``(..., 1, 1)``. ``cosh(s d) - 1``
    from one matrix product; the pairs whose rounding bound is not below ``sqrt(eps/2)`` of the
    value (close pairs, pairs far from the origin, the diagonal of ``cdist(x, x)``) are
    recomputed with the kernel of :func:`dist`, so no entry has a relative error above about
    ``sqrt(eps/2)/2`` and the diagonal is zero with a zero gradient. Memory: the output, plus
    blocks of the recomputed pairs.
    """
    return _cdist(x, y, c)


@_op(x=POINT, y=POINT, v=tangent("x"))
def transp(x: Tensor, y: Tensor, v: Tensor, *, c: Curvature) -> Tensor:
    r"""Parallel transport along the geodesic ``x -> y``: ``v + <y, v>_L (x + y) / (1/c - <x, y>_L)``.

    ``x, y, v: (..., D+1) -> (..., D+1)``; ``v`` tangent at ``x``, the result tangent at ``y``;
    preserves ``<u, v>``. ``<y, v>_L`` is evaluated as ``<y - x, v>_L`` (no cancellation for
    close points) and ``1/c - <x, y>_L = (2/c)(1 + m^2)``.
    """  # noqa: E501
    return _transp(x, y, v, c)


@_op(y=POINT, u=tangent(None))
def transp0(y: Tensor, u: Tensor, *, c: Curvature) -> Tensor:
    r"""Parallel transport from the origin to ``y``: ``u + <y_1:, u_1:> (o + y) / (R^2 + R y0)``.

    ``y, u: (..., D+1) -> (..., D+1)``; ``u`` tangent at the origin (``u0 = 0``).
    """
    return _transp0(y, u, c)


@_op(x=POINT, u=tangent("x"))
def transp0back(x: Tensor, u: Tensor, *, c: Curvature) -> Tensor:
    r"""Parallel transport from ``x`` to the origin: ``u - u0 (x + o) / (R + x0)``.

    ``x, u: (..., D+1) -> (..., D+1)``; ``u`` tangent at ``x``; the result has ``u0 = 0``.
    """
    return _transp0back(x, u, c)


@_op(x=POINT)
def centroid(
    x: Tensor,
    weights: Tensor | None = None,
    *,
    c: Curvature,
    dim: int = -2,
    keepdim: bool = False,
) -> Tensor:
    r"""Weighted Lorentzian centroid ``mu = z / (s sqrt(-<z, z>_L))``, ``z = sum_i w_i x_i``.

    ``x: (..., N, D+1)``, ``weights: x.shape[:-1]`` (broadcastable, non-negative; zeros mask
    points out) ``-> (..., D+1)`` with the ``dim`` axis reduced (kept with ``keepdim``). Law et
    al., *Lorentzian Distance Learning* (ICML 2019); the same point as the Einstein midpoint of
    the ball (:func:`hypergeo.poincare.einstein_midpoint` of the converted points). Evaluated
    as a sum of non-negative terms: identical points give the point back to rounding at any
    radius; all-zero weights give the origin.
    """
    dim = check_midpoint(x, weights, dim)
    return _centroid(x, weights, c, dim, keepdim)


@_op(x=POINT)
def lorentz_to_poincare(x: Tensor, *, c: Curvature) -> Tensor:
    r"""Hyperboloid to Poincaré ball (both of curvature ``-c``): ``p = x_1: / (1 + s x0)``.

    ``x: (..., D+1) -> (..., D)``; the stereographic projection from ``(-1/s, 0, ..., 0)``, an
    isometry onto the ball of radius ``1/s`` (:class:`~hypergeo.PoincareBall` of the same ``c``).
    """
    return _to_ball(x, c)


@functional(P.BALL)(p=POINT)
def poincare_to_lorentz(p: Tensor, *, c: Curvature) -> Tensor:
    r"""Poincaré ball to hyperboloid: ``x = ((1 + c|p|^2) / s, 2 p) / (1 - c|p|^2)``.

    ``p: (..., D) -> (..., D+1)``; the inverse of :func:`lorentz_to_poincare`, with the ball's
    floored conformal term (boundary points map to finite points; no fixed ``eps`` is added).
    """
    return _from_ball(p, c)


def random_normal(
    *size: int,
    c: Curvature,
    std: float = 1.0,
    dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
    generator: torch.Generator | None = None,
) -> Tensor:
    r"""Wrapped normal points ``exp_o((0, v))``, ``v ~ N(0, std^2 I_D)``; ``-> size = (..., D+1)``.

    The distance of each point to the origin is ``std |N(0, I_D)|`` (as for the ball's
    ``random_normal``, so both models sample the same distribution).
    """
    o = origin(*size, c=c, dtype=dtype, device=device)
    g = torch.randn(o.shape, generator=generator, dtype=o.dtype, device=o.device)
    g[..., 0] = 0
    return _expmap0(std * g, _c(c, o))


@_op(x=POINT)
def random_tangent(
    x: Tensor, *, c: Curvature, std: float = 1.0, generator: torch.Generator | None = None
) -> Tensor:
    r"""Random tangent vectors at ``x: (..., D+1)``: ``N(0, std^2)`` coordinates in an
    orthonormal basis of ``T_x`` (a Gaussian at the origin, transported to ``x``)."""
    g = torch.randn(x.shape, generator=generator, dtype=x.dtype, device=x.device)
    g[..., 0] = 0
    return _transp0(x, std * g, c)
