"""ObMan (Hasson et al. 2019) loader; also reads the synthetic set, written in the same format.

Layout: ``{root}/{split}/rgb/%08d.jpg`` and ``{root}/{split}/meta/%08d.pkl``. Meta keys used
(as in obman_train's ``handobjectdatasets/obman.py``): ``verts_3d (778, 3)``, ``coords_3d
(21, 3)`` (metres, in the renderer's OpenGL-style camera frame: the extrinsic
``diag(1, -1, -1)`` turns them into OpenCV camera axes), ``coords_2d (21, 2)`` pixels,
``hand_pose (45,)``, ``pca_pose (45,)``, ``side``, ``class_id``, ``sample_id``, ``obj_scale``,
``affine_transform (4, 4)`` (model -> camera, applied to ``obj_scale * model vertices``),
``obj_path``; optional ``shape (10,)`` (MANO betas) and the synthetic set's
``hand_global_rot (3,)`` (wrist axis-angle in OpenCV camera axes) and ``cam_intr (3, 3)``
(used when present). Camera: f = 480, c = (128, 128) at 256 x 256.

Object meshes: with ``shapenet_root`` the model is
``{shapenet_root}/{class_id}/{sample_id}/models/model_normalized.{pkl,obj}`` (the pkl is
obman_train's pre-processed mesh, a dict with ``vertices``/``faces``), and its surface points
``surface_points.pkl`` beside it; without it, a relative ``obj_path`` is resolved under
``root`` (the synthetic set) and an absolute one is used as is. If no surface-point file
exists, 600 points are sampled from the mesh with a seed fixed by the sample index.
Surface points are scaled by ``obj_scale`` like the mesh.

Hand pose in the sample: ``hand_pose = cat(hand_global_rot, pca_pose[:ncomps])``;
``has_hand_pose`` is true only when the meta has ``hand_global_rot`` (the real ObMan meta has
no global rotation).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from torch.utils.data import Dataset

from examples.dhanet.data.base import check_index
from examples.dhanet.data.io import (
    DataFileError,
    MissingFileError,
    load_image,
    load_obj,
    load_pickle,
    require_dir,
)
from examples.dhanet.data.transforms import AugmentConfig, EpochAugmentMixin, RawSample, make_sample
from examples.dhanet.files import ARRAY_PICKLE, MESH_PICKLE
from examples.dhanet.shapes import sample_surface

__all__ = ["OBMAN_K", "OPENGL_TO_OPENCV", "ObManDataset", "SyntheticDataset"]

#: ObMan's intrinsics at 256 x 256.
OBMAN_K = np.array([[480.0, 0.0, 128.0], [0.0, 480.0, 128.0], [0.0, 0.0, 1.0]])
#: ObMan's camera extrinsic rotation (and HO-3D's axis change): OpenGL-style -> OpenCV axes.
OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0])
_SPLITS = ("train", "val", "test")
_LAYOUT = "{root}/{split}/{rgb,meta}/%08d.{jpg,pkl}"


def _get(meta: dict[str, Any], key: str, path: Path, index: int) -> Any:
    if key not in meta:
        raise DataFileError(path, f"lacks the key {key!r}", kind="meta pickle", sample=index)
    return meta[key]


def _points(value: Any, path: Path, index: int) -> np.ndarray:
    """A surface-point pickle's content as ``(P, 3)`` float64 (P > 0, finite)."""
    try:
        points = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise DataFileError(
            path, f"not an array of points ({err})", kind="points pickle", sample=index
        ) from err
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise DataFileError(
            path,
            f"expected points of shape (P > 0, 3), got {points.shape}",
            kind="points pickle",
            sample=index,
        )
    if not np.isfinite(points).all():
        raise DataFileError(
            path, "non-finite point coordinates", kind="points pickle", sample=index
        )
    return points


def _mesh(value: Any, path: Path, index: int) -> tuple[np.ndarray, np.ndarray]:
    """A mesh pickle's ``{'vertices': (V, 3), 'faces': (F, 3)}`` checked and converted."""
    if not isinstance(value, dict) or not {"vertices", "faces"} <= set(value):
        keys = sorted(value) if isinstance(value, dict) else type(value).__name__
        raise DataFileError(
            path,
            f"expected a dict with 'vertices' and 'faces', got {keys}",
            kind="mesh pickle",
            sample=index,
        )
    try:
        verts = np.asarray(value["vertices"], dtype=np.float32)
        faces = np.asarray(value["faces"], dtype=np.int64)
    except (TypeError, ValueError, OverflowError) as err:
        raise DataFileError(
            path, f"bad 'vertices'/'faces' ({err})", kind="mesh pickle", sample=index
        ) from err
    if verts.ndim != 2 or verts.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise DataFileError(
            path,
            f"expected vertices (V, 3) and faces (F, 3), got {verts.shape} and {faces.shape}",
            kind="mesh pickle",
            sample=index,
        )
    if len(verts) == 0 or len(faces) == 0 or faces.min() < 0 or faces.max() >= len(verts):
        raise DataFileError(
            path,
            f"{len(verts)} vertices, {len(faces)} faces (expected both > 0 with valid indices)",
            kind="mesh pickle",
            sample=index,
        )
    if not np.isfinite(verts).all():
        raise DataFileError(path, "non-finite vertex coordinates", kind="mesh pickle", sample=index)
    return verts, faces


