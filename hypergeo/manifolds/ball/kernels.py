"""Fused Poincaré-ball kernels for the layers' hot paths (same maths as the manifold methods).

Each equals a composition of :class:`~hypergeo.PoincareBall` methods (tested against it in
float64) but runs on per-row scalars instead of chaining full-size elementwise passes, which
is what keeps the hyperbolic layers within a small factor of their Euclidean versions.
``c`` is a tensor of the inputs' dtype and device (``> 0``, already validated).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import torch
from torch import Tensor

from .. import validation as V
from ..numerics import FLOAT32_GAIN
from ..numerics import tiny as _tiny
from ..precision import float32_math
from . import math as P

if TYPE_CHECKING:
    from ..neighbourhoods import Neighbourhoods


def _exp0_scalars(u: Tensor, s: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Per-row ``(s|u|, L_y, alpha)`` of ``y = exp_0(u) = alpha u`` (projected to ``1 - eps``),
    ``L_y = 1 - c|y|^2 = sech^2(s|u|)`` without overflow; ``u: (..., D) -> 3 x (..., 1)``."""
    eps = torch.finfo(u.dtype).eps
    su = (s * torch.linalg.vector_norm(u, dim=-1, keepdim=True)).clamp_min(_tiny(u.dtype))
    t = torch.tanh(su).clamp(max=1.0 - eps)
    e = torch.exp(-2 * su)  # 1 - tanh^2 = sech^2 = 4e / (1 + e)^2
    Ly = torch.maximum(4 * e / (1 + e).square(), torch.full_like(su, eps * (2 - eps)))
    return su, Ly, t / su


def _log0_factor(z2: Tensor, LyLb: Tensor, den: Tensor, s: Tensor) -> Tensor:
    """``artanh(s|z|) / (s|z|)`` with the ``artanh`` from the exact ``1 - c|z|^2 = L_y L_b /
    den`` (accurate within rounding of the boundary); all per-row scalars."""
    eps = torch.finfo(z2.dtype).eps
    sz = (s * z2.clamp_min(0.0).sqrt()).clamp_min(_tiny(z2.dtype))
    r = sz.clamp(max=1.0 - eps)
    Lz = (LyLb / den).clamp_min(eps * (2 - eps))
    return (torch.log1p(r) - 0.5 * torch.log(Lz)) / sz


@float32_math
def exp0_add_log0(u: Tensor, b: Tensor, c: Tensor) -> Tensor:
    r"""``log_0(exp_0(u) (+) b)`` as ``A u + C b`` with per-row scalars ``A``, ``C``.

    With ``s = sqrt(c)``, ``t = min(tanh(s|u|), 1 - eps)`` (the projection of ``exp_0``),
    ``y = alpha u``, ``alpha = t / (s|u|)``, ``L_y = 1 - t^2 = sech^2(s|u|)``,
    ``L_b = 1 - c|b|^2`` and ``w = y + b``: ``z = y (+) b = (L_y w + c|w|^2 y) / den``,
    ``den = L_y L_b + c|w|^2`` (the cancellation-free form of Möbius addition), then ``log_0``
    of the projected ``z`` is ``artanh(s|z|) z / (s|z|)``, the ``artanh`` taken from the exact
    conformal term ``1 - c|z|^2 = L_y L_b / den`` so points within rounding of the boundary
    keep their accuracy. Everything but ``u`` and the output is a per-row scalar of ``|u|`` and
    ``<u, b>`` (``|w|^2 = alpha^2 |u|^2 + 2 alpha <u, b> + |b|^2``), so the kernel costs a few
    full-size passes forward and backward. Where ``y`` nearly cancels ``b`` (the expanded
    ``|w|^2`` loses more than ``64 eps`` of ``den``, or ``|w|^2 < S / 64`` with ``S`` its
    terms' sum) the tensor is evaluated from the explicit ``w`` instead.
    ``u: (..., D)``, ``b: (D,)`` ``-> (..., D)``.
    """
    return _exp0_add(u, b, c, log=True)


@float32_math
def exp0_add(u: Tensor, b: Tensor, c: Tensor) -> Tensor:
    r"""``exp_0(u) (+) b``, projected, by the per-row scalars of :func:`exp0_add_log0`.

    The Möbius linear layer ``W (x) x (+) b = exp_0(W log_0 x) (+) b`` with ``u = W log_0 x``.
    ``u: (..., D)``, ``b: (D,)`` ``-> (..., D)`` points of the ball.
    """
    return _exp0_add(u, b, c, log=False)


