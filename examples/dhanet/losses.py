"""Training losses of DHANet: the paper's Eq. (7), Hasson et al. 2019's terms without the
contact loss, with obman_train's weights (0.167 each).

Terms (every one a mean squared error in mm^2, as obman_train's ``mse_loss``):

* ``hand_verts`` (paper ``L_V_hand``, obman_train ``mano_lambda_verts``): vertices vs the
  ground truth, root-relative;
* ``hand_joints`` (``L_J``, ``mano_lambda_joints3d``): the 21 joints;
* ``hand_shape`` (``L_beta``, ``mano_lambda_shape``): ``mean beta^2``, a regulariser of the
  predicted shape towards MANO's mean shape (Hasson et al.'s ``L_beta = |beta|^2``; not a fit
  to ground-truth betas);
* ``hand_pose_reg`` (``mano_lambda_pose_reg``): ``mean`` of the squared PCA pose
  coefficients, obman_train's regulariser towards the flat hand (in its code, not in either
  paper's equations; weight 0 drops it);
* ``obj_chamfer`` (``L_V_obj``, ``atlas_final_lambda``): symmetric Chamfer of the placed
  mesh to the 600 sampled ground-truth surface points;
* ``obj_trans`` (``L_T``, ``atlas_trans_weight``): the predicted translation vs the centroid
  of those surface points (obman_train's ``AtlasLoss``: the sampled points, not the mesh
  vertices, whose density is very uneven on ShapeNet models);
* ``obj_scale`` (``L_S``, ``atlas_scale_weight``): the predicted scale (mm) vs the largest
  distance of a surface point from that centroid.

Additions for the synthetic set, which knows its MANO parameters (off by default; named
``*_fit``; ``--fit-mano-params`` in ``train``/``quick`` turns them on): ``hand_betas_fit``
(betas vs the ground truth, where ``has_hand_betas``) and ``hand_pose_fit`` (global
axis-angle + PCA coefficients vs the ground truth, where ``has_hand_pose``).

Every supervised term is averaged over the samples that have its target (``has_*`` flags);
:func:`describe_terms` writes the line the trainer logs about which terms a data set cannot
provide, and :func:`target_coverage` the per-step fraction of samples without each target.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
from torch import Tensor

from .metrics import chamfer_distance

HAND_TERMS = ("hand_verts", "hand_joints", "hand_shape", "hand_pose_reg")
OBJECT_TERMS = ("obj_chamfer", "obj_trans", "obj_scale")
SYNTHETIC_TERMS = ("hand_betas_fit", "hand_pose_fit")
#: the terms refined meshes get a second copy of (``init_*``, on the pre-refinement meshes)
INIT_TERMS = ("hand_verts", "hand_joints", "obj_chamfer")
#: the target flag each supervised term needs (the regularisers need none)
TARGET_FLAG = {
    "hand_verts": "has_hand_verts",
    "hand_joints": "has_hand_joints3d",
    "obj_chamfer": "has_obj_verts",
    "obj_trans": "has_obj_verts",
    "obj_scale": "has_obj_verts",
    "hand_betas_fit": "has_hand_betas",
    "hand_pose_fit": "has_hand_pose",
}
#: weights of earlier versions' names (``hand_betas``/``hand_pose`` were ground-truth fits)
_RENAMED = {"hand_betas": "hand_betas_fit", "hand_pose": "hand_pose_fit"}


@dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms (see the module docstring); 0.167 each as obman_train, the
    synthetic-set fits 0 (off). ``init`` scales the ``init_*`` copies of the vertex, joint and
    Chamfer terms on DHANet's initial (pre-refinement) meshes, 0 to switch them off."""

    hand_verts: float = 0.167
    hand_joints: float = 0.167
    hand_shape: float = 0.167
    hand_pose_reg: float = 0.167
    obj_chamfer: float = 0.167
    obj_trans: float = 0.167
    obj_scale: float = 0.167
    hand_betas_fit: float = 0.0
    hand_pose_fit: float = 0.0
    init: float = 1.0

    def as_dict(self) -> dict[str, float]:
        """The weights as a plain dict (for logs and checkpoints)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, float]) -> LossWeights:
        """Weights from a dict (checkpoints of earlier versions: ``hand_betas`` and
        ``hand_pose`` were the ground-truth fits, now ``*_fit``); unknown names are errors."""
        d = {_RENAMED.get(k, k): float(v) for k, v in d.items()}
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(
                f"loss_weights: unknown terms {unknown}; expected some of {sorted(known)}"
            )
        return cls(**d)

    def with_fits(self, weight: float = 0.167) -> LossWeights:
        """These weights with the synthetic-set fits (betas, pose) at ``weight``."""
        d = self.as_dict()
        d.update(hand_betas_fit=weight, hand_pose_fit=weight)
        return LossWeights(**d)


def term_names(weights: LossWeights, refined: bool, terms: str = "all") -> list[str]:
    """The loss terms :func:`dhanet_loss` reports for ``weights`` (those with a non-zero
    weight), in a fixed order (the columns of ``log.csv``)."""
    w = weights.as_dict()
    names: list[str] = []
    if terms in ("all", "hand"):
        names += [t for t in (*HAND_TERMS, *SYNTHETIC_TERMS) if w[t]]
    if terms in ("all", "object"):
        names += [t for t in OBJECT_TERMS if w[t]]
    if refined and w["init"]:
        names += [f"init_{t}" for t in INIT_TERMS if t in names]
    return names


def object_centroid_radius(points: Tensor) -> tuple[Tensor, Tensor]:
    """Centroid ``c (B, 3)`` of the sampled surface points ``points (B, P, 3)`` (mm) and
    the largest distance ``r (B,)`` of a point from it, as obman_train's ``AtlasLoss``."""
    cent = points.mean(1)
    return cent, (points - cent.unsqueeze(1)).norm(dim=-1).amax(1)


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
    """Vertex and joint MSE (mm^2): ``verts (B, 778, 3)``, ``joints (B, 21, 3)`` root-relative,
    each over the samples with that target."""
    return {
        prefix + "hand_verts": _masked_mean(
            (verts - batch["hand_verts3d"]).square().mean((1, 2)),
            _mask(batch, "has_hand_verts", verts),
        ),
        prefix + "hand_joints": _masked_mean(
            (joints - batch["hand_joints3d"]).square().mean((1, 2)),
            _mask(batch, "has_hand_joints3d", joints),
        ),
    }


