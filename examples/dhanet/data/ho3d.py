"""HO-3D v2 loader (Hampali et al. 2020).

Layout: ``{root}/{train,evaluation}/SEQ/rgb/%04d.{png,jpg}`` and ``.../SEQ/meta/%04d.pkl``;
YCB models ``{ycb_root}/models/{objName}/textured_simple.obj``. Meta keys used: ``handPose
(48,)`` (MANO axis-angles, global first), ``handTrans (3,)``, ``handBeta (10,)``,
``handJoints3D`` (``(21, 3)`` in the MANO joint order with fingertips last on ``train``; only the
root ``(3,)`` on ``evaluation``), ``objRot (3,)`` axis-angle, ``objTrans (3,)``, ``objName``,
``camMat (3, 3)``, and ``handBoundingBox`` on ``evaluation``. All in metres, OpenGL camera axes
(y up, z backwards): ``diag(1, -1, -1)`` converts to OpenCV axes.

Splits: ``'train'`` and ``'test'`` (the ``evaluation`` folder). ``'val'`` holds out every
``val_every``-th training sequence (sorted names) when ``val_every`` is set, and ``'train'`` then
excludes them. What is evaluated on ``'test'``: the object (pose given, so Chamfer and object
vertex errors) and the hand root position; the evaluation split has no 21-joint or mesh ground
truth (``has_hand_joints3d``/``has_hand_verts`` are False; hand errors need the official
server), so hand metrics in this example come from ``'val'``.

Hand vertices need a MANO model: pass ``hand_assets`` (e.g. ``from_mano_pickle``); they are
``HandLayer(handPose, handBeta, handTrans)`` (full axis-angles, ``flat_hand_mean`` as given).
Images are cropped around the hand (``scale_factor`` x the 2-D joint or box extent).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from examples.dhanet.data.base import HandCropDataset, check_index
from examples.dhanet.data.io import DataFileError, load_image, load_obj, load_pickle, require_dir
from examples.dhanet.data.transforms import (
    AugmentConfig,
    RawSample,
    axis_angle_matrix,
    matrix_axis_angle,
    project,
)
from examples.dhanet.hand import MANO_TO_MANOPTH, HandAssets, HandLayer
from examples.dhanet.shapes import sample_surface

__all__ = ["HO3DDataset"]

_LAYOUT = "{root}/{train,evaluation}/SEQ/{rgb,meta}/%04d.{png,pkl}"
_E = np.diag([1.0, -1.0, -1.0])


class HO3DDataset(HandCropDataset):
    """HO-3D v2 samples as the shared sample dict (see :mod:`examples.dhanet.data`).

    Args:
        root: HO-3D root holding ``train/`` and ``evaluation/``.
        split: ``'train'``, ``'val'`` or ``'test'``.
        ycb_root: folder holding ``models/{objName}/textured_simple.obj``; ``None`` skips
            objects (``has_obj_verts`` False).
        hand_assets: MANO assets for hand vertices and PCA pose; ``None``: no vertices.
        ncomps: PCA components in ``hand_pose``.
        flat_hand_mean: whether ``handPose`` is relative to the flat hand.
        val_every: hold out every n-th training sequence as ``'val'`` (``None``: no val split).
        augment, flip_left, seed, out_size, scale_factor: see :func:`make_sample`.
        max_samples: keep only the first ``max_samples`` frames.
    """

    name = "ho3d"

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        *,
        ycb_root: str | Path | None = None,
        hand_assets: HandAssets | None = None,
        ncomps: int = 30,
        flat_hand_mean: bool = True,
        val_every: int | None = 10,
        augment: AugmentConfig | None = None,
        flip_left: bool = True,
        seed: int = 0,
        out_size: int = 256,
        scale_factor: float = 2.2,
        max_samples: int | None = None,
    ) -> None:
        super().__init__(
            root,
            split,
            val_every=val_every,
            no_val="HO-3D has no official val split",
            ncomps=ncomps,
            augment=augment,
            flip_left=flip_left,
            seed=seed,
            out_size=out_size,
            scale_factor=scale_factor,
        )
        self.ycb_root = None if ycb_root is None else Path(ycb_root)
        folder = "evaluation" if split == "test" else "train"
        base = require_dir(self.root / folder, self.name, _LAYOUT)
        seqs = sorted(p.name for p in base.iterdir() if p.is_dir())
        if split != "test" and val_every:
            held = {s for i, s in enumerate(seqs) if i % val_every == val_every - 1}
            seqs = [s for s in seqs if (s in held) == (split == "val")]
        self.frames: list[tuple[Path, str]] = []
        for seq in seqs:
            meta_dir = require_dir(base / seq / "meta", self.name, _LAYOUT)
            require_dir(base / seq / "rgb", self.name, _LAYOUT)
            self.frames += [(base / seq, p.stem) for p in sorted(meta_dir.glob("*.pkl"))]
        if max_samples is not None:
            self.frames = self.frames[:max_samples]
        self.is_eval = folder == "evaluation"
        self.hand_layer: HandLayer | None = None
        self.components: np.ndarray | None = None
        self.hands_mean = np.zeros(45)
        if hand_assets is not None:
            self.hand_layer = HandLayer(
                hand_assets, use_pca=False, flat_hand_mean=flat_hand_mean, center_idx=None
            )
            self.components = np.asarray(hand_assets.hands_components, dtype=np.float64)
            if not flat_hand_mean:
                self.hands_mean = np.asarray(hand_assets.hands_mean, dtype=np.float64)
        self._mesh_cache: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _object(self, name: str, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if name not in self._mesh_cache:
            assert self.ycb_root is not None
            path = self.ycb_root / "models" / name / "textured_simple.obj"
            verts, faces = load_obj(path, index)
            pts = sample_surface(verts, faces, 600, np.random.default_rng((self.seed, len(name))))
            self._mesh_cache[name] = (verts.astype(np.float64), faces, pts.astype(np.float64))
        return self._mesh_cache[name]

    def load_raw(self, index: int) -> RawSample:
        """The sample ``index`` in camera coordinates (mm, OpenCV axes), before cropping."""
        check_index(index, len(self))
        seq_dir, frame = self.frames[index]
        meta_path = seq_dir / "meta" / f"{frame}.pkl"
        meta = load_pickle(meta_path, index)
        if not isinstance(meta, dict):
            raise DataFileError(
                meta_path,
                f"expected a dict, got {type(meta).__name__}",
                kind="meta pickle",
                sample=index,
            )
        rgb = seq_dir / "rgb" / f"{frame}.png"
        if not rgb.is_file() and (seq_dir / "rgb" / f"{frame}.jpg").is_file():
            rgb = seq_dir / "rgb" / f"{frame}.jpg"
        image = load_image(rgb, index)
        try:
            K = np.asarray(meta["camMat"], dtype=np.float64).reshape(3, 3)
            j3d = np.asarray(meta["handJoints3D"], dtype=np.float64)
            obj_name = str(meta["objName"])
            obj_rot = axis_angle_matrix(np.asarray(meta["objRot"]).reshape(3))
            obj_trans = np.asarray(meta["objTrans"], dtype=np.float64).reshape(3)
            hp, hb = meta.get("handPose"), meta.get("handBeta")
            if hp is not None and hb is not None:
                pose48 = np.asarray(hp, dtype=np.float64).reshape(48)
                betas = np.asarray(hb, dtype=np.float64).reshape(10)
                hand_trans = np.asarray(meta["handTrans"], dtype=np.float64).reshape(1, 3)
            else:
                pose48 = betas = hand_trans = None
            box = meta.get("handBoundingBox")
            box = None if box is None else np.asarray(box, dtype=np.float64).reshape(4)
        except KeyError as err:
            raise DataFileError(
                meta_path, f"lacks the key {err}", kind="meta pickle", sample=index
            ) from err
        except (TypeError, ValueError) as err:
            raise DataFileError(
                meta_path, f"bad values ({err})", kind="meta pickle", sample=index
            ) from err
        has_joints = j3d.shape == (21, 3)
        if not has_joints and j3d.size != 3:
            raise DataFileError(
                meta_path,
                f"key 'handJoints3D': expected shape (21, 3) or (3,), got {j3d.shape}",
                kind="meta pickle",
                sample=index,
            )
        if has_joints:
            joints_cam = j3d[list(MANO_TO_MANOPTH)] @ _E.T * 1000.0
        else:
            joints_cam = np.repeat(j3d.reshape(1, 3) @ _E.T * 1000.0, 21, axis=0)
        arrays = [K, j3d, obj_trans] + [
            a for a in (pose48, betas, hand_trans, box) if a is not None
        ]
        if not all(np.isfinite(a).all() for a in arrays):
            raise DataFileError(meta_path, "non-finite values", kind="meta pickle", sample=index)
        verts_cam = pose = None
        have_hand = pose48 is not None and betas is not None and hand_trans is not None
        if have_hand and self.hand_layer is not None and self.components is not None:
            with torch.no_grad():
                out = self.hand_layer(
                    torch.as_tensor(pose48[None], dtype=torch.float32),
                    torch.as_tensor(betas[None], dtype=torch.float32),
                    torch.as_tensor(hand_trans, dtype=torch.float32),
                )
            verts_cam = out.verts[0].double().numpy() @ _E.T
            coeffs = (pose48[3:] - self.hands_mean) @ self.components.T
            glob = matrix_axis_angle(_E @ axis_angle_matrix(pose48[:3]))
            pose = np.concatenate([glob, coeffs[: self.ncomps]])
        obj_verts = obj_faces = obj_points = None
        if self.ycb_root is not None:
            mv, mf, mp = self._object(obj_name, index)

            def to_cam(x: np.ndarray) -> np.ndarray:
                return (x @ obj_rot.T + obj_trans) @ _E.T * 1000.0

            obj_verts, obj_faces, obj_points = to_cam(mv), mf, to_cam(mp)
        joints2d = project(joints_cam, K) if has_joints else None
        return RawSample(
            image=image,
            K=K,
            joints_cam=joints_cam,
            verts_cam=verts_cam,
            obj_verts_cam=obj_verts,
            obj_faces=obj_faces,
            obj_points_cam=obj_points,
            betas=betas,
            pose=pose,
            joints2d=joints2d,
            side="right",
            sample_id=f"{seq_dir.name}/{frame}",
            dataset=self.name,
            has_hand_joints3d=has_joints,
            crop_box=None if (has_joints or box is None) else np.asarray(box, dtype=np.float64),
        )
