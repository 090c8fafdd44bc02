"""Slow, obvious float64 references for the neighbour-search tests (independent of hypergeo).

Distances by the textbook ``arcosh`` form ``d = 1/s arcosh(1 + 2c|x - y|^2 / ((1 - c|x|^2)
(1 - c|y|^2)))``, written as ``log1p(e + sqrt(e (2 + e)))`` so that it stays accurate in
float64 for close points, on direct differences of the full ``(N, M, D)`` broadcast; the
neighbours by a full sort. Point generators for the three regimes of the issue.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def dist_matrix(x: Tensor, y: Tensor, c: float | None) -> Tensor:
    """``(..., N, D), (..., M, D) -> (..., N, M)`` in float64; ``c=None`` is Euclidean."""
    x, y = x.double(), y.double()
    diff = x.unsqueeze(-2) - y.unsqueeze(-3)
    sq = (diff * diff).sum(-1)
    if c is None:
        return sq.sqrt()
    lx = 1 - c * (x * x).sum(-1)
    ly = 1 - c * (y * y).sum(-1)
    e = 2 * c * sq / (lx.unsqueeze(-1) * ly.unsqueeze(-2))
    return torch.log1p(e + torch.sqrt(e * (2 + e))) / math.sqrt(c)


def brute_force(
    x: Tensor, y: Tensor, k: int, c: float | None, exclude_self: bool = False
) -> tuple[Tensor, Tensor, Tensor]:
    """``(idx, dist, full)``: the k nearest by a full sort, and the full distance matrix."""
    full = dist_matrix(x, y, c)
    if exclude_self:
        n = min(full.shape[-2], full.shape[-1])
        ar = torch.arange(n)
        full[..., ar, ar] = math.inf
    dist, idx = full.sort(dim=-1)
    return idx[..., :k], dist[..., :k], full


def in_ball(gen: torch.Generator, shape: tuple[int, ...], c: float, lo: float, hi: float) -> Tensor:
    """Points with ``sqrt(c)|x|`` uniform in ``[lo, hi]`` and uniform directions (float64)."""
    v = torch.randn(shape, generator=gen, dtype=torch.float64)
    v = v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    r = lo + (hi - lo) * torch.rand((*shape[:-1], 1), generator=gen, dtype=torch.float64)
    return v * r / math.sqrt(c)


def clusters(
    gen: torch.Generator,
    batch: tuple[int, ...],
    n_centres: int,
    per: int,
    dim: int,
    c: float,
    offset: float = 1e-5,
    hi: float = 0.9,
) -> Tensor:
    """``n_centres * per`` near-duplicates: centres in the ball, Gaussian offsets of ``offset``."""
    centres = in_ball(gen, (*batch, n_centres, dim), c, 0.0, hi)
    pts = centres.unsqueeze(-2) + offset * torch.randn(
        (*batch, n_centres, per, dim), generator=gen, dtype=torch.float64
    ) / math.sqrt(c)
    pts = pts.reshape(*batch, n_centres * per, dim)
    perm = torch.randperm(n_centres * per, generator=gen)
    return pts[..., perm, :]