def regularisers(pose: Tensor, betas: Tensor) -> dict[str, Tensor]:
    """``hand_shape = mean beta^2`` (``betas (B, 10)``) and ``hand_pose_reg`` = mean of the
    squared PCA coefficients ``pose[:, 3:]`` (``pose (B, 3 + ncomps)``)."""
    return {"hand_shape": betas.square().mean(), "hand_pose_reg": pose[:, 3:].square().mean()}


def fit_losses(pose: Tensor, betas: Tensor, batch: dict[str, Any]) -> dict[str, Tensor]:
    """The synthetic-set additions: betas MSE (where ``has_hand_betas``; datasets without the
    flag: where ``has_hand_pose``) and pose MSE (global axis-angle + PCA, where
    ``has_hand_pose``)."""
    betas_flag = "has_hand_betas" if "has_hand_betas" in batch else "has_hand_pose"
    return {
        "hand_betas_fit": _masked_mean(
            (betas - batch["hand_betas"]).square().mean(1), _mask(batch, betas_flag, betas)
        ),
        "hand_pose_fit": _masked_mean(
            (pose - batch["hand_pose"]).square().mean(1), _mask(batch, "has_hand_pose", pose)
        ),
    }


def object_losses(
    verts: Tensor,
    trans: Tensor,
    scale: Tensor,
    batch: dict[str, Any],
    prefix: str = "",
) -> dict[str, Tensor]:
    """Chamfer (mm^2) of ``verts (B, V, 3)`` to ``obj_points3d (B, 600, 3)``; without
    ``prefix``, also translation ``trans (B, 3)`` to the points' centroid and scale
    ``scale (B,)`` to their largest distance from it (see :func:`object_centroid_radius`)."""
    mo = _mask(batch, "has_obj_verts", verts)
    points = batch["obj_points3d"]
    out = {prefix + "obj_chamfer": _masked_mean(chamfer_distance(verts, points), mo)}
    if not prefix:
        cent, radius = object_centroid_radius(points)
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
        weights: :class:`LossWeights` (defaults: the paper's terms, obman_train's weights).
        terms: ``"all"``, ``"hand"`` (hand terms only) or ``"object"`` (object terms only),
            for the staged ObMan schedule.

    Returns:
        ``(total, parts)``: the scalar loss and each unweighted term with a non-zero weight
        (``init_*`` for the initial meshes of the refining variants), named as
        :func:`term_names`.
    """
    if terms not in ("all", "hand", "object"):
        raise ValueError(f"terms: expected 'all', 'hand' or 'object', got {terms!r}")
    weights = weights or LossWeights()
    w = weights.as_dict()
    parts: dict[str, Tensor] = {}
    if terms in ("all", "hand"):
        parts.update(hand_losses(out.hand_verts, out.hand_joints, batch))
        parts.update(regularisers(out.hand_pose, out.hand_betas))
        if w["hand_betas_fit"] or w["hand_pose_fit"]:
            parts.update(fit_losses(out.hand_pose, out.hand_betas, batch))
        if out.refined:
            parts.update(hand_losses(out.hand_verts_init, out.hand_joints_init, batch, "init_"))
    if terms in ("all", "object"):
        parts.update(object_losses(out.obj_verts, out.obj_trans, out.obj_scale, batch))
        if out.refined:
            parts.update(
                object_losses(out.obj_verts_init, out.obj_trans, out.obj_scale, batch, "init_")
            )
    names = term_names(weights, bool(out.refined), terms)
    parts = {k: parts[k] for k in names}
    total = sum(
        (w[k.removeprefix("init_")] * (w["init"] if k.startswith("init_") else 1.0)) * v
        for k, v in parts.items()
    )
    if not parts:
        total = out.hand_verts.sum() * 0.0
    return total, parts  # type: ignore[return-value]


def target_coverage(batch: dict[str, Any], names: list[str]) -> dict[str, float]:
    """For each supervised term of ``names``: the fraction of the batch's samples without its
    target (``missing_<term>``, 0 to 1), so the logs show terms a data set cannot feed."""
    out = {}
    for name in names:
        flag = TARGET_FLAG.get(name.removeprefix("init_"))
        if flag is None or name.startswith("init_"):
            continue
        value = batch.get(flag)
        if flag == "has_hand_betas" and value is None:
            value = batch.get("has_hand_pose")
        if value is None:
            out[f"missing_{name}"] = 0.0
            continue
        v = torch.as_tensor(value).bool().reshape(-1)
        out[f"missing_{name}"] = float((~v).float().mean())
    return out


def describe_terms(weights: LossWeights, refined: bool, terms: str, sample: dict[str, Any]) -> str:
    """One line: the active terms and weights, the synthetic-set fits' state, and the terms
    whose target ``sample`` (a data set's first sample) lacks, e.g. ``"loss terms:
    hand_verts 0.167, ...; synthetic-set fits off (--fit-mano-params); not provided by
    'obman' (first sample): hand_pose_fit (has_hand_pose False)"``."""
    names = [n for n in term_names(weights, refined, terms) if not n.startswith("init_")]
    w = weights.as_dict()
    text = "loss terms: " + ", ".join(f"{n} {w[n]:g}" for n in names)
    if refined and w["init"]:
        text += f" (+ init_* on the initial meshes x{w['init']:g})"
    fits = [n for n in SYNTHETIC_TERMS if w[n]]
    if terms != "object":
        text += "; synthetic-set fits " + (
            ("on: " + ", ".join(fits)) if fits else "off (--fit-mano-params)"
        )
    lacking = []
    for n in names:
        flag = TARGET_FLAG.get(n)
        if flag == "has_hand_betas" and flag not in sample:
            flag = "has_hand_pose"
        if flag is not None and not bool(sample.get(flag, True)):
            lacking.append(f"{n} ({flag} False)")
    dataset = sample.get("dataset", "?")
    text += (
        f"; not provided by {dataset!r} (first sample, those terms are averaged over no "
        f"sample of it): {', '.join(lacking)}"
        if lacking
        else f"; every term has its target in {dataset!r} (first sample)"
    )
    return text
