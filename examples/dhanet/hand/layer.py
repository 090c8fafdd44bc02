"""MANO hand layer: shape and pose blend shapes, PCA pose space, linear blend skinning.

Semantics follow manopth's ``ManoLayer`` (Hasson et al.) and smplx's ``MANO``:

* ``v_shaped = T + S beta``, joints ``J = J_regressor v_shaped`` (16 skeleton joints);
* full pose ``theta = [global (3), hands_mean + coeffs @ components[:ncomps]]`` (PCA) or the
  45 joint axis-angles directly; ``R_j = rodrigues(theta_j)``;
* ``v_posed = v_shaped + P vec(R_1 - I, ..., R_15 - I)`` (135 pose features);
* world transforms along the kinematic tree ``G_j = G_parent(j) [R_j | J_j - J_parent(j)]``,
  skinning ``v = sum_j w_vj G_j (v_posed - J_j)``;
* 21 joints = 16 posed joints + 5 fingertip vertices, reordered wrist, thumb, index, middle,
  ring, pinky (base to tip); root-centred at ``center_idx`` when no translation is given;
  output in millimetres.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from .assets import HandAssets
from .rotations import axis_angle_to_matrix, pose_feature

__all__ = ["MANO_TO_MANOPTH", "HandLayer", "HandOutput"]

#: Index into ``cat(16 skeleton joints in MANO order, 5 tips)`` giving manopth's 21-joint order.
MANO_TO_MANOPTH = (0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20)


class HandOutput(NamedTuple):
    """Posed hand: ``verts (B, V, 3)`` and ``joints (B, 21, 3)``, both in millimetres."""

    verts: Tensor
    joints: Tensor


def _rigid(R: Tensor, t: Tensor) -> Tensor:
    """Homogeneous ``[[R, t], [0, 1]]``: ``R (..., 3, 3), t (..., 3) -> (..., 4, 4)``."""
    top = torch.cat((R, t.unsqueeze(-1)), dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat((top, bottom), dim=-2)


class HandLayer(nn.Module):
    """Differentiable MANO-semantics hand model (right or left), batched and device-agnostic.

    Args:
        assets: model buffers (:func:`load_bundled_hand` or :func:`from_mano_pickle`).
        ncomps: number of PCA pose components used when ``use_pca`` (1..45).
        use_pca: pose given as PCA coefficients (else 45 joint axis-angles).
        flat_hand_mean: zero pose is the flat hand (``hands_mean`` replaced by zeros).
        center_idx: joint (manopth order) subtracted when ``trans`` is None; None disables.

    Shapes:
        ``pose (B, 3 + ncomps)`` (or ``(B, 48)`` without PCA), ``betas (B, 10)``,
        ``trans (B, 3)`` metres or None -> ``verts (B, V, 3)``, ``joints (B, 21, 3)`` in mm.
        With a translation the output is not centred (``verts = 1000 (v + trans)``), as manopth.
    """

    def __init__(
        self,
        assets: HandAssets,
        ncomps: int = 30,
        use_pca: bool = True,
        flat_hand_mean: bool = True,
        center_idx: int | None = 0,
    ) -> None:
        super().__init__()
        if use_pca and not 1 <= ncomps <= 45:
            raise ValueError(f"ncomps: expected an integer in [1, 45], got {ncomps}")
        if center_idx is not None and not 0 <= center_idx < 21:
            raise ValueError(
                f"center_idx: expected None or a joint index in [0, 21), got {center_idx}"
            )
        self.side = assets.side
        self.ncomps = ncomps if use_pca else 45
        self.use_pca = use_pca
        self.flat_hand_mean = flat_hand_mean
        self.center_idx = center_idx
        f32 = torch.get_default_dtype()

        def buf(name: str, value: np.ndarray, dtype: torch.dtype = f32) -> None:
            self.register_buffer(name, torch.as_tensor(np.ascontiguousarray(value), dtype=dtype))

        buf("v_template", assets.v_template)
        buf("shapedirs", assets.shapedirs)
        buf("posedirs", assets.posedirs.reshape(assets.num_verts * 3, -1))
        buf("J_regressor", assets.J_regressor)
        buf("weights", assets.weights)
        buf("faces", assets.faces, torch.long)
        mean = np.zeros(45) if flat_hand_mean else assets.hands_mean
        buf("hands_mean", mean)
        buf("hands_components", assets.hands_components[: self.ncomps])
        buf("fingertip_ids", assets.fingertip_ids, torch.long)
        self.parents = [int(p) for p in assets.kintree_parents]

    @property
    def num_verts(self) -> int:
        """Number of mesh vertices ``V`` (778 for MANO and the bundled hand)."""
        return int(self.v_template.shape[0])

    def extra_repr(self) -> str:
        """Summary shown by ``repr``."""
        return (
            f"side={self.side!r}, ncomps={self.ncomps}, use_pca={self.use_pca}, "
            f"flat_hand_mean={self.flat_hand_mean}, center_idx={self.center_idx}, "
            f"num_verts={self.num_verts}"
        )

    def full_pose(self, pose: Tensor) -> Tensor:
        """Axis-angles of all 16 joints ``(B, 48)`` from ``pose (B, 3 + ncomps)``."""
        expected = 3 + self.ncomps
        if pose.dim() != 2 or pose.shape[1] != expected:
            raise ValueError(f"pose: expected shape (B, {expected}), got {tuple(pose.shape)}")
        hand = pose[:, 3:]
        if self.use_pca:
            hand = hand @ self.hands_components.to(pose.dtype)
        return torch.cat((pose[:, :3], self.hands_mean.to(pose.dtype) + hand), dim=1)

    def forward(self, pose: Tensor, betas: Tensor, trans: Tensor | None = None) -> HandOutput:
        """Posed vertices and 21 joints in millimetres (see class docstring for shapes)."""
        B = pose.shape[0]
        if betas.shape != (B, 10):
            raise ValueError(f"betas: expected shape ({B}, 10), got {tuple(betas.shape)}")
        if trans is not None and trans.shape != (B, 3):
            raise ValueError(f"trans: expected shape ({B}, 3) or None, got {tuple(trans.shape)}")
        dt = pose.dtype
        theta = self.full_pose(pose).reshape(B, 16, 3)
        rot = axis_angle_to_matrix(theta)  # (B, 16, 3, 3)
        v_shaped = self.v_template.to(dt) + torch.einsum(
            "vdk,bk->bvd", self.shapedirs.to(dt), betas
        )
        joints = torch.einsum("jv,bvd->bjd", self.J_regressor.to(dt), v_shaped)
        offsets = (self.posedirs.to(dt) @ pose_feature(rot).T).T.reshape(B, -1, 3)
        v_posed = v_shaped + offsets

        rel = joints.clone()
        rel[:, 1:] = joints[:, 1:] - joints[:, self.parents[1:]]
        local = _rigid(rot, rel)  # (B, 16, 4, 4)
        world: list[Tensor] = [local[:, 0]]
        for j in range(1, 16):
            world.append(world[self.parents[j]] @ local[:, j])
        G = torch.stack(world, dim=1)  # (B, 16, 4, 4)
        posed_joints = G[:, :, :3, 3]
        # Skinning transform relative to the rest joint: A_j = G_j [I | -J_j].
        A_t = posed_joints - (G[:, :, :3, :3] @ joints.unsqueeze(-1)).squeeze(-1)
        W = self.weights.to(dt)
        T_R = torch.einsum("vj,bjpq->bvpq", W, G[:, :, :3, :3])
        T_t = torch.einsum("vj,bjp->bvp", W, A_t)
        verts = (T_R @ v_posed.unsqueeze(-1)).squeeze(-1) + T_t

        tips = verts[:, self.fingertip_ids]
        jtr = torch.cat((posed_joints, tips), dim=1)[:, list(MANO_TO_MANOPTH)]
        if trans is None:
            if self.center_idx is not None:
                center = jtr[:, self.center_idx : self.center_idx + 1]
                jtr = jtr - center
                verts = verts - center
        else:
            jtr = jtr + trans.unsqueeze(1)
            verts = verts + trans.unsqueeze(1)
        return HandOutput(verts * 1000.0, jtr * 1000.0)
