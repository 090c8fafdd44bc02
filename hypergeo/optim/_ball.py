"""Fused per-row Poincaré-ball arithmetic of the Riemannian optimisers (private).

A step of Riemannian Adam or SGD on a row ``x`` of the ball of curvature ``-c`` stays in the
plane spanned by ``x`` and the step direction ``d``: the exponential map (or the retraction),
the projection and the parallel transport of the moment are all ``a x + b d`` with per-row
scalars ``a, b``. This module works out those scalars from the Gram entries ``c|x|^2``,
``c<x, d>``, ``c|d|^2`` (``(R, 1)`` each) and writes the results with a few full-size passes
over the table: no per-row ``(R, D)`` temporaries besides one buffer, and none of the
generic path's validation, broadcasting checks or ``isfinite`` sweeps over ``(R, D)``.

The formulas are those of :mod:`hypergeo.poincare` (``_expmap`` with its Möbius addition,
``_project``, ``_transp`` = ``gyr[y, -x] v L_y / L_x`` with the same non-finite fallback),
rewritten through the identities

* ``1 - c|x (+) w|^2 = L_x L_w / (L_x L_w + c|x + w|^2)`` (so ``L_y`` needs no subtraction),
* ``s|exp_x(u) - x (+) ...|``: ``w = tanh(s|u| / L_x) u / (s|u|)``, ``s|w| = tanh(s|u| / L_x)``,

and are tested against the generic path and geoopt in float64 (``tests/optim``).
Rows are ``(R, D)`` contiguous views; ``c`` is a 0-d tensor or an ``(R, 1)`` column.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..manifolds import Manifold, PoincareBall
from ..manifolds import poincare as P

__all__ = ["adam_rows", "curvature", "is_ball", "sgd_rows"]


def is_ball(manifold: object) -> bool:
    """``True`` for hypergeo's own ball (exact type: a subclass may override the maths)."""
    return type(manifold) is PoincareBall


def curvature(manifold: Manifold, like: Tensor) -> Tensor:
    """``c`` of a :class:`~hypergeo.PoincareBall` as a detached 0-d tensor like ``like``."""
    return manifold._curv(like).detach()


#: Tables with at least this many entries reduce rows by a matrix-vector product.
_MV_MIN_NUMEL = 1 << 15


def _rowdot(a: Tensor, b: Tensor, buf: Tensor, ones: Tensor | None) -> Tensor:
    """``<a_i, b_i>`` per row, ``(R, D), (R, D) -> (R, 1)``.

    With ``ones`` (a ``(D, 1)`` column of ones): an elementwise product into ``buf`` and a
    matrix-vector product, ~1.5x faster on CPU than ``(a * b).sum(-1)`` for a large table
    with small ``D``; without it (small tables, where the op count matters), the sum.
    """
    if ones is None:
        return torch.mul(a, b, out=buf).sum(dim=-1, keepdim=True)
    torch.mul(a, b, out=buf)
    return buf @ ones


def _conformal(sx: Tensor, half_eps: float) -> Tensor:
    """``L = (1 - s|x|)(1 + s|x|)`` from ``s|x|``, floored as :mod:`hypergeo.poincare` does."""
    return (1.0 - sx).clamp_min_(half_eps).mul_(1.0 + sx)