def _exp0_add(u: Tensor, b: Tensor, c: Tensor, log: bool, explicit: bool | None = None) -> Tensor:
    """:func:`exp0_add_log0` (``log``) or :func:`exp0_add`; ``explicit`` forces (True) or
    forbids (False) the explicit ``w``, ``None`` decides by the cancellation guard."""
    eps = torch.finfo(u.dtype).eps
    s = c.sqrt()
    su, Ly, alpha = _exp0_scalars(u, s)
    b2 = (b * b).sum()
    sb = s * torch.linalg.vector_norm(b)  # its gradient at b = 0 (the initial bias) is 0
    Lb = (1 - sb).clamp_min(eps / 2) * (1 + sb)  # 1 - c|b|^2
    u2 = su * su / c
    ub = (u @ b).unsqueeze(-1)  # <u, b>
    yy, yb = alpha * alpha * u2, alpha * ub
    w2 = (yy + 2 * yb + b2).clamp_min(0.0)
    S = yy + 2 * yb.abs() + b2
    if explicit is None and not V.eager():
        explicit = True  # compiled: no host-side test, always the (correct) explicit w
    if explicit is None:  # y nearly cancels b: |w|^2 from the explicit w (one more pass)
        explicit = not bool(((c * S <= 8 * (Ly * Lb + c * w2)) & (64 * w2 >= S)).all())
    w = torch.addcmul(b, alpha, u) if explicit else None  # y + b
    if w is not None:
        w2 = (w * w).sum(dim=-1, keepdim=True)
    den = (Ly * Lb + c * w2).clamp_min(torch.finfo(u.dtype).tiny)
    Pw, Pu = Ly / den, c * w2 * alpha / den  # z = Pw w + Pu u
    # |z|^2 from the scalars (where cancellation makes |z| small, it only enters
    # artanh(r)/r ~ 1 + r^2/3 or a projection factor of 1, so its relative error is harmless)
    z2 = Pw * Pw * w2 + 2 * Pw * Pu * (alpha * u2 + ub) + Pu * Pu * u2
    if log:
        g = _log0_factor(z2, Ly * Lb, den, s)
        if w is not None:
            return torch.addcmul((Pw * g) * w, Pu * g, u)
        # g z = g Pw (alpha u + b) + g Pu u
        return torch.addcmul((g * Pw) * b, g * (Pw * alpha + Pu), u)
    z = torch.addcmul(Pw * w, Pu, u) if w is not None else torch.addcmul(Pw * b, Pw * alpha + Pu, u)
    return P._project(z, c)  # from the computed norm, so rounding cannot leave the ball


def midpoint_tiers(dtype: torch.dtype) -> tuple[tuple[torch.dtype, float], ...]:
    r"""The one-product midpoint's tiers for ``dtype`` inputs: ``(working dtype, largest s|x|)``,
    cheapest first; beyond the last radius the exact edge-by-edge spread is used.

    The shortcut ``sum a_j |x_j - xbar|^2 = sum a_j |x_j|^2 - A |xbar|^2`` cancels. If each
    neighbourhood sum carries a relative rounding ``delta`` (of the sum of its terms'
    magnitudes: ``(k - 1) u`` for ``k`` terms at unit roundoff ``u``, plus a few ``u`` for the
    per-point values), then with ``B = sum a_j c|x_j|^2``: the spread is off by at most
    ``4 delta B / c`` (``delta B / c`` from ``sum a|x|^2``, ``3 delta B / c`` from ``|S|^2 / A``
    by Cauchy-Schwarz), ``Q = W^2 + 4 c A spread`` by ``16 delta A B`` and the denominator
    ``sum a (1 + c|x|^2) + sqrt(Q) >= A + B + W`` by ``8 delta A B / W``. With ``A <= W / L``,
    ``L = 1 - r^2``, ``B <= r^2 A`` (``r`` the largest ``s|x_j|``) the midpoint's relative
    error from the cancellation is at most

        ``F(r) delta``,  ``F(r) = 8 r^2 / (1 - r^4)``  (``= 2 (cosh rho - 1 / cosh rho)`` at
        geodesic radius ``rho``; about ``4 r^2 / L`` for a tight cluster),

    on top of the ``~delta`` every float32 weighted sum (the exact path's too) carries.

    - float32 (and half) inputs: float32 sums where ``F(r) <= FLOAT32_GAIN`` (8:
      ``s|x| <= 0.786``, ``rho <= 2.12``), where the midpoint is within a few ulps of its
      float32 rounding: measured at the threshold, tight clusters of 4 / 16 / 64 points are
      within 6.5 / 9.3 / 13.9 ulps (``benchmarks/midpoint_tiers.py``; the docs promise 16 for
      tight clusters); float64 sums out to ``s|x| <= 0.99996`` (``4 eps_64 / L^2 <= eps_32``,
      the loss in ``Q``);
    - float64 inputs: float64 sums while ``4 eps_64 / L^2 <= 1e-12`` (``s|x| <= 0.985``).
    """
    eps64 = torch.finfo(torch.float64).eps
    if dtype == torch.float64:
        return ((torch.float64, math.sqrt(1.0 - math.sqrt(4 * eps64 / 1e-12))),)
    g = FLOAT32_GAIN  # r^4 + (8 / g) r^2 - 1 = 0
    r32 = math.sqrt(math.sqrt(16.0 / (g * g) + 1.0) - 4.0 / g)
    wide = math.sqrt(1.0 - math.sqrt(4 * eps64 / torch.finfo(dtype).eps))
    return ((torch.float32, r32), (torch.float64, wide))


