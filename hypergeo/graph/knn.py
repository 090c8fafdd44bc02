r"""``knn``: exact k nearest neighbours by geodesic distance, in bounded memory.

The public entry point: validation, batch broadcasting, the certified search of
:mod:`hypergeo.graph.search` (no autograd), then the exact, differentiable distances of the
``k`` neighbours found, sorted.
"""

from __future__ import annotations

import math
import operator
from typing import NamedTuple

import torch
from torch import Tensor

from ..manifolds import poincare as P
from ..manifolds.ball import PoincareBall
from ..manifolds.euclidean import Euclidean
from .gather import _gather_flat
from .search import conformal, search


class KNN(NamedTuple):
    """Result of :func:`knn`: ``idx`` int64 ``(..., N, k)`` and ``dist`` ``(..., N, k)``."""

    idx: Tensor
    dist: Tensor


def _curvature(manifold: object, like: Tensor) -> Tensor | None:
    """The manifold's ``c`` as a 0-d tensor on ``like``'s device (``None`` for flat space).

    In float64 where the device has it, so that a fixed ``c`` such as 0.3 is not rounded to
    float32 (near the boundary ``L_x = 1 - c|x|^2`` amplifies that rounding 1000-fold); a 0-d
    tensor does not promote the float32 tensors it multiplies. ``ValueError`` for other types.
    """
    if isinstance(manifold, PoincareBall):
        wide = torch.float64 if like.device.type != "mps" else _work_dtype(like.dtype)
        return manifold._curv(torch.empty((), dtype=wide, device=like.device))
    if isinstance(manifold, Euclidean):
        return None
    raise ValueError(
        f"manifold must be a hypergeo.PoincareBall or hypergeo.Euclidean, got "
        f"{type(manifold).__name__}"
    )


def _check_k(k: object) -> int:
    if isinstance(k, bool):
        raise ValueError(f"k must be a positive integer, got {k!r}")
    try:
        value = operator.index(k)
    except TypeError:
        raise ValueError(f"k must be a positive integer, got {k!r}") from None
    if value < 1:
        raise ValueError(f"k must be a positive integer, got {value}")
    return value


def _check_finite(t: Tensor, name: str) -> None:
    # aminmax propagates NaN and sees +-inf: one read pass, no boolean temporary
    if t.numel() and not bool(torch.isfinite(torch.stack(torch.aminmax(t))).all()):
        raise ValueError(
            f"{name} must contain only finite values, got non-finite entries in a "
            f"tensor of shape {tuple(t.shape)}"
        )


def _work_dtype(dtype: torch.dtype) -> torch.dtype:
    """Half-precision inputs are searched in float32; float32/float64 in their own dtype."""
    return torch.float32 if torch.finfo(dtype).bits < 32 else dtype


def neighbour_dist(
    x: Tensor, y: Tensor, idx: Tensor, c: Tensor | None, dn: Tensor | None = None
) -> Tensor:
    """Exact ``d(x_i, y_idx[i, j])``: ``x: (B, N, D)``, ``y: (B, M, D)``, ``idx: (B, N, k)``
    -> ``(B, N, k)``, from ``dn = |x_i - y_idx[i, j]|`` (direct differences, given by the
    search) or, when ``x`` or ``y`` is tracked by autograd, recomputed differentiably.

    The ``asinh`` kernel of :mod:`hypergeo.poincare` on ``|x - y|`` (zero gradient at
    coincident points), with the conformal terms of :func:`~hypergeo.graph.search.conformal`.
    """
    # |x - y| does not depend on c: a learnable curvature alone keeps the search's values
    if dn is None or (torch.is_grad_enabled() and (x.requires_grad or y.requires_grad)):
        dn = P._norm(x.unsqueeze(-2) - _gather_flat(y, idx)).squeeze(-1)
    if c is None:
        return dn
    sqrt_c = c.sqrt()
    Ly = _gather_flat(conformal(y, sqrt_c), idx).squeeze(-1)
    return P._dist_from_diff(dn, conformal(x, sqrt_c), Ly, sqrt_c)


def sort_neighbours(idx: Tensor, dist: Tensor) -> tuple[Tensor, Tensor]:
    """Order each row of ``(..., k)`` neighbours by increasing distance."""
    dist, perm = dist.sort(dim=-1)
    return idx.gather(-1, perm), dist


class _Query(NamedTuple):
    """A validated search: flattened batch, work-dtype points, curvature and options."""

    x: Tensor
    y: Tensor
    c: Tensor | None
    cs: Tensor | None
    k: int
    n: int
    batch: torch.Size
    exclude_self: bool
    chunk_size: int | None


def _prepare(
    x: Tensor,
    k: int,
    y: Tensor | None,
    manifold: PoincareBall | Euclidean,
    exclude_self: bool,
    chunk_size: int | None,
) -> _Query:
    """Validate the arguments of :func:`knn` / :func:`knn_indices` and flatten the batch."""
    P._check_point_sets(x, x if y is None else y, "x", "y")
    k = _check_k(k)
    if chunk_size is not None:
        chunk_size = _check_k(chunk_size)
    c = _curvature(manifold, x)
    y_ = x if y is None else y
    if y_.dtype != x.dtype or y_.device != x.device:
        raise ValueError(
            f"x and y must share dtype and device, got {x.dtype} on {x.device} and {y_.dtype} "
            f"on {y_.device}"
        )
    N, M, D = x.shape[-2], y_.shape[-2], x.shape[-1]
    available = M - int(bool(exclude_self))
    if k > available:
        extra = " (M - 1 with exclude_self=True)" if exclude_self else ""
        raise ValueError(
            f"k must be at most the number of candidates {available}{extra}, got k={k} for x "
            f"shape {tuple(x.shape)} and y shape {tuple(y_.shape)}"
        )
    _check_finite(x, "x")
    if y is not None:
        _check_finite(y, "y")
    batch = torch.broadcast_shapes(x.shape[:-2], y_.shape[:-2])
    B = math.prod(batch)
    work = _work_dtype(x.dtype)
    xf = x.to(work).expand(*batch, N, D).reshape(B, N, D)
    yf = xf if y is None else y.to(work).expand(*batch, M, D).reshape(B, M, D)
    cs = None if c is None else c.detach()
    return _Query(xf, yf, c, cs, k, N, batch, bool(exclude_self), chunk_size)


