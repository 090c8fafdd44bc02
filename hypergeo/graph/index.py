r"""A KD-tree over the chart of a kNN ranking, built with tensor operations, and its bounds.

The exact search of :func:`hypergeo.knn` is quadratic in the number of points; in low
dimension a spatial index prunes it. The tree partitions the points of each batch element in
the Euclidean chart of the manifold's ranking (:class:`~hypergeo.manifolds.ranking.IndexChart`:
the ball's own coordinates, the hyperboloid's image on the ball, flat coordinates), where the
ranking score is a weighted squared distance ``t = scale |Z_x - Z_y|^2 W_x W_y``. A geodesic
ball is then a Euclidean ball of the chart (with another centre and radius), and a box of the
chart bounds every score of the points in it:

- lower bound of ``t`` between two boxes: ``scale * sum_i max(0, gap_i - 2 eps)^2 * min W_x *
  min W_y`` (``gap_i`` the distance between the boxes' intervals along axis ``i``);
- upper bound between a box and a point: ``scale * sum_i (max(|z_i - lo_i|, |hi_i - z_i|) +
  2 eps)^2 * max W_x * W_y``;

both scaled by ``(1 -+ 2 (Dz + 8) u)(1 -+ 5 omega)`` for the rounding of their evaluation
(``u`` of the chart's dtype, a sum of ``Dz`` squares and a few products: Higham's
``gamma_{Dz + 6}``) and of the weights, so that they hold for the exact scores.

The tree (:func:`build`) is complete and implicit: ``2^depth`` leaves of ``leaf`` slots each
(``slots = 2^depth * leaf >= M``, the extra slots are padding), node ``j`` of level ``l``
(heap numbering, root ``1``, children ``2j, 2j + 1``) holds the slots ``[(j - 2^l) s, (j -
2^l + 1) s)``, ``s = slots / 2^l``. Each level splits every node at the median of its cell's
longest axis (:func:`.select.kth_smallest` per node, ties split in order), for all nodes and batch
elements at once: ``depth`` passes over the points, no per-point Python loop, ``O(M)``
memory. Node boxes are the tight bounding boxes of their valid points (padding and invalid
points never count), computed bottom-up from the leaves.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from ..manifolds.ranking import IndexChart
from .select import kth_smallest

__all__ = [
    "LEAF_SIZE",
    "KDTree",
    "box_lower_bound",
    "box_upper_bound",
    "build",
    "distance_lower_bound",
    "pair_upper_bound",
]

#: Target slots per leaf (the leaves hold between ``LEAF_SIZE / 2`` and ``LEAF_SIZE``).
LEAF_SIZE = 16


class KDTree(NamedTuple):
    """A complete implicit KD-tree over ``B`` point sets of ``M`` points (see the module).

    ``order: (B, slots)`` int64, the point in each slot (``M`` in the padding slots);
    ``valid: (B, slots)`` bool, a real point (neither padding nor an invalid point); ``lo,
    hi: (B, 2^(depth+1), Dz)`` the node boxes in heap order (index 0 unused; ``+inf / -inf``
    for a node without valid points); ``wmin, wmax: (B, 2^(depth+1))`` the extreme weights
    of each node's valid points (``None`` without weights); ``count: (B, 2^(depth+1))`` its
    valid points; ``z: (B, slots, Dz)`` and ``w: (B, slots)`` the chart coordinates and
    weights in slot order.
    """

    order: Tensor
    valid: Tensor
    depth: int
    leaf: int
    lo: Tensor
    hi: Tensor
    wmin: Tensor | None
    wmax: Tensor | None
    count: Tensor
    z: Tensor
    w: Tensor | None

    @property
    def num_leaves(self) -> int:
        return 1 << self.depth

    @property
    def slots(self) -> int:
        return self.order.shape[1]


def shape(M: int, leaf_size: int = LEAF_SIZE) -> tuple[int, int]:
    """``(depth, leaf)`` of the tree over ``M`` points: ``2^depth`` leaves of ``leaf`` slots,
    ``leaf <= leaf_size`` and ``2^depth * leaf >= M``."""
    depth = max(0, math.ceil(math.log2(max(M, 1) / leaf_size)))
    return depth, max(1, -(-M // (1 << depth)))


def build(z: Tensor, w: Tensor | None, valid: Tensor | None, leaf_size: int = LEAF_SIZE) -> KDTree:
    """The :class:`KDTree` of chart coordinates ``z: (B, M, Dz)`` with weights ``w: (B, M)``
    (or ``None``); ``valid: (B, M)`` bool marks the real points (``None``: all). Detached."""
    B, M, Dz = z.shape
    dev = z.device
    depth, leaf = shape(M, leaf_size)
    S = leaf << depth
    inf = math.inf
    ok = torch.ones(B, M, dtype=torch.bool, device=dev) if valid is None else valid
    slot_ok = torch.zeros(B, S, dtype=torch.bool, device=dev)
    slot_ok[:, :M] = ok
    order = torch.arange(S, device=dev).clamp_max_(M).expand(B, S).contiguous()  # padding: M
    zp = z.permute(2, 0, 1).contiguous()  # (Dz, B, M): planar
    # the split keys, read from float32 copies (the tree's shape needs no rigour, its boxes do)
    # with one more entry per axis and batch element, read by the padding slots (index M)
    keys = zp.to(torch.float32) if zp.dtype == torch.float64 else zp
    flat = torch.cat([keys, keys.new_zeros(Dz, B, 1)], dim=-1).reshape(-1)
    base = (torch.arange(B, device=dev) * (M + 1)).view(B, 1)
    cell_lo = torch.where(ok, zp, inf).amin(dim=-1).T.unsqueeze(1)  # (B, 1, Dz): the root cell
    cell_hi = torch.where(ok, zp, -inf).amax(dim=-1).T.unsqueeze(1)
    cell_lo = torch.where(torch.isfinite(cell_lo), cell_lo, 0.0)
    cell_hi = torch.where(torch.isfinite(cell_hi), cell_hi, 0.0)
    for level in range(depth):
        nodes, size = 1 << level, S >> level
        half = size // 2
        dim = (cell_hi - cell_lo).argmax(dim=-1)  # (B, nodes): the cell's longest axis
        src = (base + order) + dim.repeat_interleave(size, dim=1) * (B * (M + 1))
        key = flat.index_select(0, src.view(-1)).view(B, S).masked_fill_(~slot_ok, inf)
        key = key.view(B, nodes, size)
        med = kth_smallest(key, half)  # (B, nodes, 1)
        less = key < med
        eq = key == med
        quota = half - less.sum(dim=-1, keepdim=True)
        left = less | (eq & (eq.cumsum(dim=-1) <= quota))  # exactly `half` slots go left
        # the left slots first, each side in order: left j -> (lefts up to j) - 1, right j ->
        # half + (rights before j) = half + j - (lefts up to j)
        cl = left.cumsum(dim=-1)
        j = torch.arange(size, device=dev)
        pos = torch.where(left, cl - 1, half + j - cl)
        pos = (pos + (torch.arange(nodes, device=dev) * size).view(1, nodes, 1)).view(B, S)
        order = torch.empty_like(order).scatter_(1, pos, order)
        slot_ok = torch.empty_like(slot_ok).scatter_(1, pos, slot_ok)
        # the children's cells: the parent's, cut at the median (clamped into the cell)
        d = dim.unsqueeze(-1)
        cut = med.to(cell_lo.dtype).clamp(cell_lo.gather(-1, d), cell_hi.gather(-1, d))
        lo2 = cell_lo.repeat_interleave(2, dim=1)
        hi2 = cell_hi.repeat_interleave(2, dim=1)
        hi2[:, 0::2].scatter_(-1, d, cut)
        lo2[:, 1::2].scatter_(-1, d, cut)
        cell_lo, cell_hi = lo2, hi2
    return _finish(zp, w, order, slot_ok, depth, leaf)


def _finish(
    zp: Tensor, w: Tensor | None, order: Tensor, slot_ok: Tensor, depth: int, leaf: int
) -> KDTree:
    """Slot-ordered coordinates and the node boxes, weights and counts, bottom-up."""
    Dz, B, M = zp.shape
    S = order.shape[1]
    nl = 1 << depth
    inf = math.inf
    src = order.clamp_max(M - 1)
    zs = zp.gather(2, src.unsqueeze(0).expand(Dz, B, S))  # (Dz, B, S)
    lo = torch.empty(Dz, B, 2 * nl, dtype=zp.dtype, device=zp.device)
    hi = torch.empty_like(lo)
    count = torch.zeros(B, 2 * nl, dtype=torch.int64, device=zp.device)
    lo[..., nl:] = torch.where(slot_ok, zs, inf).view(Dz, B, nl, leaf).amin(dim=-1)
    hi[..., nl:] = torch.where(slot_ok, zs, -inf).view(Dz, B, nl, leaf).amax(dim=-1)
    count[:, nl:] = slot_ok.view(B, nl, leaf).sum(dim=-1)
    ws = wmin = wmax = None
    if w is not None:
        ws = w.gather(1, src)
        wmin = torch.empty(B, 2 * nl, dtype=w.dtype, device=w.device)
        wmax = torch.empty_like(wmin)
        wmin[:, nl:] = torch.where(slot_ok, ws, inf).view(B, nl, leaf).amin(dim=-1)
        wmax[:, nl:] = torch.where(slot_ok, ws, -inf).view(B, nl, leaf).amax(dim=-1)
    for level in range(depth - 1, -1, -1):
        a, b = 1 << level, 2 << level
        lo[..., a:b] = lo[..., b : 2 * b].view(Dz, B, a, 2).amin(dim=-1)
        hi[..., a:b] = hi[..., b : 2 * b].view(Dz, B, a, 2).amax(dim=-1)
        count[:, a:b] = count[:, b : 2 * b].view(B, a, 2).sum(dim=-1)
        if wmin is not None and wmax is not None:
            wmin[:, a:b] = wmin[:, b : 2 * b].view(B, a, 2).amin(dim=-1)
            wmax[:, a:b] = wmax[:, b : 2 * b].view(B, a, 2).amax(dim=-1)

    def rows(t: Tensor) -> Tensor:  # interleaved (B, n, Dz): a node's box is one row
        return t.permute(1, 2, 0).contiguous()

    return KDTree(order, slot_ok, depth, leaf, rows(lo), rows(hi), wmin, wmax, count, rows(zs), ws)


def _factors(chart: IndexChart, dtype: torch.dtype, Dz: int) -> tuple[float, float]:
    """``(low, high)``: the factors that make a bound evaluated in ``dtype`` rigorous."""
    u = torch.finfo(dtype).eps / 2
    r = 2.0 * (Dz + 8) * u
    lo = chart.scale * (1 - r) * (1 - 5 * chart.omega)
    return lo, chart.scale * (1 + r) * (1 + 5 * chart.omega)


#: Lower bounds below this are taken as 0: a value that went through a subnormal square can
#: have rounded up by more than the relative bound.
_FLUSH = 2.0**-900


def _sum_sq(d: Tensor) -> Tensor:
    """``sum_i d_i^2`` over the last axis of ``d: (..., Dz)`` (squared in place), as a
    matrix-vector product: a reduction over an axis of a few elements is ~3x slower."""
    d = d.square_()
    return d @ torch.ones(d.shape[-1], dtype=d.dtype, device=d.device)


def _round_up(sq: Tensor, chart: IndexChart, Dz: int) -> Tensor:
    """``sq`` (a computed sum of squares) times the upper factor, plus the smallest normal
    number where it is not exactly 0 (which covers a subnormal square rounded down; an exact
    0 is a sum of exact zeros: coincident points, whose score is 0)."""
    t = sq * _factors(chart, sq.dtype, Dz)[1]
    return torch.where(sq > 0, t + torch.finfo(sq.dtype).tiny, t)


def box_lower_bound(
    alo: Tensor,
    ahi: Tensor,
    aw: Tensor | None,
    blo: Tensor,
    bhi: Tensor,
    bw: Tensor | None,
    chart: IndexChart,
) -> Tensor:
    """Rigorous lower bound of the exact score between any point of the box ``[alo, ahi]``
    (minimum weight ``aw``) and any point of ``[blo, bhi]`` (minimum weight ``bw``).

    Boxes ``(..., Dz)`` of one shape (a broadcast along an inner axis is ~10x slower per
    element on a CPU), weights ``(...)`` or ``None`` ``-> (...)``; ``+inf`` where a box is
    empty (``lo = +inf``). A point is the box ``[z, z]``.
    """
    gap = torch.maximum(blo - ahi, alo - bhi)
    if chart.eps:
        gap = gap.sub_(2.0 * chart.eps)
    t = _sum_sq(gap.clamp_min_(0.0))
    t = t.mul_(_factors(chart, t.dtype, alo.shape[-1])[0])
    t = t.masked_fill_(t < _FLUSH, 0.0)
    for wt in (aw, bw):
        if wt is not None:
            t = t.mul_(wt)
    return t


def box_upper_bound(
    lo: Tensor, hi: Tensor, aw: Tensor | None, z: Tensor, w: Tensor | None, chart: IndexChart
) -> Tensor:
    """Rigorous upper bound of the exact score between any point of the box ``[lo, hi]``
    (maximum weight ``aw``) and the point ``z`` (weight ``w``): shapes as
    :func:`box_lower_bound`."""
    far = torch.maximum((z - lo).abs_(), (hi - z).abs_())
    return _upper_from_gaps(far, aw, w, chart)


def pair_upper_bound(
    za: Tensor, wa: Tensor | None, zb: Tensor, wb: Tensor | None, chart: IndexChart
) -> Tensor:
    """Rigorous upper bound of the exact score of the pairs ``(za, zb)`` (shapes as
    :func:`box_lower_bound`)."""
    return _upper_from_gaps((za - zb).abs_(), wa, wb, chart)


def _upper_from_gaps(
    gap: Tensor, wa: Tensor | None, wb: Tensor | None, chart: IndexChart
) -> Tensor:
    """The rigorous upper bound of a score from per-coordinate gaps ``gap`` (``>= 0``, consumed
    in place): the chart's rounding ``eps`` added to each gap, the squared sum rounded up, then
    times both weights."""
    if chart.eps:
        gap = gap.add_(2.0 * chart.eps)
    t = _round_up(_sum_sq(gap), chart, gap.shape[-1])
    for wt in (wa, wb):
        if wt is not None:
            t = t.mul_(wt)
    return t


def distance_lower_bound(
    dist: Tensor, wa: Tensor | None, wb: Tensor | None, chart: IndexChart, Dz: int
) -> Tensor:
    """Rigorous lower bound of the exact scores of pairs from their chart distances ``dist``
    (``torch.cdist`` of the chart coordinates, direct differences: relative error at most
    ``(Dz + 3) u``): ``max(0, dist (1 - (Dz + 3) u) - 2 eps sqrt(Dz))^2`` times the scale
    and weights (the rounding of their product folded into the factor as elsewhere)."""
    u = torch.finfo(dist.dtype).eps / 2
    d = dist * (1 - (Dz + 3) * u)
    if chart.eps:
        d = d.sub_(2.0 * chart.eps * math.sqrt(Dz)).clamp_min_(0.0)
    t = d.square_().mul_(_factors(chart, d.dtype, Dz)[0])
    t = t.masked_fill_(t < _FLUSH, 0.0)
    for wt in (wa, wb):
        if wt is not None:
            t = t.mul_(wt)
    return t
