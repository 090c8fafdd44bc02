"""Refinement decoder of DHANet: per-vertex offsets from vertex and global features."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class OffsetDecoder(nn.Module):
    r"""Per-vertex MLP predicting a 3-D offset that refines an initial mesh.

    .. math::
        v_i' = v_i + s\,\mathrm{MLP}([g_i, f, v_i / r]), \qquad
        \mathrm{MLP}: (G + F + 3) \to b/2 \to b/4 \to 3

    where ``g_i`` is the per-vertex feature (IHGC's 32-d output, or the DHGC features
    mapped to the tangent space at 0), ``f`` the 512-d global image feature, ``v_i`` the
    initial vertex (mm) divided by ``r`` (``coord_scale``), and ``s`` (``offset_scale``) mm.
    It is AtlasNet's decoder pattern (shared per-vertex layers with batch norm on a per-vertex
    concatenation with the global feature), so the refinement is "the decoder" the paper
    names; the last layer starts at zero so the refined mesh equals the initial one at
    initialisation, matching the paper's start from a trained baseline.

    The first layer's weight is split by columns, ``W [g_i, f, v_i/r] = W_v [g_i, v_i/r] +
    W_f f``: the global part is one product per image instead of one per vertex (the same
    function, ``N`` times less work on the 512 columns), and every layer is a matrix product
    on channels-last rows (``nn.Linear``) rather than a 1x1 ``Conv1d``. Batch norm normalises
    each channel over all ``B N`` vertices, as ``BatchNorm1d`` on ``(B, C, N)`` does.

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
        self.vert_in = nn.Linear(vert_dim + 3, b // 2)
        self.feat_in = nn.Linear(feat_dim, b // 2, bias=False)
        self.bn1 = nn.BatchNorm1d(b // 2)
        self.hidden = nn.Linear(b // 2, b // 4)
        self.bn2 = nn.BatchNorm1d(b // 4)
        self.out = nn.Linear(b // 4, 3)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """``nn.Linear``'s init of the full first layer (fan-in ``G + F + 3``, split by
        columns), default init elsewhere, then a zero last layer (the refinement starts as
        the identity)."""
        bound = 1.0 / math.sqrt(self.vert_dim + self.feat_dim + 3)
        for lin in (self.vert_in, self.feat_in):
            nn.init.uniform_(lin.weight, -bound, bound)
        nn.init.uniform_(self.vert_in.bias, -bound, bound)
        for m in (self.bn1, self.hidden, self.bn2):
            m.reset_parameters()
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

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
        x = self.vert_in(torch.cat([vert_feat, verts / self.coord_scale], dim=-1))
        x = x + self.feat_in(feat).unsqueeze(1)  # (B, N, b/2)
        x = torch.relu(self.bn1(x.flatten(0, 1)))
        x = torch.relu(self.bn2(self.hidden(x)))
        offsets = self.offset_scale * self.out(x).view(b, n, 3)
        return verts + offsets, offsets
