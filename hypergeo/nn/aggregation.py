"""Einstein-midpoint aggregation: the hyperbolic mean of points and of k-neighbourhoods."""

from __future__ import annotations

import torch
from torch import Tensor

from ..graph import knn_gather
from ..manifolds import Euclidean, Manifold, PoincareBall
from ._checks import check_manifold
from ._fused import neighbour_midpoint_ball, neighbour_sum

__all__ = ["einstein_midpoint", "neighbour_midpoint"]


def _mask_weights(mask: Tensor | None, weights: Tensor | None, like: Tensor) -> Tensor | None:
    if mask is None:
        return weights
    if not isinstance(mask, Tensor) or mask.dtype != torch.bool:
        got = mask.dtype if isinstance(mask, Tensor) else type(mask).__name__
        raise ValueError(f"mask must be a bool tensor (True = keep), got {got}")
    m = mask.to(like.dtype)
    return m if weights is None else m * weights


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
    mapped back, Ungar 2008); the weighted mean ``sum w_i x_i / sum w_i`` under
    ``Euclidean()``. ``mask`` (bool, ``True`` = keep) multiplies the weights; a fully masked
    set gives the origin.

    Shapes:
        ``x: (..., N, D)``; ``weights``, ``mask``: broadcastable to ``x.shape[:-1]``;
        ``-> (..., D)`` with ``dim`` reduced (kept with ``keepdim``).
    """
    check_manifold(manifold)
    w = _mask_weights(mask, weights, x)
    return manifold.einstein_midpoint(x, w, dim=dim, keepdim=keepdim)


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

    On :class:`~hypergeo.PoincareBall` the per-point factors are computed once per point and
    summed over the neighbourhoods with one sparse product (a fused kernel, equal to gathering
    the neighbourhoods and calling ``manifold.einstein_midpoint``); on :class:`~hypergeo.Euclidean`
    the weighted mean is the same sparse product; other manifolds gather the neighbourhoods
    and call ``manifold.einstein_midpoint``.
    """
    check_manifold(manifold)
    w = _mask_weights(mask, weights, x)
    if isinstance(manifold, PoincareBall):
        if not (isinstance(x, Tensor) and x.is_floating_point() and x.dim() >= 2):
            got = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
            raise ValueError(f"x must be a floating-point tensor of shape (..., M, D), got {got}")
        if w is not None and w.shape[-1] != idx.shape[-1]:
            raise ValueError(
                f"weights/mask must have shape (..., N, k) = {tuple(idx.shape)}, got "
                f"{tuple(w.shape)}"
            )
        return neighbour_midpoint_ball(x, idx, w, manifold._curv(x))
    if isinstance(manifold, Euclidean) and isinstance(x, Tensor) and x.dim() >= 2:
        if w is None:
            return neighbour_sum(x, idx, None) / idx.shape[-1]
        den = w.sum(dim=-1, keepdim=True)
        tiny = torch.finfo(x.dtype).tiny
        den = torch.where(den.abs() < tiny, torch.full_like(den, tiny), den)
        return neighbour_sum(x, idx, w) / den
    return manifold.einstein_midpoint(knn_gather(x, idx), w, dim=-2)
