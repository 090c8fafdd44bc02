r"""Certified candidate search for exact kNN (the engine behind :func:`hypergeo.knn`).

One engine for every model: the manifold's ``neighbour_ranking`` hook
(:mod:`hypergeo.manifolds.ranking`) gives a *ranking score* ``t`` that increases with the
geodesic distance for a fixed query, augmented coordinates whose matrix product bounds it,
and its exact evaluation. On the ball of curvature ``-c`` ``t_j = w_j |x - y_j|^2`` with
``w_j = 1 / L_{y_j}`` (``d = 2/s asinh(s sqrt(delta))`` increases with ``delta = |x - y|^2 /
(L_x L_y)``, and ``L_x`` is common to all candidates; ``w_j = 1`` in flat space); on the
hyperboloid ``t = sinh^2(s d / 2)`` as a sum of a radial and an angular term. Per block of
query rows:

1. one batched matrix product of the augmented coordinates gives ``lb_j <= t_j`` rigorously
   (the rounding bound of the expanded form folded in: ``poincare._gram_error``), with no
   transcendental function and no ``(N, M, D)`` tensor;
2. the ``k + SPARE`` smallest ``lb`` are kept as candidates (:func:`~.select.smallest_k`,
   exact like ``torch.topk`` and faster): every other point has ``t >= lb >=`` the largest
   candidate ``lb``;
3. the candidates are re-ranked by exact scores (ball and flat: one fused ``torch.cdist``
   of direct differences on the gathered candidates; hyperboloid: the cancellation-free
   distance kernel of :mod:`hypergeo.lorentz`), and the ``k`` best are *certified* when
   their largest exact score, allowing for its rounding, does not exceed the largest
   candidate ``lb``;
4. uncertified rows (near-duplicate clusters, ties) are searched exhaustively from the
   exact scores.

The result is the exact set of ``k`` nearest neighbours (up to the rounding of the exact
scores, i.e. ties), never an approximation. The per-point terms (the ball's conformal
factor, the hyperboloid's radii and directions) are evaluated in float64 for float32 points
(``O(N D)``, cheap), so neighbours near the boundary / far out keep float32 accuracy.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..manifolds.numerics import RERANK_ELEMS, direct_norm, full_precision_matmul
from ..manifolds.ranking import NeighbourRanking, Operands
from ._parallel import run_blocks, workers
from .select import select_k, smallest_k

__all__ = ["BLOCK_ELEMS", "RERANK_ELEMS", "SPARE", "direct_norm", "search"]

#: Spare candidates kept beyond ``k`` by the matrix-product search.
SPARE = 4
#: Scores per block of the matrix-product search (16 MiB of float32), which bounds its memory.
BLOCK_ELEMS = 2**22
#: Smallest block of scores handed to a worker thread (see :mod:`._parallel`).
MIN_PARALLEL_ELEMS = 2**18


def search(
    x: Tensor,
    y: Tensor,
    k: int,
    ranking: NeighbourRanking,
    exclude_self: bool,
    chunk_size: int | None = None,
    y_valid: Tensor | None = None,
    self_cols: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """The ``k`` nearest ``y`` of each ``x``: ``(idx, aux, t)``, all ``(B, N, k)``, with
    ``t`` the exact ranking scores (increasing with the distance for a fixed query) and
    ``aux`` the model's by-product that :meth:`~hypergeo.manifolds.ranking.NeighbourRanking.
    distances` turns into distances (``|x - y|`` on the ball and in flat space, the
    half-chord ``m`` on the hyperboloid).

    ``x: (B, N, n)``, ``y: (B, M, n)`` detached, ``ranking`` the manifold's
    (``manifold.neighbour_ranking``); ``exclude_self`` masks ``j == i``; ``y_valid: (B, M)``
    bool marks the real points of padded ragged batches (a row with fewer than ``k`` real
    candidates is completed with invalid ones). ``self_cols: (B, N)`` int64 in ``[0, M)``:
    the column that ``exclude_self`` masks in each row (default ``j == i``; the spatial index
    of :mod:`.index_search` passes its own, or the column of a padding point). The neighbours
    of a row are in no particular order. Requires ``k <= M - exclude_self``. Memory per
    block: ``O(rows * M)`` scores (``BLOCK_ELEMS``).
    """
    B, N, _ = x.shape
    M = y.shape[1]
    invalid = None if y_valid is None else ~y_valid
    ops = ranking.operands(x, y, invalid)
    available = M - int(exclude_self)
    kk = min(k + SPARE, available)
    inf = float("inf")
    out = torch.empty(B, N, k, dtype=torch.int64, device=x.device)
    out_aux = torch.empty(B, N, k, dtype=x.dtype, device=x.device)
    out_t = torch.empty(B, N, k, dtype=x.dtype, device=x.device)
    nw = workers(x.device)
    blocks = _blocks(B, N, max(M, kk), chunk_size, nw)

    def run(block: tuple[int, int, int, int]) -> None:
        b0, b1, r0, r1 = block
        lb = torch.bmm(ops.xa[b0:b1, r0:r1], ops.yaT[b0:b1])  # (bb, n, M)
        if invalid is not None:
            lb.masked_fill_(invalid[b0:b1, None, :], inf)
        if exclude_self and self_cols is not None:
            lb.scatter_(-1, self_cols[b0:b1, r0:r1].unsqueeze(-1), inf)
        elif exclude_self:
            lb.diagonal(offset=r0, dim1=1, dim2=2).fill_(inf)
        lbk, cand = smallest_k(lb, kk)
        del lb
        t, aux = ops.candidates(b0, b1, r0, r1, cand)
        t = t.masked_fill_(torch.isinf(lbk), inf)  # masked: self, padding
        tk, pos = select_k(t, k)
        idx_k, aux_k = cand.gather(-1, pos), aux.gather(-1, pos)
        out[b0:b1, r0:r1] = idx_k
        out_aux[b0:b1, r0:r1] = aux_k
        out_t[b0:b1, r0:r1] = tk
        if kk < available:
            # every point left out has t >= its lb >= the largest candidate lb
            ok = ops.certified(tk, aux_k, idx_k, lbk, b0, r0)
            if not bool(ok.all()):
                bl, il = (~ok).nonzero(as_tuple=True)
                outs = (out, out_aux, out_t)
                exhaustive(ops, bl + b0, il + r0, k, outs, exclude_self, invalid, self_cols)

    with full_precision_matmul():  # set once: the precision is process-wide
        run_blocks(run, blocks, nw)
    return out, out_aux, out_t


def _blocks(
    B: int, N: int, width: int, chunk_size: int | None, n_workers: int
) -> list[tuple[int, int, int, int]]:
    """``(b0, b1, r0, r1)`` blocks of the batch and query rows, each of at most
    ``BLOCK_ELEMS`` scores (``chunk_size`` rows if given); with several workers, small
    enough that each worker gets about four (but at least ``2^18`` scores each)."""
    elems = BLOCK_ELEMS
    if n_workers > 1 and chunk_size is None:
        elems = min(elems, max(MIN_PARALLEL_ELEMS, B * N * width // (4 * n_workers)))
    bb = max(1, min(B, elems // max(1, width * (chunk_size or N or 1))))
    rows = chunk_size or max(1, elems // max(1, bb * width))
    return [
        (b0, min(B, b0 + bb), r0, min(N, r0 + rows))
        for b0 in range(0, B, bb)
        for r0 in range(0, N, rows)
    ]


def exhaustive(
    ops: Operands,
    b: Tensor,
    i: Tensor,
    k: int,
    outs: tuple[Tensor, Tensor, Tensor],
    exclude_self: bool,
    invalid: Tensor | None,
    self_cols: Tensor | None = None,
) -> None:
    """Exact kNN of the rows ``(b, i)`` against all ``M`` points from the exact scores,
    written into ``outs = (idx, aux, t)`` (``self_cols`` as in :func:`search`).

    Rows are grouped by batch element and blocked to ``BLOCK_ELEMS`` scores (divided by the
    model's temporaries per pair).
    """
    inf = float("inf")
    out, out_aux, out_t = outs
    M = ops.y.shape[1]
    step = max(1, BLOCK_ELEMS // max(1, M * ops.pair_width))
    for bb in torch.unique(b).tolist():
        rows = i[b == bb]
        for q0 in range(0, rows.numel(), step):
            iq = rows[q0 : q0 + step]
            t, aux = ops.rows(bb, iq)
            if exclude_self and self_cols is not None:
                t.scatter_(-1, self_cols[bb, iq].unsqueeze(-1), inf)
            elif exclude_self:
                mine = (iq < M).nonzero(as_tuple=True)[0]
                t[mine, iq[mine]] = inf
            if invalid is not None:
                t = t.masked_fill(invalid[bb].view(1, M), inf)
            tk, pos = smallest_k(t, k)
            out[bb, iq] = pos
            out_aux[bb, iq] = aux.gather(-1, pos)
            out_t[bb, iq] = tk
