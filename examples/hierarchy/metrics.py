"""Reconstruction metrics of an embedded tree (Nickel & Kiela 2017; Sala et al. 2018)."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from hypergeo import Manifold

from .data import Tree


class Reconstruction(NamedTuple):
    """``mean_ap``: mean over nodes of the average precision of ranking all other nodes by
    embedding distance, the relatives (ancestors and descendants) being the positives;
    ``mean_rank``: mean over (node, relative) pairs of ``1 +`` the number of non-relatives
    closer to the node than that relative (1 is perfect); ``distortion``: Sala et al.'s
    average distortion ``mean |s d_emb(u, v) / d_tree(u, v) - 1|`` over all node pairs, at the
    global scale ``s`` that minimises it (a rescaling is a change of curvature on the ball)."""

    mean_ap: float
    mean_rank: float
    distortion: float


def reconstruction(
    z: Tensor, tree: Tree, manifold: Manifold, tree_dist: Tensor, chunk: int = 256
) -> Reconstruction:
    """Metrics of the embedding ``z: (N, D)`` of ``tree``; ``tree_dist: (N, N)`` hop distances.

    Rows are processed in chunks of ``chunk`` nodes (``O(chunk N)`` memory).
    """
    N = z.shape[0]
    aps, rank_sum, rank_cnt = [], 0.0, 0
    ratios = []
    with torch.no_grad():
        for lo in range(0, N, chunk):
            rows = torch.arange(lo, min(lo + chunk, N))
            d = manifold.cdist(z[rows], z)  # (B, N)
            d[torch.arange(len(rows)), rows] = float("inf")  # the node itself is not ranked
            pos = tree.related(rows[:, None], torch.arange(N)[None])
            pos[torch.arange(len(rows)), rows] = False
            order = d.argsort(dim=1)
            pos_sorted = pos.gather(1, order)
            neg_before = torch.cumsum(~pos_sorted, 1) - (~pos_sorted).long()
            # average precision: at the i-th relative (1-based) found at position p: i / p
            hits = torch.cumsum(pos_sorted, 1)
            position = torch.arange(1, N + 1).expand_as(hits)
            prec = torch.where(pos_sorted, hits / position, torch.zeros(()))
            npos = pos.sum(1)
            has = npos > 0
            aps.append(prec.sum(1)[has] / npos[has])
            rank_sum += float((neg_before + 1)[pos_sorted].sum())
            rank_cnt += int(pos_sorted.sum())
            mask = torch.arange(N)[None] > rows[:, None]  # each unordered pair once
            ratios.append(d[mask] / tree_dist[rows][mask])
    r = torch.cat(ratios).double()
    # min_s sum |s r_i - 1| = min_s sum r_i |s - 1 / r_i|: the r-weighted median of 1 / r
    inv = 1 / r
    order = inv.argsort()
    w = r[order].cumsum(0)
    s = inv[order][int(torch.searchsorted(w, w[-1] / 2))]
    distortion = float((s * r - 1).abs().mean())
    return Reconstruction(float(torch.cat(aps).mean()), rank_sum / max(rank_cnt, 1), distortion)
