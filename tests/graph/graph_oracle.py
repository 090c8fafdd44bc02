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


# --------------------------------------------------------------------------------------------
# the hyperboloid (points (..., D + 1), time coordinate first, read from their spatial part)
# --------------------------------------------------------------------------------------------


def lorentz_dist_matrix(x: Tensor, y: Tensor, c: float) -> Tensor:
    """``(..., N, D+1), (..., M, D+1) -> (..., N, M)`` float64 distances on the hyperboloid.

    From direct differences of the spatial parts: ``sinh^2(s d / 2) = (c/4) (|x_s - y_s|^2 -
    c <x_s - y_s, x_s + y_s>^2 / (C_x + C_y)^2)`` (``C = sqrt(1 + c|x_s|^2) = s x0``: the
    Minkowski chord ``|x - y|_L^2 = |x_s - y_s|^2 - (x0 - y0)^2`` with ``x0 - y0`` written
    without cancellation), then ``d = 2/s asinh(sqrt(.))``. Accurate to ``1e-16 C^2`` relative,
    far below float32 resolution at the radii of the tests.
    """
    s = math.sqrt(c)
    xs, ys = x[..., 1:].double().unsqueeze(-2), y[..., 1:].double().unsqueeze(-3)
    delta = xs - ys
    Cx = torch.sqrt(1 + c * (xs * xs).sum(-1))
    Cy = torch.sqrt(1 + c * (ys * ys).sum(-1))
    dt = (delta * (xs + ys)).sum(-1) * s / (Cx + Cy)  # s (x0 - y0)
    m2 = (c / 4) * ((delta * delta).sum(-1) - dt * dt)
    return 2 / s * torch.asinh(m2.clamp_min(0).sqrt())


def on_hyperboloid(spatial: Tensor, c: float) -> Tensor:
    """Points ``(..., D+1)`` with the given spatial parts ``(..., D)`` (float64)."""
    x0 = torch.sqrt(1 / c + (spatial * spatial).sum(-1, keepdim=True))
    return torch.cat([x0, spatial], dim=-1)


def hyperboloid_points(
    gen: torch.Generator, shape: tuple[int, ...], c: float, lo: float, hi: float
) -> Tensor:
    """Points ``shape = (..., D+1)`` with ``s d(o, x)`` uniform in ``[lo, hi]`` (float64)."""
    v = torch.randn((*shape[:-1], shape[-1] - 1), generator=gen, dtype=torch.float64)
    v = v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    rho = lo + (hi - lo) * torch.rand((*shape[:-1], 1), generator=gen, dtype=torch.float64)
    return on_hyperboloid(torch.sinh(rho) * v / math.sqrt(c), c)


def hyperboloid_clusters(
    gen: torch.Generator, n_centres: int, per: int, dim: int, c: float, hi: float, offset: float
) -> Tensor:
    """``n_centres * per`` near-duplicates ``(N, dim + 1)``: centres with ``s d(o, x) <= hi``,
    spatial offsets of ``offset`` times the centre's ``x0`` (a geodesic spread of about
    ``offset``)."""
    centres = hyperboloid_points(gen, (n_centres, dim + 1), c, 0.0, hi)
    noise = torch.randn((n_centres, per, dim), generator=gen, dtype=torch.float64)
    sp = centres[:, None, 1:] + offset * centres[:, None, :1] * noise
    pts = on_hyperboloid(sp.reshape(n_centres * per, dim), c)
    return pts[torch.randperm(n_centres * per, generator=gen)]


def hyperboloid_rays(
    gen: torch.Generator, n_rays: int, per: int, dim: int, c: float, lo: float, hi: float
) -> Tensor:
    """``n_rays * per`` points on a few geodesic rays from the origin (nearly radial
    neighbours, the hardest pairs of the hyperboloid's distance kernel), ``(N, dim + 1)``."""
    v = torch.randn((n_rays, 1, dim), generator=gen, dtype=torch.float64)
    v = v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    rho = lo + (hi - lo) * torch.rand((n_rays, per, 1), generator=gen, dtype=torch.float64)
    pts = on_hyperboloid((torch.sinh(rho) * v / math.sqrt(c)).reshape(-1, dim), c)
    return pts[torch.randperm(n_rays * per, generator=gen)]
