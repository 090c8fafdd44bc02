"""Crop, flip and augmentation of one sample, keeping image, intrinsics and 3-D/2-D targets
consistent, and assembly of the shared sample dict.

Pixel convention (OpenCV): the centre of pixel (row i, column j) is at ``(u, v) = (j, i)``.
Every geometric step is a pixel map ``M`` (3x3) with the matching camera update:

* left/right flip (as obman_train, left hands become right): ``u' = W - 1 - u``, ``x' = -x``,
  ``cx' = W - 1 - cx``, object faces reversed to stay outward;
* in-plane rotation by ``theta`` about the optical axis: ``X' = R_z(theta) X`` and the image
  moves by the homography ``K R_z K^-1`` (affine, since ``R_z`` keeps ``z``);
* crop + scale of a square of side ``s`` centred at ``c`` to ``out x out``:
  ``S = [[a, 0, (out - 1)/2 - a c_x], [0, a, (out - 1)/2 - a c_y], [0, 0, 1]]``, ``a = out / s``,
  ``K' = S K``.

So ``K' X' = S K R_z X = (S K R_z K^-1) (K X)``: projecting the new 3-D targets with the new
``K`` gives exactly the warped 2-D targets. Colour jitter changes brightness, contrast,
saturation and per-channel gains.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from PIL import Image

__all__ = [
    "AugmentConfig",
    "EpochAugmentMixin",
    "RawSample",
    "augment_rng",
    "axis_angle_matrix",
    "crop_matrix",
    "make_sample",
    "matrix_axis_angle",
    "project",
]


@dataclass
class AugmentConfig:
    """Training augmentations: crop-centre jitter as a fraction of the crop side, relative
    scale jitter, maximum in-plane rotation (radians) and colour jitter strengths. The
    defaults are milder than obman_train's (centre 0.2, scale 0.3, brightness / contrast /
    saturation 0.5, hue 0.15, blur; see docs/dhanet.md, "Departures")."""

    center_jitter: float = 0.1
    scale_jitter: float = 0.1
    max_rot: float = np.pi
    brightness: float = 0.3
    contrast: float = 0.3
    saturation: float = 0.3
    channel_gain: float = 0.05


@dataclass
class RawSample:
    """A sample in camera coordinates (OpenCV axes, mm) before crop/augmentation:
    ``image (H, W, 3)`` uint8, ``K (3, 3)``, ``joints_cam (21, 3)``, optional ``verts_cam
    (778, 3)``, ``obj_verts_cam (V, 3)``, ``obj_faces (F, 3)``, ``obj_points_cam (P, 3)``,
    ``betas (10,)``, ``pose (3 + ncomps,)`` (``pose_valid`` False: only its PCA part is
    known), given ``joints2d (21, 2)`` (else projected), and
    ``crop_box (4,)`` ``(x0, y0, x1, y1)`` pixels used instead of the joints for hand crops."""

    image: np.ndarray
    K: np.ndarray
    joints_cam: np.ndarray
    side: str
    sample_id: str
    dataset: str
    verts_cam: np.ndarray | None = None
    obj_verts_cam: np.ndarray | None = None
    obj_faces: np.ndarray | None = None
    obj_points_cam: np.ndarray | None = None
    betas: np.ndarray | None = None
    pose: np.ndarray | None = None
    pose_valid: bool = True
    joints2d: np.ndarray | None = None
    has_hand_joints3d: bool = True
    crop_box: np.ndarray | None = None


def augment_rng(seed: int, index: int, epoch: int | None = None) -> np.random.Generator:
    """A generator for one sample's augmentation. With ``epoch``: seeded by
    ``(seed, index, epoch)``, fully deterministic (a resumed run sees the same frames). Without:
    ``(seed, index)`` plus a draw from torch's global generator, so augmentations differ
    between epochs yet follow ``torch.manual_seed`` (and DataLoader worker seeding)."""
    if epoch is not None:
        return np.random.default_rng((seed, index, 1 << 40, epoch))
    return np.random.default_rng((seed, index, int(torch.randint(2**62, ()))))


class EpochAugmentMixin:
    """``set_epoch(e)`` for the loaders: augmentations then depend on ``(seed, index, e)``
    only (call it before each epoch, as with ``DistributedSampler.set_epoch``)."""

    seed: int
    epoch: int | None = None

    def set_epoch(self, epoch: int) -> None:
        """Make the augmentation of every sample a function of ``(seed, index, epoch)``."""
        self.epoch = int(epoch)

    def _augment_rng(self, index: int) -> np.random.Generator:
        return augment_rng(self.seed, index, self.epoch)


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection ``(K X)[:2] / z``; ``points (N, 3)``, ``K (3, 3)`` -> ``(N, 2)``."""
    p = np.asarray(points, dtype=np.float64) @ np.asarray(K, dtype=np.float64).T
    return p[:, :2] / p[:, 2:3]


