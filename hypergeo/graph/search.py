r"""Certified candidate search for exact kNN (the engine behind :func:`hypergeo.knn`).

On the ball of curvature ``-c`` the distance ``d(x, y) = 2/s asinh(s sqrt(delta))`` is
increasing in ``delta = |x - y|^2 / (L_x L_y)``; for a fixed query ``x`` the factor ``L_x`` is
common to all candidates, so neighbours are ranked by the *score* ``t_j = w_j |x - y_j|^2``
with ``w_j = 1 / L_{y_j}`` (``w_j = 1`` in flat space). Per block of query rows:

1. one batched matrix product of augmented coordinates (centred at the mean of ``y``) gives
   ``lb_j = w_j (|x|^2 + |y_j|^2 - 2<x, y_j>) - 2 g0 W_j``, ``W_j = w_j (|x| + |y_j|)^2``,
   where ``g0 W_j`` bounds the rounding of the expanded form (``poincare._gram_error``); so
   ``lb_j <= t_j`` rigorously, with no transcendental function and no ``(N, M, D)`` tensor;
2. the ``k + SPARE`` smallest ``lb`` are kept as candidates (:func:`~.select.smallest_k`,
   exact like ``torch.topk`` and faster): every other point has ``t >= lb >=`` the largest
   candidate ``lb``;
3. the candidates are re-ranked by exact scores from direct differences (one fused
   ``torch.cdist`` on the gathered candidates), and the ``k`` best are *certified* when their
   largest exact score does not exceed the largest candidate ``lb``;
4. uncertified rows (near-duplicate clusters, ties) are searched exhaustively from direct
   differences.

The result is the exact set of ``k`` nearest neighbours (up to the rounding of the exact
scores, i.e. ties), never an approximation. Scores and distances use the conformal term
evaluated in float64 for float32 points (``O(N D)``, cheap), so neighbours near the boundary
keep float32 accuracy.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..manifolds import poincare as P
from ._parallel import run_blocks, workers
from .gather import _gather_flat
from .select import smallest_k

#: Spare candidates kept beyond ``k`` by the matrix-product search.
SPARE = 4
#: Scores per block of the matrix-product search (16 MiB of float32), which bounds its memory.
BLOCK_ELEMS = 2**22
#: Smallest block of scores handed to a worker thread (see :mod:`._parallel`).
MIN_PARALLEL_ELEMS = 2**18
#: Coordinates per sub-block of the exact re-rank (4 MiB of float32: within a CPU's last-level
#: cache; 1 MiB blocks measured 10-20% slower at DHANet sizes, from the Python loop).
RERANK_ELEMS = 2**20


def conformal(x: Tensor, sqrt_c: Tensor) -> Tensor:
    """``L_x = (1 - s|x|)(1 + s|x|)`` (``poincare._conformal``), evaluated in float64 when
    ``x`` is in a lower precision (and the device has float64), returned in ``x``'s dtype.

    ``x: (..., D) -> (..., 1)``. Removes the ``1 / (1 - |x|)`` amplification of the rounding
    of ``|x|`` near the boundary. Floored at ``finfo(x.dtype).eps`` like the kernel, so a
    point on the boundary counts as one rounding step inside. Differentiable in ``x`` and
    ``sqrt_c``.
    """
    if x.dtype == torch.float64 or x.device.type == "mps":
        return P._conformal(x, sqrt_c.to(x.dtype))
    n = torch.linalg.vector_norm(x, dim=-1, keepdim=True, dtype=torch.float64)  # no f64 copy
    L = P._conformal_of_norm(n, sqrt_c.double()).to(x.dtype)
    return L.clamp_min(torch.finfo(x.dtype).eps)


def direct_norm(x: Tensor, y: Tensor) -> Tensor:
    """``|x_i - y_j|`` from direct differences, fused (no ``(..., N, M, D)`` temporary).

    ``x: (B, N, D)``, ``y: (B, M, D) -> (B, N, M)``; not differentiable at ``x_i = y_j``, so
    only used without autograd.
    """
    return torch.cdist(x, y, compute_mode="donot_use_mm_for_euclid_dist")


class Operands:
    """Precomputed, detached operands of one search: ``x: (B, N, D)``, ``y: (B, M, D)``."""

    def __init__(
        self, x: Tensor, y: Tensor, c: Tensor | None, exclude_self: bool, invalid: Tensor | None
    ) -> None:
        self.x, self.y = x, y
        self.exclude_self, self.invalid = exclude_self, invalid
        dtype, D = x.dtype, x.shape[-1]
        self.u = torch.finfo(dtype).eps / 2
        g = 2.0 * P._gram_error(dtype, D)
        centre = y.mean(dim=1, keepdim=True)
        xc, yc = x - centre, y - centre
        nx = torch.linalg.vector_norm(xc, dim=-1, keepdim=True)  # (B, N, 1)
        ny = torch.linalg.vector_norm(yc, dim=-1, keepdim=True)  # (B, M, 1)
        if c is None:
            self.w = None
            w = torch.ones_like(ny)
        else:
            w = 1.0 / conformal(y, c.sqrt())  # (B, M, 1)
            self.w = w
        one = torch.ones_like(nx)
        self.xa = torch.cat([xc, nx * nx * (1 - g), one, nx], dim=-1)  # (B, N, D + 3)
        self.yaT = torch.cat(
            [-2.0 * w * yc, w, w * ny * ny * (1 - g), -2.0 * g * w * ny], dim=-1
        ).transpose(1, 2)  # (B, D + 3, M)

    def score(self, dn: Tensor, w: Tensor | None) -> Tensor:
        """Exact ranking score ``w |x - y|^2`` from ``|x - y|`` and the gathered weights."""
        sq = dn * dn
        return sq if w is None else sq * w


def search(
    x: Tensor,
    y: Tensor,
    k: int,
    c: Tensor | None,
    exclude_self: bool,
    chunk_size: int | None = None,
    y_valid: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """The ``k`` nearest ``y`` of each ``x``: ``(idx, |x - y_idx|, t)``, all ``(B, N, k)``, with
    ``t`` the exact ranking scores (increasing with the distance for a fixed query).

    ``x: (B, N, D)``, ``y: (B, M, D)`` detached, ``c`` a detached 0-d tensor or ``None``
    (flat); ``exclude_self`` masks ``j == i``; ``y_valid: (B, M)`` bool marks the real points
    of padded ragged batches (a row with fewer than ``k`` real candidates is completed with
    invalid ones). The neighbours of a row are in no particular order. Requires
    ``k <= M - exclude_self``. Memory per block: ``O(rows * M)`` scores (``BLOCK_ELEMS``).
    """
    B, N, _ = x.shape
    M = y.shape[1]
    invalid = None if y_valid is None else ~y_valid
    ops = Operands(x, y, c, exclude_self, invalid)
    available = M - int(exclude_self)
    kk = min(k + SPARE, available)
    inf = float("inf")
    out = torch.empty(B, N, k, dtype=torch.int64, device=x.device)
    out_dn = torch.empty(B, N, k, dtype=x.dtype, device=x.device)
    out_t = torch.empty(B, N, k, dtype=x.dtype, device=x.device)
    nw = workers(x.device)
    blocks = _blocks(B, N, max(M, kk), chunk_size, nw)

    def run(block: tuple[int, int, int, int]) -> None:
        b0, b1, r0, r1 = block
        lb = torch.bmm(ops.xa[b0:b1, r0:r1], ops.yaT[b0:b1])  # (bb, n, M)
        if invalid is not None:
            lb.masked_fill_(invalid[b0:b1, None, :], inf)
        if exclude_self:
            lb.diagonal(offset=r0, dim1=1, dim2=2).fill_(inf)
        lbk, cand = smallest_k(lb, kk)
        del lb
        dn = _candidate_norms(x[b0:b1, r0:r1], y[b0:b1], cand)
        w = None if ops.w is None else _gather_flat(ops.w[b0:b1], cand).squeeze(-1)
        t = ops.score(dn, w).masked_fill_(torch.isinf(lbk), inf)  # masked: self, padding
        tk, pos = t.topk(k, dim=-1, largest=False, sorted=False)
        out[b0:b1, r0:r1] = cand.gather(-1, pos)
        out_dn[b0:b1, r0:r1] = dn.gather(-1, pos)
        out_t[b0:b1, r0:r1] = tk
        if kk < available:
            # every point left out has t >= its lb >= the largest candidate lb
            ok = tk.amax(dim=-1) * (1 + 8 * ops.u) <= lbk.amax(dim=-1)
            if not bool(ok.all()):
                bl, il = (~ok).nonzero(as_tuple=True)
                exhaustive(ops, bl + b0, il + r0, k, (out, out_dn, out_t))

    with P._full_precision_matmul():  # set once: the precision is process-wide
        run_blocks(run, blocks, nw)
    return out, out_dn, out_t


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


def _candidate_norms(x: Tensor, y: Tensor, cand: Tensor) -> Tensor:
    """``|x_i - y_cand[i, j]|`` for ``x: (b, n, D)``, ``y: (b, M, D)``, ``cand: (b, n, kk)``.

    Gathers and reduces in sub-blocks of about ``RERANK_ELEMS`` coordinates, so that the
    gathered candidates stay in cache (4x faster than one large gather on a CPU).
    """
    b, n, kk = cand.shape
    D = x.shape[-1]
    flat = (cand + torch.arange(b, device=cand.device).mul_(y.shape[1]).view(b, 1, 1)).view(-1, kk)
    xs, ys = x.reshape(b * n, 1, D), y.reshape(-1, D)
    step = max(1, RERANK_ELEMS // (kk * D))
    out = torch.empty(b * n, kk, dtype=x.dtype, device=x.device)
    for q0 in range(0, b * n, step):
        q1 = min(b * n, q0 + step)
        yc = ys.index_select(0, flat[q0:q1].reshape(-1)).view(q1 - q0, kk, D)
        out[q0:q1] = direct_norm(xs[q0:q1], yc).view(q1 - q0, kk)
    return out.view(b, n, kk)


def exhaustive(
    ops: Operands, b: Tensor, i: Tensor, k: int, outs: tuple[Tensor, Tensor, Tensor]
) -> None:
    """Exact kNN of the rows ``(b, i)`` against all ``M`` points from direct differences,
    written into ``outs = (idx, |x - y_idx|, t)``.

    Rows are grouped by batch element and blocked to ``BLOCK_ELEMS`` scores.
    """
    inf = float("inf")
    out, out_dn, out_t = outs
    M = ops.y.shape[1]
    step = max(1, BLOCK_ELEMS // max(1, M))
    for bb in torch.unique(b).tolist():
        rows = i[b == bb]
        for q0 in range(0, rows.numel(), step):
            iq = rows[q0 : q0 + step]
            dn = direct_norm(ops.x[bb, iq].unsqueeze(0), ops.y[bb : bb + 1]).squeeze(0)
            w = None if ops.w is None else ops.w[bb].view(1, M)
            t = ops.score(dn, w)
            if ops.exclude_self:
                mine = (iq < M).nonzero(as_tuple=True)[0]
                t[mine, iq[mine]] = inf
            if ops.invalid is not None:
                t = t.masked_fill(ops.invalid[bb].view(1, M), inf)
            tk, pos = smallest_k(t, k)
            out[bb, iq] = pos
            out_dn[bb, iq] = dn.gather(-1, pos)
            out_t[bb, iq] = tk