def _step_rows(
    x: Tensor,
    d: Tensor,
    k: Tensor,
    v: Tensor | None,
    X: Tensor,
    L: Tensor,
    c: Tensor,
    retraction: bool,
    buf: Tensor,
    ones: Tensor | None,
) -> None:
    """In place: ``x <- Exp_x(k d)`` (or ``project(x + k d)``), ``v <- P_{x -> x'}(v)``.

    ``x, d, v: (R, D)``; ``k, X = c|x|^2, L = L_x: (R, 1)``. ``v`` may be ``d`` itself
    (Adam transports the direction it stepped along) or ``None`` (no transport).
    """
    finfo = torch.finfo(x.dtype)
    half_eps, tiny = finfo.eps / 2, finfo.tiny
    Q = _rowdot(x, d, buf, ones).mul_(c)  # c<x, d>
    M = _rowdot(d, d, buf, ones).mul_(c)  # c|d|^2
    if retraction:
        # y = x + k d; c|y|^2 = X + k (2Q + k M); y - x = k d exactly
        sy = torch.addcmul(X, k, torch.addcmul(2 * Q, k, M)).clamp_min_(0.0).sqrt_()
        score = sy / (1.0 - _NEAR_ULPS * finfo.eps)
        Am1, B = None, k
    else:
        # u = k d; w = t d with s|w| = tanh(s|u| / L_x); then y = x (+) w = alpha x + beta d
        su = M.sqrt().mul_(k.abs()).clamp_min_(tiny)
        tau = torch.tanh(su / L)
        t = (tau / su).mul_(k)
        Lw = _conformal(tau, half_eps)
        Z = torch.addcmul(X, t, torch.addcmul(2 * Q, t, M)).clamp_min_(0.0)  # c|x + w|^2
        den = torch.addcmul(Z, L, Lw).clamp_min_(tiny)
        a = L / den
        Am1 = a * (1.0 - Lw)  # alpha - 1 = L_x (1 - L_w) / den, exactly
        B = a * t
        Ly = a * Lw  # 1 - c|y|^2 without cancellation
        sy = (1.0 - Ly).clamp_min_(0.0).sqrt_()
        # c|x + w|^2 from the Gram entries cancels when w ~ -x (a long step towards the
        # origin from near the boundary): flag rows where that error reaches den
        pieces = torch.addcmul(X, t.abs(), torch.addcmul(2 * Q.abs(), t.abs(), M))
        score = torch.maximum(
            pieces.div_(den).mul_(1.0 / _MAX_CANCELLATION), sy / (1.0 - _NEAR_ULPS * finfo.eps)
        )
    # Rows that end within a few rounding steps of the boundary (where the projection acts)
    # or that are ill-conditioned in this basis take the generic path's vector formulas.
    fallback = _gather_fallback(score, x, d, k, v, c)
    if v is None:  # x <- x + (A - 1) x + B d
        if Am1 is not None:
            x.addcmul_(x, Am1)
        x.addcmul_(d, B)
        _apply_fallback(fallback, x, v, retraction)
        return
    if Am1 is None:  # retraction: L_y of y = x + k d
        Ly = _conformal(sy, half_eps)
        Am1 = torch.zeros_like(k)
    # Gram entries of z = y - x = (A - 1) x + B d, all scaled by c
    ZX = torch.addcmul(Am1 * X, B, Q)  # c<z, x>
    ZD = torch.addcmul(Am1 * Q, B, M)  # c<z, d>
    ZZ = torch.addcmul(Am1 * ZX, B, ZD)  # c|z|^2
    YY = 1.0 - Ly  # c|y|^2
    YZ = ZX + ZZ  # c<y, z>
    two_over_den = torch.addcmul(ZZ, Ly, L).clamp_min_(tiny).reciprocal_().mul_(2.0)
    f = Ly / L  # lambda_x / lambda_y
    if v is d:
        ZV, YV = ZD, Q + ZD  # c<z, v>, c<y, v>
    else:
        QV = _rowdot(x, v, buf, ones).mul_(c)
        DV = _rowdot(d, v, buf, ones).mul_(c)
        ZV = torch.addcmul(Am1 * QV, B, DV)
        YV = QV + ZV
    # gyr[y, -x] v = v + ag y + bg z (the closed form of poincare._gyration, c-scaled). Its
    # denominator L_y L_x + c|y - x|^2 >= L_y L_x > eps^2 / 4 has no cancellation, so the
    # generic path's fallback for non-finite rows is not needed here.
    ag = torch.add(Ly, YZ, alpha=2.0).mul_(ZV).sub_(YV * ZZ).mul_(two_over_den)
    nbg = torch.addcmul(Ly * YV, YY, ZV).mul_(two_over_den)  # -bg
    # P(v) = f [(ag A + bg (A - 1)) x + (ag + bg) B d + v] = f [(ag + s) x + s B d + v]
    agbg = ag - nbg  # s = ag + bg
    cx = torch.addcmul(ag, agbg, Am1).mul_(f)
    cd = agbg.mul_(B).mul_(f)
    # y = x + (A - 1) x + B d into buf, then v (which needs the old x), then x
    torch.addcmul(x, x, Am1, out=buf).addcmul_(d, B)
    if v is d:
        v.mul_(cd.add_(f)).addcmul_(x, cx)
    else:
        v.mul_(f).addcmul_(x, cx).addcmul_(d, cd)
    x.copy_(buf)
    _apply_fallback(fallback, x, v, retraction)


