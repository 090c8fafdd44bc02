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
final ``topk`` runs over ``k b`` candidates only.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["smallest_k"]

#: Slices per strided block, largest first: the first with at least ``2 k`` blocks is used
#: (8: ``8 k`` candidates per row; 4 for rows of ``8 k`` to ``16 k`` scores, 1.3x faster than
#: ``topk`` on 256 scores, ``k = 20``, measured on the CPU box; below, plain ``topk``).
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
        return scores.topk(k, dim=-1, largest=False, sorted=False)
    n = M // b
    full = n * b
    view = scores[..., :full].unflatten(-1, (b, n))  # (..., b, n): slice t, block j
    _, blocks = smallest_k(view.amin(dim=-2), k)  # (..., k) in [0, n)
    lead = blocks.shape[:-1]
    # the chosen blocks' scores, position p -> slice p // k of block blocks[p % k]
    cand = view.gather(-1, blocks.unsqueeze(-2).expand(*lead, b, k)).flatten(-2)
    if full < M:
        cand = torch.cat([cand, scores[..., full:]], dim=-1)
    values, pos = cand.topk(k, dim=-1, largest=False, sorted=False)
    cols = torch.div(pos, k, rounding_mode="floor") * n + blocks.gather(-1, pos.remainder(k))
    if full < M:
        in_tail = pos >= b * k
        cols = torch.where(in_tail, pos - b * k + full, cols)
    return values, cols
