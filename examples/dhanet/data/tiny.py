"""Tiny data for tests, benchmarks and smoke runs: writers of tiny data sets in the real
on-disk formats (ObMan, HO-3D v2, FHB), and :class:`TinyDataset`, in-memory samples with the
loaders' keys.

Each writer poses the bundled hand with random parameters, places a small box near it, and
writes exactly the files and keys the real data set has (see the loader modules), returning
the ground truth it wrote in OpenCV camera axes and mm so tests can compare.
"""

from __future__ import annotations

import functools
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image
from torch.utils.data import Dataset

from examples.dhanet.data.fhb import FHB_CAM_EXTR, FHB_TO_MANOPTH
from examples.dhanet.data.io import save_obj_text
from examples.dhanet.data.transforms import axis_angle_matrix, matrix_axis_angle, project
from examples.dhanet.hand import MANO_TO_MANOPTH, HandLayer, load_bundled_hand
from examples.dhanet.icosphere import icosphere
from examples.dhanet.shapes import make_shape

__all__ = ["TinyDataset", "hand_sample", "write_tiny_fhb", "write_tiny_ho3d", "write_tiny_obman"]

_E = np.diag([1.0, -1.0, -1.0])


@functools.lru_cache(maxsize=1)
def _layer() -> HandLayer:
    return HandLayer(load_bundled_hand("right"), use_pca=False, center_idx=None)


def hand_sample(rng: np.random.Generator, depth_m: float = 0.5) -> dict[str, np.ndarray]:
    """A random right hand in OpenCV camera coordinates ``depth_m`` in front of the camera:
    ``pose (48,)`` (global rotation first), ``betas (10,)``, ``trans (3,)`` m and the
    HandLayer's ``verts (778, 3)``, ``joints (21, 3)`` (manopth order) in mm."""
    layer = _layer()
    pose = np.concatenate([rng.normal(0, 0.6, 3), rng.normal(0, 0.2, 45)])
    betas = rng.normal(0, 0.5, 10)
    trans = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), depth_m])
    with torch.no_grad():
        out = layer(
            torch.tensor(pose[None], dtype=torch.float32),
            torch.tensor(betas[None], dtype=torch.float32),
            torch.tensor(trans[None], dtype=torch.float32),
        )
    return {
        "pose": pose,
        "betas": betas,
        "trans": trans,
        "verts": out.verts[0].double().numpy(),
        "joints": out.joints[0].double().numpy(),
    }


def _image(rng: np.random.Generator, h: int, w: int) -> Image.Image:
    return Image.fromarray(rng.integers(0, 255, size=(h, w, 3), dtype=np.uint8))