def crop_matrix(center: np.ndarray, side: float, out: int) -> np.ndarray:
    """Pixel map of a square crop of side ``side`` centred at ``center (2,)`` resized to
    ``out x out`` -> (3, 3)."""
    a = out / side
    return np.array(
        [
            [a, 0.0, (out - 1) / 2 - a * center[0]],
            [0.0, a, (out - 1) / 2 - a * center[1]],
            [0.0, 0.0, 1.0],
        ]
    )


def _rot_z(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _apply_h(M: np.ndarray, uv: np.ndarray) -> np.ndarray:
    p = np.concatenate([uv, np.ones((len(uv), 1))], axis=1) @ M.T
    return p[:, :2] / p[:, 2:3]


def _warp(image: np.ndarray, M: np.ndarray, out: int) -> np.ndarray:
    """Resample ``image`` so that output pixel ``q`` shows input pixel ``M^-1 q`` (bilinear)."""
    if image.shape[0] == out and image.shape[1] == out and np.allclose(M, np.eye(3)):
        return image
    inv = np.linalg.inv(M)
    # PIL puts pixel centres at half-integers: conjugate by the half-pixel shift.
    shift = np.array([[1.0, 0, 0.5], [0, 1.0, 0.5], [0, 0, 1.0]])
    unshift = np.array([[1.0, 0, -0.5], [0, 1.0, -0.5], [0, 0, 1.0]])
    pil_inv = shift @ inv @ unshift
    coeffs = tuple(pil_inv[:2].reshape(-1))
    img = Image.fromarray(image).transform(
        (out, out), Image.Transform.AFFINE, coeffs, resample=Image.Resampling.BILINEAR
    )
    return np.array(img)


def _colour_jitter(img: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    x = img.astype(np.float32) / 255.0
    x = x * rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)
    mean = x.mean()
    x = (x - mean) * rng.uniform(1 - cfg.contrast, 1 + cfg.contrast) + mean
    gray = x @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
    x = (x - gray[..., None]) * rng.uniform(1 - cfg.saturation, 1 + cfg.saturation) + gray[
        ..., None
    ]
    x = x * rng.uniform(1 - cfg.channel_gain, 1 + cfg.channel_gain, size=3).astype(np.float32)
    return (np.clip(x, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def _hand_crop(
    joints2d: np.ndarray, scale_factor: float, integer_center: bool = False
) -> tuple[np.ndarray, float]:
    """Centre of the 2-D box of ``joints2d`` (truncated to whole pixels with
    ``integer_center``, as obman_train's ``get_annot_center``) and ``scale_factor`` x its
    larger side (at least 32 px), as obman_train's ``get_annot_scale``."""
    lo, hi = joints2d.min(axis=0), joints2d.max(axis=0)
    center = (lo + hi) / 2
    if integer_center:
        center = np.trunc(center)
    return center, max(float((hi - lo).max()) * scale_factor, 32.0)


def make_sample(
    raw: RawSample,
    *,
    out_size: int = 256,
    crop: str = "full",
    scale_factor: float = 2.2,
    flip_left: bool = True,
    augment: AugmentConfig | None = None,
    rng: np.random.Generator | None = None,
    ncomps: int = 30,
    integer_center: bool = False,
) -> dict[str, Any]:
    """Flip, crop (``'full'``: the whole image, centred; ``'hand'``: a square of side
    ``scale_factor`` x the 2-D joint extent around the joints, its centre truncated to whole
    pixels with ``integer_center``), optionally augment, and return the shared sample dict
    (see :mod:`examples.dhanet.data`); a missing pose becomes ``zeros(3 + ncomps)``."""
    if crop not in ("full", "hand"):
        raise ValueError(f"crop: expected 'full' or 'hand', got {crop!r}")
    if augment is not None and rng is None:
        raise ValueError("rng: expected a numpy Generator when augment is given, got None")
    image = raw.image
    K = np.asarray(raw.K, dtype=np.float64)
    h, w = image.shape[:2]
    pts = {
        "joints": raw.joints_cam,
        "verts": raw.verts_cam,
        "obj_verts": raw.obj_verts_cam,
        "obj_points": raw.obj_points_cam,
    }
    pts = {k: None if v is None else np.asarray(v, dtype=np.float64) for k, v in pts.items()}
    joints2d = (
        np.asarray(raw.joints2d, dtype=np.float64)
        if raw.joints2d is not None
        else project(pts["joints"], K)
    )
    obj_faces = None if raw.obj_faces is None else np.asarray(raw.obj_faces, dtype=np.int64)
    side = raw.side
    pose_valid = raw.pose is not None and raw.pose_valid
    if side == "left" and flip_left:
        image = image[:, ::-1]
        mirror = np.array([[-1.0, 0, w - 1], [0, 1.0, 0], [0, 0, 1.0]])
        K = mirror @ K @ np.diag([-1.0, 1.0, 1.0])
        pts = {k: None if v is None else v * np.array([-1.0, 1.0, 1.0]) for k, v in pts.items()}
        joints2d = _apply_h(mirror, joints2d)
        if obj_faces is not None:
            obj_faces = obj_faces[:, ::-1].copy()
        side = "right"
        pose_valid = False  # a left-hand MANO pose does not drive the right-hand layer

    if crop == "hand" and raw.crop_box is not None:
        box = np.asarray(raw.crop_box, dtype=np.float64).reshape(2, 2)
        if side != raw.side:  # flipped above
            box = _apply_h(mirror, box)
        center, size = _hand_crop(box, scale_factor, integer_center)
    elif crop == "hand":
        center, size = _hand_crop(joints2d, scale_factor, integer_center)
    else:
        center, size = np.array([(w - 1) / 2, (h - 1) / 2]), float(max(h, w))
    R = np.eye(3)
    if augment is not None:
        assert rng is not None
        center = center + rng.uniform(-1, 1, size=2) * augment.center_jitter * size
        size = size * rng.uniform(1 - augment.scale_jitter, 1 + augment.scale_jitter)
        R = _rot_z(rng.uniform(-augment.max_rot, augment.max_rot))
    H_rot = K @ R @ np.linalg.inv(K)
    center = _apply_h(H_rot, center[None])[0]
    S = crop_matrix(center, size, out_size)
    M = S @ H_rot
    image = _warp(np.ascontiguousarray(image), M, out_size)
    K = S @ K
    pts = {k: None if v is None else v @ R.T for k, v in pts.items()}
    joints2d = _apply_h(M, joints2d)
    if augment is not None:
        assert rng is not None
        image = _colour_jitter(image, augment, rng)

    root = pts["joints"][0]

    def rel(x: np.ndarray | None, n: int) -> torch.Tensor:
        if x is None:
            return torch.zeros(n, 3)
        return torch.from_numpy((x - root).astype(np.float32))

    pose = np.zeros(3 + ncomps) if raw.pose is None else np.asarray(raw.pose, dtype=np.float64)
    if pose.shape != (3 + ncomps,):
        raise ValueError(f"raw.pose: expected shape ({3 + ncomps},), got {pose.shape}")
    if pose_valid and not np.allclose(R, np.eye(3)):
        pose = pose.copy()
        pose[:3] = _rotate_axis_angle(pose[:3], R)
    has_obj = pts["obj_verts"] is not None and obj_faces is not None
    img_t = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float() / 255.0 - 0.5
    return {
        "image": img_t,
        "hand_verts3d": rel(pts["verts"], 778),
        "hand_joints3d": rel(pts["joints"], 21) if raw.has_hand_joints3d else torch.zeros(21, 3),
        "hand_joints2d": torch.from_numpy(joints2d.astype(np.float32)),
        "hand_betas": torch.zeros(10)
        if raw.betas is None
        else torch.as_tensor(np.asarray(raw.betas, dtype=np.float32)),
        "hand_pose": torch.from_numpy(pose.astype(np.float32)),
        "obj_verts3d": rel(pts["obj_verts"], 0),
        "obj_faces": torch.zeros(0, 3, dtype=torch.int64)
        if obj_faces is None
        else torch.from_numpy(obj_faces),
        "obj_points3d": rel(pts["obj_points"], 600),
        "root_joint_cam": torch.from_numpy(root.astype(np.float32)),
        "K": torch.from_numpy(K.astype(np.float32)),
        "side": side,
        "sample_id": raw.sample_id,
        "dataset": raw.dataset,
        "has_hand_pose": bool(pose_valid),
        "has_hand_betas": raw.betas is not None,
        "has_hand_verts": pts["verts"] is not None,
        "has_hand_joints3d": bool(raw.has_hand_joints3d),
        "has_obj_verts": bool(has_obj),
    }


def axis_angle_matrix(aa: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``R = I + sin(t) [k]x + (1 - cos(t)) [k]x^2``; ``aa (3,) -> (3, 3)``."""
    aa = np.asarray(aa, dtype=np.float64).reshape(3)
    t = np.linalg.norm(aa)
    if t < 1e-12:
        return np.eye(3)
    k = aa / t
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(t) * Kx + (1 - np.cos(t)) * Kx @ Kx


def _rotate_axis_angle(aa: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Axis-angle of ``R @ Rodrigues(aa)``."""
    return matrix_axis_angle(R @ axis_angle_matrix(aa))


def matrix_axis_angle(Q: np.ndarray) -> np.ndarray:
    """Axis-angle ``theta k`` of a rotation matrix ``Q (3, 3) -> (3,)``, ``theta in [0, pi]``."""
    cos = np.clip((np.trace(Q) - 1) / 2, -1.0, 1.0)
    ang = np.arccos(cos)
    if ang < 1e-9:
        return np.zeros(3)
    if np.pi - ang < 1e-6:
        # Near pi: axis from the symmetric part.
        B = (Q + np.eye(3)) / 2
        axis = np.sqrt(np.clip(np.diag(B), 0, None))
        i = int(np.argmax(axis))
        axis = B[:, i] / np.sqrt(max(B[i, i], 1e-30))
        return axis * ang
    axis = np.array([Q[2, 1] - Q[1, 2], Q[0, 2] - Q[2, 0], Q[1, 0] - Q[0, 1]]) / (2 * np.sin(ang))
    return axis * ang
