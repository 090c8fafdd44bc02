"""Einstein-midpoint aggregation: the hyperbolic mean of points and of k-neighbourhoods."""

from __future__ import annotations

import torch
from torch import Tensor

from ..graph import knn_gather
from ..graph.batch import check_edge_index, edge_index_to_neighbours
from ..manifolds import Euclidean, Lorentz, Manifold, PoincareBall
from ..manifolds import validation as V
from ..manifolds.precision import float32_math
from ._checks import check_manifold, check_on
from ._fused import (
    EdgeList,
    edge_midpoint_ball,
    kernel_for,
    neighbour_midpoint_ball,
    neighbour_sum,
)
from ._fused_lorentz import edge_centroid_lorentz, neighbour_centroid_lorentz

__all__ = ["edge_midpoint", "einstein_midpoint", "neighbour_midpoint"]


def _mask_weights(mask: Tensor | None, weights: Tensor | None, like: Tensor) -> Tensor | None:
    if mask is None:
        return weights
    if not isinstance(mask, Tensor) or mask.dtype != torch.bool:
        got = mask.dtype if isinstance(mask, Tensor) else type(mask).__name__
        raise ValueError(f"mask must be a bool tensor (True = keep), got {got}")
    m = mask.to(like.dtype)
    return m if weights is None else m * weights


@float32_math
def einstein_midpoint(
    x: Tensor,
    weights: Tensor | None = None,
    *,
    manifold: Manifold,
    dim: int = -2,
    keepdim: bool = False,
    mask: Tensor | None = None,
) -> Tensor:
    r"""Weighted, masked Einstein midpoint over ``dim``.

    .. math::
        m = \tfrac12 \otimes_c \frac{\sum_i w_i \lambda_{x_i} x_i}{\sum_i w_i (\lambda_{x_i} - 1)}

    on the Poincaré ball of curvature ``-c`` (the Einstein midpoint of the Klein-model points
    mapped back, Ungar 2008); on the hyperboloid the weighted Lorentzian centroid, the same
    point (:func:`hypergeo.lorentz.centroid`); the weighted mean ``sum w_i x_i / sum w_i``
    under ``Euclidean()``. ``mask`` (bool, ``True`` = keep) multiplies the weights; a fully masked
    set gives the origin.

    Shapes:
        ``x: (..., N, D)``; ``weights``, ``mask``: broadcastable to ``x.shape[:-1]``;
        ``-> (..., D)`` with ``dim`` reduced (kept with ``keepdim``).
    """
    check_manifold(manifold)
    w = _mask_weights(mask, weights, x)
    return manifold.einstein_midpoint(x, w, dim=dim, keepdim=keepdim)


@float32_math
def neighbour_midpoint(
    x: Tensor,
    idx: Tensor,
    *,
    manifold: Manifold,
    mask: Tensor | None = None,
    weights: Tensor | None = None,
) -> Tensor:
    r"""Aggregate each point's k-neighbourhood by its Einstein midpoint.

    .. math::
        m_i = \operatorname{mid}_c\{x_j : j \in \mathcal N(i)\}
        \quad (\text{mean } \tfrac1k \textstyle\sum_j x_j \text{ under } \texttt{Euclidean()})

    Args:
        x: points ``(..., M, D)``.
        idx: neighbour indices into ``x``'s points axis, ``(..., N, k)`` int64 (e.g. the
            ``idx`` of :func:`hypergeo.knn`); batch axes broadcast.
        manifold: the manifold of ``x``.
        mask: optional bool ``(..., N, k)``, ``False`` for padding entries (ragged
            neighbourhoods such as mesh 1-rings).
        weights: optional non-negative ``(..., N, k)`` weights.

    Shapes:
        ``-> (..., N, D)``.

    On :class:`~hypergeo.PoincareBall` and :class:`~hypergeo.Lorentz` (the centroid) the
    per-point factors are computed once per point and summed over the neighbourhoods with one
    sparse product (fused kernels, equal to gathering the neighbourhoods and calling
    ``manifold.einstein_midpoint``); on :class:`~hypergeo.Euclidean` the weighted mean is the
    same sparse product; other manifolds gather the neighbourhoods and call
    ``manifold.einstein_midpoint``.
    """
    check_manifold(manifold)
    if not (isinstance(x, Tensor) and x.is_floating_point() and x.dim() >= 2):
        got = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
        raise ValueError(f"x must be a floating-point tensor of shape (..., M, D), got {got}")
    if not isinstance(idx, Tensor) or idx.dim() < 2:
        got = tuple(idx.shape) if isinstance(idx, Tensor) else type(idx).__name__
        raise ValueError(f"idx must have shape (..., N, k), got {got}")
    if weights is not None:
        V.check_weights(weights)
    check_on(manifold, x, "x")
    w = _mask_weights(mask, weights, x)
    kernel = kernel_for(_NEIGHBOUR_KERNELS, manifold)
    if kernel is not None:
        if w is not None and w.shape[-1] != idx.shape[-1]:
            raise ValueError(
                f"weights/mask must have shape (..., N, k) = {tuple(idx.shape)}, got "
                f"{tuple(w.shape)}"
            )
        return kernel(x, idx, w, manifold)
    with V.trusted():
        return manifold.einstein_midpoint(knn_gather(x, idx), w, dim=-2)


