r"""Fused per-point chains of the hyperboloid's layer hooks: autograd Functions with a
closed-form backward over per-row scalars (as :mod:`hypergeo.manifolds.ball.fused`).

- :func:`log0_features`: ``log_o(x)_1: = phi x_s``, ``phi = asinh(s|x_s|) / (s|x_s|)``;
- :func:`exp0_features`: ``exp_o((0, v)) = (cosh(rho) / s, phi v)``, ``phi = sinh(rho) /
  rho``, ``rho = s|v|``;
- :func:`exp0_transport`: the bias step ``y_s = alpha u + b_s`` of
  :func:`~hypergeo.manifolds.lorentz.kernels.exp0_transport`, with the bias's projection and
  the output's time coordinate (and their clamps to the representable range) in the same
  Function.

For ``out = phi(|x|) x`` the backward is ``phi g + ((psi - phi) / |x|^2) <g, x> x`` with
``psi`` the derivative of ``phi(|x|) |x|`` (the cancellation of ``psi - phi`` near 0 costs
an absolute ``eps |g|``, rounding); for ``y_s = alpha(|u|, <u, b_s>, |b_s|^2) u + b_s`` it is
``alpha g + (alpha' / |u|) <g, u> u + alpha_q <g, u> b_s``. The forwards are the eager
kernels' arithmetic (the same values); the backwards equal autograd through them to rounding.
They run where the curvature needs no gradient (:func:`~hypergeo.manifolds.fusion.
fusable`); elsewhere the eager kernels run. The centroid's per-point and per-target steps
are in :mod:`~hypergeo.manifolds.lorentz.centroid_fused`.
On a CPU, inputs above :data:`~hypergeo.manifolds.fusion.ROW_BLOCK_ELEMS` elements run in
row blocks (:func:`~hypergeo.manifolds.fusion.by_rows`): the same values.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from ..fusion import Radial, RadialForm, by_rows, eager_vjp, fusable
from ..fusion import dot as _dot
from ..numerics import norm as _norm
from ..numerics import safe_norm as _safe_norm
from ..numerics import tiny as _tiny
from . import kernels
from . import math as L

__all__ = ["exp0_features", "exp0_transport", "log0_features"]


def _log0_features_compute(xs: Tensor, c: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``asinh(s|x_s|) x_s / (s|x_s|)`` (``Lorentz.logmap0_features``' arithmetic) for
    :class:`~hypergeo.manifolds.fusion.Radial`: ``psi = 1 / sqrt(1 + S^2)``, torch's
    ``asinh`` backward."""
    n = _norm(xs)
    S = c.sqrt() * n
    phi = torch.asinh(S) / S
    psi = torch.rsqrt(S * S + 1.0)
    return phi * xs, phi, (psi - phi) / n, n


class _Exp0Features(torch.autograd.Function):
    """``(cosh(rc) / s, (sinh(rc) / rho) v)``, ``rc = min(rho, rho_max)`` (the arithmetic of
    :func:`hypergeo.lorentz.expmap0` on ``(0, v)``), with the closed-form backward."""

    @staticmethod
    def _compute(v: Tensor, c: Tensor) -> tuple[Tensor, ...]:  # type: ignore[override]
        s = c.sqrt()
        n = _safe_norm(v).clamp_min(_tiny(v.dtype))
        rho = s * n
        top = L._max_rho(s, v.dtype)
        rc = torch.minimum(rho, top)
        phi = torch.sinh(rc) / rho
        out = torch.cat([torch.cosh(rc) / s, phi * v], dim=-1)
        free = rho < top
        slope = (torch.where(free, torch.cosh(rc), 0.0) - phi) / n
        tslope = torch.where(free, s * phi, 0.0)  # d(cosh(rho) / s) / d|v| over |v|
        return out, phi, slope, tslope, n

    @staticmethod
    def forward(ctx: Any, v: Tensor, c: Tensor) -> Tensor:  # type: ignore[override]
        # one output: the backward's per-row scalars are saved, not returned
        output = by_rows(_Exp0Features._compute, (v,), c)
        ctx.save_for_backward(v, *output[1:])
        ctx.c = c
        return output[0]

    @staticmethod
    def backward(ctx: Any, g: Tensor | None, *_: Tensor) -> tuple[Tensor | None, None]:  # type: ignore[override]
        v, phi, slope, tslope, n = ctx.saved_tensors
        if g is None:
            return None, None
        if torch.is_grad_enabled():  # a differentiable backward: through the eager kernel
            return eager_vjp(_exp0_features_eager, (v, ctx.c), ctx.needs_input_grad, g)
        (gv,) = by_rows(_exp0_features_backward_rows, (g, v, phi, slope, tslope, n))
        return gv, None


