r"""Fused per-point chains of the ball's layer hooks: autograd Functions with a closed-form
backward over per-row scalars.

Each map here is a few full-size vectors (``u``, ``b``, ``w = exp_0(u) + b``) times per-row
scalars of their norms and inner products. Eager autograd records every scalar step (about
300 recorded ops per Möbius linear layer, forward and backward); the reverse pass written
out by hand is again a few per-row scalars times ``g``, ``u``, ``w`` and ``b``:

- ``exp_0`` / ``log_0``, ``out = phi(|x|) x``: ``phi g + ((psi - phi) / |x|) <g, x / |x|> x``;
- the bias step ``z = P_w w + P_u u`` (:class:`_Exp0Add`): the gradients of the scalars
  ``P_w = L_y / den``, ``P_u = c |w|^2 alpha / den`` reach ``u`` and ``b`` through ``w``
  itself, so no two cancelling coefficients are formed where ``exp_0(u)`` nearly cancels
  ``b``.

The forwards are the eager kernels' arithmetic (the same values to rounding; the bias step
always in the kernel's explicit-``w`` form, which it takes when compiled or near
cancellation); the backwards equal autograd through the eager kernels to rounding (tests:
float64 to 1e-12 of the gradient's scale, ``gradcheck``). They are used where the curvature
does not require grad (fixed curvature, or a learnable one under ``torch.no_grad``); a
learnable curvature in training takes the eager kernels, whose autograd reaches ``c``.
Device-agnostic torch only (no compiled extension); ``c`` is a tensor of the inputs' dtype.
On a CPU, inputs above :data:`~hypergeo.manifolds.fusion.ROW_BLOCK_ELEMS` elements run in
row blocks (:func:`~hypergeo.manifolds.fusion.by_rows`): the same values.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from ..fusion import Radial, RadialForm, by_rows, dot, eager_vjp, fusable
from ..numerics import norm as _norm
from ..numerics import safe_norm as _safe_norm
from ..numerics import sq as _sq
from ..numerics import tiny as _tiny
from . import kernels
from . import math as P

if TYPE_CHECKING:
    from ..neighbourhoods import Neighbourhoods

__all__ = ["MIDPOINT", "exp0", "exp0_add", "log0", "midpoint"]


# --- the ball's exp_0 and log_0 (Radial maps) -------------------------------------------------


def _exp0_compute(u: Tensor, c: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``exp_0(u) = min(tanh(s|u|), rmax) u / (s|u|)`` (:func:`hypergeo.poincare.expmap0`'s
    kernel), ``psi = sech^2(s|u|)`` (0 where the projection clamps ``tanh``)."""
    n = _safe_norm(u).clamp_min(_tiny(u.dtype))
    t = torch.tanh(c.sqrt() * n)
    rmax = P._max_radius(u.dtype)
    phi = t.clamp_max(rmax) / (c.sqrt() * n)
    psi = torch.where(t > rmax, 0.0, 1.0 - t * t)
    return phi * u, phi, (psi - phi) / n, n


