"""AtlasNet decoder (Groueix et al. 2018) deforming a template sphere, as in Hasson et al. 2019."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class AtlasNetDecoder(nn.Module):
    r"""Per-vertex 1x1-conv MLP deforming template vertices conditioned on a global feature.

    .. math::
        u_i = \tanh(\mathrm{MLP}([t_i, f])), \qquad \text{MLP: } (3+F) \to (3+F) \to
        \lfloor (3+F)/2 \rfloor \to \lfloor (3+F)/4 \rfloor \to 3

    with batch norm and ReLU after the first three 1x1 convolutions (F = 512 gives the
    baseline's 515-515-257-128-3). The output ``out_factor * u`` is in millimetres
    (``out_factor = 200`` as in Hasson et al.'s ``AtlasBranch``): an object-centred shape
    that the model then places with the scale and translation heads. With
    ``use_tanh=False``, ``u_i = MLP([t_i, f])`` (obman_train's ``PointGenCon`` as its
    training script builds it, ``atlas_use_tanh=False``).

    Args:
        feat_dim: size F of the global image feature (512).
        out_factor: multiplier of the output (200 mm).
        use_tanh: bound the output by ``tanh`` (the default here) or not (obman_train).

    Shapes:
        ``template: (N, 3)`` or ``(B, N, 3)``, ``feat: (B, F)`` -> ``(B, N, 3)`` mm.
    """

    def __init__(
        self, feat_dim: int = 512, out_factor: float = 200.0, use_tanh: bool = True
    ) -> None:
        super().__init__()
        self.use_tanh = bool(use_tanh)
        b = feat_dim + 3
        self.feat_dim = feat_dim
        self.out_factor = float(out_factor)
        self.conv1 = nn.Conv1d(b, b, 1)
        self.conv2 = nn.Conv1d(b, b // 2, 1)
        self.conv3 = nn.Conv1d(b // 2, b // 4, 1)
        self.conv4 = nn.Conv1d(b // 4, 3, 1)
        self.bn1 = nn.BatchNorm1d(b)
        self.bn2 = nn.BatchNorm1d(b // 2)
        self.bn3 = nn.BatchNorm1d(b // 4)
        self.relu = nn.ReLU(inplace=True)

    def extra_repr(self) -> str:
        b = self.feat_dim + 3
        return (
            f"{b}-{b}-{b // 2}-{b // 4}-3, out_factor={self.out_factor:g}, use_tanh={self.use_tanh}"
        )

    def forward(self, template: Tensor, feat: Tensor) -> Tensor:
        """``template (N, 3)|(B, N, 3)``, ``feat (B, F)`` -> deformed vertices ``(B, N, 3)``."""
        if feat.dim() != 2 or feat.shape[1] != self.feat_dim:
            raise ValueError(f"feat: expected (B, {self.feat_dim}), got {tuple(feat.shape)}")
        if template.dim() == 2:
            template = template.unsqueeze(0).expand(feat.shape[0], -1, -1)
        if template.dim() != 3 or template.shape[-1] != 3 or template.shape[0] != feat.shape[0]:
            raise ValueError(
                f"template: expected (N, 3) or (B={feat.shape[0]}, N, 3), "
                f"got {tuple(template.shape)}"
            )
        n = template.shape[1]
        x = template.transpose(1, 2)  # (B, 3, N)
        f = feat.unsqueeze(-1).expand(-1, -1, n)
        h = self.relu(self.bn1(self.conv1(torch.cat([x, f], dim=1))))
        h = self.relu(self.bn2(self.conv2(h)))
        h = self.relu(self.bn3(self.conv3(h)))
        u = self.conv4(h)
        return self.out_factor * (u.tanh() if self.use_tanh else u).transpose(1, 2)