def _exp0_features_backward_rows(
    g: Tensor, v: Tensor, phi: Tensor, slope: Tensor, tslope: Tensor, n: Tensor
) -> tuple[Tensor]:
    g0, gs = g[..., :1], g[..., 1:]
    return (torch.addcmul(phi * gs, slope * (_dot(gs, v) / n) + tslope * g0, v),)


def _clamp_factor(xs: Tensor, lim: Tensor) -> tuple[Tensor, Tensor]:
    """``(|x_s|, lim / max(|x_s|, lim))``: :func:`hypergeo.lorentz.project`'s clamp of the
    spatial part to the representable range (a factor of exactly 1 inside)."""
    n = _safe_norm(xs)
    return n, lim / n.clamp_min(lim)


class _Transport(torch.autograd.Function):
    """The bias step of :func:`~hypergeo.manifolds.lorentz.kernels.exp0_transport` as one
    Function, with the bias's projection and the output's time coordinate folded in:
    ``b_s`` clamped to the representable range (:func:`hypergeo.lorentz.project`), ``y_s =
    alpha u + b_s`` (its per-row scalars in float64 for lower precisions, as there), ``y =
    (sqrt(1/c + |y_s|^2), y_s)`` with ``y_s`` clamped the same way; ``u: (R, D)``, ``bias:
    (D+1,)`` (its time coordinate is not read) ``-> (R, D+1)``."""

    @staticmethod
    def forward(ctx: Any, u: Tensor, bias: Tensor, c: Tensor) -> Tensor:  # type: ignore[override]
        # one output: the backward's per-row scalars are saved, not returned
        terms = _transport_bias(u, bias, c)
        rows = by_rows(_transport_rows, (u,), *terms[:2], c)
        ctx.save_for_backward(u, bias, *terms, *rows[1:])
        ctx.c = c
        return rows[0]

    @staticmethod
    def backward(  # type: ignore[override]
        ctx: Any, g: Tensor | None, *_: Tensor
    ) -> tuple[Tensor | None, Tensor | None, None]:
        u, bias, bs, lim, nb, fb, *rows = ctx.saved_tensors
        if g is None:
            return None, None, None
        if torch.is_grad_enabled():  # a differentiable backward: through the eager kernels
            return eager_vjp(_transport_eager, (u, bias, ctx.c), ctx.needs_input_grad, g)
        need_u, need_b = ctx.needs_input_grad[:2]
        grad_u, gy_sum, Rq_u, b2_sum = by_rows(
            _transport_backward_rows, (g, u, *rows), bs, lim, need_u, reduced=3
        )
        grad_b = None
        if need_b:
            gbs = gy_sum + Rq_u + bs * (2.0 * b2_sum)
            gbs = L._clamp_backward(gbs, bias[1:], nb, fb, lim)
            grad_b = torch.cat([torch.zeros_like(gbs[:1]), gbs])
        return (grad_u if need_u else None), grad_b, None


def _transport_bias(u: Tensor, bias: Tensor, c: Tensor) -> tuple[Tensor, ...]:
    """The bias's terms of :func:`_transport_rows`: ``(b_s, lim, |b_s raw|, fb)``, ``b_s``
    clamped to the representable range ``lim`` by ``fb``."""
    lim = L._limit(c.rsqrt(), u.dtype)
    bs_raw = bias[1:]
    nb, fb = _clamp_factor(bs_raw, lim)
    return bs_raw * fb, lim, nb, fb


