r"""Fused per-row hyperboloid arithmetic of the Riemannian optimisers: the hyperboloid's
:meth:`~hypergeo.Lorentz.row_step` (public-internal).

A row is a point ``x = (x0, x_s)`` of the hyperboloid of curvature ``-c`` (``s = sqrt(c)``,
time coordinate first, ``x0 = sqrt(1/c + |x_s|^2)``); a tangent vector ``u`` at ``x`` is
determined by its spatial part (``u0 = <x_s, u_s> / x0``), as everywhere in
:mod:`hypergeo.lorentz`. One step of Riemannian Adam or SGD is then, with per-row scalars
(``(R, 1)`` columns) formed from the Gram entries ``n2 = |x_s|^2``, ``<x_s, d_s>``,
``|d_s|^2`` and a few full-size passes over the ``(R, D)`` spatial parts:

* the Riemannian gradient ``proju(x, J g)``, ``J = diag(-1, 1, ..., 1)``:
  ``r_s = g_s + k x_s`` with ``k = c (x0 g0 + <x_s, g_s>)``;
* its squared norm (Adam's second moment, :func:`hypergeo.lorentz.inner`):
  ``|r|_x^2 = |r_s|^2 - <x_s, r_s>^2 / x0^2``;
* the exponential map along ``u = k d`` (``k`` a per-row scalar, ``rho = s |u|_x``):
  ``y_s = cosh(rho) x_s + k sinh(rho) / rho d_s``;
* the parallel transport of a tangent ``v`` along that geodesic: ``P(v) = v + <e, v>_x
  (s sinh(rho) x + (cosh(rho) - 1) e)``, ``e = u / |u|_x``, i.e. ``P(v)_s = v_s + A x_s + B d_s``
  with ``A = c k sinh(rho) / rho <d, v>_x`` and ``B = c k^2 (cosh(rho) - 1) / rho^2 <d, v>_x``
  (for ``v = d``: ``P(d)_s = cosh(rho) d_s + A x_s``);
* the retraction ``y_s = x_s + k d_s`` and the parallel transport ``x -> y`` of
  :func:`hypergeo.lorentz.transp`, ``P(v) = v + q (x + y)``, ``q = <y - x, v>_L / (1/c -
  <x, y>_L)`` with ``<y - x, v>_L = k <d_s, v_s> - (2k <x_s, d_s> + k^2 |d_s|^2) <x_s, v_s> /
  (x0 (x0 + y0))`` (no cancellation for short steps) and ``1/c - <x, y>_L = 1/c + x0 y0 -
  <x_s, y_s> >= 1/c``;
* the time coordinates last: ``y0 = sqrt(1/c + |y_s|^2)``, ``P(v)_0 = <y_s, P(v)_s> / y0``.

These closed forms are used where they are well conditioned: rows with ``c|x_s|^2 <= 16``
(within ``sinh(s r) = 4`` of the origin, geodesic radius ``2.09 / s``: the subtractions above
cancel at most ``C_x^2 <= 17`` times, and the terms of ``y_s`` and ``P(v)_s`` are at most
``cosh(2) + 4 sinh(2) < 19`` times the result's size) and steps with ``rho <= 2`` (the
landing point is then far inside the optimisers' largest radius, so the step cap never acts).
Every other row (far from the origin, long steps, non-finite steps) takes the generic path's
vector formulas of :mod:`hypergeo.lorentz` (``egrad2rgrad``, ``inner``, ``expmap`` /
``project``, the step cap ``_step_bound``, ``transp``) on its gathered rows, so the kernel is
never less accurate than the generic path. Tested against it in float64 and float32
(``tests/optim/test_lorentz_rows.py``). Rows are ``(R, D+1)`` contiguous tensors; ``c`` is a
float or a 0-d tensor.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

from .. import validation as V
from ..curvature import curvature_floor
from ..moments import adam_denominator
from . import math as L

__all__ = ["adam_rows", "sgd_rows"]

#: Rows with ``c |x_s|^2`` above this take the vector formulas (``sinh(s r) > 4``, geodesic
#: radius ``s r > 2.09``).
_MAX_SPATIAL2 = 16.0
#: Steps with ``rho = s |u|_x`` above this take the vector formulas.
_MAX_RHO = 2.0


class _Rows:
    """The per-row pieces of one step on ``x: (R, D+1)``: spatial view, ``n2 = |x_s|^2``,
    ``x0`` (recomputed from ``x_s``), ``c`` as a tensor and ``s``, and the far rows."""

    def __init__(self, x: Tensor, g: Tensor, c: Tensor | float) -> None:
        self.x = x
        self.xs = x[:, 1:]
        if isinstance(c, float):
            self.ct = torch.tensor(c, dtype=x.dtype, device=x.device)
        else:  # a learnable curvature, as Lorentz.curvature(x) gives it
            self.ct = c.to(dtype=x.dtype, device=x.device).clamp_min(curvature_floor(x.dtype))
        self.c = c if isinstance(c, float) else self.ct
        self.s = math.sqrt(c) if isinstance(c, float) else self.ct.sqrt()
        self.inv_c = 1.0 / c if isinstance(c, float) else self.ct.reciprocal()
        self.n2 = _rowdot(self.xs, self.xs)
        self.x0 = torch.add(self.n2, self.inv_c).sqrt_()
        S2 = self.n2 * self.c
        checking = V.active()
        if checking:
            dev = (x[:, :1] - self.x0).abs_().div_(self.x0).amax()
            flags = torch.stack([S2.amax(), dev, g.abs().amax()])
            worst_s2, worst_dev, worst_g = (float(t) for t in flags)
            tol = V.radius_tolerance(x.dtype, x.shape[-1])
            if not (worst_dev <= tol and math.isfinite(worst_g) and worst_s2 <= _MAX_SPATIAL2):
                # the model's own checks (a far row alone passes them)
                V.check_hyperboloid(x, self.s, "x")
                V.check_finite(g, "grad", "a gradient")
        else:
            worst_s2 = float(S2.amax())
        self.far: Tensor | None = None
        if not worst_s2 <= _MAX_SPATIAL2:
            self.far = (S2 > _MAX_SPATIAL2).view(-1).nonzero().squeeze(1)


def _rowdot(a: Tensor, b: Tensor) -> Tensor:
    """``<a_i, b_i>`` per row, ``(R, D), (R, D) -> (R, 1)``."""
    return torch.linalg.vecdot(a, b).unsqueeze(-1)


def _signed_grad(g: Tensor, x: Tensor, weight_decay: float, maximize: bool) -> Tensor:
    """``(-g if maximize else g) + weight_decay * x`` (torch's order, the generic path's)."""
    if maximize:
        g = g.neg()
    return g.add(x, alpha=weight_decay) if weight_decay != 0 else g


def _rgrad(rw: _Rows, h: Tensor, with_sq: bool) -> tuple[Tensor, Tensor | None]:
    """The spatial part of ``proju(x, J h)`` and (``with_sq``) its squared norm ``(R, 1)``."""
    xs, hs = rw.xs, h[:, 1:]
    k = torch.addcmul(_rowdot(xs, hs), rw.x0, h[:, :1]).mul_(rw.c)
    r = torch.addcmul(hs, xs, k)
    sq = None
    if with_sq:
        P = _rowdot(xs, r)
        sq = _sq(r, P, rw.x0)
    if rw.far is not None:  # the generic path's vector formulas on the far rows
        idx = rw.far
        xf = rw.x[idx]
        rf = L._egrad2rgrad(xf, h[idx], rw.ct)
        r[idx] = rf[:, 1:]
        if sq is not None:
            sq[idx] = L._inner(xf, rf, rf, rw.ct, keepdim=True)
    return r, sq


def _sq(r: Tensor, P: Tensor, x0: Tensor) -> Tensor:
    """``|r|_x^2 = |r_s|^2 - <x_s, r_s>^2 / x0^2`` (floored at 0)."""
    return torch.sub(_rowdot(r, r), P.div(x0).square_()).clamp_min_(0.0)


def _move(
    rw: _Rows,
    d: Tensor,
    k: Tensor,
    v: Tensor | None,
    vfull: Tensor | None,
    retraction: bool,
    fallback_u: Callable[[Tensor], Tensor] | None = None,
) -> None:
    """In place: ``x <- Exp_x(k d)`` (or the retraction) and ``vfull <- P_{x -> x'}(v)``.

    ``d: (R, D)`` the spatial part of the step direction, ``k: (R, 1)`` its per-row factor;
    ``v`` the spatial part of the transported tangent (``d`` itself, or another vector, or
    ``None``), ``vfull: (R, D+1)`` the tensor it lives in (its time coordinate rewritten);
    ``fallback_u(idx)``: the spatial step of rows ``idx`` as the generic path rounds it
    (default ``k d``).
    """
    x, xs, c = rw.x, rw.xs, rw.c
    Pd = _rowdot(xs, d)
    DD = _rowdot(d, d)
    x0 = rw.x0
    N2 = torch.sub(DD, Pd.div(x0).square_()).clamp_min_(0.0)  # |d|_x^2
    kk = k.abs()
    rho = N2.sqrt().mul_(kk).mul_(rw.s)  # s |u|_x
    worst = float(rho.amax())
    bad = rw.far
    if not worst <= _MAX_RHO:
        long = ((rho > _MAX_RHO) | rho.isnan()).view(-1)
        if bad is not None:
            long[bad] = True
        bad = long.nonzero().squeeze(1)
    fallback = None
    if bad is not None and bad.numel():
        xf = x[bad].clone()
        us = d[bad] * k[bad] if fallback_u is None else fallback_u(bad)
        uf = torch.cat([torch.zeros_like(us[:, :1]), us], dim=-1)
        vf = None if v is None else torch.cat([torch.zeros_like(v[bad][:, :1]), v[bad]], -1)
        fallback = (bad, xf, uf, vf)
    if retraction:
        ys = torch.addcmul(xs, d, k)
    else:
        rho_f = rho.clamp_min(torch.finfo(x.dtype).tiny)
        ch = torch.cosh(rho)
        shr = torch.sinh(rho_f).div_(rho_f)  # sinh(rho) / rho
        ys = torch.addcmul(xs * ch, d, k * shr)
    ny2 = _rowdot(ys, ys)
    y0 = torch.add(ny2, rw.inv_c).sqrt_()
    if v is not None:
        if retraction:
            # q = <y - x, v>_L / (1/c + x0 y0 - <x_s, y_s>); P(v)_s = v_s + q (2 x_s + k d_s)
            Pv = Pd if v is d else _rowdot(xs, v)
            DV = DD if v is d else _rowdot(d, v)
            dy0 = torch.addcmul(Pd * 2.0, k, DD).mul_(k).div_(x0 + y0)  # y0 - x0
            num = torch.mul(k, DV).sub_(dy0.mul_(Pv).div_(x0))
            den = torch.addcmul(x0 * y0, k, Pd, value=-1.0).sub_(rw.n2).add_(rw.inv_c)
            q = num.div_(den)
            if v is d:
                v.mul_(torch.addcmul(torch.ones_like(q), q, k)).addcmul_(xs, q, value=2.0)
            else:
                v.addcmul_(xs, q, value=2.0).addcmul_(d, q * k)
        else:
            # A = c k shr <d, v>_x, B = c k^2 (cosh rho - 1) / rho^2 <d, v>_x
            if v is d:
                A = shr.mul_(k).mul_(N2).mul_(c)
                v.mul_(ch).addcmul_(xs, A)
            else:
                DV = torch.sub(_rowdot(d, v), Pd.mul(_rowdot(xs, v)).div_(x0.square()))
                half = rho_f * 0.5
                h2 = torch.sinh(half).div_(half).square_().mul_(0.5)  # (cosh rho - 1) / rho^2
                A = shr.mul_(k).mul_(DV).mul_(c)
                B = h2.mul_(k.square()).mul_(DV).mul_(c)
                v.addcmul_(xs, A).addcmul_(d, B)
    xs.copy_(ys)
    x[:, :1] = y0
    if vfull is not None:
        vfull[:, :1] = _rowdot(ys, vfull[:, 1:]).div_(y0)
    if fallback is not None:
        _apply_fallback(rw, fallback, vfull, retraction)


def _apply_fallback(
    rw: _Rows,
    fallback: tuple[Tensor, Tensor, Tensor, Tensor | None],
    vfull: Tensor | None,
    retraction: bool,
) -> None:
    """Overwrite the flagged rows with the generic path's move (:func:`hypergeo.optim.
    _generic.move` on the hyperboloid: the map, the step cap, the transport)."""
    idx, xf, uf, vf = fallback
    ct = rw.ct
    y = L._project(xf + uf, ct) if retraction else L._expmap(xf, uf, ct)
    y = L._step_bound(y, ct)
    rw.x[idx] = y
    if vfull is not None and vf is not None:
        vfull[idx] = L._transp(xf, y, vf, ct)


def adam_rows(
    x: Tensor,
    g: Tensor,
    m: Tensor,
    v: Tensor,
    vmax: Tensor | None,
    c: Tensor | float,
    *,
    lr: float,
    beta1: float,
    beta2: float,
    eps: float,
    bias_correction1: float,
    bias_correction2: float,
    weight_decay: float,
    maximize: bool,
    retraction: bool,
) -> None:
    """One Riemannian Adam step on hyperboloid rows, in place on ``x, m, v`` (and ``vmax``).

    ``r = proju(x, J g)``, ``m <- b1 m + (1 - b1) r``, ``v <- b2 v + (1 - b2) |r|_x^2``,
    ``x <- Exp_x(-lr m_hat / (sqrt(v_hat) + eps))`` (or the retraction ``project(x + u)``),
    capped at the optimisers' largest radius, ``m <- P_{x -> x'}(m)``: the generic path's step
    (:class:`~hypergeo.optim.RiemannianAdam`). ``x, g, m: (R, D+1)`` contiguous, ``v, vmax:
    (R, 1)``, ``c`` a float or 0-d; ``g`` (the Euclidean gradient) is read only. Raises
    ``ValueError`` (value checks on) for rows off the hyperboloid or a non-finite ``g``,
    before writing anything.
    """
    if x.shape[0] == 0:
        return
    rw = _Rows(x, g, c)
    h = _signed_grad(g, x, weight_decay, maximize)
    r, sq = _rgrad(rw, h, with_sq=True)
    assert sq is not None
    ms = m[:, 1:]
    ms.mul_(beta1).add_(r, alpha=1.0 - beta1)
    denom = adam_denominator(v, vmax, sq, beta2=beta2, eps=eps, bias_correction2=bias_correction2)
    k = denom.reciprocal().mul_(-lr / bias_correction1)  # u = k m

    def generic_u(idx: Tensor) -> Tensor:  # the generic path's rounding of u
        return -lr * (ms[idx].div(bias_correction1) / denom[idx])

    _move(rw, ms, k, ms, m, retraction, generic_u)


def sgd_rows(
    x: Tensor,
    g: Tensor,
    buf_m: Tensor | None,
    c: Tensor | float,
    *,
    lr: float,
    momentum: float,
    dampening: float,
    nesterov: bool,
    weight_decay: float,
    maximize: bool,
    retraction: bool,
    first: bool,
) -> None:
    """One Riemannian SGD step on hyperboloid rows, in place on ``x`` and the momentum ``buf_m``.

    ``r = proju(x, J g)``; ``b <- mu b + (1 - dampening) r`` (``b = r`` when ``first``);
    ``d = r + mu b`` (Nesterov) or ``b``; ``x <- Exp_x(-lr d)`` (or the retraction), capped at
    the optimisers' largest radius, ``b <- P_{x -> x'}(b)``: the generic path's step
    (:class:`~hypergeo.optim.RiemannianSGD`). ``x, g, buf_m: (R, D+1)`` contiguous (``buf_m``
    ``None`` without momentum), ``c`` a float or 0-d. Raises ``ValueError`` as
    :func:`adam_rows`.
    """
    if x.shape[0] == 0:
        return
    rw = _Rows(x, g, c)
    h = _signed_grad(g, x, weight_decay, maximize)
    r, _ = _rgrad(rw, h, with_sq=False)
    k = torch.full_like(rw.n2, -lr)
    if buf_m is None:
        _move(rw, r, k, None, None, retraction)
        return
    bs = buf_m[:, 1:]
    if first:
        bs.copy_(r)
    else:
        bs.mul_(momentum).add_(r, alpha=1.0 - dampening)
    d = r.add(bs, alpha=momentum) if nesterov else bs
    _move(rw, d, k, bs, buf_m, retraction)
