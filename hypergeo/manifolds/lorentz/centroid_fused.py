r"""The hyperboloid's one-product centroid as two autograd Functions with a closed-form backward
over per-row scalars (as :mod:`hypergeo.manifolds.lorentz.fused`), around the one sparse sum
that stays eager (its backward is a sparse product):

- :class:`CentroidValues`, per point: ``x: (..., M, D+1) -> [x_s, C]: (..., M, D+1)`` in the
  tier's work dtype, ``C = cosh(s r) = sqrt(1 + c |x_s|^2)`` from the float64 norm. Backward:
  ``grad x_s = g_x + (c g_C / C) x_s`` (``d C / d x_s = c x_s / C``, 0 at the origin as
  autograd's norm gives), the ``C`` factor in float64, ``0`` for the time coordinate;
- :class:`CentroidPoint`, per target: the sums ``S = [S_x, S_C]: (..., N, D+1)`` (work
  dtype) and ``W: (..., N, 1)`` ``->`` the centroid ``(..., N, D+1)`` in the output dtype:
  ``W' = W`` (``tiny`` where ``|W| < tiny``), ``xbar = S_x / W'``, ``C_p = sqrt(1 + c
  |xbar|^2)``, ``M = max(0, C_p (S_C / W' - C_p) / 2)``, ``q = 1 + 4 M + 4 (M / C_p)^2``,
  ``mu_s = xbar / sqrt(q)`` cast to the output dtype, then
  :func:`hypergeo.lorentz.project`'s clamp and the time coordinate (``_with_time``).
  Backward (work dtype, after the output dtype's time / clamp step): where ``M`` is not
  clamped, ``q = A^2 - c |xbar|^2`` (``A = S_C / W'``; the identity ``1 + 4 M + 4 (M /
  C_p)^2 = 1 + A^2 - C_p^2``), so with ``t = <g_mu, mu_s>`` and ``t_q = t / q`` (``0``
  where ``M`` is clamped, as ``clamp_min``'s backward): ``grad S_x = (g_mu / sqrt(q) + c t_q
  xbar) / W'``, ``grad S_C = -t_q A / W'``; ``mu_s`` is homogeneous of degree 0 in ``(S,
  W)`` there, so ``grad W = 0``, and ``-t / W'`` where ``M`` is clamped (``q = 1``, ``mu_s =
  xbar``; ``0`` where ``W`` was replaced by ``tiny``).

The forwards are :func:`~hypergeo.manifolds.lorentz.kernels.centroid_lorentz`'s arithmetic
(the same values); the backwards equal autograd through it to rounding, each step in the
dtype the eager graph uses (float64 sums keep float64 gradients). They run where
:func:`~hypergeo.manifolds.fusion.fusable` (the curvature needs no gradient); a backward
run with grad mode on goes through the eager forms (:func:`values_eager`,
:func:`point_eager`), so double backward stays right.
On a CPU, inputs above :data:`~hypergeo.manifolds.fusion.ROW_BLOCK_ELEMS` elements run in
row blocks (:func:`~hypergeo.manifolds.fusion.by_rows`): the same values.
"""

from __future__ import annotations

import functools
from typing import Any

import torch
from torch import Tensor

from ..fusion import by_rows, dot, eager_vjp
from ..numerics import safe_norm
from . import math as L

__all__ = ["CentroidPoint", "CentroidValues", "cosh64", "point_eager", "values_eager"]


def cosh64(xs: Tensor, c: Tensor) -> Tensor:
    """``C = cosh(s r) = sqrt(1 + (s |x_s|)^2)`` in float64 for spatial parts ``xs: (..., D)
    -> (..., 1)``, ``s = sqrt(c)`` rounded in ``c``'s dtype (the tiers' host-side check and
    the per-point values)."""
    n64 = torch.linalg.vector_norm(xs, dim=-1, keepdim=True, dtype=torch.float64)
    return L._cosh_r(n64, c.sqrt().to(torch.float64))


def values_eager(x: Tensor, c: Tensor, work: torch.dtype, C64: Tensor | None = None) -> Tensor:
    """The per-point values ``[x_s, C]`` of the points ``x: (..., M, D+1)`` in ``work``
    ``-> (..., M, D+1)``, differentiable by autograd (``C64`` if already computed)."""
    xs = x[..., 1:]
    C64 = cosh64(xs, c) if C64 is None else C64
    return torch.cat([xs.to(work), C64.to(work)], dim=-1)