def fast_midpoint_plan(dtype: torch.dtype) -> tuple[torch.dtype, float]:
    """The widest one-product tier of :func:`midpoint_tiers`: ``(working dtype, largest s|x|)``
    (float64 sums for every input dtype); beyond it, the exact edge-by-edge spread."""
    return midpoint_tiers(dtype)[-1]


def midpoint_work_dtype(dtype: torch.dtype, r_max: float) -> torch.dtype | None:
    """The working dtype of the first tier of :func:`midpoint_tiers` whose radius holds
    ``r_max`` (the largest ``s|x|`` of the points), ``None`` for the exact path."""
    for work, radius in midpoint_tiers(dtype):
        if r_max <= radius:
            return work
    return None


class MidpointSteps(NamedTuple):
    """The two per-point / per-target steps of :func:`midpoint_ball`'s one-product tiers
    (their eager forms below; the fused Functions of :mod:`hypergeo.manifolds.ball.fused`):

    - ``points(x, c, work) -> (..., M, D + 2)``: ``[x / L, 1 / L, |x|^2 / L]`` per point in
      the ``work`` dtype, ``L = 1 - c|x|^2``;
    - ``finish(sums, W, c, dtype) -> (..., N, D)``: the projected midpoint from the
      neighbourhood sums ``[S, A, sum a|x|^2]`` and ``W = sum w``, in ``dtype``.
    """

    points: Callable[[Tensor, Tensor, torch.dtype], Tensor]
    finish: Callable[[Tensor, Tensor | float, Tensor, torch.dtype], Tensor]


def midpoint_points(x: Tensor, c: Tensor, work: torch.dtype) -> Tensor:
    """``[x / L, 1 / L, |x|^2 / L]``, ``L = 1 - c|x|^2`` (``|x|^2`` summed in ``work``: exact
    to its rounding for float32 points in float64), ``(..., M, D) -> (..., M, D + 2)``."""
    xw, cw = x.to(work), c.to(work)
    n2 = (xw * xw).sum(dim=-1, keepdim=True)
    invL = 1.0 / (1.0 - cw * n2)
    return torch.cat([invL * xw, invL, invL * n2], -1)


def midpoint_finish(sums: Tensor, W: Tensor | float, c: Tensor, dtype: torch.dtype) -> Tensor:
    """The projected midpoint ``2 S / (A + c S_2 + sqrt(W^2 + 4 c A spread))`` in ``dtype``
    from the sums ``[S, A, S_2 = sum a|x|^2]: (..., N, D + 2)`` (``spread = S_2 -
    |S|^2 / A``, clamped at 0) in their working dtype, ``W`` their total weight."""
    work = sums.dtype
    cw = c.to(work)
    # split, not slices: its backward is one cat, where each slice's would zero-fill a
    # full (..., N, D + 2) gradient
    S, A, S2 = sums.split([sums.shape[-1] - 2, 1, 1], dim=-1)
    floor = 1e-300 if work == torch.float64 else torch.finfo(work).tiny
    spread = (S2 - (S * S).sum(dim=-1, keepdim=True) / A.clamp_min(floor)).clamp_min(0.0)
    Dsum = A + cw * S2  # sum a (1 + c|x|^2): non-negative terms, no cancellation
    return project_midpoint(_midpoint_from_sums(S, A, Dsum, spread, W, cw).to(dtype), c)