def _box_near(
    joints_mm: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 4 cm box (model frame, m) and a model -> camera transform (OpenCV, m) placing its
    centre 1-2 cm from the middle-finger base; returns ``(verts, faces, T (4, 4))``."""
    box = make_shape("box", sx=0.04, sy=0.03, sz=0.05)
    T = np.eye(4)
    T[:3, :3] = axis_angle_matrix(rng.normal(0, 1, 3))
    T[:3, 3] = joints_mm[9] / 1000.0 + rng.normal(0, 0.01, 3)
    return box.verts.astype(np.float64), box.faces, T


def write_tiny_obman(
    root: str | Path,
    n: int = 3,
    seed: int = 0,
    split: str = "train",
    shapenet: bool = True,
    left_every: int = 0,
) -> list[dict[str, Any]]:
    """ObMan layout under ``root`` (``{split}/rgb``, ``{split}/meta``) and, with ``shapenet``,
    the objects as ShapeNet models under ``root/ShapeNetCore.v2/{class}/{sample}/models``
    (``model_normalized.pkl`` + ``surface_points.pkl``) with an absolute ``obj_path`` from
    the original machine (as in the real meta); else ``.obj`` files with relative paths. Every
    ``left_every``-th frame is a left hand (mirrored). Returns per frame the ground truth
    ``joints, verts, obj_verts (mm, OpenCV), joints2d, faces, side``."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    K = np.array([[480.0, 0, 128], [0, 480.0, 128], [0, 0, 1]])
    components = load_bundled_hand().hands_components
    truth = []
    for i in range(n):
        h = hand_sample(rng)
        side = "left" if left_every and i % left_every == left_every - 1 else "right"
        flip = np.diag([-1.0, 1.0, 1.0]) if side == "left" else np.eye(3)
        joints, verts = h["joints"] @ flip, h["verts"] @ flip
        mv, mf, T = _box_near(joints, rng)
        scale = 0.8
        T_cv = T
        E4 = np.diag([1.0, -1.0, -1.0, 1.0])
        class_id, sample_id = "02876657", f"{i:032x}"
        if shapenet:
            mdir = root / "ShapeNetCore.v2" / class_id / sample_id / "models"
            mdir.mkdir(parents=True, exist_ok=True)
            with open(mdir / "model_normalized.pkl", "wb") as f:
                pickle.dump({"vertices": mv, "faces": mf}, f)
            pts = mv[rng.integers(0, len(mv), 800)]
            with open(mdir / "surface_points.pkl", "wb") as f:
                pickle.dump(pts, f)
            # An absolute path from the machine that made the data, as in the real meta.
            obj_path = (
                "/sequoia/data2/dataset/shapenet/ShapeNetCore.v2/"
                f"{class_id}/{sample_id}/models/model_normalized.obj"
            )
        else:
            obj_path = f"objects/{class_id}/{sample_id}/models/model_normalized.obj"
            (root / obj_path).parent.mkdir(parents=True, exist_ok=True)
            (root / obj_path).write_bytes(save_obj_text(mv, mf))
        meta = {
            "verts_3d": verts / 1000.0 @ _E.T,
            "coords_3d": joints / 1000.0 @ _E.T,
            "coords_2d": project(joints, K),
            "hand_pose": h["pose"][3:],
            "pca_pose": h["pose"][3:] @ components.T,
            "shape": h["betas"],
            "side": side,
            "class_id": class_id,
            "sample_id": sample_id,
            "obj_scale": scale,
            "affine_transform": E4 @ T_cv,
            "obj_path": obj_path,
            "depth_min": 0.4,
            "depth_max": 0.6,
            "hand_depth_min": 0.4,
            "hand_depth_max": 0.6,
            "obj_depth_min": 0.4,
            "obj_depth_max": 0.6,
        }
        for sub in ("rgb", "meta"):
            (root / split / sub).mkdir(parents=True, exist_ok=True)
        _image(rng, 256, 256).save(root / split / "rgb" / f"{i:08d}.jpg")
        with open(root / split / "meta" / f"{i:08d}.pkl", "wb") as f:
            pickle.dump(meta, f, protocol=2)
        obj_cam = (mv * scale) @ T_cv[:3, :3].T + T_cv[:3, 3]
        truth.append(
            {
                "joints": joints,
                "verts": verts,
                "obj_verts": obj_cam * 1000.0,
                "joints2d": meta["coords_2d"],
                "faces": mf,
                "side": side,
            }
        )
    return truth


def write_tiny_ho3d(
    root: str | Path,
    ycb_root: str | Path,
    seqs: tuple[str, ...] = ("ABF10",),
    frames: int = 2,
    split: str = "train",
    seed: int = 0,
) -> list[dict[str, Any]]:
    """HO-3D v2 layout: ``{root}/{train|evaluation}/SEQ/{rgb/%04d.png, meta/%04d.pkl}`` and
    ``{ycb_root}/models/{objName}/textured_simple.obj``. The evaluation split gets only the
    root joint and a hand bounding box, as the real one. Returns per frame the ground truth
    (mm, OpenCV) ``joints, verts, obj_verts, pose, betas``."""
    root, ycb_root = Path(root), Path(ycb_root)
    rng = np.random.default_rng(seed)
    folder = "evaluation" if split == "test" else "train"
    K = np.array([[614.0, 0, 320.0], [0, 614.0, 240.0], [0, 0, 1]])
    inverse = np.argsort(MANO_TO_MANOPTH)  # manopth order -> MANO order (HO-3D's)
    truth = []
    obj_name = "003_cracker_box"
    box = make_shape("box", sx=0.06, sy=0.03, sz=0.08)
    mpath = ycb_root / "models" / obj_name / "textured_simple.obj"
    mpath.parent.mkdir(parents=True, exist_ok=True)
    mpath.write_bytes(save_obj_text(box.verts, box.faces))
    for seq in seqs:
        for sub in ("rgb", "meta"):
            (root / folder / seq / sub).mkdir(parents=True, exist_ok=True)
        for k in range(frames):
            h = hand_sample(rng)
            # The hand lives in OpenGL camera axes in HO-3D: X_gl = E X_cv. Pose the hand in
            # GL axes directly: the global rotation is E R_cv, the translation E t_cv.
            glob_gl = matrix_axis_angle(_E @ axis_angle_matrix(h["pose"][:3]))
            joints_cv, verts_cv = h["joints"], h["verts"]
            rot = rng.normal(0, 1, 3)
            R = axis_angle_matrix(rot)
            t_cv = joints_cv[9] / 1000.0 + rng.normal(0, 0.01, 3)
            obj_cv = (box.verts.astype(np.float64) @ R.T + _E @ t_cv) @ _E.T * 1000.0
            meta: dict[str, Any] = {
                "camMat": K,
                "objName": obj_name,
                "objRot": rot.reshape(3, 1),
                "objTrans": _E @ t_cv,
                "objCorners3D": np.zeros((8, 3)),
            }
            if folder == "train":
                meta.update(
                    {
                        "handPose": np.concatenate([glob_gl, h["pose"][3:]]),
                        "handBeta": h["betas"],
                        "handTrans": _gl_trans(h),
                        "handJoints3D": (joints_cv[inverse] / 1000.0) @ _E.T,
                    }
                )
            else:
                uv = project(joints_cv, K)
                meta.update(
                    {
                        "handPose": None,
                        "handBeta": None,
                        "handTrans": None,
                        "handJoints3D": (joints_cv[0] / 1000.0) @ _E.T,
                        "handBoundingBox": np.concatenate([uv.min(0) - 5, uv.max(0) + 5]),
                    }
                )
            _image(rng, 480, 640).save(root / folder / seq / "rgb" / f"{k:04d}.png")
            with open(root / folder / seq / "meta" / f"{k:04d}.pkl", "wb") as f:
                pickle.dump(meta, f, protocol=2)
            truth.append(
                {
                    "joints": joints_cv,
                    "verts": verts_cv,
                    "obj_verts": obj_cv,
                    "pose": h["pose"],
                    "betas": h["betas"],
                }
            )
    return truth


def _gl_trans(h: dict[str, np.ndarray]) -> np.ndarray:
    """MANO translation that puts the hand posed with the GL global rotation at ``E X_cv``.

    MANO rotates about the rest root joint ``J0``: ``X = R (v - J0) + J0 + t``. With
    ``R_gl = E R_cv``, ``E X_cv = E R_cv (v - J0) + E (J0 + t_cv)`` must equal
    ``R_gl (v - J0) + J0 + t_gl``, so ``t_gl = E (J0 + t_cv) - J0``.
    """
    with torch.no_grad():
        j0 = (
            _layer()(
                torch.zeros(1, 48),
                torch.tensor(h["betas"][None], dtype=torch.float32),
                torch.zeros(1, 3),
            )
            .joints[0, 0]
            .double()
            .numpy()
            / 1000.0
        )
    return _E @ (j0 + h["trans"]) - j0


def write_tiny_fhb(root: str | Path, seed: int = 0, frames: int = 3) -> list[dict[str, Any]]:
    """FHB layout with one ``juice_bottle`` sequence for Subject_1 (train) and Subject_2 (test);
    the last frame of each sequence has the object 30 cm away (removed by the 10 mm filter).
    Returns per subject and frame the ground truth joints (camera mm, manopth order) and
    whether the frame is in contact."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    import trimesh

    bottle = make_shape("cylinder", r=0.03, h=0.15)
    mdir = root / "Object_models" / "juice_bottle_model"
    mdir.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(bottle.verts, bottle.faces, process=False).export(
        mdir / "juice_bottle_model.ply"
    )
    extr_inv = np.linalg.inv(FHB_CAM_EXTR)
    inverse = np.argsort(FHB_TO_MANOPTH)
    truth = []
    for subject in ("Subject_1", "Subject_2"):
        action, seq = "open_juice_bottle", "1"
        vdir = root / "Video_files" / subject / action / seq / "color"
        sdir = root / "Hand_pose_annotation_v1" / subject / action / seq
        odir = root / "Object_6D_pose_annotation_v1_1" / subject / action / seq
        for d in (vdir, sdir, odir):
            d.mkdir(parents=True, exist_ok=True)
        skel_lines, obj_lines = [], []
        for k in range(frames):
            h = hand_sample(rng, depth_m=0.45)
            joints_cam = h["joints"]
            far = k == frames - 1
            T_cam = np.eye(4)
            T_cam[:3, :3] = axis_angle_matrix(rng.normal(0, 1, 3))
            # The index tip sits 2 mm off a vertex of the bottle's middle ring (mm frame).
            offset = T_cam[:3, :3] @ np.array([bottle.params["r"] * 1000.0 + 2.0, 0.0, 0.0])
            T_cam[:3, 3] = joints_cam[8] - offset + (np.array([300.0, 0, 0]) if far else 0.0)
            T_world = extr_inv @ T_cam  # model (mm) -> world
            world_j = (np.concatenate([joints_cam, np.ones((21, 1))], 1) @ extr_inv.T)[:, :3]
            skel_lines.append(f"{k} " + " ".join(f"{x:.6f}" for x in world_j[inverse].ravel()))
            obj_lines.append(f"{k} " + " ".join(f"{x:.8f}" for x in T_world.T.ravel()))
            _image(rng, 108, 192).resize((1920, 1080)).save(vdir / f"color_{k:04d}.jpeg")
            truth.append(
                {
                    "subject": subject,
                    "frame": k,
                    "joints": joints_cam,
                    "contact": not far,
                    "T_cam": T_cam,
                }
            )
        (sdir / "skeleton.txt").write_text("\n".join(skel_lines) + "\n")
        (odir / "object_pose.txt").write_text("\n".join(obj_lines) + "\n")
    return truth


class TinyDataset(Dataset):
    """``n`` in-memory samples with the data sets' keys (see :mod:`examples.dhanet.data`):
    the bundled hand at a random pose and shape (30 PCA components), an icosphere of radius
    30-40 mm beside it (162 vertices, subdivision 2) with 600 points sampled on the sphere, a
    random ``image x image`` picture; all root-relative mm, deterministic per ``(seed, index)``.
    For tests and benchmarks of the model and the training loop (no files are read)."""

    def __init__(self, n: int, seed: int = 0, image: int = 64) -> None:
        self.n, self.seed, self.image = n, seed, image
        self.layer = HandLayer(load_bundled_hand("right"), ncomps=30)
        verts, faces = icosphere(2)
        self.sphere = np.asarray(verts, dtype=np.float64)
        self.faces = torch.as_tensor(np.asarray(faces, dtype=np.int64))

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not 0 <= i < self.n:
            raise IndexError(f"index: expected 0 <= index < {self.n}, got {i}")
        g = torch.Generator().manual_seed(self.seed * 1000 + i)
        pose = 0.3 * torch.randn(1, 33, generator=g)
        betas = 0.5 * torch.randn(1, 10, generator=g)
        with torch.no_grad():
            hand = self.layer(pose, betas)
        rng = np.random.default_rng(self.seed * 1000 + i)
        centre = np.array([40.0, 20.0, 10.0]) + rng.normal(scale=5.0, size=3)
        radius = 30.0 + 10 * rng.random()
        samples = rng.normal(size=(600, 3))
        samples = samples / np.linalg.norm(samples, axis=1, keepdims=True) * radius + centre
        return {
            "image": torch.rand(3, self.image, self.image, generator=g) - 0.5,
            "hand_verts3d": hand.verts[0],
            "hand_joints3d": hand.joints[0],
            "hand_joints2d": torch.zeros(21, 2),
            "hand_betas": betas[0],
            "hand_pose": pose[0],
            "obj_verts3d": torch.tensor(self.sphere * radius + centre, dtype=torch.float32),
            "obj_faces": self.faces.clone(),
            "obj_points3d": torch.tensor(samples, dtype=torch.float32),
            "root_joint_cam": torch.tensor([0.0, 0.0, 500.0]),
            "K": torch.tensor([[120.0, 0, 32], [0, 120.0, 32], [0, 0, 1]]),
            "side": "right",
            "sample_id": f"tiny{i:04d}",
            "dataset": "tiny",
            "has_hand_pose": True,
            "has_hand_betas": True,
            "has_hand_verts": True,
            "has_hand_joints3d": True,
            "has_obj_verts": True,
        }