def _transport_rows(u: Tensor, bs: Tensor, lim: Tensor, c: Tensor) -> tuple[Tensor, ...]:
    """The output rows ``(R, D + 1)`` of :class:`_Transport` for rows ``u: (R, D)`` and the
    clamped bias ``b_s``, then the per-row terms of the backward."""
    dtype = u.dtype
    R = c.rsqrt()
    wide = dtype if u.device.type == "mps" else torch.float64
    cw = c.to(wide)
    s = cw.sqrt()
    bw = bs.to(wide)
    b2 = (bw * bw).sum()
    Cb = torch.sqrt(1.0 + cw * b2)
    un = torch.linalg.vector_norm(u, dim=-1, keepdim=True, dtype=wide).clamp_min(
        math.sqrt(torch.finfo(dtype).tiny)
    )
    rho = s * un
    top = L._max_rho(s, dtype)
    rc = torch.minimum(rho, top)
    shc = torch.sinh(rc) / rho
    half = torch.sinh(0.5 * rc)
    chc = 2.0 * half * half / (rho * rho)
    ub = (u @ bs).unsqueeze(-1).to(wide)
    alpha = Cb * shc + chc * (cw * ub)
    big = (2.0**8 if wide == dtype else 2.0**20) * L._limit(cw.rsqrt(), dtype)
    inside = alpha.abs() <= big / un
    alpha = alpha.clamp(-big / un, big / un)
    # d alpha / d|u| over |u|, d alpha / d<u, b_s>, d alpha / d|b_s|^2 (0 where clamped)
    free = rho < top
    alpha_n = (
        Cb * (torch.where(free, torch.cosh(rc), 0.0) - shc)
        + cw * ub * (torch.where(free, shc, 0.0) - 2.0 * chc)
    ) / un
    alpha_n = torch.where(inside, alpha_n, 0.0).to(dtype)
    alpha_q = torch.where(inside, cw * chc, 0.0).to(dtype)
    alpha_b2 = torch.where(inside, cw * shc / (2.0 * Cb), 0.0).to(dtype)
    alpha = alpha.to(dtype)
    ys = torch.addcmul(bs, alpha, u)
    ny, fy = _clamp_factor(ys, lim)
    x0 = torch.hypot(R.expand_as(ny), ny * fy)
    out = torch.cat([x0, ys * fy], dim=-1)
    return out, alpha, alpha_n, alpha_q, alpha_b2, un.to(dtype), ys, ny, fy, x0


def _transport_backward_rows(
    g: Tensor,
    u: Tensor,
    alpha: Tensor,
    alpha_n: Tensor,
    alpha_q: Tensor,
    alpha_b2: Tensor,
    un: Tensor,
    ys: Tensor,
    ny: Tensor,
    fy: Tensor,
    x0: Tensor,
    bs: Tensor,
    lim: Tensor,
    need_u: bool,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The reverse pass of :func:`_transport_rows` on rows: ``grad_u`` (an empty row block
    when not needed) and the rows' sums that make the bias's gradient."""
    # the output: x0 = hypot(R, |y_s| f) (constant where clamped), spatial y_s f
    g0, gs = g[..., :1], g[..., 1:]
    gy = L._clamp_backward(gs, ys, ny, fy, lim)
    gy = torch.addcmul(gy, torch.where(ny > lim, 0.0, g0 / x0), ys)
    gu = _dot(gy, u)
    Rq = alpha_q * gu
    grad_u = u[:, :0]
    if need_u:
        grad_u = torch.addcmul(torch.addcmul(alpha * gy, alpha_n * (gu / un), u), Rq, bs)
    return grad_u, gy.sum(0), Rq.squeeze(-1) @ u, (alpha_b2 * gu).sum()


def _log0_features_eager(xs: Tensor, c: Tensor) -> Tensor:
    S = c.sqrt() * _norm(xs)
    return (torch.asinh(S) / S) * xs


_LOG0_FEATURES = RadialForm(_log0_features_compute, _log0_features_eager)


def _exp0_features_eager(v: Tensor, c: Tensor) -> Tensor:
    return L._expmap0(torch.cat([torch.zeros_like(v[..., :1]), v], dim=-1), c)


def _transport_eager(u: Tensor, b: Tensor, c: Tensor) -> Tensor:
    return kernels.exp0_transport(u, L._project(b, c), c)


def log0_features(x: Tensor, c: Tensor) -> Tensor:
    """The spatial part of ``log_o(x)``, ``x: (..., D+1) -> (..., D)``: the fused Function
    where :func:`~hypergeo.manifolds.fusion.fusable`, else the eager arithmetic."""
    xs = x[..., 1:]
    if fusable(c, x):
        return Radial.apply(xs, c, _LOG0_FEATURES)
    return _log0_features_eager(xs, c)


def exp0_features(v: Tensor, c: Tensor) -> Tensor:
    """``exp_o((0, v))``, ``v: (..., D) -> (..., D+1)``: the fused Function where
    :func:`~hypergeo.manifolds.fusion.fusable`, else :func:`hypergeo.lorentz.expmap0`'s
    kernel."""
    if fusable(c, v):
        return _Exp0Features.apply(v, c)
    return _exp0_features_eager(v, c)


def exp0_transport(u: Tensor, b: Tensor, c: Tensor) -> Tensor:
    """:func:`~hypergeo.manifolds.lorentz.kernels.exp0_transport` of the projected bias
    (``hypergeo.lorentz.project(b)``): ``u: (..., D)``, ``b: (D+1,)`` ``-> (..., D+1)``; one
    fused Function where :func:`~hypergeo.manifolds.fusion.fusable`."""
    if not fusable(c, u, b):
        return _transport_eager(u, b, c)
    lead, D = u.shape[:-1], u.shape[-1]
    return _Transport.apply(u.reshape(-1, D), b, c).view(*lead, D + 1)
