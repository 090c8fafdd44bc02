"""Geodesic kNN graphs as PyTorch Geometric ``edge_index`` tensors (flat points + ``batch``)."""

from __future__ import annotations

import torch
from torch import Tensor

from ..manifolds import poincare as P
from ..manifolds.ball import PoincareBall
from ..manifolds.euclidean import Euclidean
from .gather import _gather_flat
from .knn import (
    _check_finite,
    _check_k,
    _curvature,
    _work_dtype,
    neighbour_dist,
    sort_neighbours,
)
from .search import search


def _check_batch(batch: Tensor | None, P_: int, x: Tensor) -> Tensor:
    if batch is None:
        return torch.zeros(P_, dtype=torch.int64, device=x.device)
    if not isinstance(batch, Tensor) or batch.dim() != 1 or batch.shape[0] != P_:
        got = tuple(batch.shape) if isinstance(batch, Tensor) else type(batch).__name__
        raise ValueError(
            f"batch must have shape (P,) = ({P_},) for x of shape {tuple(x.shape)}, got {got}"
        )
    if batch.dtype.is_floating_point or batch.dtype.is_complex or batch.dtype == torch.bool:
        raise ValueError(f"batch must be an integer tensor, got dtype {batch.dtype}")
    if batch.device != x.device:
        raise ValueError(f"batch must be on x's device {x.device}, got {batch.device}")
    if P_ and int(batch.min()) < 0:
        raise ValueError(f"batch must hold graph ids >= 0, got minimum {int(batch.min())}")
    return batch.to(torch.int64)


def knn_graph(
    x: Tensor,
    k: int,
    batch: Tensor | None = None,
    *,
    manifold: PoincareBall | Euclidean,
    loop: bool = False,
) -> Tensor:
    r"""Geodesic kNN graph ``{(j -> i) : j among the k nearest points of i in its graph}``.

    PyTorch Geometric's convention (``torch_geometric.nn.knn_graph`` with
    ``flow="source_to_target"``): ``x: (P, D)`` the points of all graphs stacked, ``batch:
    (P,)`` int64 the graph of each point (any order; default one graph) ``-> edge_index:
    (2, E)`` int64 with ``edge_index[0]`` the *source* = neighbour ``j`` and
    ``edge_index[1]`` the *target* = query ``i``, so messages flow from neighbours to the
    point. Edges are grouped by target in increasing order, each group sorted by increasing
    distance. Neighbours never cross graphs. ``loop=False`` excludes ``i`` itself by index.
    As in PyG, a graph with fewer than ``k`` candidates (``k + 1`` without loops) gives each
    of its points all its candidates, so ``E <= k P``. Distance: that of ``manifold``
    (geodesic on the ball of curvature ``-c``), computed exactly by :func:`hypergeo.knn`.

    Example:
        >>> import torch, hypergeo
        >>> x = hypergeo.PoincareBall().expmap0(0.3 * torch.randn(10, 3))
        >>> batch = torch.tensor([0] * 6 + [1] * 4)
        >>> hypergeo.knn_graph(x, 2, batch, manifold=hypergeo.PoincareBall()).shape
        torch.Size([2, 20])
    """
    P._check_point(x, "x")
    if x.dim() != 2:
        raise ValueError(f"x must have shape (P, D) (flat points, see batch), got {tuple(x.shape)}")
    k = _check_k(k)
    c = _curvature(manifold, x)
    n_pts, D = x.shape
    batch = _check_batch(batch, n_pts, x)
    _check_finite(x, "x")
    inf = float("inf")
    empty = torch.empty(2, 0, dtype=torch.int64, device=x.device)
    if n_pts == 0:
        return empty
    with torch.no_grad():
        order = torch.argsort(batch, stable=True)
        sorted_batch = batch[order]
        counts = torch.bincount(sorted_batch)
        ptr = torch.cumsum(counts, 0) - counts
        n_max = int(counts.max())
        k_eff = min(k, n_max - int(not loop))
        if k_eff < 1:
            return empty
        G = counts.numel()
        local = torch.arange(n_pts, device=x.device) - ptr[sorted_batch]
        work = _work_dtype(x.dtype)
        padded = x.new_zeros(G, n_max, D, dtype=work)
        padded[sorted_batch, local] = x.detach()[order].to(work)
        valid = torch.zeros(G, n_max, dtype=torch.bool, device=x.device)
        valid[sorted_batch, local] = True
        cs = None if c is None else c.detach()
        idx, dn, _ = search(padded, padded, k_eff, cs, not loop, y_valid=valid)
        dist = neighbour_dist(padded, padded, idx, cs, dn)
        dist = dist.masked_fill(~_gather_flat(valid.unsqueeze(-1), idx).squeeze(-1), inf)
        idx, dist = sort_neighbours(idx, dist)
        idx, dist = idx[sorted_batch, local], dist[sorted_batch, local]  # (P, k_eff)
        keep = torch.isfinite(dist)
        source = order[(ptr[sorted_batch].unsqueeze(-1) + idx)[keep]]
        target = order.unsqueeze(-1).expand(-1, k_eff)[keep]
        if not bool((order[1:] > order[:-1]).all()):
            perm = torch.argsort(target, stable=True)
            source, target = source[perm], target[perm]
    return torch.stack([source, target])
