"""Fused Poincaré-ball kernels for the layers' hot paths (same maths as the manifold methods).

Each equals a composition of :class:`~hypergeo.PoincareBall` methods (tested against it in
float64) but runs on per-row scalars instead of chaining full-size elementwise passes, which
is what keeps the hyperbolic layers within a small factor of their Euclidean versions.
``c`` is a tensor of the inputs' dtype and device (``> 0``, already validated).
"""

from __future__ import annotations

import math
import warnings

import torch
from torch import Tensor

from ..graph import knn_gather
from ..manifolds import poincare as P
from ..manifolds import validation as V
from ..manifolds.precision import float32_math


def kernel_for(table: dict, manifold: object):
    """The fused kernel of ``manifold``'s model in ``table`` (keyed by manifold class, looked
    up along the class's MRO, so subclasses inherit it), or ``None`` (the generic path)."""
    for cls in type(manifold).__mro__:
        if cls in table:
            return table[cls]
    return None


def _tiny(dtype: torch.dtype) -> float:
    return math.sqrt(torch.finfo(dtype).tiny)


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


@float32_math
def neighbour_sum(values: Tensor, idx: Tensor, weights: Tensor | None) -> Tensor:
    r"""``out[..., i, :] = sum_j w_ij values[..., idx[..., i, j], :]`` as one sparse product.

    ``values: (..., M, F)``, ``idx: (..., N, k)`` (batch axes broadcast), ``weights``
    broadcastable to ``idx`` or ``None`` ``-> (..., N, F)``. The neighbourhood matrix is a
    CSR matrix with ``k`` entries per row, so neither the forward nor the backward
    materialises the ``(..., N, k, F)`` neighbour tensor (2-3x faster than gather + sum on
    CPU). Differentiable in ``values``. Other devices, half precision and weights that
    require grad use gather + sum.
    """
    M, F = values.shape[-2:]
    N, k = idx.shape[-2:]
    if V.eager() and idx.numel() and (bool((idx < 0).any()) or bool((idx >= M).any())):
        raise ValueError(
            f"idx must lie in [0, M) = [0, {M}) for points of shape {tuple(values.shape)}, got "
            f"values in [{int(idx.min())}, {int(idx.max())}]"
        )
    sparse_ok = (
        V.eager()  # compiled graphs take gather + sum: no sparse tensors in them
        and values.device.type == "cpu"
        and values.dtype in (torch.float32, torch.float64)
        and not (weights is not None and weights.requires_grad)
    )
    if not sparse_ok:
        g = knn_gather(values, idx)
        return g.sum(dim=-2) if weights is None else (weights.unsqueeze(-1) * g).sum(dim=-2)
    batch = torch.broadcast_shapes(values.shape[:-2], idx.shape[:-2])
    nb = math.prod(batch)
    idx_b = idx.to(torch.int64).expand(*batch, N, k).reshape(nb, N * k)
    cols = (idx_b + torch.arange(nb, device=idx.device).unsqueeze(1) * M).reshape(-1)
    crow = torch.arange(0, nb * N * k + 1, k, device=idx.device)
    if weights is None:
        vals = torch.ones(nb * N * k, dtype=values.dtype, device=values.device)
    else:
        vals = weights.to(values.dtype).expand(*batch, N, k).reshape(-1)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Ss]parse CSR.*", category=UserWarning)
        # indices validated above; rows may hold unsorted or repeated columns (summed), which
        # the CPU kernel accepts, hence the CPU-only path
        A = torch.sparse_csr_tensor(crow, cols, vals, (nb * N, nb * M), check_invariants=False)
        out = A @ values.expand(*batch, M, F).reshape(nb * M, F)
    return out.view(*batch, N, F)


def fast_midpoint_plan(dtype: torch.dtype) -> tuple[torch.dtype, float]:
    """The working dtype and largest ``s|x|`` of the one-gather midpoint for ``dtype`` inputs.

    The shortcut ``sum a_j |x_j - xbar|^2 = sum a_j |x_j|^2 - A |xbar|^2`` loses about
    ``4 eps_work / L^2`` (relative, in the denominator) for points with conformal term
    ``L = 1 - c|x|^2``. Half-precision and float32 inputs are summed in float64 and need
    ``<= eps`` of the input (``s|x| <= 0.99996`` in float32); float64 inputs need
    ``<= 1e-12`` (``s|x| <= 0.985``). Beyond, the exact edge-by-edge spread is used.
    """
    if dtype == torch.float64:
        work, target = torch.float64, 1e-12
    else:
        work, target = torch.float64, torch.finfo(dtype).eps
    L_min = math.sqrt(4 * torch.finfo(work).eps / target)
    return work, math.sqrt(1.0 - L_min)