class ObManDataset(EpochAugmentMixin, Dataset):
    """ObMan-format hand-object samples as the shared sample dict (see
    :mod:`examples.dhanet.data`).

    Args:
        root: data set root holding ``train/``, ``val/``, ``test/``.
        split: ``'train'``, ``'val'`` or ``'test'``.
        shapenet_root: ShapeNetCore.v2 root for the real ObMan objects (see module doc).
        ncomps: PCA components kept in ``hand_pose``.
        augment: training augmentations, or ``None`` for evaluation.
        flip_left: mirror left hands to right ones (the baseline).
        seed: seeds augmentation and point sampling (per sample: ``(seed, index)``).
        max_samples: keep only the first ``max_samples`` frames.
        out_size: side of the output image (``None``: the stored size, 256 for ObMan, with
            ``crop='full'``; 256 with ``crop='hand'``).
        crop: ``'full'`` keeps the whole frame (the default here; ObMan's frames are already
            256 x 256 around the hand); ``'hand'`` crops as obman_train does before its
            encoder: a square of ``scale_factor`` (2.2) x the larger side of the 2-D joints'
            box, centred on the box centre truncated to whole pixels, resized to ``out_size``.
        scale_factor: the crop's size relative to the joints' extent (``crop='hand'``).
    """

    name = "obman"

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        *,
        shapenet_root: str | Path | None = None,
        ncomps: int = 30,
        augment: AugmentConfig | None = None,
        flip_left: bool = True,
        seed: int = 0,
        max_samples: int | None = None,
        out_size: int | None = None,
        crop: str = "full",
        scale_factor: float = 2.2,
    ) -> None:
        if crop not in ("full", "hand"):
            raise ValueError(f"crop: expected 'full' or 'hand', got {crop!r}")
        if not scale_factor > 0:
            raise ValueError(f"scale_factor: expected > 0, got {scale_factor}")
        self.crop, self.scale_factor = crop, float(scale_factor)
        if split not in _SPLITS:
            raise ValueError(f"split: expected one of {_SPLITS}, got {split!r}")
        if not 0 <= ncomps <= 45:
            raise ValueError(f"ncomps: expected 0..45, got {ncomps}")
        self.root = Path(root)
        self.split = split
        self.shapenet_root = None if shapenet_root is None else Path(shapenet_root)
        self.ncomps = ncomps
        self.augment = augment
        self.flip_left = flip_left
        self.seed = seed
        self.out_size = out_size
        split_dir = require_dir(self.root / split, self.name, _LAYOUT)
        self.meta_dir = require_dir(split_dir / "meta", self.name, _LAYOUT)
        self.rgb_dir = require_dir(split_dir / "rgb", self.name, _LAYOUT)
        self.prefixes = sorted(p.stem for p in self.meta_dir.glob("*.pkl"))
        if max_samples is not None:
            self.prefixes = self.prefixes[:max_samples]
        self._mesh_cache: dict[Path, tuple[np.ndarray, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.prefixes)

    def _model_paths(self, meta: dict[str, Any], meta_path: Path, index: int) -> tuple[Path, Path]:
        if self.shapenet_root is not None:
            folder = (
                self.shapenet_root
                / str(_get(meta, "class_id", meta_path, index))
                / str(_get(meta, "sample_id", meta_path, index))
                / "models"
            )
            model = folder / "model_normalized.pkl"
            if not model.is_file():
                if not (folder / "model_normalized.obj").is_file():
                    raise MissingFileError(
                        model,
                        "no such file, nor model_normalized.obj beside it",
                        kind="mesh pickle",
                        sample=index,
                    )
                model = folder / "model_normalized.obj"
        else:
            obj_path = Path(str(_get(meta, "obj_path", meta_path, index)))
            model = obj_path if obj_path.is_absolute() else self.root / obj_path
        return model, model.parent / "surface_points.pkl"

    def _load_mesh(self, path: Path, index: int) -> tuple[np.ndarray, np.ndarray]:
        if path not in self._mesh_cache:
            if path.suffix == ".pkl":
                mesh = _mesh(load_pickle(path, index, MESH_PICKLE), path, index)
            else:
                mesh = load_obj(path, index)
            if len(self._mesh_cache) > 64:
                self._mesh_cache.clear()
            self._mesh_cache[path] = mesh
        return self._mesh_cache[path]

    def load_raw(self, index: int) -> RawSample:
        """The sample ``index`` in camera coordinates (mm, OpenCV axes), before cropping."""
        check_index(index, len(self))
        prefix = self.prefixes[index]
        meta_path = self.meta_dir / f"{prefix}.pkl"
        meta = load_pickle(meta_path, index)
        if not isinstance(meta, dict):
            raise DataFileError(
                meta_path,
                f"expected a dict, got {type(meta).__name__}",
                kind="meta pickle",
                sample=index,
            )
        image = load_image(self.rgb_dir / f"{prefix}.jpg", index)
        E = OPENGL_TO_OPENCV
        try:
            joints = np.asarray(_get(meta, "coords_3d", meta_path, index), dtype=np.float64)
            verts = np.asarray(_get(meta, "verts_3d", meta_path, index), dtype=np.float64)
            joints2d = np.asarray(_get(meta, "coords_2d", meta_path, index), dtype=np.float64)
            T = np.asarray(_get(meta, "affine_transform", meta_path, index), dtype=np.float64)
            pca = np.asarray(_get(meta, "pca_pose", meta_path, index), dtype=np.float64)
            scale = float(meta.get("obj_scale", 1.0))
        except (TypeError, ValueError) as err:
            raise DataFileError(
                meta_path, f"bad values ({err})", kind="meta pickle", sample=index
            ) from err
        shapes = {
            "coords_3d": (joints, (21, 3)),
            "verts_3d": (verts, (778, 3)),
            "coords_2d": (joints2d, (21, 2)),
            "affine_transform": (T, (4, 4)),
        }
        for key, (val, shape) in shapes.items():
            if val.shape != shape:
                raise DataFileError(
                    meta_path,
                    f"key {key!r}: expected shape {shape}, got {val.shape}",
                    kind="meta pickle",
                    sample=index,
                )
            if not np.isfinite(val).all():
                raise DataFileError(
                    meta_path, f"key {key!r}: non-finite values", kind="meta pickle", sample=index
                )
        model_path, points_path = self._model_paths(meta, meta_path, index)
        mverts, mfaces = self._load_mesh(model_path, index)
        if points_path.is_file():
            points = _points(load_pickle(points_path, index, ARRAY_PICKLE), points_path, index)
        else:
            points = sample_surface(mverts, mfaces, 600, np.random.default_rng((self.seed, index)))
        rng = np.random.default_rng((self.seed, index, 1))
        if len(points) != 600:
            points = points[rng.choice(len(points), 600, replace=len(points) < 600)]

        def to_cam(x: np.ndarray) -> np.ndarray:
            hom = np.concatenate([x * scale, np.ones((len(x), 1))], axis=1)
            return (hom @ T.T)[:, :3] @ E.T * 1000.0

        glob = meta.get("hand_global_rot")
        pose = np.concatenate(
            [
                np.zeros(3) if glob is None else np.asarray(glob, dtype=np.float64),
                pca[: self.ncomps],
            ]
        )
        betas = meta.get("shape")
        return RawSample(
            image=image,
            K=np.asarray(meta.get("cam_intr", OBMAN_K), dtype=np.float64).reshape(3, 3),
            joints_cam=joints @ E.T * 1000.0,
            verts_cam=verts @ E.T * 1000.0,
            joints2d=joints2d,
            obj_verts_cam=to_cam(mverts.astype(np.float64)),
            obj_faces=mfaces,
            obj_points_cam=to_cam(points),
            betas=None if betas is None else np.asarray(betas, dtype=np.float64),
            pose=pose,
            pose_valid=glob is not None,
            side=str(meta.get("side", "right")),
            sample_id=f"{self.split}/{prefix}",
            dataset=self.name,
        )

    def __getitem__(self, index: int) -> dict[str, Any]:
        raw = self.load_raw(index)
        rng = self._augment_rng(index) if self.augment else None
        if self.crop == "hand":
            size = self.out_size or 256
        else:
            size = self.out_size or max(raw.image.shape[:2])
        return make_sample(
            raw,
            out_size=size,
            crop=self.crop,
            scale_factor=self.scale_factor,
            integer_center=True,
            flip_left=self.flip_left,
            augment=self.augment,
            rng=rng,
            ncomps=self.ncomps,
        )


class SyntheticDataset(ObManDataset):
    """The generated set (``python -m examples.dhanet generate-data``), read by the ObMan
    loader: object paths are relative to ``root``."""

    name = "synthetic"

    def __init__(self, root: str | Path, split: str = "train", **kwargs: Any) -> None:
        if "shapenet_root" in kwargs:
            raise ValueError("shapenet_root: not used by the synthetic set (meshes live in root)")
        super().__init__(root, split, **kwargs)
