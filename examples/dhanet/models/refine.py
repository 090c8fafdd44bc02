"""Refinement decoder of DHANet: per-vertex offsets from vertex and global features."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class OffsetDecoder(nn.Module):
    r"""Per-vertex 1x1-conv MLP predicting a 3-D offset that refines an initial mesh.

    .. math::
        v_i' = v_i + s\,\mathrm{MLP}([g_i, f, v_i / r]), \qquad
        \mathrm{MLP}: (G + F + 3) \to b/2 \to b/4 \to 3

    where ``g_i`` is the per-vertex feature (IHGC's 32-d output, or the DHGC features
    mapped to the tangent space at 0), ``f`` the 512-d global image feature, ``v_i`` the
    initial vertex (mm) divided by ``r`` (``coord_scale``), and ``s`` (``offset_scale``) mm.
    It is AtlasNet's decoder pattern (1x1 convs with batch norm on a per-vertex
    concatenation with the global feature), so the refinement is "the decoder" the paper
    names; the last layer starts at zero so the refined mesh equals the initial one at
    initialisation, matching the paper's start from a trained baseline.

    Args:
        vert_dim: size G of the per-vertex feature.
        feat_dim: size F of the global feature.
        coord_scale: ``r`` in mm (100).
        offset_scale: ``s`` in mm (10).

    Shapes:
        ``verts: (B, N, 3)`` mm, ``vert_feat: (B, N, G)``, ``feat: (B, F)`` ->
        refined vertices ``(B, N, 3)`` and offsets ``(B, N, 3)`` mm.
    """

    def __init__(
        self,
        vert_dim: int,
        feat_dim: int = 512,
        coord_scale: float = 100.0,
        offset_scale: float = 10.0,
    ) -> None:
        super().__init__()
        b = vert_dim + feat_dim + 3
        self.vert_dim, self.feat_dim = vert_dim, feat_dim
        self.coord_scale, self.offset_scale = float(coord_scale), float(offset_scale)
        self.net = nn.Sequential(
            nn.Conv1d(b, b // 2, 1),
            nn.BatchNorm1d(b // 2),
            nn.ReLU(inplace=True),
            nn.Conv1d(b // 2, b // 4, 1),
            nn.BatchNorm1d(b // 4),
            nn.ReLU(inplace=True),
            nn.Conv1d(b // 4, 3, 1),
        )
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Default init, then a zero last layer (the refinement starts as the identity)."""
        for m in self.net:
            if hasattr(m, "reset_parameters"):
                m.reset_parameters()
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def extra_repr(self) -> str:
        return (
            f"vert_dim={self.vert_dim}, feat_dim={self.feat_dim}, "
            f"coord_scale={self.coord_scale:g}, offset_scale={self.offset_scale:g}"
        )

    def forward(self, verts: Tensor, vert_feat: Tensor, feat: Tensor) -> tuple[Tensor, Tensor]:
        """``verts (B, N, 3)``, ``vert_feat (B, N, G)``, ``feat (B, F)`` -> (refined, offsets)."""
        b, n = verts.shape[:2]
        if vert_feat.shape != (b, n, self.vert_dim):
            raise ValueError(
                f"vert_feat: expected {(b, n, self.vert_dim)}, got {tuple(vert_feat.shape)}"
            )
        if feat.shape != (b, self.feat_dim):
            raise ValueError(f"feat: expected {(b, self.feat_dim)}, got {tuple(feat.shape)}")
        x = torch.cat(
            [vert_feat, feat.unsqueeze(1).expand(-1, n, -1), verts / self.coord_scale], dim=-1
        )
        offsets = self.offset_scale * self.net(x.transpose(1, 2)).transpose(1, 2)
        return verts + offsets, offsets
