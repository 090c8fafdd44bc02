r"""Exact ``k``-smallest selection along the last axis, faster than ``torch.topk`` on a CPU.

``torch.topk`` costs about 25 ns per element on rows of a few hundred scores (its CPU kernel
copies every row into a queue of (value, index) pairs and runs ``nth_element`` there), which
made the selection, not the matrix product, the larger part of a kNN search. This module
selects through *strided block minima*: split a row of ``M`` scores into ``b`` contiguous
slices of ``n = M // b`` and take their elementwise minimum ``m_j = min_t s_{j + n t}`` (one
vectorised pass); the ``k`` smallest scores all lie in the ``k`` blocks ``{j + n t}_t`` with the
smallest ``m_j`` (plus the ``M mod b`` tail scores, always kept). Proof: a score ``s`` outside
those blocks is ``>= m_{j(s)} >= m_j`` for each of the ``k`` chosen ``j``, and the chosen minima
are ``k`` distinct scores, so ``k`` scores precede ``s`` (ties aside, which any exact selection
breaks arbitrarily). The block minima are selected by the same rule, recursively, and the
final selection runs over ``k b`` candidates only.

The base selection (:func:`select_k`) is ``torch.topk`` except for float32 / float64 tensors
on a CPU, where it is numpy's introselect: ``np.partition`` gives each row's ``k``-th smallest
value ``tau`` (values only: 3-7x faster than ``topk`` on rows of 20-256 scores), the positions
are the scores ``<= tau`` read back in row order by one ``np.flatnonzero`` (exactly ``k`` per
row unless ``tau`` is tied; then the scores ``< tau`` and the first tied ones). Both return the
same multiset of values, so a search's result does not depend on which one ran; positions
may differ between tied values, as between any two exact selections.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = ["kth_smallest", "select_k", "smallest_k"]

#: Slices per strided block, largest first: the first with at least ``2 k`` blocks is used
#: (8: ``8 k`` candidates per row; 4 for rows of ``8 k`` to ``16 k`` scores; below, one
#: :func:`select_k`). With numpy's selection as the base, measured on the CPU box (1 thread,
#: ``k = 20``): 4.1 ms for (16, 256, 256) scores against 5.2 ms for one ``select_k`` and 12.2
#: ms for ``topk``; (4, 778, 778) 6.8 / 8.5 / 24.4 ms; (2, 512, 4096) 4.8 / 10.3 / 12.6 ms;
#: ``(8,)``, ``(4,)`` and ``(16, 8, 4)`` were no faster.
BLOCKS = (8, 4)


def smallest_k(scores: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """The ``k`` smallest entries of every row and their positions, in no particular order.

    ``scores: (..., M)`` real, ``+inf`` allowed, no NaN (a NaN would hide its block),
    ``1 <= k <= M`` ``-> (values (..., k), indices (..., k) int64)``, the same multiset of
    values as ``scores.topk(k, largest=False)`` (positions may differ between tied values).
    Not differentiable (a search primitive; gather the values again if gradients are needed).
    """
    M = scores.shape[-1]
    if not 1 <= k <= M:
        raise ValueError(
            f"k must be in [1, {M}] for scores of shape {tuple(scores.shape)}, got {k}"
        )
    b = next((b for b in BLOCKS if M // b >= 2 * k), None)
    if b is None:
        return select_k(scores, k)
    n = M // b
    full = n * b
    view = scores[..., :full].unflatten(-1, (b, n))  # (..., b, n): slice t, block j
    _, blocks = smallest_k(view.amin(dim=-2), k)  # (..., k) in [0, n)
    lead = blocks.shape[:-1]
    # the chosen blocks' scores, position p -> slice p // k of block blocks[p % k]
    cand = view.gather(-1, blocks.unsqueeze(-2).expand(*lead, b, k)).flatten(-2)
    if full < M:
        cand = torch.cat([cand, scores[..., full:]], dim=-1)
    values, pos = select_k(cand, k)
    cols = torch.div(pos, k, rounding_mode="floor") * n + blocks.gather(-1, pos.remainder(k))
    if full < M:
        in_tail = pos >= b * k
        cols = torch.where(in_tail, pos - b * k + full, cols)
    return values, cols


def select_k(scores: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """The ``k`` smallest entries of every row and their positions, in no particular order,
    by one selection (no blocks): ``scores: (..., M)`` as in :func:`smallest_k` (``1 <= k <=
    M`` not checked here) ``-> (values (..., k), indices (..., k) int64)``.

    ``torch.topk`` on every device and dtype except float32 / float64 on a CPU, where it is
    :func:`_partition_k` (see the module); both rank NaN above every number (a row with
    fewer than ``k`` numbers: its numbers and NaNs).
    """
    if _numpy_rows(scores):
        return _partition_k(scores, k)
    return scores.topk(k, dim=-1, largest=False, sorted=False)


_NUMPY_DTYPES = (torch.float32, torch.float64)


def _numpy_rows(scores: Tensor) -> bool:
    return scores.device.type == "cpu" and scores.dtype in _NUMPY_DTYPES and scores.numel() > 0


def kth_smallest(scores: Tensor, k: int) -> Tensor:
    """The ``k``-th smallest entry of every row (``k`` from 1, as ``torch.kthvalue``):
    ``scores: (..., M)``, ``1 <= k <= M`` ``-> (..., 1)``. A value, so every exact method
    gives the same one: ``np.partition`` for float32 / float64 on a CPU (3-5x faster than
    ``kthvalue`` there), ``torch.kthvalue`` elsewhere (NaN ranks above every number in
    both)."""
    if _numpy_rows(scores):
        a = _numpy_view(scores)
        kth = np.empty((a.shape[0], 1), dtype=a.dtype)
        for r0, r1 in _chunks(a):
            kth[r0:r1] = np.partition(a[r0:r1], k - 1, axis=1)[:, k - 1 : k]
        return torch.from_numpy(kth).view(*scores.shape[:-1], 1)
    return scores.kthvalue(k, dim=-1, keepdim=True).values


#: Scores per numpy call (1 MiB of float32): ``np.partition`` copies its rows, and larger
#: temporaries made glibc's heap trim and fault its pages in again on the tensors allocated
#: next (measured: the ball's brute-force search of (8, 778, 64) points 51-58 ms with
#: one call per block against 40-42 ms in chunks of 2^16-2^18 scores; 2^12 was slower again).
CHUNK_ELEMS = 2**18


def _numpy_view(scores: Tensor) -> np.ndarray:
    """``scores: (..., M)`` as a C-contiguous ``(R, M)`` array (a view when it can be)."""
    return scores.detach().reshape(-1, scores.shape[-1]).contiguous().numpy()


def _chunks(a: np.ndarray) -> list[tuple[int, int]]:
    """Row ranges of ``a: (R, M)`` of about :data:`CHUNK_ELEMS` scores (at least one row)."""
    step = max(1, CHUNK_ELEMS // max(1, a.shape[1]))
    return [(r0, min(a.shape[0], r0 + step)) for r0 in range(0, a.shape[0], step)]


def _partition_k(scores: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """:func:`select_k` through ``np.partition`` and ``np.flatnonzero`` (CPU float tensors),
    in chunks of rows (:data:`CHUNK_ELEMS`)."""
    a = _numpy_view(scores)
    cols = np.empty((a.shape[0], k), dtype=np.int64)
    for r0, r1 in _chunks(a):
        cols[r0:r1] = _partition_rows(a[r0:r1], k)
    idx = torch.from_numpy(cols).view(*scores.shape[:-1], k)
    return scores.gather(-1, idx), idx


def _partition_rows(a: np.ndarray, k: int) -> np.ndarray:
    """The positions ``(R, k)`` of the ``k`` smallest of every row of ``a: (R, M)``, in
    increasing order within a row (ties at the ``k``-th value: the first ones)."""
    R, M = a.shape
    tau = np.partition(a, k - 1, axis=1)[:, k - 1 : k]  # (R, 1): each row's k-th smallest
    sel = a <= tau  # at least k per row, exactly k unless tau is tied or NaN
    nan = np.isnan(tau)  # fewer than k numbers in the row (partition, like topk, sorts NaN last)
    if nan.any() or np.count_nonzero(sel) != R * k:
        # the scores below tau, then the first tied ones (a NaN row: its numbers, then NaNs)
        below = a < tau
        tied = sel & ~below
        if nan.any():
            below |= nan & ~np.isnan(a)
            tied |= nan & np.isnan(a)
        need = k - np.count_nonzero(below, axis=1, keepdims=True)
        sel = below | (tied & (np.cumsum(tied, axis=1) <= need))
    return np.flatnonzero(sel).reshape(R, k) - (np.arange(R) * M)[:, None]
