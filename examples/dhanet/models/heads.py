"""Regression heads of the baseline (Hasson et al. 2019) on the pooled encoder feature."""

from __future__ import annotations

import itertools
from typing import NamedTuple

import torch
from torch import Tensor, nn


class HandParams(NamedTuple):
    """``pose (B, 3 + ncomps)`` (global axis-angle + PCA coefficients), ``betas (B, 10)``."""

    pose: Tensor
    betas: Tensor


def _check_feat(feat: Tensor, dim: int) -> None:
    if feat.dim() != 2 or feat.shape[1] != dim:
        raise ValueError(f"feat: expected (B, {dim}), got {tuple(feat.shape)}")


class HandHead(nn.Module):
    """MANO-parameter MLP ``F -> 2F -> F/2 -> (3 + ncomps) pose, 10 betas`` (512-1024-256).

    Args:
        feat_dim: size F of the pooled image feature (512 for ResNet-18).
        ncomps: PCA pose coefficients (30 as in the baseline; pose has 3 + ncomps values).
        num_betas: shape coefficients (10).
        hidden: the hidden layer sizes (default ``(2F, F/2)``; obman_train's
            ``--hidden_neurons``, e.g. ``(256,)``, to load a model trained with them).

    Shapes:
        ``feat: (B, F)`` -> :class:`HandParams` ``pose (B, 3 + ncomps)``, ``betas (B, 10)``.
    """

    def __init__(
        self,
        feat_dim: int = 512,
        ncomps: int = 30,
        num_betas: int = 10,
        hidden: tuple[int, ...] | None = None,
    ) -> None:
        super().__init__()
        self.feat_dim = feat_dim
        sizes = [feat_dim, *(hidden or (2 * feat_dim, feat_dim // 2))]
        if len(sizes) < 2 or min(sizes) < 1:
            raise ValueError(f"hidden: expected positive layer sizes, got {hidden}")
        layers: list[nn.Module] = []
        for a, b in itertools.pairwise(sizes):
            layers += [nn.Linear(a, b), nn.ReLU(inplace=True)]
        self.mlp = nn.Sequential(*layers)
        self.pose = nn.Linear(sizes[-1], 3 + ncomps)
        self.betas = nn.Linear(sizes[-1], num_betas)

    def forward(self, feat: Tensor) -> HandParams:
        """``feat (B, F)`` -> pose ``(B, 3 + ncomps)`` and betas ``(B, 10)``."""
        _check_feat(feat, self.feat_dim)
        h = self.mlp(feat)
        return HandParams(self.pose(h), self.betas(h))


class VectorHead(nn.Module):
    """Two-layer MLP ``F -> F/2 -> out`` (the baseline's translation 512-256-3, scale 512-256-1).

    Args:
        feat_dim: input size F.
        out_dim: output size (3 for translation, 1 for scale).
        bias_init: initial value of the output bias (e.g. a typical object scale), or None
            for PyTorch's default initialisation.

    Shapes:
        ``feat: (B, F)`` -> ``(B, out_dim)``.
    """

    def __init__(self, feat_dim: int, out_dim: int, bias_init: float | None = None) -> None:
        super().__init__()
        self.feat_dim = feat_dim
        self.fc1 = nn.Linear(feat_dim, feat_dim // 2)
        self.fc2 = nn.Linear(feat_dim // 2, out_dim)
        if bias_init is not None:
            with torch.no_grad():
                self.fc2.bias.fill_(bias_init)

    def forward(self, feat: Tensor) -> Tensor:
        """``feat (B, F) -> (B, out_dim)``."""
        _check_feat(feat, self.feat_dim)
        return self.fc2(torch.relu(self.fc1(feat)))