def _weight(W: Tensor) -> Tensor:
    """``W`` with ``tiny`` (of its dtype) where ``|W| < tiny`` (an empty neighbourhood)."""
    tiny = torch.finfo(W.dtype).tiny
    return torch.where(W.abs() < tiny, torch.full_like(W, tiny), W)


def point_eager(sums: Tensor, W: Tensor, c: Tensor, dtype: torch.dtype) -> Tensor:
    """The centroid from the sums ``[S_x, S_C]: (..., N, D+1)`` and weights ``W: (..., N, 1)``
    (work dtype) ``-> (..., N, D+1)`` in ``dtype``, differentiable by autograd."""
    D = sums.shape[-1] - 1
    W = _weight(W)
    xbar = sums[..., :D] / W
    Cp = L._cosh_r(torch.linalg.vector_norm(xbar, dim=-1, keepdim=True), c.sqrt().to(W.dtype))
    M = (0.5 * Cp * (sums[..., D:] / W - Cp)).clamp_min(0.0)
    mu_s = xbar / torch.sqrt(1.0 + 4.0 * M + 4.0 * (M / Cp) ** 2)
    return L._with_time(mu_s.to(dtype), c.rsqrt())


class CentroidValues(torch.autograd.Function):
    """:func:`values_eager` with the closed-form backward ``(0, g_x + (c g_C / C) x_s)``;
    ``C64`` the points' float64 ``cosh(s r)`` (:func:`cosh64`, no graph), ``c`` without
    gradient."""

    @staticmethod
    def forward(ctx: Any, x: Tensor, C64: Tensor, c: Tensor, work: torch.dtype) -> Tensor:  # type: ignore[override]
        ctx.save_for_backward(x, C64)
        ctx.c, ctx.work = c, work
        (out,) = by_rows(_values_rows, (x, C64), c, work)
        return out

    @staticmethod
    def backward(ctx: Any, g: Tensor | None) -> tuple[Tensor | None, None, None, None]:  # type: ignore[override]
        x, C64 = ctx.saved_tensors
        if g is None or not ctx.needs_input_grad[0]:
            return None, None, None, None
        if torch.is_grad_enabled():  # a differentiable backward: through the eager form
            eager = functools.partial(values_eager, c=ctx.c, work=ctx.work)
            return (*eager_vjp(eager, (x,), (True,), g), None, None, None)
        (gx,) = by_rows(_values_backward_rows, (g, x, C64), ctx.c)
        return gx, None, None, None


def _values_rows(x: Tensor, C64: Tensor, c: Tensor, work: torch.dtype) -> tuple[Tensor]:
    return (values_eager(x, c, work, C64),)


def _values_backward_rows(g: Tensor, x: Tensor, C64: Tensor, c: Tensor) -> tuple[Tensor]:
    """``(0, g_x + (c g_C / C) x_s)`` of rows."""
    D = x.shape[-1] - 1
    s64 = c.sqrt().to(torch.float64)
    k = (g[..., D:].to(torch.float64) * (s64 * s64) / C64).to(x.dtype)
    gxs = torch.addcmul(g[..., :D].to(x.dtype), k, x[..., 1:])
    return (torch.cat([torch.zeros_like(gxs[..., :1]), gxs], dim=-1),)