def _log0_compute(y: Tensor, c: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``log_0(y) = artanh(s|y|) y / (s|y|)`` (:func:`hypergeo.poincare.logmap0`'s kernel),
    ``psi = 1 / (1 - r^2)`` as autograd's ``atanh`` backward forms it (0 where the
    ``artanh`` argument is clamped)."""
    n = _norm(y)
    r = c.sqrt() * n
    a = P._artanh_ratio(r)
    top = 1.0 - torch.finfo(y.dtype).eps / 2
    psi = torch.where(r > top, 0.0, 1.0 / (1.0 - r * r))
    return a * y, a, (psi - a) / n, n


_EXP0 = RadialForm(_exp0_compute, P._expmap0)
_LOG0 = RadialForm(_log0_compute, P._logmap0)


def exp0(u: Tensor, c: Tensor) -> Tensor:
    """``exp_0(u)``, ``u: (..., D) -> (..., D)``: the fused Function where :func:`fusable`,
    else the eager kernel (the same values)."""
    return Radial.apply(u, c, _EXP0) if fusable(c, u) else P._expmap0(u, c)


def log0(y: Tensor, c: Tensor) -> Tensor:
    """``log_0(y)``, ``y: (..., D) -> (..., D)``: the fused Function where :func:`fusable`,
    else the eager kernel (the same values)."""
    return Radial.apply(y, c, _LOG0) if fusable(c, y) else P._logmap0(y, c)


# --- exp_0(u) (+) b: out = f (Pw b + K u) -----------------------------------------------------


def _bias_terms(b: Tensor, c: Tensor) -> tuple[Tensor, ...]:
    """The bias's terms of :func:`_bias_rows`: ``(b, s|b_raw|, fb, L_b, dL_b / d|b|^2)`` of
    the projected ``b = fb b_raw`` (:func:`P._project`'s factor ``fb = rmax / max(s|b_raw|,
    rmax)``, folded in)."""
    eps = torch.finfo(b.dtype).eps
    s = c.sqrt()
    rmax = P._max_radius(b.dtype)
    sb_raw = s * _norm(b)
    fb = rmax / sb_raw.clamp_min(rmax)
    b = b * fb
    sb = s * torch.linalg.vector_norm(b)
    Lb = (1 - sb).clamp_min(eps / 2) * (1 + sb)
    Lb_b2 = torch.where(1 - sb > eps / 2, -c, torch.zeros_like(c))
    return b, sb_raw, fb, Lb, Lb_b2


def _bias_rows(u: Tensor, b: Tensor, Lb: Tensor, c: Tensor) -> tuple[Tensor, ...]:
    """``exp_0(u) (+) b``, projected, for rows ``u: (R, D)`` and the projected bias ``b:
    (D,)``, as :func:`~hypergeo.manifolds.ball.kernels.exp0_add` computes it with the
    explicit ``w = y + b`` (``z = P_w w + P_u u``; the form the kernel takes when compiled or
    where ``y`` nearly cancels ``b``, accurate everywhere: no guard, no host
    synchronisation), then the per-row terms of the backward. ``L_y = sech^2(s|u|)`` as ``1
    / cosh^2`` (the kernel's ``4 e / (1 + e)^2``, ``e = exp(-2 s|u|)``, to rounding)."""
    eps = torch.finfo(u.dtype).eps
    s = c.sqrt()
    rmax = P._max_radius(u.dtype)
    su = (s * torch.linalg.vector_norm(u, dim=-1, keepdim=True)).clamp_min(_tiny(u.dtype))
    t_raw = torch.tanh(su)
    t = t_raw.clamp(max=1.0 - eps)
    Ly_raw = torch.cosh(su).square().reciprocal()
    Ly = Ly_raw.clamp_min(eps * (2 - eps))
    alpha = t / su
    w = torch.addcmul(b, alpha, u)  # y + b
    w2 = _sq(w)
    den = torch.addcmul(c * w2, Ly, Lb).clamp_min(torch.finfo(u.dtype).tiny)
    Pw, Pu = Ly / den, c * w2 * alpha / den
    z = torch.addcmul(Pw * w, Pu, u)
    # the projection (P._project: the norm of the computed z), f = rmax / max(s|z|, rmax)
    sz = s * _norm(z)
    f = rmax / sz.clamp_min(rmax)
    # d alpha / d|u| over |u|: (tanh' - alpha) / |u|^2, tanh' = 0 where t is clamped
    alpha_n = (torch.where(t_raw > 1.0 - eps, 0.0, 1.0 - t_raw * t_raw) - alpha) * (c / su) / su
    Ly_n = torch.where(Ly_raw > eps * (2 - eps), -2 * c * alpha * Ly, 0.0)
    return z * f, alpha, alpha_n, Ly, Ly_n, w, w2, den, Pw, Pu, f, sz


class _Exp0Add(torch.autograd.Function):
    """``exp_0(u) (+) project(b)``, projected (:func:`~hypergeo.manifolds.ball.kernels.exp0_add`
    of the projected bias), with a closed-form backward; ``u: (R, D)``, ``b: (D,)``.

    The backward is the reverse pass of the explicit form ``z = P_w w + P_u u``, ``w = alpha u
    + b``, ``P_w = L_y / den``, ``P_u = c |w|^2 alpha / den``, ``den = L_y L_b + c |w|^2``,
    on per-row scalars: the ``|w|^2`` term reaches ``u`` and ``b`` through the vector ``w``
    itself, so where ``exp_0(u)`` nearly cancels ``b`` the gradient keeps the accuracy of
    autograd through the explicit kernel (no cancelling ``u`` and ``b`` coefficients). Both
    passes run in row blocks (:func:`~hypergeo.manifolds.fusion.by_rows`)."""

    @staticmethod
    def forward(ctx: Any, u: Tensor, b: Tensor, c: Tensor) -> Tensor:  # type: ignore[override]
        # one output: the backward's per-row scalars are saved, not returned
        bp, sb_raw, fb, Lb, Lb_b2 = _bias_terms(b, c)
        rows = by_rows(_bias_rows, (u,), bp, Lb, c)
        ctx.save_for_backward(u, b, c, bp, sb_raw, fb, Lb, Lb_b2, *rows)
        return rows[0]

    @staticmethod
    def backward(  # type: ignore[override]
        ctx: Any, g: Tensor | None, *_: Tensor
    ) -> tuple[Tensor | None, Tensor | None, None]:
        u, b_raw, c, b, sb_raw, fb, Lb, Lb_b2, *rows = ctx.saved_tensors
        if g is None:
            return None, None, None
        if torch.is_grad_enabled():  # a differentiable backward: through the eager kernels
            return eager_vjp(_exp0_add_eager, (u, b_raw, c), ctx.needs_input_grad, g)
        need_u, need_b = ctx.needs_input_grad[:2]
        grad_u, gw_sum, dLy_sum = by_rows(
            _bias_backward_rows, (g, u, *rows), Lb, c, need_u, reduced=2
        )
        grad_b = None
        if need_b:  # b through w and through L_b = 1 - c |b|^2
            rmax = P._max_radius(u.dtype)
            grad_b = gw_sum + b * (2 * Lb_b2 * dLy_sum)
            # through the projection b = fb b_raw (its radial part constant where it acts)
            k = torch.where(sb_raw > rmax, -fb * (grad_b @ b_raw) * c / (sb_raw * sb_raw), 0.0)
            grad_b = torch.addcmul(fb * grad_b, k, b_raw)
        return (grad_u if need_u else None), grad_b, None


def _bias_backward_rows(
    g: Tensor,
    u: Tensor,
    out: Tensor,
    alpha: Tensor,
    alpha_n: Tensor,
    Ly: Tensor,
    Ly_n: Tensor,
    w: Tensor,
    w2: Tensor,
    den: Tensor,
    Pw: Tensor,
    Pu: Tensor,
    f: Tensor,
    sz: Tensor,
    Lb: Tensor,
    c: Tensor,
    need_u: bool,
) -> tuple[Tensor, Tensor, Tensor]:
    """The reverse pass of :func:`_bias_rows` on rows: ``grad_u`` (an empty row block when
    not needed), and the rows' sums of the gradient reaching ``w`` and of ``d_den L_y``
    (the bias's)."""
    rmax = P._max_radius(u.dtype)
    # out = f z, f = rmax / max(s|z|, rmax): grad_z = f g + m z, m = -f <g, z> / |z|^2
    # where the projection acts (<g, z> = <g, out> / f, m z = (m / f) out)
    tiny = torch.finfo(u.dtype).tiny
    z2 = (sz * sz / c).clamp_min(tiny)  # |z|^2
    m = torch.where(sz > rmax, -dot(g, out) / z2, 0.0)
    gz = torch.addcmul(f * g, m / f, out)
    GW, GU = dot(gz, w), dot(gz, u)
    d_den = -(GW * Pw + GU * Pu) / den
    d_Ly = GW / den + d_den * Lb
    d_w2 = c * (GU * alpha / den + d_den)
    gw = torch.addcmul(Pw * gz, 2 * d_w2, w)  # the gradient reaching w = alpha u + b
    grad_u = u[:, :0]
    if need_u:
        d_alpha = GU * c * w2 / den + dot(gw, u)
        grad_u = torch.addcmul(Pu * gz, alpha, gw)
        grad_u = torch.addcmul(grad_u, d_alpha * alpha_n + d_Ly * Ly_n, u)
    return grad_u, gw.sum(0), (d_den * Ly).sum()


def _exp0_add_eager(u: Tensor, b: Tensor, c: Tensor) -> Tensor:
    """The eager composition :class:`_Exp0Add` fuses."""
    return kernels.exp0_add(u, P._project(b, c), c)


def exp0_add(u: Tensor, b: Tensor, c: Tensor) -> Tensor:
    """``exp_0(u) (+) project(b)``, projected: ``u: (..., D)``, ``b: (D,)`` a bias point (its
    projection onto the ball folded into the Function) ``-> (..., D)``; the fused Function
    where :func:`fusable`, else the eager kernels (the same values)."""
    if not fusable(c, u, b):
        return _exp0_add_eager(u, b, c)
    lead = u.shape[:-1]
    return _Exp0Add.apply(u.reshape(-1, u.shape[-1]), b, c).view(*lead, u.shape[-1])


# --- the Einstein midpoint's per-point and per-target steps -------------------------------------
#
# points: P = [x / L, 1 / L, |x|^2 / L], L = 1 - c|x|^2; with d(1 / L) = 2c (1 / L)^2 <x, dx>
# and 1 + c|x|^2 / L = 1 / L, grad_x = G_S / L + 2 (c <G_S, x> + c G_A + G_B) x / L^2.
# finish: m = 2 S / den, den = A + c S_2 + sqrt(Q), Q = W^2 + 4 c A spread, spread = S_2 -
# |S|^2 / A: every term but S itself is a per-row scalar of (|S|^2, A, S_2, W).


class _MidpointPoints(torch.autograd.Function):
    """:func:`~hypergeo.manifolds.ball.kernels.midpoint_points` with the closed-form backward
    ``G_S / L + 2 (c <G_S, x> + c G_A + G_B) x / L^2``; ``x: (..., M, D)``, ``c`` without
    gradient, ``work`` the working dtype."""

    @staticmethod
    def forward(ctx: Any, x: Tensor, c: Tensor, work: torch.dtype) -> Tensor:  # type: ignore[override]
        out, invL = by_rows(_points_rows, (x,), c.to(work), work)
        ctx.save_for_backward(x, c, invL)
        ctx.work = work
        return out

    @staticmethod
    def backward(ctx: Any, G: Tensor) -> tuple[Tensor | None, None, None]:  # type: ignore[override]
        x, c, invL = ctx.saved_tensors
        if torch.is_grad_enabled():  # a differentiable backward: through the eager form
            work = ctx.work
            (gx,) = eager_vjp(lambda x, c: kernels.midpoint_points(x, c, work), (x, c), (True,), G)
            return gx, None, None
        (gx,) = by_rows(_points_backward_rows, (G, x, invL), c.to(ctx.work))
        return gx, None, None


def _points_rows(x: Tensor, cw: Tensor, work: torch.dtype) -> tuple[Tensor, Tensor]:
    """``[x / L, 1 / L, |x|^2 / L]`` in ``work`` and ``1 / L`` of rows ``x: (..., D)``."""
    xw = x.to(work)
    n2 = dot(xw, xw)
    invL = 1.0 / (1.0 - cw * n2)
    D = x.shape[-1]
    out = xw.new_empty(*x.shape[:-1], D + 2)  # written in place: no cat
    torch.mul(invL, xw, out=out[..., :D])
    out[..., D : D + 1] = invL
    torch.mul(invL, n2, out=out[..., D + 1 :])
    return out, invL


def _points_backward_rows(G: Tensor, x: Tensor, invL: Tensor, cw: Tensor) -> tuple[Tensor]:
    """``G_S / L + 2 (c <G_S, x> + c G_A + G_B) x / L^2`` in ``x``'s dtype."""
    xw = x.to(invL.dtype)
    GS, GA, GB = G.split([x.shape[-1], 1, 1], dim=-1)
    coef = (2.0 * invL * invL) * torch.addcmul(GB, cw, dot(GS, xw) + GA)
    return (torch.addcmul(invL * GS, coef, xw).to(x.dtype),)


class _MidpointFinish(torch.autograd.Function):
    """:func:`~hypergeo.manifolds.ball.kernels.midpoint_finish` with a closed-form backward
    over per-row scalars: ``sums: (..., N, D + 2)`` in the working dtype, ``W`` a tensor
    ``(..., N, 1)`` or a number, ``c`` without gradient, ``dtype`` the output's."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, sums: Tensor, W: Tensor | float, c: Tensor, dtype: torch.dtype
    ) -> Tensor:
        Wt = W if isinstance(W, Tensor) else None
        cw = c.to(sums.dtype)
        if Wt is not None and Wt.dim() == sums.dim() and Wt.shape[:-1] == sums.shape[:-1]:
            rows = by_rows(_finish_rows, (sums, Wt), cw, c, dtype)
        else:  # a number, or weights broadcast over the rows: one call
            rows = _finish_rows(sums, W, cw, c, dtype)
        m, k, rm, *terms = rows
        eps = torch.finfo(dtype).eps
        ctx.projects = bool((rm > 1.0 - eps).any())
        ctx.save_for_backward(sums, Wt, c, m, k, rm, *terms)
        ctx.W, ctx.dtype = W, dtype
        return m * k if ctx.projects else m

    @staticmethod
    def backward(  # type: ignore[override]
        ctx: Any, g: Tensor
    ) -> tuple[Tensor | None, Tensor | None, None, None]:
        sums, Wt, c, *rows = ctx.saved_tensors
        if torch.is_grad_enabled():  # a differentiable backward: through the eager form
            dtype, needs = ctx.dtype, ctx.needs_input_grad
            if Wt is None:  # a number: no gradient
                W = ctx.W
                (gs,) = eager_vjp(
                    lambda s, c: kernels.midpoint_finish(s, W, c, dtype), (sums, c), needs[:1], g
                )
                return gs, None, None, None
            gs, gw = eager_vjp(
                lambda s, w, c: kernels.midpoint_finish(s, w, c, dtype), (sums, Wt, c), needs[:2], g
            )
            return gs, gw, None, None
        cw = c.to(sums.dtype)
        grad, gQ = by_rows(_finish_backward_rows, (g, sums, *rows), cw, c, ctx.projects)
        gW = None
        if ctx.needs_input_grad[1]:
            gW = (gQ * 2 * Wt).sum_to_size(Wt.shape)
        return grad, gW, None, None


def _finish_rows(
    sums: Tensor, W: Tensor | float, cw: Tensor, c: Tensor, dtype: torch.dtype
) -> tuple[Tensor, ...]:
    """The midpoint ``m`` (in ``dtype``) of rows of ``sums: (..., D + 2)``, its projection
    factor ``k`` and radius ``rm``, and the per-row scalars of the backward."""
    work = sums.dtype
    S, A, S2 = sums.split([sums.shape[-1] - 2, 1, 1], dim=-1)
    floor = 1e-300 if work == torch.float64 else torch.finfo(work).tiny
    tiny = torch.finfo(work).tiny
    Af = A.clamp_min(floor)
    SS = dot(S, S)
    spread_raw = S2 - SS / Af
    spread = spread_raw.clamp_min(0.0)
    Ap = torch.where(A.abs() < tiny, tiny, A)
    Q_raw = W * W + 4 * cw * Ap * spread
    sq = torch.sqrt(Q_raw.clamp_min(tiny))
    den = A + cw * S2 + sq
    m = (S * (2 / den)).to(dtype)
    # the projection (kernels.project_midpoint), in the output dtype; applied by the caller
    # only where a row needs it (the usual case needs none)
    eps = torch.finfo(dtype).eps
    rm = (c.sqrt() * torch.linalg.vector_norm(m, dim=-1, keepdim=True)).clamp_min(_tiny(dtype))
    k = torch.where(rm > 1.0 - eps, (1.0 - eps) / rm, 1.0)
    return m, k, rm, A, Af, Ap, SS, spread_raw, Q_raw, sq, den


def _finish_backward_rows(
    g: Tensor,
    sums: Tensor,
    m: Tensor,
    k: Tensor,
    rm: Tensor,
    A: Tensor,
    Af: Tensor,
    Ap: Tensor,
    SS: Tensor,
    spread_raw: Tensor,
    Q_raw: Tensor,
    sq: Tensor,
    den: Tensor,
    cw: Tensor,
    c: Tensor,
    projects: bool,
) -> tuple[Tensor, Tensor]:
    """``[g_S, g_A, g_S2]`` of rows and ``g_Q`` (for the weights' gradient)."""
    work = sums.dtype
    dtype = m.dtype
    eps = torch.finfo(dtype).eps
    tiny = torch.finfo(work).tiny
    floor = 1e-300 if work == torch.float64 else tiny
    S = sums[..., :-2]
    # out = k m: where the projection acts, grad_m = k (g - <g, m> m / |m|^2)
    gm = g
    if projects:
        m2 = (rm * rm / c).clamp_min(torch.finfo(dtype).tiny)
        proj = torch.where(rm > 1.0 - eps, k * dot(g, m) / m2, 0.0)
        gm = torch.addcmul(k * g, proj, m, value=-1.0)
    gm = gm.to(work)
    g_den = -2 * dot(gm, S) / (den * den)
    gQ = torch.where(Q_raw >= tiny, g_den / (2 * sq), 0.0)
    spread = spread_raw.clamp_min(0.0)
    g_spread = torch.where(spread_raw >= 0, gQ * (4 * cw) * Ap, 0.0)
    gA = g_den + torch.where(A.abs() < tiny, 0.0, gQ * (4 * cw) * spread)
    gA = gA + torch.where(A.ge(floor), g_spread * SS / (Af * Af), 0.0)
    gS2 = g_den * cw + g_spread
    D = S.shape[-1]
    grad = torch.empty_like(sums)  # [gS, gA, gS2] written in place: no cat
    torch.mul(gm, 2 / den, out=grad[..., :D]).addcmul_(-2 * g_spread / Af, S)
    grad[..., D : D + 1] = gA
    grad[..., D + 1 :] = gS2
    return grad, gQ


MIDPOINT = kernels.MidpointSteps(
    lambda x, c, work: _MidpointPoints.apply(x, c, work),
    lambda sums, W, c, dtype: _MidpointFinish.apply(sums, W, c, dtype),
)


def midpoint(x: Tensor, nb: Neighbourhoods, c: Tensor) -> Tensor:
    """The Einstein midpoint of every neighbourhood
    (:func:`~hypergeo.manifolds.ball.kernels.midpoint_ball`), its one-product tiers' steps
    the fused Functions where :func:`fusable` (the same values)."""
    return kernels.midpoint_ball(x, nb, c, MIDPOINT if fusable(c, x) else None)