def knn(
    x: Tensor,
    k: int,
    y: Tensor | None = None,
    *,
    manifold: PoincareBall | Euclidean,
    exclude_self: bool = False,
    chunk_size: int | None = None,
) -> KNN:
    r"""Exact k nearest neighbours by geodesic distance: ``idx[i] = argmin-k_j d(x_i, y_j)``.

    ``d`` is the distance of ``manifold``: on a :class:`~hypergeo.PoincareBall` (curvature
    ``-c``, any ``c``, learnable included) ``d(x, y) = 2/s asinh(s|x - y| / sqrt(L_x L_y))``,
    on :class:`~hypergeo.Euclidean` ``d = |x - y|``.

    Args:
        x: query points ``(..., N, D)``.
        k: number of neighbours, ``1 <= k <= M`` (``M - 1`` with ``exclude_self``).
        y: reference points ``(..., M, D)``, batch axes broadcastable with ``x``'s; default
            ``x`` itself.
        manifold: a ``PoincareBall`` or ``Euclidean`` instance.
        exclude_self: never return ``j == i`` for query ``i`` (masked by index, so duplicates
            of the query at other indices are still found). Meant for ``y = x``.
        chunk_size: query rows per block of the search (default: a block of about ``2^22``
            scores); only memory and speed depend on it, never the result.

    Returns:
        ``KNN(idx, dist)``: ``idx`` int64 ``(..., N, k)``, indices into ``y``'s points axis
        sorted by increasing distance, and ``dist (..., N, k)`` the exact distances,
        differentiable with respect to ``x``, ``y`` and a learnable curvature. Ties are broken
        arbitrarily.

    The search needs no transcendental function and never builds an ``(N, M)`` or
    ``(N, M, D)`` tensor: one matrix product per row block bounds the ranking score, a few
    spare candidates are re-ranked exactly from direct differences, and any query whose
    ranking is not certified by the rounding bound is recomputed exactly (see
    :mod:`hypergeo.graph.search`). Raises ``ValueError`` for a bad ``k``, mismatched shapes
    or non-finite points.

    Example:
        >>> import torch, hypergeo
        >>> ball = hypergeo.PoincareBall(c=1.0)
        >>> x = ball.expmap0(0.5 * torch.randn(2, 100, 8))
        >>> idx, dist = hypergeo.knn(x, 16, manifold=ball, exclude_self=True)
        >>> idx.shape, bool((dist[..., 1:] >= dist[..., :-1]).all())
        (torch.Size([2, 100, 16]), True)
    """
    q = _prepare(x, k, y, manifold, exclude_self, chunk_size)
    with torch.no_grad():
        idx, dn, _ = search(q.x.detach(), q.y.detach(), q.k, q.cs, q.exclude_self, q.chunk_size)
    dist = neighbour_dist(q.x, q.y, idx, q.c, dn)
    idx, dist = sort_neighbours(idx, dist)
    return KNN(idx.view(*q.batch, q.n, q.k), dist.to(x.dtype).view(*q.batch, q.n, q.k))


def knn_indices(
    x: Tensor,
    k: int,
    y: Tensor | None = None,
    *,
    manifold: PoincareBall | Euclidean,
    exclude_self: bool = False,
    chunk_size: int | None = None,
    sort: bool = True,
) -> Tensor:
    r"""The neighbour indices of :func:`knn` alone: ``idx[i] = argmin-k_j d(x_i, y_j)``.

    The same exact, certified search, without the distances: nothing is differentiable
    (indices never are), so no autograd graph is built and no ``asinh`` is evaluated; what a
    graph layer needs to build its neighbourhoods. ``sort=True`` orders each row by
    increasing distance (by the exact ranking score, which increases with it), ``False``
    leaves the rows in no particular order (a set, e.g. for a midpoint).

    Args and validation as :func:`knn`. Returns ``idx`` int64 ``(..., N, k)``.

    Example:
        >>> import torch, hypergeo
        >>> ball = hypergeo.PoincareBall(c=1.0)
        >>> x = ball.expmap0(0.5 * torch.randn(2, 100, 8))
        >>> idx = hypergeo.knn_indices(x, 16, manifold=ball)
        >>> bool((idx == hypergeo.knn(x, 16, manifold=ball).idx).all())
        True
    """
    q = _prepare(x, k, y, manifold, exclude_self, chunk_size)
    with torch.no_grad():
        idx, _, t = search(q.x.detach(), q.y.detach(), q.k, q.cs, q.exclude_self, q.chunk_size)
        if sort:
            t, perm = t.sort(dim=-1)
            idx = idx.gather(-1, perm)
    return idx.view(*q.batch, q.n, q.k)
