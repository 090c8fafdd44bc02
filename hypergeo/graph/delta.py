r"""Gromov's four-point hyperbolicity ``delta`` of a graph or of a point set.

For a metric space, ``delta`` is the smallest constant with, for all quadruples ``x, y, z, w``
and ``S_1 >= S_2 >= S_3`` the three sums ``d(x, y) + d(z, w)``, ``d(x, z) + d(y, w)``,
``d(x, w) + d(y, z)``: ``(S_1 - S_2) / 2 <= delta`` (Gromov 1987). Trees have ``delta = 0``;
the more tree-like a graph, the smaller its ``delta`` relative to its diameter; this is the
statistic HGCN (Chami et al., NeurIPS 2019) reports to predict when hyperbolic models help.
The relative ``delta_rel = 2 delta / diam`` (Khrulkov et al., *Hyperbolic Image Embeddings*,
CVPR 2020, and their ``hyptorch``) lies in ``[0, 1]`` because ``delta <= diam / 2``.

Exact for small inputs, through the equivalent Gromov-product form: with the products
``(x|y)_w = (d(x, w) + d(y, w) - d(x, y)) / 2`` at a base point ``w``,
``delta = max_w max_{x, z} (max_y min((x|y)_w, (y|z)_w) - (x|z)_w)``, one max-min matrix
product per base point (``O(N^4)`` work, ``O(N^2)`` memory per base point). Sampled for large
inputs, as HGCN's ``hyperbolicity_sample``: the maximum of ``(S_1 - S_2) / 2`` over uniformly
drawn quadruples (seeded), a lower bound of ``delta`` that tightens with more samples.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from ..manifolds import Manifold
from .batch import check_edge_index

__all__ = ["GromovDelta", "gromov_delta", "shortest_path_lengths"]


class GromovDelta(NamedTuple):
    """Result of :func:`gromov_delta`: ``(delta, diameter, relative, exact, num_points)``.

    ``delta`` is the four-point ``delta`` (exact, or the largest over the sampled quadruples:
    a lower bound); ``diameter`` the largest distance (exact for a distance matrix and for
    exact runs; for a sampled graph or point set the largest distance from the sampled pool
    of points to all points, a lower bound); ``relative`` is ``2 delta / diameter`` in
    ``[0, 1]`` (0 when the diameter is 0); ``exact`` says whether ``delta`` is exact;
    ``num_points`` is the number of points ``N`` of the input.
    """

    delta: float
    diameter: float
    relative: float
    exact: bool
    num_points: int


# --------------------------------------------------------------------------------------------
# kernels
# --------------------------------------------------------------------------------------------

#: Elements of the temporary (base points x N x N) block of the exact kernel.
_BLOCK = 2**20


def _delta_exact(D: Tensor) -> float:
    """Exact ``delta`` of a validated ``(N, N)`` distance matrix (float64 work)."""
    N = D.shape[0]
    if N < 4:
        return 0.0  # every metric space of at most three points is 0-hyperbolic
    D = D.to(torch.float64)
    best = 0.0
    wb = max(1, _BLOCK // (N * N))
    for w0 in range(0, N, wb):
        rows = D[w0 : w0 + wb]  # (b, N): distances from the base points
        G = (rows[:, :, None] + rows[:, None, :] - D) / 2  # Gromov products (b, N, N)
        M = torch.full_like(G, -math.inf)
        tmp = torch.empty_like(G)
        for y in range(N):  # max-min product over the middle point, in place
            torch.minimum(G[:, :, y : y + 1], G[:, y : y + 1, :], out=tmp)
            torch.maximum(M, tmp, out=M)
        best = max(best, float((M - G).amax()))
    return best


def _four_point(D: Tensor, q: Tensor) -> Tensor:
    """``(S_1 - S_2) / 2`` of the quadruples ``q (S, 4)`` (rows/columns of ``D``)."""
    a, b, c, d = q.unbind(-1)
    s = torch.stack([D[a, b] + D[c, d], D[a, c] + D[b, d], D[a, d] + D[b, c]], -1)
    top = s.topk(2, dim=-1).values
    return (top[..., 0] - top[..., 1]) / 2


def _delta_sampled(D: Tensor, num_samples: int, gen: torch.Generator) -> float:
    N = D.shape[0]
    best, done, chunk = 0.0, 0, 1 << 18
    D = D.to(torch.float64)
    while done < num_samples:
        n = min(chunk, num_samples - done)
        q = torch.randint(N, (n, 4), generator=gen).to(D.device)
        best = max(best, float(_four_point(D, q).amax()))
        done += n
    return best


def _result(delta: float, diameter: float, exact: bool, n: int) -> GromovDelta:
    rel = 2 * delta / diameter if diameter > 0 else 0.0
    return GromovDelta(delta, diameter, rel, exact, n)


# --------------------------------------------------------------------------------------------
# validation and shortest paths
# --------------------------------------------------------------------------------------------


def _check_dist(dist: object) -> Tensor:
    if not isinstance(dist, Tensor) or dist.dim() != 2 or dist.shape[0] != dist.shape[1]:
        got = tuple(dist.shape) if isinstance(dist, Tensor) else type(dist).__name__
        raise ValueError(f"dist must be a square (N, N) distance matrix, got {got}")
    if not dist.is_floating_point():
        dist = dist.to(torch.float64)
    if dist.numel() == 0:
        return dist
    d = dist.detach()
    lo, hi = (float(v) for v in torch.aminmax(d))
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(
            f"dist must be finite (a connected graph / one metric space), got NaN or inf in a "
            f"matrix of shape {tuple(d.shape)}"
        )
    if lo < 0:
        raise ValueError(f"dist must be non-negative, got a minimum of {lo:.6g}")
    # float32 rounding of a distance computation (torch.cdist's matrix-product path among
    # them, also when cast to float64 afterwards): 4 sqrt(eps_32) of the largest distance
    tol = 4 * math.sqrt(torch.finfo(torch.float32).eps) * max(hi, 1.0)
    asym = float((d - d.T).abs().amax())
    if asym > tol:
        raise ValueError(f"dist must be symmetric, got |dist - dist.T| up to {asym:.6g}")
    diag = float(d.diagonal().abs().amax())
    if diag > tol:
        raise ValueError(f"dist must have a zero diagonal, got entries up to {diag:.6g}")
    return torch.maximum(d, d.T).fill_diagonal_(0)


def _adjacency(edge_index: Tensor, num_nodes: int) -> Tensor:
    """Symmetric 0/1 sparse adjacency (float32, CSR-friendly COO), self loops dropped."""
    e = edge_index[:, edge_index[0] != edge_index[1]]
    e = torch.cat([e, e.flip(0)], 1)
    vals = torch.ones(e.shape[1], dtype=torch.float32, device=e.device)
    A = torch.sparse_coo_tensor(e, vals, (num_nodes, num_nodes), check_invariants=True)
    A = A.coalesce()
    return torch.sparse_coo_tensor(
        A.indices(), torch.ones_like(A.values()), A.shape, is_coalesced=True, check_invariants=False
    )


def shortest_path_lengths(
    edge_index: Tensor, num_nodes: int | None = None, sources: Tensor | None = None
) -> Tensor:
    r"""Hop distances of an unweighted, undirected graph by breadth-first search.

    ``edge_index: (2, E)`` int64 (PyG; each edge taken in both directions, self loops
    ignored), ``num_nodes`` (default ``max + 1``), ``sources: (S,)`` node ids (default all)
    ``-> (S, N)`` float32 distances, ``inf`` where a node is unreachable. All sources advance
    together: one sparse-dense product per BFS level (``O(diam E S)`` work, ``O(S N)`` memory).
    """
    e = check_edge_index(edge_index, num_nodes)
    if num_nodes is None:
        num_nodes = int(e.max()) + 1 if e.numel() else 0
    N = num_nodes
    if sources is None:
        src = torch.arange(N, device=e.device)
    else:
        src = check_edge_index(sources.view(1, -1).expand(2, -1), N, "sources")[0]
    A = _adjacency(e, N)
    S = src.numel()
    dist = torch.full((S, N), math.inf, device=e.device)
    frontier = torch.zeros(S, N, device=e.device)
    frontier[torch.arange(S, device=e.device), src] = 1.0
    dist[frontier > 0] = 0.0
    level = 0
    while bool(frontier.any()):
        level += 1
        reach = torch.sparse.mm(A, frontier.T).T > 0  # neighbours of the frontier
        new = reach & torch.isinf(dist)
        dist[new] = float(level)
        frontier = new.to(frontier.dtype)
    return dist


# --------------------------------------------------------------------------------------------
# public entry point
# --------------------------------------------------------------------------------------------


def gromov_delta(
    dist: Tensor | None = None,
    *,
    edge_index: Tensor | None = None,
    num_nodes: int | None = None,
    x: Tensor | None = None,
    manifold: Manifold | None = None,
    max_exact: int = 128,
    num_samples: int = 100_000,
    pool_size: int = 1024,
    seed: int = 0,
) -> GromovDelta:
    r"""Gromov's four-point ``delta`` and the relative ``2 delta / diam`` of a metric space.

    ``delta = max_{x,y,z,w} (S_1 - S_2) / 2`` over the three pair sums of each quadruple (see
    the module docstring). Give exactly one of:

    - ``dist: (N, N)``: a distance matrix (symmetric, zero diagonal, finite);
    - ``edge_index: (2, E)`` (PyG, undirected hop distances; ``num_nodes`` default
      ``max + 1``): a connected graph's shortest-path metric (a disconnected graph is an
      error: take its largest component, as HGCN does);
    - ``x: (N, D)`` with ``manifold=``: points and their geodesic distances (the ball of
      curvature ``-c``, or ``Euclidean()``).

    With ``N <= max_exact`` the value is exact (``O(N^4)``: 0.3 s at ``N = 128`` on one CPU
    core); so is a connected graph with ``N - 1`` edges (a tree: ``delta = 0``). Otherwise
    ``num_samples`` uniform quadruples (``torch.Generator`` seeded by ``seed``) give a lower
    bound: from all ``N`` points of ``dist``, and from a pool of ``pool_size`` points for a
    graph or a point set (only the pool's distances are computed: BFS from the pool,
    ``O(pool E)``; ``cdist`` of the pool). ``result.exact`` says which.

    Returns:
        :class:`GromovDelta` ``(delta, diameter, relative, exact, num_points)``.

    Example:
        >>> import torch
        >>> from hypergeo.graph import gromov_delta
        >>> cycle = torch.tensor([[0, 1, 2, 3, 4, 5, 6, 7], [1, 2, 3, 4, 5, 6, 7, 0]])
        >>> gromov_delta(edge_index=cycle)  # C_8: delta = 8 / 4, diameter 4
        GromovDelta(delta=2.0, diameter=4.0, relative=1.0, exact=True, num_points=8)
    """
    given = [n for n, v in (("dist", dist), ("edge_index", edge_index), ("x", x)) if v is not None]
    if len(given) != 1:
        raise ValueError(f"pass exactly one of dist, edge_index and x, got {given or 'none'}")
    for name, v in (
        ("max_exact", max_exact),
        ("num_samples", num_samples),
        ("pool_size", pool_size),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    gen = torch.Generator().manual_seed(int(seed))
    if dist is not None:
        D = _check_dist(dist)
        n = D.shape[0]
        diam = float(D.amax()) if n else 0.0
        if n <= max_exact:
            return _result(_delta_exact(D), diam, True, n)
        return _result(_delta_sampled(D, num_samples, gen), diam, False, n)
    if edge_index is not None:
        e = check_edge_index(edge_index, num_nodes)
        n = num_nodes if num_nodes is not None else (int(e.max()) + 1 if e.numel() else 0)
        pool = None if n <= max_exact else _pool(n, pool_size, gen, e.device)
        rows = shortest_path_lengths(e, n, pool)
        if rows.numel() and bool(torch.isinf(rows).any()):
            unreached = int(torch.isinf(rows[0]).sum())
            first = int(pool[0]) if pool is not None else 0
            raise ValueError(
                f"edge_index must describe a connected graph (its shortest-path metric), got "
                f"{unreached} of {n} nodes unreachable from node {first}; pass its largest "
                "connected component"
            )
        if n > max_exact and _is_tree(e, n):  # connected with N - 1 edges: delta = 0 exactly
            return _result(0.0, float(rows.amax()) if rows.numel() else 0.0, True, n)
        return _from_rows(rows, pool, n, max_exact, num_samples, gen)
    if manifold is None or not isinstance(manifold, Manifold):
        raise ValueError(f"x needs manifold= (a hypergeo Manifold), got {type(manifold).__name__}")
    if not isinstance(x, Tensor) or x.dim() != 2:
        got = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
        raise ValueError(f"x must be points of shape (N, D), got {got}")
    manifold.check_point(x, "x")
    n = x.shape[0]
    xd = x.detach()
    with torch.no_grad():
        if n <= max_exact:
            D = manifold.cdist(xd, xd)
            return _result(
                _delta_exact(D.fill_diagonal_(0)), float(D.amax()) if n else 0.0, True, n
            )
        pool = _pool(n, pool_size, gen, x.device)
        rows = torch.cat(
            [manifold.cdist(xd[pool[i : i + 256]], xd) for i in range(0, len(pool), 256)]
        )
    return _from_rows(rows, pool, n, max_exact, num_samples, gen)


def _is_tree(e: Tensor, n: int) -> bool:
    """Whether a connected graph has exactly ``n - 1`` distinct undirected edges."""
    e = e[:, e[0] != e[1]]
    key = torch.minimum(e[0], e[1]) * n + torch.maximum(e[0], e[1])
    return int(torch.unique(key).numel()) == n - 1


def _pool(n: int, size: int, gen: torch.Generator, device: torch.device) -> Tensor:
    return torch.randperm(n, generator=gen)[: min(n, size)].to(device)


def _from_rows(
    rows: Tensor,
    pool: Tensor | None,
    n: int,
    max_exact: int,
    num_samples: int,
    gen: torch.Generator,
) -> GromovDelta:
    """``rows (S, N)``: distances from the pool (all points when ``pool`` is None)."""
    diam = float(rows.amax()) if rows.numel() else 0.0
    if pool is None:
        return _result(_delta_exact(rows), diam, True, n)
    D = rows[:, pool]
    D = torch.maximum(D, D.T).fill_diagonal_(0)  # exact symmetry (cdist rounding)
    if len(pool) <= max_exact:
        return _result(_delta_exact(D), diam, len(pool) == n, n)
    return _result(_delta_sampled(D, num_samples, gen), diam, False, n)