#: A fused row is recomputed by the generic path when the pieces of ``c|x + w|^2`` exceed
#: the Möbius denominator this many times (error > 16 eps / den) ...
_MAX_CANCELLATION = 16.0
#: ... or when it lands beyond ``s|y| = 1 - 8 eps``, where the projection may act.
_NEAR_ULPS = 8.0
_Fallback = tuple[Tensor, Tensor, Tensor, Tensor | None, Tensor] | None


def _gather_fallback(
    score: Tensor, x: Tensor, d: Tensor, k: Tensor, v: Tensor | None, c: Tensor
) -> _Fallback:
    """Inputs (copies) of the rows with ``score > 1``, or ``None`` if there are none.

    One float reduction and one host read per chunk: cheaper on CPU than a boolean mask.
    """
    if not float(score.max()) > 1.0:
        return None
    idx = (score.view(-1) > 1.0).nonzero().squeeze(1)
    u = d[idx] * k[idx]
    vf = None if v is None else v[idx]
    return idx, x[idx], u, vf, (c if c.dim() == 0 else c[idx])


def _apply_fallback(fallback: _Fallback, x: Tensor, v: Tensor | None, retraction: bool) -> None:
    """Overwrite the flagged rows with the generic path's step (:func:`_generic.move`)."""
    if fallback is None:
        return
    idx, xf, u, vf, cf = fallback
    y = P.project(xf + u, c=cf) if retraction else P.expmap(xf, u, c=cf)
    x[idx] = y
    if v is not None and vf is not None:
        moved = P.transp(xf, y, vf, c=cf)
        plain = vf * (P.lambda_x(xf, c=cf, keepdim=True) / P.lambda_x(y, c=cf, keepdim=True))
        v[idx] = torch.where(torch.isfinite(moved).all(dim=-1, keepdim=True), moved, plain)


def _signed_grad(g: Tensor, x: Tensor, weight_decay: float, maximize: bool) -> tuple[Tensor, float]:
    """``(h, sign)`` with ``sign * h = (-g if maximize else g) + weight_decay * x`` (torch's
    order); without weight decay ``h`` is ``g`` itself (no copy) and the sign is folded in."""
    if weight_decay == 0:
        return g, (-1.0 if maximize else 1.0)
    if maximize:
        return torch.add(g, x, alpha=-weight_decay).neg_(), 1.0
    return g.add(x, alpha=weight_decay), 1.0


def _prepare(
    x: Tensor, c: Tensor, buf: Tensor, ones: Tensor | None
) -> tuple[Tensor, Tensor, Tensor]:
    """``X = c|x|^2``, ``L_x`` and ``q = (L_x / 2)^2`` (egrad2rgrad's factor), ``(R, 1)``."""
    X = _rowdot(x, x, buf, ones).mul_(c)
    L = _conformal(X.sqrt(), torch.finfo(x.dtype).eps / 2)
    q = L.square().mul_(0.25)
    return X, L, q


#: Bytes of one ``(rows, 1)`` column of a chunk. The per-row scalars are ~40 such columns
#: alive at once; below glibc's default mmap threshold (128 KiB) they are recycled from the
#: heap instead of being mapped (and page-faulted in) afresh for every op, which made the
#: unchunked step of a (100000, 10) table ~3x slower than its arithmetic.
_CHUNK_COLUMN_BYTES = 1 << 16