class CentroidPoint(torch.autograd.Function):
    """:func:`point_eager` with the closed-form backward of the module docstring; ``sums:
    (..., N, D+1)``, ``W: (..., N, 1)`` (work dtype), ``c`` without gradient, ``dtype`` the
    output's."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, sums: Tensor, W: Tensor, c: Tensor, dtype: torch.dtype
    ) -> Tensor:
        out, *rows = by_rows(_point_rows, (sums, W), c, dtype)
        ctx.save_for_backward(sums, W, c, *rows)
        ctx.c, ctx.dtype = c, dtype
        return out

    @staticmethod
    def backward(  # type: ignore[override]
        ctx: Any, g: Tensor | None
    ) -> tuple[Tensor | None, Tensor | None, None, None]:
        if g is None:
            return None, None, None, None
        sums, W, c, *rows = ctx.saved_tensors
        needs = ctx.needs_input_grad[:2]
        if torch.is_grad_enabled():  # a differentiable backward: through the eager form
            eager = functools.partial(point_eager, c=ctx.c, dtype=ctx.dtype)
            return (*eager_vjp(eager, (sums, W), needs, g), None, None)
        grad_sums, grad_W = by_rows(_point_backward_rows, (g, W, *rows), c, *needs)
        return (grad_sums if needs[0] else None), (grad_W if needs[1] else None), None, None


def _point_rows(sums: Tensor, W: Tensor, c: Tensor, dtype: torch.dtype) -> tuple[Tensor, ...]:
    """:func:`point_eager` of rows, then the per-row terms of the backward."""
    D = sums.shape[-1] - 1
    Wc = _weight(W)
    xbar = sums[..., :D] / Wc
    n = torch.linalg.vector_norm(xbar, dim=-1, keepdim=True)
    sw = c.sqrt().to(W.dtype)
    Cp = L._cosh_r(n, sw)
    A = sums[..., D:] / Wc
    M_raw = 0.5 * Cp * (A - Cp)
    M = M_raw.clamp_min(0.0)
    q = 1.0 + 4.0 * M + 4.0 * (M / Cp) ** 2
    rq = torch.sqrt(q)
    mu_w = xbar / rq
    mu = mu_w.to(dtype)
    # _with_time: the spatial part clamped to the representable range, x0 = hypot(R, |mu|)
    R = c.rsqrt()
    nm = safe_norm(mu)
    lim = L._limit(R, dtype)
    f = lim / nm.clamp_min(lim)
    x0 = torch.hypot(R.expand_as(nm), nm * f)
    out = torch.cat([x0, mu * f], dim=-1)
    return out, Wc, xbar, A, M_raw, q, rq, mu_w, mu, nm, f, x0


def _point_backward_rows(
    g: Tensor,
    W: Tensor,
    Wc: Tensor,
    xbar: Tensor,
    A: Tensor,
    M_raw: Tensor,
    q: Tensor,
    rq: Tensor,
    mu_w: Tensor,
    mu: Tensor,
    nm: Tensor,
    f: Tensor,
    x0: Tensor,
    c: Tensor,
    need_sums: bool,
    need_W: bool,
) -> tuple[Tensor, Tensor]:
    """The gradients of rows' sums and weights (empty row blocks where not needed)."""
    sw = c.sqrt().to(W.dtype)
    lim = L._limit(c.rsqrt(), mu.dtype)
    # the output dtype's step: x0 = hypot(R, |mu| f), spatial mu f; where the clamp acts
    # (|mu| > lim) the radial part is constant: grad mu = f g_s - f <g_s, mu> mu / |mu|^2
    g0, gs = g[..., :1], g[..., 1:]
    clamped = nm > lim
    beta = torch.where(clamped, dot(gs, mu) * (-f / (nm * nm)), g0 / x0)
    gmu = torch.addcmul(f * gs, beta, mu).to(xbar.dtype)
    # the work dtype's: mu_w = xbar / sqrt(q), q = A^2 - c |xbar|^2 where M is not clamped
    # (else q = 1): t = <g_mu, mu_w>, g_q = -t / (2 q), tq = -2 g_q
    t = dot(gmu, mu_w)
    free = M_raw >= 0.0
    tq = torch.where(free, t / q, 0.0)
    iW = Wc.reciprocal()
    grad_sums, grad_W = W[..., :0], W[..., :0]
    if need_sums:  # grad xbar = g_mu / sqrt(q) + c tq xbar, grad A = -tq A
        g_x = torch.addcmul(gmu * (iW / rq), tq * ((sw * sw) * iW), xbar)
        grad_sums = torch.cat([g_x, tq * (A * -iW)], dim=-1)
    if need_W:  # -(<grad xbar, xbar> + grad A A) / W: 0 where not clamped (degree 0)
        kept = free | (W.abs() < torch.finfo(W.dtype).tiny)
        grad_W = torch.where(kept, 0.0, -t * iW)
    return grad_sums, grad_W