class Neighbourhoods:
    """Dense neighbour lists ``idx: (..., N, k)`` (optionally weighted ``(..., N, k)``): the
    sums, gathers and reductions the midpoint kernel needs, so one kernel serves both
    graph layouts (see :class:`EdgeList`)."""

    def __init__(self, idx: Tensor, weights: Tensor | None) -> None:
        self.idx, self.w = idx, weights

    def sum(self, values: Tensor, w: Tensor | None) -> Tensor:
        """``out_i = sum_{j in N(i)} w_ij values_j``: ``(..., M, F) -> (..., N, F)``."""
        return neighbour_sum(values, self.idx, w)

    def gather(self, values: Tensor) -> Tensor:
        """Per-edge source values ``(..., M, F) -> (..., N, k, F)``."""
        return knn_gather(values, self.idx)

    def reduce(self, per_edge: Tensor) -> Tensor:
        """Per-edge values ``(..., N, k, F)`` summed to their targets ``(..., N, F)``."""
        return per_edge.sum(dim=-2)

    def spread(self, per_target: Tensor) -> Tensor:
        """Per-target values ``(..., N, F)`` broadcast to the edges ``(..., N, 1, F)``."""
        return per_target.unsqueeze(-2)

    def edge_weights(self, w: Tensor) -> Tensor:
        """Weights as a factor of per-edge values ``(..., N, k, 1)``."""
        return w.unsqueeze(-1)

    def total_weight(self, w: Tensor | None, like: Tensor) -> Tensor | float:
        """``W_i = sum_j w_ij`` (``k`` unweighted) as ``(..., N, 1)``."""
        return float(self.idx.shape[-1]) if w is None else w.sum(dim=-1, keepdim=True)


class EdgeList:
    """A PyG edge list ``src -> dst`` (``(E,)`` int64 each) into ``num_targets`` points, with
    optional weights ``(E,)`` or ``(..., E)``: the :class:`Neighbourhoods` interface in
    ``O(E)`` memory (``index_add`` over the edges, no padding to the largest degree)."""

    def __init__(self, src: Tensor, dst: Tensor, num_targets: int, weights: Tensor | None) -> None:
        self.src, self.dst, self.n, self.w = src, dst, num_targets, weights
        self._csr: tuple[Tensor, Tensor, Tensor] | None = None

    def csr(self) -> tuple[Tensor, Tensor, Tensor]:
        """``(order, counts, crow)``: the edges sorted by target (stable), the in-degrees and
        the CSR row pointers; computed once per edge list."""
        if self._csr is None:
            d = self.dst
            if d.numel() < 2 or bool((d[1:] >= d[:-1]).all()):  # grouped already (knn_graph)
                order = torch.arange(d.numel(), device=d.device)
            else:
                order = torch.argsort(d, stable=True)
            counts = torch.bincount(self.dst, minlength=self.n)
            crow = torch.cat([counts.new_zeros(1), torch.cumsum(counts, 0)])
            self._csr = (order, counts, crow)
        return self._csr

    def _scatter(self, per_edge: Tensor) -> Tensor:
        out = per_edge.new_zeros(*per_edge.shape[:-2], self.n, per_edge.shape[-1])
        return out.index_add_(-2, self.dst, per_edge)

    def sum(self, values: Tensor, w: Tensor | None) -> Tensor:
        """``out_i = sum_{(j -> i)} w_e values_j``: one CSR product on the CPU (rows = targets,
        so the ``(E, F)`` per-edge tensor is never built, forward or backward), else gather +
        ``index_add``."""
        if (
            V.eager()
            and values.device.type == "cpu"
            and values.dtype in (torch.float32, torch.float64)
            and not (w is not None and w.requires_grad)
        ):
            return self._csr_sum(values, w)
        per_edge = values.index_select(-2, self.src)
        if w is not None:
            per_edge = per_edge * w.unsqueeze(-1)
        return self._scatter(per_edge)

    def _csr_sum(self, values: Tensor, w: Tensor | None) -> Tensor:
        M, F = values.shape[-2:]
        lead = values.shape[:-2]
        order, _, crow = self.csr()
        if w is None:
            vals = torch.ones(order.numel(), dtype=values.dtype, device=values.device)
        else:
            vals = w.to(values.dtype)[order]
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*[Ss]parse CSR.*", category=UserWarning)
            A = torch.sparse_csr_tensor(
                crow, self.src[order], vals, (self.n, M), check_invariants=False
            )
            # leading axes share the graph: one product on (M, lead * F) columns
            cols = values.movedim(-2, 0).reshape(M, -1)
            out = A @ cols
        return out.view(self.n, *lead, F).movedim(0, -2)

    def gather(self, values: Tensor) -> Tensor:
        return values.index_select(-2, self.src)

    def reduce(self, per_edge: Tensor) -> Tensor:
        return self._scatter(per_edge)

    def spread(self, per_target: Tensor) -> Tensor:
        return per_target.index_select(-2, self.dst)

    def edge_weights(self, w: Tensor) -> Tensor:
        return w.unsqueeze(-1)

    def total_weight(self, w: Tensor | None, like: Tensor) -> Tensor:
        if w is None and V.eager():  # the in-degrees
            return self.csr()[1].to(like.dtype).unsqueeze(-1)
        if w is None:
            return self._scatter(
                torch.ones(self.src.numel(), 1, dtype=like.dtype, device=like.device)
            )
        return self._scatter(w.unsqueeze(-1).to(like.dtype))


