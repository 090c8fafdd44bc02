"""The two graph layouts of the aggregation hooks (:class:`~hypergeo.manifolds.neighbourhoods.
Neighbourhoods`): dense neighbour lists and PyG edge lists, with their sparse sums.

:class:`DenseNeighbourhoods` (``idx: (..., N, k)``, optional weights) and :class:`EdgeList`
(``src -> dst`` into ``N`` targets, optional per-edge weights, ``O(E)`` memory) give a model's
midpoint kernel the sums, gathers and reductions it needs, so one kernel serves both layouts.
On the CPU the neighbourhood sums are one sparse CSR product (neither the forward nor the
backward builds the per-edge tensor); elsewhere gather + sum / ``index_add``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ..manifolds import validation as V
from ..manifolds.precision import float32_math
from .batch import edge_index_to_neighbours
from .gather import knn_gather
from .sparse_sum import CSRSum, group_rows

__all__ = ["DenseNeighbourhoods", "EdgeList", "neighbour_sum"]


@float32_math
def neighbour_sum(
    values: Tensor,
    idx: Tensor,
    weights: Tensor | None,
    *,
    cache: dict[tuple[object, ...], CSRSum] | None = None,
) -> Tensor:
    r"""``out[..., i, :] = sum_j w_ij values[..., idx[..., i, j], :]`` as one sparse product.

    ``values: (..., M, F)``, ``idx: (..., N, k)`` (batch axes broadcast), ``weights``
    broadcastable to ``idx`` or ``None`` ``-> (..., N, F)``. The neighbourhood matrix is a
    block-diagonal CSR matrix ``(nb N, nb M)`` with ``k`` entries per row (``nb`` the batch
    size), so neither the forward nor the backward materialises the ``(..., N, k, F)``
    neighbour tensor (2-3x faster than gather + sum on CPU); the backward is one product with
    the transposed pattern (:class:`~hypergeo.graph.sparse_sum.CSRSum`), kept in ``cache``
    (a dict owned by the caller, e.g. a :class:`DenseNeighbourhoods`) when one is given, so
    neighbour lists reused across calls sort their entries once. Differentiable in
    ``values`` (to any order). Other devices, half precision, weights that require grad and
    compiled graphs use gather + sum.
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
    if not sparse_ok or k == 0:  # (CSR rows of k = 0 entries: no step to lay them out)
        g = knn_gather(values, idx)
        return g.sum(dim=-2) if weights is None else (weights.unsqueeze(-1) * g).sum(dim=-2)
    batch = torch.broadcast_shapes(values.shape[:-2], idx.shape[:-2])
    nb = math.prod(batch)
    key = (batch, M, idx.device)
    op = None if cache is None else cache.get(key)
    if op is None:
        op = _dense_matrix(idx, batch, M)
        if cache is not None:
            cache[key] = op
    vals = None if weights is None else weights.to(values.dtype).expand(*batch, N, k).reshape(-1)
    out = op(values.expand(*batch, M, F).reshape(nb * M, F), vals)
    return out.view(*batch, N, F)


def _dense_matrix(idx: Tensor, batch: tuple[int, ...], M: int) -> CSRSum:
    """The block-diagonal neighbourhood matrix ``(nb N, nb M)`` of ``idx (..., N, k)``
    broadcast to ``batch``, entries in row-major ``(nb, N, k)`` order (grouped by row)."""
    N, k = idx.shape[-2:]
    nb = math.prod(batch)
    idx_b = idx.to(torch.int64).expand(*batch, N, k).reshape(nb, N * k)
    cols = (idx_b + torch.arange(nb, device=idx.device).unsqueeze(1) * M).reshape(-1)
    crow = torch.arange(0, nb * N * k + 1, k, device=idx.device)
    # indices validated by the caller; rows may hold unsorted or repeated columns (summed),
    # which the CPU kernel accepts, hence the CPU-only path
    return CSRSum(None, cols, (nb * N, nb * M), csr=(None, crow, cols))


class DenseNeighbourhoods:
    """Dense neighbour lists ``idx: (..., N, k)`` (optionally weighted ``(..., N, k)``): the
    sums, gathers and reductions the midpoint kernel needs, so one kernel serves both
    graph layouts (see :class:`EdgeList`). The sparse matrices of its sums (with their
    transposes, built at the first backward) are kept with it, per batch shape and point
    count, and shared by :meth:`reweighted` copies."""

    def __init__(self, idx: Tensor, weights: Tensor | None) -> None:
        self.idx, self.w = idx, weights
        self._ops: dict[tuple[object, ...], CSRSum] = {}

    def sum(self, values: Tensor, w: Tensor | None) -> Tensor:
        """``out_i = sum_{j in N(i)} w_ij values_j``: ``(..., M, F) -> (..., N, F)``."""
        return neighbour_sum(values, self.idx, w, cache=self._ops)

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

    def padded(self, x: Tensor) -> tuple[Tensor, Tensor | None]:
        """``(x[idx]: (..., N, k, n), w)`` (no padding: ``k`` entries per row)."""
        return knn_gather(x, self.idx), self.w

    def reduce_max(self, per_edge: Tensor) -> Tensor:
        """Per-target maximum of per-edge values ``(..., N, k, F) -> (..., N, F)``."""
        return per_edge.amax(dim=-2)

    def reweighted(self, w: Tensor | None) -> DenseNeighbourhoods:
        """The same neighbourhoods with the weights ``w`` (``(..., N, k)`` or ``None``)."""
        out = DenseNeighbourhoods(self.idx, w)
        out._ops = self._ops
        return out


