"""Maps between Euclidean features and points: ``expmap0`` (optionally clipped) and ``logmap0``."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ..manifolds import Manifold
from ..manifolds import poincare as P
from ..manifolds import validation as V
from ._checks import check_manifold, check_on

__all__ = ["ExpMap0", "LogMap0", "clip_features"]


def clip_features(v: Tensor, r: float | None) -> Tensor:
    r"""Feature clipping ``v -> min(1, r / |v|) v`` (Guo et al., CVPR 2022); ``None``: identity.

    ``v: (..., D) -> (..., D)``. Bounds the norm of Euclidean features before ``expmap0`` so
    that points stay away from the boundary, where ``tanh`` saturates.
    """
    if r is None:
        return v
    norm = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    scale = torch.clamp(r / norm.clamp_min(torch.finfo(v.dtype).tiny), max=1.0)
    return v * scale


def _check_clip(clip_r: float | None) -> float | None:
    if clip_r is not None and not (isinstance(clip_r, int | float) and clip_r > 0):
        raise ValueError(f"clip_r must be None or a positive number, got {clip_r!r}")
    return None if clip_r is None else float(clip_r)


class ExpMap0(nn.Module):
    r"""Euclidean features to points: ``x = exp_0(min(1, r/|v|) v)``.

    Args:
        manifold: the target manifold (``PoincareBall`` or ``Lorentz`` of curvature ``-c``,
            or ``Euclidean``).
        clip_r: clip radius ``r`` of :func:`clip_features`; ``None`` (default) disables it.

    Shapes:
        ``v: (..., D) -> (..., D)`` (``(..., D + 1)`` points of the hyperboloid:
        :meth:`~hypergeo.Manifold.expmap0_features`).
    """

    def __init__(self, manifold: Manifold, clip_r: float | None = None) -> None:
        super().__init__()
        self.manifold = check_manifold(manifold)
        self.clip_r = _check_clip(clip_r)

    def forward(self, v: Tensor) -> Tensor:
        """Map tangent vectors at the origin ``v: (..., D)`` to points."""
        if V.active():
            P._check_point(v, "v")  # features (..., D): any finite vector
            V.check_finite(v, "v", "tangent vectors", force=True)
        with V.trusted():
            return self.manifold.expmap0_features(clip_features(v, self.clip_r))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(manifold={self.manifold!r}, clip_r={self.clip_r})"


class LogMap0(nn.Module):
    r"""Points to Euclidean features: ``v = log_0(x)``.

    Args:
        manifold: the manifold the points lie on.

    Shapes:
        ``x: (..., D) -> (..., D)`` (from ``(..., D + 1)`` points of the hyperboloid:
        :meth:`~hypergeo.Manifold.logmap0_features`).
    """

    def __init__(self, manifold: Manifold) -> None:
        super().__init__()
        self.manifold = check_manifold(manifold)

    def forward(self, x: Tensor) -> Tensor:
        """Map points ``x: (..., D)`` to tangent vectors at the origin."""
        check_on(self.manifold, x, "x")
        with V.trusted():
            return self.manifold.logmap0_features(x)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(manifold={self.manifold!r})"
