"""Axis-angle rotations and MANO's pose feature, batched and safe at the zero rotation.

Conventions follow manopth / smplx: an axis-angle vector ``w = theta * n`` (radians, ``n`` a unit
axis) maps to ``R = I + sin(theta) K + (1 - cos(theta)) K^2`` with ``K = [n]_x`` (Rodrigues).
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["axis_angle_to_matrix", "pose_feature", "skew"]


def skew(v: Tensor) -> Tensor:
    """Cross-product matrix ``[v]_x`` with ``[v]_x u = v x u``; ``v: (..., 3) -> (..., 3, 3)``."""
    if v.shape[-1] != 3:
        raise ValueError(f"v: expected shape (..., 3), got {tuple(v.shape)}")
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack((o, -z, y, z, o, -x, -y, x, o), dim=-1).reshape(*v.shape[:-1], 3, 3)


def axis_angle_to_matrix(w: Tensor) -> Tensor:
    """Rodrigues: ``R = I + sin(t)/t [w]_x + (1 - cos t)/t^2 [w]_x^2``, ``t = |w|``.

    ``w: (..., 3)`` axis-angle (radians) -> ``(..., 3, 3)``.

    The coefficients are evaluated through their Taylor series for small ``t``, so the map and
    its gradient are exact and finite at ``w = 0`` (where ``dR/dw = [.]_x``), unlike the
    ``w / (|w| + eps)`` normalisation of manopth, which is only approximately a rotation.
    """
    if w.shape[-1] != 3:
        raise ValueError(f"w: expected axis-angle vectors of shape (..., 3), got {tuple(w.shape)}")
    t2 = (w * w).sum(-1, keepdim=True).unsqueeze(-1)  # (..., 1, 1)
    small = t2 < 1e-6
    t2_safe = torch.where(small, torch.ones_like(t2), t2)
    t = t2_safe.sqrt()
    a = torch.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, torch.sin(t) / t)
    b = torch.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - torch.cos(t)) / t2_safe)
    K = skew(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand_as(K)
    return eye + a * K + b * (K @ K)


def pose_feature(rotations: Tensor) -> Tensor:
    """MANO's pose-blend-shape input ``vec(R_j - I)`` over the non-root joints.

    ``rotations: (B, J, 3, 3)`` with joint 0 the root (excluded) -> ``(B, (J - 1) * 9)``
    (135 values for MANO's 16 joints, row-major per joint as in manopth's ``posemap``).
    """
    if rotations.dim() != 4 or rotations.shape[-2:] != (3, 3):
        raise ValueError(f"rotations: expected shape (B, J, 3, 3), got {tuple(rotations.shape)}")
    eye = torch.eye(3, dtype=rotations.dtype, device=rotations.device)
    return (rotations[:, 1:] - eye).reshape(rotations.shape[0], -1)