def neighbour_midpoint_ball(x: Tensor, idx: Tensor, weights: Tensor | None, c: Tensor) -> Tensor:
    r"""Einstein midpoint of every k-neighbourhood, ``x: (B, M, D)``, ``idx: (B, N, k)``,
    ``weights: (B, N, k)`` or ``None`` ``-> (B, N, D)``; see :func:`midpoint_ball`."""
    return midpoint_ball(x, Neighbourhoods(idx, weights), c)


def edge_midpoint_ball(
    x: Tensor, src: Tensor, dst: Tensor, num_targets: int, weights: Tensor | None, c: Tensor
) -> Tensor:
    r"""Einstein midpoint of the sources of each target's edges, ``x: (..., M, D)``,
    ``src, dst: (E,)`` ``-> (..., num_targets, D)`` (the origin for a target without
    edges); see :func:`midpoint_ball`."""
    return midpoint_ball(x, EdgeList(src, dst, num_targets, weights), c)


@float32_math
def midpoint_ball(x: Tensor, nb: Neighbourhoods | EdgeList, c: Tensor) -> Tensor:
    r"""Einstein midpoint of every neighbourhood of ``nb`` over the points ``x: (..., M, D)``.

    The cancellation-free form of :func:`hypergeo.poincare.einstein_midpoint`: with
    ``a_j = w_j / L_j``, ``A = sum a_j``, ``W = sum w_j``, ``S = sum a_j x_j``,
    ``xbar = S / A``: ``m = 2 S / (sum a_j (1 + c|x_j|^2) + sqrt(W^2 + 4 c A sum a_j
    |x_j - xbar|^2))``, projected. All per-point factors are computed once per point. When
    every point has ``s|x|`` within :func:`fast_midpoint_plan`'s radius, the neighbourhood
    sums are one sparse product (:func:`neighbour_sum`, or one ``index_add`` over an edge
    list) of ``[x/L, 1/L, (1 + c|x|^2)/L, |x|^2/L]`` in float64 and the spread is
    ``sum a|x|^2 - A|xbar|^2``; otherwise the spread is summed edge by edge in the input dtype.
    """
    work, r_fast = fast_midpoint_plan(x.dtype)
    s = c.sqrt()
    r = s * torch.linalg.vector_norm(x, dim=-1, keepdim=True)
    # compiled graphs take the exact path (no host-side choice; equal to rounding)
    if V.eager() and (r.numel() == 0 or bool(r.max() <= r_fast)):
        xw, cw, rw = x.to(work), c.to(work), r.to(work)
        ww = None if nb.w is None else nb.w.to(work)
        invL = 1.0 / ((1.0 - rw) * (1.0 + rw))
        per_point = torch.cat([invL * xw, invL, invL * (1 + rw * rw), invL * (rw * rw) / cw], -1)
        sums = nb.sum(per_point, ww)  # (..., N, D + 3)
        D = x.shape[-1]
        # split, not slices: its backward is one cat, where each slice's would zero-fill a
        # full (..., N, D + 3) float64 gradient
        S, A, Dsum, S2 = sums.split([D, 1, 1, 1], dim=-1)
        spread = (S2 - (S * S).sum(dim=-1, keepdim=True) / A.clamp_min(1e-300)).clamp_min(0.0)
        m = _midpoint_from_sums(S, A, Dsum, spread, nb.total_weight(ww, xw), cw).to(x.dtype)
    else:
        m = _midpoint_exact(x, r, nb, c)
    eps = torch.finfo(x.dtype).eps
    rm = (s * torch.linalg.vector_norm(m, dim=-1, keepdim=True)).clamp_min(_tiny(x.dtype))
    return m * torch.where(rm > 1.0 - eps, (1.0 - eps) / rm, torch.ones_like(rm))


def _midpoint_from_sums(
    S: Tensor, A: Tensor, Dsum: Tensor, spread: Tensor, W: Tensor | float, c: Tensor
) -> Tensor:
    """``2 S / (D + sqrt(W^2 + 4 c A spread))`` with ``W = sum w``."""
    tiny = torch.finfo(S.dtype).tiny
    A = torch.where(A.abs() < tiny, torch.full_like(A, tiny), A)
    Q = (W * W + 4 * c * A * spread).clamp_min(tiny)
    return 2 * S / (Dsum + torch.sqrt(Q))


def _midpoint_exact(x: Tensor, r: Tensor, nb: Neighbourhoods | EdgeList, c: Tensor) -> Tensor:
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