def _neighbour_flat(x: Tensor, idx: Tensor, w: Tensor | None, manifold: Manifold) -> Tensor:
    if w is None:
        return neighbour_sum(x, idx, None) / idx.shape[-1]
    den = w.sum(dim=-1, keepdim=True)
    tiny = torch.finfo(x.dtype).tiny
    den = torch.where(den.abs() < tiny, torch.full_like(den, tiny), den)
    return neighbour_sum(x, idx, w) / den


def _edge_flat(x: Tensor, src: Tensor, dst: Tensor, n: int, weights, manifold) -> Tensor:
    nb = EdgeList(src, dst, n, None if weights is None else weights.to(x.dtype))
    den = nb.total_weight(nb.w, x)
    tiny = torch.finfo(x.dtype).tiny
    den = torch.where(den.abs() < tiny, torch.full_like(den, tiny), den)
    return nb.sum(x, nb.w) / den


#: The fused aggregation kernels by model (``(x, idx, w, manifold)`` and ``(x, src, dst,
#: num_targets, weights, manifold)``); a model without one gathers the neighbourhoods and
#: calls its ``einstein_midpoint``. Looked up along the class's MRO (subclasses inherit).
_NEIGHBOUR_KERNELS = {
    PoincareBall: lambda x, idx, w, m: neighbour_midpoint_ball(x, idx, w, m._curv(x)),
    Lorentz: lambda x, idx, w, m: neighbour_centroid_lorentz(x, idx, w, m._curv(x)),
    Euclidean: _neighbour_flat,
}
_EDGE_KERNELS = {
    PoincareBall: lambda x, s, d, n, w, m: edge_midpoint_ball(x, s, d, n, w, m._curv(x)),
    Lorentz: lambda x, s, d, n, w, m: edge_centroid_lorentz(x, s, d, n, w, m._curv(x)),
    Euclidean: _edge_flat,
}


@float32_math
def edge_midpoint(
    x: Tensor,
    edge_index: Tensor,
    *,
    manifold: Manifold,
    weights: Tensor | None = None,
    num_nodes: int | None = None,
) -> Tensor:
    r"""Aggregate each target's incoming messages of a PyG edge list by their Einstein midpoint.

    .. math::
        m_i = \operatorname{mid}_c\{x_j : (j \to i) \in E\}
        \quad (\text{the weighted mean under } \texttt{Euclidean()})

    Messages flow from ``edge_index[0]`` (source ``j``) to ``edge_index[1]`` (target ``i``),
    PyG's ``flow="source_to_target"``; the midpoint is that of
    :func:`hypergeo.poincare.einstein_midpoint` (ball of curvature ``-c``) in the
    cancellation-free form of :func:`neighbour_midpoint`, computed with one ``index_add``
    over the edges (``O(E)`` memory, no padding to the largest degree). A target without
    incoming edges gets the origin. Self loops are not added (see
    :func:`hypergeo.graph.add_remaining_self_loops`).

    Args:
        x: points ``(..., N, D)`` (PyG: ``(N, D)``; leading axes share the graph).
        edge_index: ``(2, E)`` int64 indices into ``x``'s points axis.
        manifold: the manifold of ``x``.
        weights: optional non-negative per-edge weights ``(E,)``.
        num_nodes: number of targets; default ``N``.

    Shapes:
        ``-> (..., num_nodes, D)``.
    """
    check_manifold(manifold)
    if not (isinstance(x, Tensor) and x.is_floating_point() and x.dim() >= 2):
        got = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
        raise ValueError(f"x must be a floating-point tensor of shape (..., N, D), got {got}")
    e = check_edge_index(edge_index, x.shape[-2])
    n = x.shape[-2] if num_nodes is None else int(num_nodes)
    if V.eager() and e.numel() and int(e[1].max()) >= n:
        raise ValueError(f"edge_index targets must be < num_nodes = {n}, got {int(e[1].max())}")
    if weights is not None:
        if not isinstance(weights, Tensor) or weights.shape != e.shape[1:]:
            got = tuple(weights.shape) if isinstance(weights, Tensor) else type(weights).__name__
            raise ValueError(f"weights must have shape (E,) = ({e.shape[1]},), got {got}")
        V.check_weights(weights)
    check_on(manifold, x, "x")
    src, dst = e[0], e[1]
    kernel = kernel_for(_EDGE_KERNELS, manifold)
    if kernel is not None:
        return kernel(x, src, dst, n, weights, manifold)
    idx, mask = edge_index_to_neighbours(e, n)
    w = mask.to(x.dtype)
    if weights is not None:  # the weight of each kept entry, in the converter's order
        order = torch.argsort(dst, stable=True)
        w = w.masked_scatter(mask, weights.to(x.dtype)[order])
    return manifold.einstein_midpoint(knn_gather(x, idx), w, dim=-2)