def _chunks(x: Tensor) -> tuple[int, Tensor, Tensor | None]:
    """Rows per chunk, the ``(chunk, D)`` scratch buffer and the ones column of ``_rowdot``."""
    rows = x.shape[0]
    chunk = max(1, _CHUNK_COLUMN_BYTES // x.element_size())
    chunk = min(rows, chunk) if x.device.type == "cpu" else rows
    buf = torch.empty((chunk, x.shape[1]), dtype=x.dtype, device=x.device)
    ones = None
    if buf.numel() >= _MV_MIN_NUMEL:
        ones = torch.ones(x.shape[1], 1, dtype=x.dtype, device=x.device)
    return chunk, buf, ones


def _col(c: Tensor, a: int, b: int) -> Tensor:
    """Rows ``a:b`` of a per-row curvature column, or ``c`` itself when it is 0-d."""
    return c if c.dim() == 0 else c[a:b]


def adam_rows(
    x: Tensor,
    g: Tensor,
    m: Tensor,
    v: Tensor,
    vmax: Tensor | None,
    c: Tensor,
    **kw: float | bool,
) -> None:
    """One Riemannian Adam step on ball rows, in place on ``x, m, v`` (and ``vmax``).

    ``r = (L_x/2)^2 g``, ``m <- b1 m + (1 - b1) r``, ``v <- b2 v + (1 - b2) |r|_x^2``,
    ``x <- Exp_x(-lr m_hat / (sqrt(v_hat) + eps))`` (or the retraction), ``m <- P(m)``;
    ``x, g, m: (R, D)`` contiguous, ``v, vmax: (R, 1)``, ``c`` 0-d or ``(R, 1)``; ``g`` (the
    Euclidean gradient) is read only. Keywords: those of :func:`_adam_chunk`.
    """
    chunk, buf, ones = _chunks(x)
    for a in range(0, x.shape[0], chunk):
        b = min(a + chunk, x.shape[0])
        _adam_chunk(
            x[a:b],
            g[a:b],
            m[a:b],
            v[a:b],
            None if vmax is None else vmax[a:b],
            _col(c, a, b),
            buf=buf[: b - a],
            ones=ones,
            **kw,
        )


def sgd_rows(x: Tensor, g: Tensor, buf_m: Tensor | None, c: Tensor, **kw: float | bool) -> None:
    """One Riemannian SGD step on ball rows, in place on ``x`` and the momentum ``buf_m``.

    ``x, g, buf_m: (R, D)`` contiguous, ``c`` 0-d or ``(R, 1)``. Keywords: those of
    :func:`_sgd_chunk`.
    """
    chunk, buf, ones = _chunks(x)
    for a in range(0, x.shape[0], chunk):
        b = min(a + chunk, x.shape[0])
        _sgd_chunk(
            x[a:b],
            g[a:b],
            None if buf_m is None else buf_m[a:b],
            _col(c, a, b),
            buf=buf[: b - a],
            ones=ones,
            **kw,
        )


def _adam_chunk(
    x: Tensor,
    g: Tensor,
    m: Tensor,
    v: Tensor,
    vmax: Tensor | None,
    c: Tensor,
    *,
    buf: Tensor,
    ones: Tensor | None,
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
    """:func:`adam_rows` on one chunk of rows; ``buf: (R, D)`` scratch."""
    g, sign = _signed_grad(g, x, weight_decay, maximize)
    X, L, q = _prepare(x, c, buf, ones)
    G = _rowdot(g, g, buf, ones)
    m.mul_(beta1).addcmul_(g, q, value=sign * (1.0 - beta1))
    v.mul_(beta2).addcmul_(q, G, value=1.0 - beta2)  # |r|_x^2 = lambda^2 |q g|^2 = q |g|^2
    second = v
    if vmax is not None:
        torch.maximum(vmax, v, out=vmax)
        second = vmax
    k = (second / bias_correction2).sqrt_().add_(eps).reciprocal_().mul_(-lr / bias_correction1)
    _step_rows(x, m, k, m, X, L, c, retraction, buf, ones)


def _sgd_chunk(
    x: Tensor,
    g: Tensor,
    buf_m: Tensor | None,
    c: Tensor,
    *,
    buf: Tensor,
    ones: Tensor | None,
    lr: float,
    momentum: float,
    dampening: float,
    nesterov: bool,
    weight_decay: float,
    maximize: bool,
    retraction: bool,
    first: bool,
) -> None:
    """:func:`sgd_rows` on one chunk: ``r = (L_x/2)^2 g``; ``b <- mu b + (1 - dampening) r``
    (``b = r`` when ``first``); ``d = r + mu b`` (Nesterov) or ``b``; ``x <- Exp_x(-lr d)``,
    ``b <- P(b)``. ``buf_m`` is ``None`` without momentum.
    """
    g, sign = _signed_grad(g, x, weight_decay, maximize)
    X, L, q = _prepare(x, c, buf, ones)
    if buf_m is None:  # x <- Exp_x(-lr q g)
        _step_rows(x, g, q.mul_(-lr * sign), None, X, L, c, retraction, buf, ones)
        return
    if first:
        torch.mul(g, q, out=buf_m)
        if sign < 0:
            buf_m.neg_()
    else:
        buf_m.mul_(momentum).addcmul_(g, q, value=sign * (1.0 - dampening))
    if nesterov:
        d = torch.mul(g, q.mul_(sign)).add_(buf_m, alpha=momentum)
        _step_rows(x, d, torch.full_like(q, -lr), buf_m, X, L, c, retraction, buf, ones)
    else:
        _step_rows(x, buf_m, torch.full_like(q, -lr), buf_m, X, L, c, retraction, buf, ones)
