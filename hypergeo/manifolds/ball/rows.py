"""Fused per-row Poincaré-ball arithmetic of the Riemannian optimisers: the ball's
:meth:`~hypergeo.PoincareBall.row_step` (public-internal).

A step of Riemannian Adam or SGD on a row ``x`` of the ball of curvature ``-c`` (``s =
sqrt(c)``) stays in the plane spanned by ``x`` and the step direction ``d``: the exponential
map (or the retraction) and the parallel transport of the moment are ``a x + b d`` with
per-row scalars ``a, b``. This module works those scalars out from the Gram entries
``X = c|x|^2``, ``Q = c<x, d>``, ``M = c|d|^2`` (``(R, 1)`` columns) and writes the results
with a few full-size passes over the table: one ``(R, D)`` scratch buffer, and none of the
generic path's validation, broadcasting checks or ``isfinite`` sweeps over ``(R, D)``.

The maths is that of :mod:`hypergeo.poincare` (``expmap`` = ``x (+) tanh(s|u| / L_x) u /
(s|u|)``, ``transp`` = ``gyr[y, -x] v L_y / L_x`` by Ungar's closed form), rewritten with

* ``s|w| = tanh(s|u| / L_x)`` for the second summand ``w`` of the exponential map,
* ``1 - c|x (+) w|^2 = L_x L_w / (L_x L_w + c|x + w|^2)``, so ``L_y`` needs no subtraction.

Rows where this basis is ill-conditioned (``c|x + w|^2`` from Gram entries cancels when a
long step runs from near the boundary towards the origin: the Möbius denominator is then
small) or that land within ``8 eps`` of the boundary (where the projection acts) are
recomputed with :mod:`hypergeo.poincare`'s vector formulas, so the kernel is never less
accurate than the generic path. Tested against it, against mpmath and against geoopt in
float64 (``tests/optim``). Rows are ``(R, D)`` contiguous views; ``c`` is a float or a 0-d tensor.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import torch
from torch import Tensor

from ..moments import adam_denominator
from . import math as P

__all__ = ["adam_rows", "sgd_rows"]


def _scale_by(t: Tensor, c: Tensor | float) -> Tensor:
    """``t *= c`` in place, skipped for the default ``c = 1``."""
    return t if isinstance(c, float) and c == 1.0 else t.mul_(c)


#: Tables with at least this many entries reduce rows by a matrix-vector product.
_MV_MIN_NUMEL = 1 << 15
#: Rows whose Möbius denominator ``L_x L_w + c|x + w|^2`` is below this take the vector
#: formulas: its Gram-entry pieces sum to at most ``(s|x| + s|w|)^2 < 4``, so the relative
#: error of the denominator stays below ``16 eps``.
_MIN_DEN = 0.25
#: Retraction rows with ``s|u|`` above this take the vector formulas (see ``_step_rows``).
_MAX_RETRACTION_STEP = 0.4
#: Adam keeps ``m / beta1`` during the step (one pass less) for ``beta1`` at least this.
_MIN_FOLDED_BETA1 = 1e-3
#: ... as do rows that land beyond ``s|y| = 1 - 8 eps`` (``L_y < 16 eps``).
_NEAR_ULPS = 8.0
#: Bytes of one ``(rows, 1)`` column of a chunk (262 144 float32 rows: a (100000, 10) table
#: is one chunk). Each chunk costs ~45 column ops; at the former 124 KiB (below glibc's 128
#: KiB mmap threshold) that table took four chunks. Interleaved in one process on the 2-core
#: dev box, loaded (load average ~4): 12.6 ms per step at 124 KiB, 11.5 ms at 1 MiB; minor
#: page faults per step 0 at 124 KiB, 0-49 at 1 MiB.
_CHUNK_COLUMN_BYTES = 1 << 20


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


def _step_rows(
    x: Tensor,
    d: Tensor,
    eta: float,
    scale: Tensor | None,
    v: Tensor | None,
    X: Tensor,
    L: Tensor,
    c: Tensor | float,
    retraction: bool,
    buf: Tensor,
    ones: Tensor | None,
    v_scale: float = 1.0,
) -> None:
    """In place: ``x <- Exp_x(u)`` (or ``project(x + u)``), ``v <- v_scale P_{x -> x'}(v)``,
    with ``u = -eta * scale * d``.

    ``x, d, v: (R, D)``; ``scale, X = c|x|^2, L = L_x: (R, 1)``; ``eta >= 0``; ``scale``
    ``None`` means 1. ``v`` may be ``d`` itself (Adam transports the direction it stepped
    along) or ``None`` (no transport).
    """
    finfo = torch.finfo(x.dtype)
    eps, tiny = finfo.eps, finfo.tiny
    Q = _scale_by(_rowdot(x, d, buf, ones), c)  # c<x, d>
    M = _scale_by(_rowdot(d, d, buf, ones), c)  # c|d|^2
    if retraction:
        # y = x + k d, k = -eta * scale; c|y|^2 = X + 2k (Q + k M / 2); y - x = k d exactly
        k = torch.full_like(X, -eta) if scale is None else scale * -eta
        Y = torch.addcmul(X, k, torch.addcmul(Q, k, M, value=0.5), value=2.0)
        sy = Y.clamp_min_(0.0).sqrt_()
        # the pieces of c|y|^2 sum to at most (s|x| + s|u|)^2: below 2 for s|u| <= 0.4, so
        # that s|y| is good to a few eps; longer steps and boundary landings take the vectors
        su = M.sqrt().mul_(k.abs())
        near = 1.0 - _NEAR_ULPS * eps
        fallback = _gather_fallback(
            not (float(sy.max()) <= near and float(su.max()) <= _MAX_RETRACTION_STEP),
            x,
            d,
            k,
            v,
            c,
            lambda: (sy > near) | (su > _MAX_RETRACTION_STEP) | sy.isnan(),
        )
        Am1, B = None, k
        if v is not None:
            Ly = torch.rsub(sy.square(), 1.0).clamp_min_(eps)
    else:
        # w = t d with s|w| = tau = tanh(s|u| / L_x); y = x (+) w = (1 + Am1) x + B d
        sqrtM = M.sqrt().clamp_min_(tiny)
        su = sqrtM * eta if scale is None else torch.mul(scale, sqrtM).mul_(eta)  # s|u|
        tau = torch.tanh(su.div_(L))
        t = tau.div(sqrtM).neg_()
        tau2 = tau.square_()
        Lw = torch.rsub(tau2, 1.0).clamp_min_(eps)
        Z = torch.addcmul(X, t, torch.addcmul(Q, t, M, value=0.5), value=2.0)  # c|x + w|^2
        den = torch.addcmul(Z, L, Lw)  # L_x L_w + c|x + w|^2
        rden = den.reciprocal()  # one division for a, f and the transport's h
        a = L * rden
        Am1 = a * tau2  # alpha - 1 = L_x (1 - L_w) / den, exactly
        B = a * t
        Ly = a * Lw  # 1 - c|y|^2 without cancellation
        bad = not (float(den.min()) >= _MIN_DEN and float(Ly.min()) >= 2 * _NEAR_ULPS * eps)
        fallback = _gather_fallback(
            bad,
            x,
            d,
            None,
            v,
            c,
            lambda: (den < _MIN_DEN) | (Ly < 2 * _NEAR_ULPS * eps) | den.isnan(),
            eta=eta,
            scale=scale,
        )
    if v is None:  # x <- x + (A - 1) x + B d
        if Am1 is not None:
            x.addcmul_(x, Am1)
        x.addcmul_(d, B)
        _apply_fallback(fallback, x, v, retraction)
        return
    # f = v_scale L_y / L_x, the transport's conformal factor (L_w / den on the exponential map)
    f = Ly.div(L) if Am1 is None else Lw * rden
    if v_scale != 1.0:
        f.mul_(v_scale)
    if Am1 is None:
        cx, cd, cv = _transport_retraction(x, d, v, B, X, Q, M, L, Ly, f, c, buf, ones)
    else:
        cx, cd, cv = _transport_expmap(x, d, v, t, rden, X, Q, M, f, c, buf, ones)
    # y = A x + B d in place, then P(v) = cx x + cd d + cv v from y: x = (y - B d) / A, so
    # P(v) = cy y + (cd - cy B) d + cv v with cy = cx / A (an identity: no scratch copy of x;
    # y's rounding enters P(v) times cx, a factor that vanishes with the step)
    if Am1 is None:
        x.addcmul_(d, B)
        cy = cx
    else:
        x.addcmul_(x, Am1).addcmul_(d, B)
        cy = cx.div_(Am1 + 1.0)
    if cd is None:  # v is d
        v.mul_(cv.addcmul_(cy, B, value=-1.0)).addcmul_(x, cy)
    else:
        v.mul_(cv).addcmul_(x, cy).addcmul_(d, cd.addcmul_(cy, B, value=-1.0))
    _apply_fallback(fallback, x, v, retraction, v_scale)


def _transport_expmap(
    x: Tensor,
    d: Tensor,
    v: Tensor,
    t: Tensor,
    rden: Tensor,
    X: Tensor,
    Q: Tensor,
    M: Tensor,
    f: Tensor,
    c: Tensor | float,
    buf: Tensor,
    ones: Tensor | None,
) -> tuple[Tensor, Tensor | None, Tensor]:
    """``(cx, cd, cv)`` with ``P(v) = cx x + cd d + cv v`` for ``y = x (+) t d``, each times
    the caller's ``v_scale`` (folded into ``f = v_scale L_y / L_x``).

    ``gyr[x (+) w, -x] = gyr[x, w]`` (a gyrogroup identity), so with Ungar's closed form for
    ``gyr[x, w] v`` and ``w = t d`` everything is in Gram entries already at hand:
    ``P(v) = f (v + 2 (A x + B t d) / den)``, ``f = L_y / L_x``, ``den = 1 + 2c<x, w> +
    c^2 |x|^2 |w|^2``, ``A = t c<d, v> (1 + 2 t Q) - t^2 M c<x, v>``,
    ``B = -(t c<d, v> X + c<x, v>)``; for ``v = d``: ``A = t M (1 + t Q)``, ``B = -(t M X +
    Q)``; ``rden = 1 / den`` (the caller's ``L_x L_w + c|x + w|^2``, the same number). No
    cancellation: ``den >= 1/4`` on this path and ``A`` vanishes with the step.
    """
    h = torch.mul(f, rden).mul_(2.0)  # 2 f / den
    if v is d:
        tM = t * M
        A = torch.mul(t, Q).add_(1.0).mul_(tM)
        nB = torch.addcmul(Q, tM, X)  # -B
        return h.mul(A), None, torch.addcmul(f, h, t * nB, value=-1.0)
    QV = _scale_by(_rowdot(x, v, buf, ones), c)
    DV = _scale_by(_rowdot(d, v, buf, ones), c)
    tDV = t * DV
    A = torch.addcmul(tDV, tDV, t * Q, value=2.0).sub_(t.square().mul_(M).mul_(QV))
    nB = torch.addcmul(QV, tDV, X)
    return h * A, h.mul_(t).mul_(nB).neg_(), f


def _transport_retraction(
    x: Tensor,
    d: Tensor,
    v: Tensor,
    k: Tensor,
    X: Tensor,
    Q: Tensor,
    M: Tensor,
    L: Tensor,
    Ly: Tensor,
    f: Tensor,
    c: Tensor | float,
    buf: Tensor,
    ones: Tensor | None,
) -> tuple[Tensor, Tensor | None, Tensor]:
    """``(cx, cd, cv)`` with ``P(v) = cx x + cd d + cv v`` for ``y = x + k d``, each times
    the caller's ``v_scale`` (folded into ``f = v_scale L_y / L_x``).

    ``P(v) = f gyr[y, -x] v`` by :func:`hypergeo.poincare.gyration`'s closed form written
    with ``z = y - x = k d`` (c-scaled Gram entries): ``gyr[y, -x] v = v + ag y + bg z``,
    ``ag = 2h ((L_y + 2 c<y, z>) c<z, v> - c<y, v> c|z|^2)``, ``bg = -2h (L_y c<y, v> +
    c|y|^2 c<z, v>)``, ``h = 1 / (L_y L_x + c|z|^2)``.
    """
    ZX, ZD = k * Q, k * M  # c<z, x>, c<z, d>
    ZZ = k * ZD  # c|z|^2
    YY = torch.rsub(Ly, 1.0)  # c|y|^2
    YZ = ZX + ZZ  # c<y, z>
    h = torch.addcmul(ZZ, Ly, L).reciprocal_()
    if v is d:
        ZV, YV = ZD, Q + ZD  # c<z, v>, c<y, v>
    else:
        QV = _scale_by(_rowdot(x, v, buf, ones), c)
        ZV = k * _scale_by(_rowdot(d, v, buf, ones), c)
        YV = QV + ZV
    nag = torch.addcmul(YV * ZZ, torch.add(Ly, YZ, alpha=2.0), ZV, value=-1.0).mul_(h)  # -ag/2
    nbg = torch.addcmul(Ly * YV, YY, ZV).mul_(h)  # -bg/2
    # P(v) = f [v + ag x + (ag + bg) k d]
    s = nag.add(nbg).mul_(-2.0)  # ag + bg
    cx = nag.mul_(-2.0).mul_(f)
    cd = s.mul_(k).mul_(f)
    if v is d:
        return cx, None, cd.add_(f)
    return cx, cd, f


_Fallback = tuple[Tensor, Tensor, Tensor, Tensor | None, Tensor | float] | None


def _gather_fallback(
    any_bad: bool,
    x: Tensor,
    d: Tensor,
    k: Tensor | None,
    v: Tensor | None,
    c: Tensor | float,
    mask: Callable[[], Tensor],
    eta: float = 0.0,
    scale: Tensor | None = None,
) -> _Fallback:
    """Inputs (copies) of the flagged rows, or ``None`` when no row is (the common case:
    the flag is two reductions read on the host per chunk, no boolean ``(R, 1)`` ops)."""
    if not any_bad:
        return None
    idx = mask().view(-1).nonzero().squeeze(1)
    if k is None:
        u = d[idx] * -eta if scale is None else d[idx] * (scale[idx] * -eta)
    else:
        u = d[idx] * k[idx]
    vf = None if v is None else v[idx]
    return idx, x[idx], u, vf, c


def _apply_fallback(
    fallback: _Fallback, x: Tensor, v: Tensor | None, retraction: bool, v_scale: float = 1.0
) -> None:
    """Overwrite the flagged rows with the generic path's step (:func:`_generic.move`)."""
    if fallback is None:
        return
    idx, xf, u, vf, cf = fallback
    y = P.project(xf + u, c=cf) if retraction else P.expmap(xf, u, c=cf)
    # poincare.project aims at s|y| = 1 - eps, which a rounding of the rescale (or of the
    # caller's own s|y|) can put a unit in the last place past 1: aim 4 eps lower instead
    limit = 1.0 - 4 * torch.finfo(y.dtype).eps
    sy = torch.linalg.vector_norm(y, dim=-1, keepdim=True).mul_(
        math.sqrt(cf) if isinstance(cf, float) else cf.sqrt()
    )
    y = y * (limit / sy.clamp_min(limit))
    x[idx] = y
    if v is not None and vf is not None:
        moved = P.transp(xf, y, vf, c=cf)
        plain = vf * (P.lambda_x(xf, c=cf, keepdim=True) / P.lambda_x(y, c=cf, keepdim=True))
        moved = torch.where(torch.isfinite(moved).all(dim=-1, keepdim=True), moved, plain)
        v[idx] = moved if v_scale == 1.0 else moved * v_scale


def _signed_grad(g: Tensor, x: Tensor, weight_decay: float, maximize: bool) -> tuple[Tensor, float]:
    """``(h, sign)`` with ``sign * h = (-g if maximize else g) + weight_decay * x`` (torch's
    order); without weight decay ``h`` is ``g`` itself (no copy) and the sign is folded in."""
    if weight_decay == 0:
        return g, (-1.0 if maximize else 1.0)
    if maximize:
        return torch.add(g, x, alpha=-weight_decay).neg_(), 1.0
    return g.add(x, alpha=weight_decay), 1.0


def _prepare(
    x: Tensor, c: Tensor | float, buf: Tensor, ones: Tensor | None
) -> tuple[Tensor, Tensor]:
    """``X = c|x|^2`` and ``L_x = 1 - c|x|^2`` floored at ``eps``, ``(R, 1)``.

    ``1 - X`` and the factored ``(1 - s|x|)(1 + s|x|)`` carry the same absolute error
    (``|x|`` is rounded either way); the floor keeps ``L_x > 0`` on the boundary.
    """
    X = _scale_by(_rowdot(x, x, buf, ones), c)
    L = torch.rsub(X, 1.0).clamp_min_(torch.finfo(x.dtype).eps)
    return X, L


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


def _rows(buf: Tensor, n: int) -> Tensor:
    """The first ``n`` rows of the scratch buffer (itself when it has ``n`` rows)."""
    return buf if buf.shape[0] == n else buf[:n]


def _slices(
    rows: int, chunk: int, *tensors: Tensor | None
) -> Iterator[tuple[int, int, tuple[Tensor | None, ...]]]:
    """``(a, b, views)`` for each chunk of rows (the tensors themselves for one chunk)."""
    if chunk >= rows:
        yield 0, rows, tensors
        return
    for a in range(0, rows, chunk):
        b = min(a + chunk, rows)
        yield a, b, tuple(None if t is None else t[a:b] for t in tensors)


def adam_rows(
    x: Tensor,
    g: Tensor,
    m: Tensor,
    v: Tensor,
    vmax: Tensor | None,
    c: Tensor | float,
    **kw: float | bool,
) -> None:
    """One Riemannian Adam step on ball rows, in place on ``x, m, v`` (and ``vmax``).

    ``r = (L_x/2)^2 g``, ``m <- b1 m + (1 - b1) r``, ``v <- b2 v + (1 - b2) |r|_x^2``,
    ``x <- Exp_x(-lr m_hat / (sqrt(v_hat) + eps))`` (or the retraction), ``m <- P(m)``;
    ``x, g, m: (R, D)`` contiguous, ``v, vmax: (R, 1)``, ``c`` a float or 0-d; ``g`` (the Euclidean
    gradient) is read only. Keywords: those of :func:`_adam_chunk`.
    """
    chunk, buf, ones = _chunks(x)
    for a, b, (xs, gs, ms, vs, vms) in _slices(x.shape[0], chunk, x, g, m, v, vmax):
        _adam_chunk(xs, gs, ms, vs, vms, c, buf=_rows(buf, b - a), ones=ones, **kw)


def sgd_rows(
    x: Tensor, g: Tensor, buf_m: Tensor | None, c: Tensor | float, **kw: float | bool
) -> None:
    """One Riemannian SGD step on ball rows, in place on ``x`` and the momentum ``buf_m``.

    ``x, g, buf_m: (R, D)`` contiguous, ``c`` a float or 0-d. Keywords: those of :func:`_sgd_chunk`.
    """
    chunk, buf, ones = _chunks(x)
    for a, b, (xs, gs, bs) in _slices(x.shape[0], chunk, x, g, buf_m):
        _sgd_chunk(xs, gs, bs, c, buf=_rows(buf, b - a), ones=ones, **kw)


def _adam_chunk(
    x: Tensor,
    g: Tensor,
    m: Tensor,
    v: Tensor,
    vmax: Tensor | None,
    c: Tensor | float,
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
    X, L = _prepare(x, c, buf, ones)
    L2 = L.square()  # r = (L_x / 2)^2 g and |r|_x^2 = (L_x / 2)^2 |g|^2
    G = _rowdot(g, g, buf, ones)
    eta = lr / bias_correction1
    if beta1 >= _MIN_FOLDED_BETA1:
        # m_new = b1 (m + (1 - b1) / b1 r): keep m~ = m_new / b1 in m (one pass less) and
        # fold b1 into the step length and the transport's coefficients
        m.addcmul_(g, L2, value=0.25 * sign * (1.0 - beta1) / beta1)
        eta, v_scale = eta * beta1, beta1
    else:
        m.mul_(beta1).addcmul_(g, L2, value=0.25 * sign * (1.0 - beta1))
        v_scale = 1.0
    denom = adam_denominator(
        v,
        vmax,
        L2,
        beta2=beta2,
        eps=eps,
        bias_correction2=bias_correction2,
        sq_factor=G,
        sq_scale=0.25,
    )
    _step_rows(x, m, eta, denom.reciprocal_(), m, X, L, c, retraction, buf, ones, v_scale)


def _sgd_chunk(
    x: Tensor,
    g: Tensor,
    buf_m: Tensor | None,
    c: Tensor | float,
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
    X, L = _prepare(x, c, buf, ones)
    q = L.square().mul_(0.25 * sign)  # r = q g
    if buf_m is None:  # x <- Exp_x(-lr q g)
        if sign < 0:
            g, q = g.neg(), q.neg_()
        _step_rows(x, g, lr, q, None, X, L, c, retraction, buf, ones)
        return
    if first:
        torch.mul(g, q, out=buf_m)
    else:
        buf_m.mul_(momentum).addcmul_(g, q, value=1.0 - dampening)
    d = torch.mul(g, q).add_(buf_m, alpha=momentum) if nesterov else buf_m
    _step_rows(x, d, lr, None, buf_m, X, L, c, retraction, buf, ones)
