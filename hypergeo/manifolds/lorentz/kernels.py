"""Fused hyperboloid kernels for the layers' hot paths (same maths as the ``Lorentz`` methods):
the neighbourhood centroid and the tangent form of the Möbius bias step.

Each equals a composition of :class:`~hypergeo.Lorentz` methods (tested against it in
float64) but works on per-point sums and per-row scalars. ``c`` is a tensor of the inputs'
dtype and device (``> 0``, already validated).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from .. import validation as V
from ..fusion import fusable
from ..numerics import FLOAT32_GAIN
from ..precision import float32_math
from . import centroid_fused as CF
from . import math as L

if TYPE_CHECKING:
    from ..neighbourhoods import Neighbourhoods


def centroid_tiers(dtype: torch.dtype) -> tuple[tuple[torch.dtype, float], ...]:
    r"""The one-product centroid's tiers for ``dtype`` inputs: ``(working dtype, largest C)``
    with ``C = cosh(s r) = sqrt(1 + c|x_s|^2)``, cheapest first; beyond the last, the exact
    edge-by-edge centroid (:func:`hypergeo.lorentz.centroid`'s non-negative terms).

    The shortcut ``M = C_p (mean C - C_p) / 2`` cancels: with a relative rounding ``delta`` in
    each neighbourhood sum (``(k - 1) u`` for ``k`` terms, plus a few ``u`` per point),
    ``mean C`` is off by ``delta C`` and ``C_p = sqrt(1 + c|xbar_s|^2)`` by
    ``delta sinh(s r) <= delta C``, so ``M`` (with ``C_p <= mean C <= C``, Jensen) by about
    ``delta C^2``; ``mu_s = xbar_s / sqrt(1 + 4 M + 4 (M / C_p)^2)`` then carries a relative
    error of at most ``2 Delta M``, i.e.

        ``F(C) delta``,  ``F(C) = 2 C^2``  (``C`` the largest of the points; a tight cluster
        is the worst case, a wide neighbourhood's ``M`` dilutes it),

    on top of the ``~delta`` of the weighted mean ``xbar_s`` itself.

    - float32 (and half) inputs: float32 sums where ``F(C) <= FLOAT32_GAIN`` (8, as the ball's:
      ``C <= 2``, ``s r <= 1.32``; measured at the threshold, tight clusters of 4 / 16 / 64
      points are within 9.4 / 10.4 / 15.7 ulps of the spatial part,
      ``benchmarks/midpoint_tiers.py``); float64 sums while ``eps_64 C^2 <= eps / 4``
      (``s r <= 10``);
    - float64 inputs, whose sums cannot be widened: ``C <= sqrt(1e-12 / (4 eps_64))``
      (``s r <= 3.5``).
    """
    eps64 = torch.finfo(torch.float64).eps
    if dtype == torch.float64:
        return ((torch.float64, math.sqrt(1e-12 / (4 * eps64))),)
    wide = math.sqrt(torch.finfo(dtype).eps / (4 * eps64))
    return ((torch.float32, math.sqrt(FLOAT32_GAIN / 2.0)), (torch.float64, wide))


def fast_centroid_limit(dtype: torch.dtype) -> tuple[torch.dtype, float]:
    """The widest one-product tier of :func:`centroid_tiers`: ``(working dtype, largest C =
    cosh(s r))`` (float64 sums for every input dtype); beyond it, the exact centroid."""
    return centroid_tiers(dtype)[-1]


def centroid_work_dtype(dtype: torch.dtype, C_max: float) -> torch.dtype | None:
    """The working dtype of the first tier of :func:`centroid_tiers` whose limit holds
    ``C_max`` (the largest ``cosh(s r)`` of the points), ``None`` for the exact path."""
    for work, limit in centroid_tiers(dtype):
        if C_max <= limit:
            return work
    return None


@float32_math
def centroid_lorentz(x: Tensor, nb: Neighbourhoods, c: Tensor) -> Tensor:
    r"""Lorentzian centroid of every neighbourhood of ``nb`` over the points ``x: (..., M, D+1)``
    ``-> (..., N, D+1)`` (the origin for an empty or zero-weight neighbourhood).

    The centroid ``z / (s sqrt(-<z, z>_L))``, ``z = sum_j w_j x_j``, evaluated as
    :func:`hypergeo.lorentz.centroid` does: ``mu_s = xbar_s / sqrt(1 + 4 M + 4 (M / C_p)^2)``
    with ``xbar_s`` the weighted mean of the spatial parts, ``p`` the point with that spatial
    part and ``M = sum w_j m_j^2 / W`` the mean squared half-chord to ``p``. When every point
    has ``C = cosh(s r)`` within a limit of :func:`centroid_tiers` (a host-side check, eager
    only), the sums are one sparse product of ``[x_s, C]`` in that tier's dtype (float32 near
    the origin, else float64) and ``M = C_p (sum w C / W - C_p) / 2`` (the identity
    ``sum w m^2 = (C_p sum w C - W - c W |xbar_s|^2) / 2``); otherwise (and in compiled
    graphs) ``M`` is summed edge by edge from the cancellation-free half-chords
    (``lorentz._pair``). On the one-product path, where the curvature needs no gradient, the
    steps before and after the sum are the Functions of
    :mod:`~hypergeo.manifolds.lorentz.centroid_fused` (``CentroidValues``, ``CentroidPoint``:
    closed-form backwards, the same values).
    """
    xs = x[..., 1:]
    work = None
    # the Functions where a graph is recorded (without one, the same ops run eagerly)
    graph = torch.is_grad_enabled() and (
        x.requires_grad or (nb.w is not None and nb.w.requires_grad)
    )
    fused = graph and fusable(c, x)
    # compiled graphs take the exact path (no host-side choice; equal to rounding)
    if V.eager():
        with torch.set_grad_enabled(torch.is_grad_enabled() and not fused):
            C64 = CF.cosh64(xs, c)  # the fused Function's backward needs no graph of it
        work = centroid_work_dtype(x.dtype, float(C64.detach().max()) if C64.numel() else 1.0)
    if work is not None:
        if fused:
            values = CF.CentroidValues.apply(x, C64, c, work)
        else:
            values = CF.values_eager(x, c, work, C64)
        ww = None if nb.w is None else nb.w.to(work)
        sums = nb.sum(values, ww)  # (..., N, D + 1)
        W = nb.total_weight(ww, sums)
        if not isinstance(W, Tensor):
            W = torch.full_like(sums[..., :1], W)
        if fused:
            return CF.CentroidPoint.apply(sums, W, c, x.dtype)
        return CF.point_eager(sums, W, c, x.dtype)
    return _centroid_exact(xs, nb, c)


def _centroid_exact(xs: Tensor, nb: Neighbourhoods, c: Tensor) -> Tensor:
    """The centroid from per-edge half-chords to ``p`` (spatial parts ``xs: (..., M, D)``)."""
    s = c.sqrt()
    xg = nb.gather(xs)  # (..., N, k, D) or (..., E, D)
    w = nb.w
    ones = torch.ones_like(xg[..., :1])
    we = ones if w is None else nb.edge_weights(w.to(xs.dtype)) * ones
    W = nb.reduce(we)
    tiny = torch.finfo(xs.dtype).tiny
    W = torch.where(W.abs() < tiny, torch.full_like(W, tiny), W)
    xbar = nb.reduce(we * xg) / W  # (..., N, D)
    m = L._pair(xg, nb.spread(xbar), s).m
    M = nb.reduce(we * (m * m)) / W
    Cp = L._cosh_r(torch.linalg.vector_norm(xbar, dim=-1, keepdim=True), s)
    mu_s = xbar / torch.sqrt(1.0 + 4.0 * M + 4.0 * (M / Cp) ** 2)
    return L._with_time(mu_s, c.rsqrt())


def _exp0_transport(u: Tensor, b: Tensor, c: Tensor, explicit: bool | None) -> tuple[Tensor, ...]:
    """The per-row scalars of ``y = exp_h(P_{o->h}(log_o b))``, ``h = exp_o((0, u))``:
    ``y_s = alpha u + b_s``; returns ``(alpha, |y_s|, y_s or None)``, the scalars in float64
    for lower-precision inputs (``alpha |u|`` reaches ``cosh(s r_b) sinh(s r_h)``, beyond
    float32's range where the result is clamped anyway)."""
    dtype = u.dtype
    wide = dtype if u.device.type == "mps" else torch.float64
    cw = c.to(wide)
    s = cw.sqrt()
    bs = b[..., 1:]
    bw = bs.to(wide)
    b2 = (bw * bw).sum()
    Cb = torch.sqrt(1.0 + cw * b2)  # s b0, from the spatial part
    tiny = math.sqrt(torch.finfo(dtype).tiny)
    un = torch.linalg.vector_norm(u, dim=-1, keepdim=True, dtype=wide).clamp_min(tiny)
    rho = s * un
    rc = torch.minimum(rho, L._max_rho(s, dtype))
    shc = torch.sinh(rc) / rho  # sinh(rho) / rho, 1 at the origin
    half = torch.sinh(0.5 * rc)
    chc = 2.0 * half * half / (rho * rho)  # (cosh(rho) - 1) / rho^2, 1/2 at the origin
    ub = (u @ bs).unsqueeze(-1).to(wide)  # <u, b_s>
    alpha = Cb * shc + chc * (cw * ub)
    # |alpha u| beyond 2^20 (2^8 in float64) times the largest representable |y_s| only
    # tilts the clamped result by |b_s| / |alpha u|: bounded there, so its square is finite
    big = (2.0**8 if wide == dtype else 2.0**20) * L._limit(cw.rsqrt(), dtype)
    alpha = alpha.clamp(-big / un, big / un)
    a_u2 = alpha * alpha * (un * un)  # |alpha u|^2
    y2 = (a_u2 + 2.0 * alpha * ub + b2).clamp_min(0.0)
    if explicit is None and not V.eager():
        explicit = True  # compiled: no host-side test, always the (exact) explicit y_s
    if explicit is None:  # alpha u nearly cancels b_s: |y_s| from the explicit vector
        explicit = not bool((64 * y2 >= a_u2 + 2.0 * (alpha * ub).abs() + b2).all())
    alpha = alpha.to(dtype)
    ys = torch.addcmul(bs, alpha, u) if explicit else None
    if ys is not None:
        y2 = torch.linalg.vector_norm(ys, dim=-1, keepdim=True, dtype=wide).square()
    return alpha, y2.sqrt(), ys


@float32_math
def exp0_transport(u: Tensor, b: Tensor, c: Tensor, explicit: bool | None = None) -> Tensor:
    r"""``y = exp_h(P_{o->h}(log_o b))`` with ``h = exp_o((0, u))``, on per-row scalars.

    The hyperboloid's tangent form of ``exp_0(u) (+) b`` (the Möbius linear layer's bias
    step): with ``rho = s|u|``, ``S_b = s b_s``, ``C_b = s b_0`` (``s = sqrt(c)``), the
    transported log of ``b`` and the geodesic from ``h`` give, in closed form,

        ``y_s = alpha u + b_s``,  ``alpha = C_b sinh(rho) / rho + c <u, b_s> (cosh(rho) - 1)
        / rho^2``,

    so the kernel costs three full-size passes (``|u|``, ``<u, b_s>``, the axpy) instead of
    the chain ``expmap0``, ``transp0``, ``expmap``. ``rho`` is clamped to the representable
    range as in :func:`hypergeo.lorentz.expmap0`; where ``alpha u`` nearly cancels ``b_s``
    (``|y_s|^2`` below 1/64 of its terms' sum) its norm comes from the explicit vector.
    ``u: (..., D)`` Euclidean features, ``b: (D+1,)`` a point ``-> (..., D+1)`` points.
    """
    alpha, _, ys = _exp0_transport(u, b, c, explicit)
    if ys is None:
        ys = torch.addcmul(b[..., 1:], alpha, u)
    return L._with_time(ys, c.rsqrt())


@float32_math
def exp0_transport_log0(u: Tensor, b: Tensor, c: Tensor, explicit: bool | None = None) -> Tensor:
    r"""The Euclidean features of :func:`exp0_transport`'s point, ``log_o(y)_1:``:
    ``g (alpha u + b_s)`` with ``g = asinh(s|y_s|) / (s|y_s|)`` from the per-row scalars.
    ``u: (..., D)``, ``b: (D+1,)`` ``-> (..., D)``."""
    alpha, yn, ys = _exp0_transport(u, b, c, explicit)
    sy = (c.to(yn.dtype).sqrt() * yn).clamp_min(math.sqrt(torch.finfo(u.dtype).tiny))
    g = (torch.asinh(sy) / sy).to(u.dtype)
    if ys is not None:
        return g * ys
    return torch.addcmul(g * b[..., 1:], g * alpha, u)
