"""Training losses of DHANet (Hasson et al. 2019's terms without the contact loss).

All terms are mean squared errors in millimetres squared, weighted 0.167 each as in the
baseline: hand vertices, hand joints, MANO betas and PCA pose; object symmetric Chamfer
distance (mean squared nearest distance both ways, as :func:`examples.dhanet.metrics.
chamfer_distance`), translation to the ground-truth object centroid and scale to the
ground-truth maximum radius about that centroid. Hand terms are masked per sample by
``has_hand_verts`` / ``has_hand_pose``, object terms by ``has_obj_verts``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import Tensor

from .metrics import chamfer_distance

HAND_TERMS = ("hand_verts", "hand_joints", "hand_betas", "hand_pose")
OBJECT_TERMS = ("obj_chamfer", "obj_trans", "obj_scale")


@dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms (all 0.167 as in Hasson et al. 2019); ``init`` scales the
    same terms on DHANet's initial (pre-refinement) meshes, 0 to switch them off."""

    hand_verts: float = 0.167
    hand_joints: float = 0.167
    hand_betas: float = 0.167
    hand_pose: float = 0.167
    obj_chamfer: float = 0.167
    obj_trans: float = 0.167
    obj_scale: float = 0.167
    init: float = 1.0

    def as_dict(self) -> dict[str, float]:
        """The weights as a plain dict (for logs and checkpoints)."""
        return asdict(self)


def object_centroid_radius(batch: dict[str, Any]) -> tuple[Tensor, Tensor]:
    """Ground-truth object centroid ``(B, 3)`` mm and maximum radius about it ``(B,)`` mm.

    ``c = mean_i v_i`` over the valid object vertices (``obj_verts_mask`` when the batch is
    padded), ``r = max_i |v_i - c|``.
    """
    verts = batch["obj_verts3d"]
    if isinstance(verts, (list, tuple)):
        cents = [v.mean(0) for v in verts]
        radii = [(v - c).norm(dim=-1).max() for v, c in zip(verts, cents, strict=True)]
        return torch.stack(cents), torch.stack(radii)
    mask = batch.get("obj_verts_mask")
    if mask is None:
        mask = torch.ones(verts.shape[:2], dtype=torch.bool, device=verts.device)
    w = mask.to(verts.dtype).unsqueeze(-1)
    cent = (verts * w).sum(1) / w.sum(1).clamp_min(1.0)
    dist = (verts - cent.unsqueeze(1)).norm(dim=-1).masked_fill(~mask, 0.0)
    return cent, dist.amax(1)


def _masked_mean(per_sample: Tensor, mask: Tensor) -> Tensor:
    m = mask.to(per_sample.dtype)
    return (per_sample * m).sum() / m.sum().clamp_min(1.0)


def _mask(batch: dict[str, Any], key: str, like: Tensor) -> Tensor:
    value = batch.get(key)
    if value is None:
        return torch.ones(like.shape[0], dtype=torch.bool, device=like.device)
    return torch.as_tensor(value, device=like.device).bool().reshape(-1)


def hand_losses(
    verts: Tensor, joints: Tensor, batch: dict[str, Any], prefix: str = ""
) -> dict[str, Tensor]:
    """Vertex and joint MSE (mm^2): ``verts (B, 778, 3)``, ``joints (B, 21, 3)`` root-relative."""
    mv = _mask(batch, "has_hand_verts", verts)
    out = {
        prefix + "hand_verts": _masked_mean(
            (verts - batch["hand_verts3d"]).square().mean((1, 2)), mv
        ),
        prefix + "hand_joints": _masked_mean(
            (joints - batch["hand_joints3d"]).square().mean((1, 2)),
            _mask(batch, "has_hand_joints3d", joints),
        ),
    }
    return out


def param_losses(pose: Tensor, betas: Tensor, batch: dict[str, Any]) -> dict[str, Tensor]:
    """MANO betas and PCA-pose MSE, masked by ``has_hand_pose``.

    ``pose (B, 3 + ncomps)``, ``betas (B, 10)`` against ``hand_pose``, ``hand_betas``.
    """
    mp = _mask(batch, "has_hand_pose", pose)
    return {
        "hand_betas": _masked_mean((betas - batch["hand_betas"]).square().mean(1), mp),
        "hand_pose": _masked_mean((pose - batch["hand_pose"]).square().mean(1), mp),
    }


def object_losses(
    verts: Tensor,
    trans: Tensor,
    scale: Tensor,
    batch: dict[str, Any],
    prefix: str = "",
) -> dict[str, Tensor]:
    """Chamfer (mm^2) of ``verts (B, V, 3)`` to ``obj_points3d (B, 600, 3)``, translation
    ``trans (B, 3)`` to the GT centroid and scale ``scale (B,)`` to the GT max radius."""
    mo = _mask(batch, "has_obj_verts", verts)
    out = {prefix + "obj_chamfer": _masked_mean(chamfer_distance(verts, batch["obj_points3d"]), mo)}
    if not prefix:
        cent, radius = object_centroid_radius(batch)
        out["obj_trans"] = _masked_mean((trans - cent).square().mean(1), mo)
        out["obj_scale"] = _masked_mean((scale - radius).square(), mo)
    return out


def dhanet_loss(
    out: Any, batch: dict[str, Any], weights: LossWeights | None = None, terms: str = "all"
) -> tuple[Tensor, dict[str, Tensor]]:
    """Weighted sum of the loss terms of a :class:`~examples.dhanet.models.DHANetOutput`.

    Args:
        out: the model output (final and initial meshes, MANO parameters, object placement).
        batch: a collated batch of the data sets' sample dicts.
        weights: :class:`LossWeights` (defaults to the paper's).
        terms: ``"all"``, ``"hand"`` (hand terms only) or ``"object"`` (object terms only),
            for the staged ObMan schedule.

    Returns:
        ``(total, parts)``: the scalar loss and each unweighted term (``init_*`` for the
        initial meshes of the refining variants).
    """
    if terms not in ("all", "hand", "object"):
        raise ValueError(f"terms: expected 'all', 'hand' or 'object', got {terms!r}")
    w = (weights or LossWeights()).as_dict()
    parts: dict[str, Tensor] = {}
    if terms in ("all", "hand"):
        parts.update(hand_losses(out.hand_verts, out.hand_joints, batch))
        parts.update(param_losses(out.hand_pose, out.hand_betas, batch))
        if out.refined:
            parts.update(hand_losses(out.hand_verts_init, out.hand_joints_init, batch, "init_"))
    if terms in ("all", "object"):
        parts.update(object_losses(out.obj_verts, out.obj_trans, out.obj_scale, batch))
        if out.refined:
            parts.update(
                object_losses(out.obj_verts_init, out.obj_trans, out.obj_scale, batch, "init_")
            )
    total = sum(
        (w[k.removeprefix("init_")] * (w["init"] if k.startswith("init_") else 1.0)) * v
        for k, v in parts.items()
    )
    return total, parts