def project_midpoint(m: Tensor, c: Tensor) -> Tensor:
    """``m`` scaled onto ``s|m| <= 1 - eps`` where rounding left it outside (the norm of the
    computed ``m``, in its dtype)."""
    eps = torch.finfo(m.dtype).eps
    rm = (c.sqrt() * torch.linalg.vector_norm(m, dim=-1, keepdim=True)).clamp_min(_tiny(m.dtype))
    return m * torch.where(rm > 1.0 - eps, (1.0 - eps) / rm, torch.ones_like(rm))


EAGER_STEPS = MidpointSteps(midpoint_points, midpoint_finish)


@float32_math
def midpoint_ball(
    x: Tensor, nb: Neighbourhoods, c: Tensor, steps: MidpointSteps | None = None
) -> Tensor:
    r"""Einstein midpoint of every neighbourhood of ``nb`` over the points ``x: (..., M, D)``.

    The cancellation-free form of :func:`hypergeo.poincare.einstein_midpoint`: with
    ``a_j = w_j / L_j``, ``A = sum a_j``, ``W = sum w_j``, ``S = sum a_j x_j``,
    ``xbar = S / A``: ``m = 2 S / (sum a_j (1 + c|x_j|^2) + sqrt(W^2 + 4 c A sum a_j
    |x_j - xbar|^2))``, projected. All per-point factors are computed once per point. When
    every point has ``s|x|`` within a radius of :func:`midpoint_tiers` (a host-side check,
    eager only), the neighbourhood sums are one sparse product (:func:`neighbour_sum`, or one
    ``index_add`` over an edge list) of ``[x/L, 1/L, |x|^2/L]`` in that tier's dtype (float32
    near the origin, else float64), ``sum a (1 + c|x|^2) = A + c sum a|x|^2`` and the spread is
    ``sum a|x|^2 - A|xbar|^2``; otherwise (and in compiled graphs) the spread is summed edge
    by edge in the input dtype. ``steps`` computes the tiers' per-point and per-target steps
    (:class:`MidpointSteps`; default their eager forms, the same values).
    """
    # compiled graphs take the exact path (no host-side choice; equal to rounding)
    work = None
    if V.eager():
        n = torch.linalg.vector_norm(x.detach(), dim=-1)
        r_max = float(c.detach().sqrt() * n.max()) if n.numel() else 0.0
        work = midpoint_work_dtype(x.dtype, r_max)
    if work is None:
        s = c.sqrt()
        r = s * torch.linalg.vector_norm(x, dim=-1, keepdim=True)
        return project_midpoint(_midpoint_exact(x, r, nb, c), c)
    steps = steps or EAGER_STEPS
    ww = None if nb.w is None else nb.w.to(work)
    per_point = steps.points(x, c, work)
    return steps.finish(nb.sum(per_point, ww), nb.total_weight(ww, per_point), c, x.dtype)


def _midpoint_from_sums(
    S: Tensor, A: Tensor, Dsum: Tensor, spread: Tensor, W: Tensor | float, c: Tensor
) -> Tensor:
    """``2 S / (D + sqrt(W^2 + 4 c A spread))`` with ``W = sum w``."""
    tiny = torch.finfo(S.dtype).tiny
    A = torch.where(A.abs() < tiny, torch.full_like(A, tiny), A)
    Q = (W * W + 4 * c * A * spread).clamp_min(tiny)
    return S * (2 / (Dsum + torch.sqrt(Q)))


def _midpoint_exact(x: Tensor, r: Tensor, nb: Neighbourhoods, c: Tensor) -> Tensor:
    """The edge-by-edge spread, for neighbourhoods within rounding of the boundary."""
    eps = torch.finfo(x.dtype).eps
    D = x.shape[-1]
    invL = 1.0 / ((1.0 - r).clamp_min(eps / 2) * (1.0 + r))
    g = nb.gather(torch.cat([x, invL, invL * (1 + r * r)], dim=-1))  # per edge (..., D + 2)
    xg, a, d = g.split([D, 1, 1], dim=-1)
    w = nb.w
    if w is not None:
        we = nb.edge_weights(w.to(x.dtype))
        a, d = a * we, d * we
    A = nb.reduce(a)
    tiny = torch.finfo(x.dtype).tiny
    S = nb.reduce(a * xg)  # (..., N, D)
    xbar = S / torch.where(A.abs() < tiny, torch.full_like(A, tiny), A)
    diff = xg - nb.spread(xbar)
    spread = nb.reduce(a * (diff * diff).sum(dim=-1, keepdim=True))
    W = nb.total_weight(None if w is None else w.to(x.dtype), x)
    return _midpoint_from_sums(S, A, nb.reduce(d), spread, W, c)