class EdgeList:
    """A PyG edge list ``src -> dst`` (``(E,)`` int64 each) into ``num_targets`` points, with
    optional weights ``(E,)`` or ``(..., E)``: the :class:`Neighbourhoods` interface in
    ``O(E)`` memory (``index_add`` over the edges, no padding to the largest degree). The
    CSR order and the sparse matrices of its sums (with their transposes, built at the first
    backward) are kept with it and shared by :meth:`reweighted` copies, so a graph reused
    across steps sorts its edges once for the forward and once for the backward."""

    def __init__(self, src: Tensor, dst: Tensor, num_targets: int, weights: Tensor | None) -> None:
        self.src, self.dst, self.n, self.w = src, dst, num_targets, weights
        self._csr: tuple[Tensor | None, Tensor, Tensor] | None = None
        self._ops: dict[int, CSRSum] = {}

    def csr(self) -> tuple[Tensor | None, Tensor, Tensor]:
        """``(order, counts, crow)``: the stable order that sorts the edges by target
        (``None`` where they are sorted already, as ``knn_graph``'s), the in-degrees and the
        CSR row pointers (:func:`~.sparse_sum.group_rows`); computed once per edge list."""
        if self._csr is None:
            self._csr = group_rows(self.dst, self.n)
        return self._csr

    def _scatter(self, per_edge: Tensor) -> Tensor:
        out = per_edge.new_zeros(*per_edge.shape[:-2], self.n, per_edge.shape[-1])
        return out.index_add_(-2, self.dst, per_edge)

    @float32_math
    def sum(self, values: Tensor, w: Tensor | None) -> Tensor:
        """``out_i = sum_{(j -> i)} w_e values_j``: one CSR product on the CPU (rows = targets,
        so the ``(E, F)`` per-edge tensor is never built, forward or backward; the backward is
        one product with the transposed matrix, kept with the edge list), else gather +
        ``index_add`` (also for weights that require grad or have leading axes)."""
        if (
            V.eager()
            and values.device.type == "cpu"
            and values.dtype in (torch.float32, torch.float64)
            and not (w is not None and (w.requires_grad or w.dim() != 1))
        ):
            return self._csr_sum(values, w)
        per_edge = values.index_select(-2, self.src)
        if w is not None:
            per_edge = per_edge * w.unsqueeze(-1)
        return self._scatter(per_edge)

    def _matrix(self, M: int) -> CSRSum:
        """The ``(N, M)`` sparse matrix of the edges (rows = targets), entries in edge order."""
        op = self._ops.get(M)
        if op is None:
            order, _, crow = self.csr()
            col = self.src if order is None else self.src.index_select(0, order)
            op = CSRSum(self.dst, self.src, (self.n, M), csr=(order, crow, col))
            self._ops[M] = op
        return op

    def _csr_sum(self, values: Tensor, w: Tensor | None) -> Tensor:
        M, F = values.shape[-2:]
        lead = values.shape[:-2]
        vals = None if w is None else w.to(values.dtype)
        # leading axes share the graph: one product on (M, lead * F) columns (sized
        # explicitly: -1 is ambiguous for M = 0 points)
        cols = values.movedim(-2, 0).reshape(M, math.prod(lead) * F)
        out = self._matrix(M)(cols, vals)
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

    def reduce_max(self, per_edge: Tensor) -> Tensor:
        """Per-target maximum of per-edge values ``(..., E, F) -> (..., N, F)`` (``0`` for a
        target without edges)."""
        shape = (*per_edge.shape[:-2], self.n, per_edge.shape[-1])
        out = per_edge.new_full(shape, -math.inf)
        index = self.dst.view(*([1] * (per_edge.dim() - 2)), -1, 1).expand_as(per_edge)
        out = out.scatter_reduce(-2, index, per_edge, "amax", include_self=True)
        return torch.where(torch.isinf(out), torch.zeros_like(out), out)

    def reweighted(self, w: Tensor | None) -> EdgeList:
        """The same edges with the weights ``w`` (``(..., E)`` or ``None``); the CSR order
        and the sparse matrices are shared."""
        out = EdgeList(self.src, self.dst, self.n, w)
        out._csr, out._ops = self._csr, self._ops
        return out

    def padded(self, x: Tensor) -> tuple[Tensor, Tensor | None]:
        """The in-neighbourhoods padded to the largest in-degree (:func:`edge_index_to_neighbours`),
        padding weighted 0; the given weights in the converter's order (stable by target)."""
        e = torch.stack([self.src, self.dst])
        idx, mask = edge_index_to_neighbours(e, self.n)
        w = mask.to(x.dtype)
        if self.w is not None:
            order = self.csr()[0]  # the converter's order: stable by target
            wv = self.w.to(x.dtype)
            w = w.masked_scatter(mask, wv if order is None else wv.index_select(0, order))
        # idx (N, K) is shared by x's leading axes (not knn_gather: a (2, K) list of two
        # targets would read as an edge_index there)
        N, K = idx.shape
        xg = x.index_select(-2, idx.reshape(-1)).view(*x.shape[:-2], N, K, x.shape[-1])
        return xg, w
