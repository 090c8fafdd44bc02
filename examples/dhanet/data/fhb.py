"""First-Person Hand Action benchmark loader, FHB- subset (Garcia-Hernando et al. 2018, as
filtered by Hasson et al. 2019).

Layout read (nothing else is needed): ``{root}/Video_files/Subject_X/ACTION/SEQ/color/
color_%04d.jpeg``, ``{root}/Hand_pose_annotation_v1/Subject_X/ACTION/SEQ/skeleton.txt`` (per
line: frame index and 21 x 3 world joints in mm, FHB order wrist, 5 MCPs, then PIP, DIP, TIP
per finger), ``{root}/Object_6D_pose_annotation_v1_1/Subject_X/ACTION/SEQ/object_pose.txt``
(per line: frame index and a 4 x 4 model -> world matrix, column-major) and
``{root}/Object_models/{obj}_model/{obj}_model.ply`` (metres). The object of an action is
its name without the verb (``open_juice_bottle`` -> ``juice_bottle``).

FHB-: frames whose object (posed model vertices) is within ``contact_mm`` (10 mm) of a hand
joint; subjects 1, 3, 4 train and 2, 5, 6 test (``'val'`` only with ``val_every``: every n-th
training sequence held out). Camera: the color sensor's extrinsic and intrinsics from the
data set's documentation (as in obman_train). FHB has joints only: ``has_hand_verts`` and
``has_hand_pose`` are False, betas zero. Images are cropped around the hand.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from examples.dhanet.data.base import HandCropDataset, check_index
from examples.dhanet.data.io import DataFileError, load_image, require_dir
from examples.dhanet.data.transforms import AugmentConfig, RawSample
from examples.dhanet.files import require_file
from examples.dhanet.shapes import sample_surface

__all__ = ["FHB_CAM_EXTR", "FHB_CAM_INTR", "FHB_TO_MANOPTH", "FHBDataset", "load_ply"]

#: Color camera extrinsic (world mm -> camera mm).
FHB_CAM_EXTR = np.array(
    [
        [0.999988496304, -0.00468848412856, 0.000982563360594, 25.7],
        [0.00469115935266, 0.999985218048, -0.00273845880292, 1.22],
        [-0.000969709653873, 0.00274303671904, 0.99999576807, 3.902],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
#: Color camera intrinsics (1920 x 1080).
FHB_CAM_INTR = np.array(
    [[1395.749023, 0.0, 935.732544], [0.0, 1395.749268, 540.681030], [0.0, 0.0, 1.0]]
)
#: FHB joint order -> manopth order (wrist, thumb MCP, PIP, DIP, TIP, index ..., pinky ...).
FHB_TO_MANOPTH = (0, 1, 6, 7, 8, 2, 9, 10, 11, 3, 12, 13, 14, 4, 15, 16, 17, 5, 18, 19, 20)
TRAIN_SUBJECTS = ("Subject_1", "Subject_3", "Subject_4")
TEST_SUBJECTS = ("Subject_2", "Subject_5", "Subject_6")
_LAYOUT = (
    "{root}/{Video_files,Hand_pose_annotation_v1,Object_6D_pose_annotation_v1_1,Object_models}"
)


def load_ply(path: Path, index: int | str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a PLY mesh (through trimesh) -> ``(V, 3)``, ``(F, 3)``."""
    require_file(path, "PLY mesh", index)
    try:
        import trimesh
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError("FHB object models (.ply) need trimesh: pip install trimesh") from err
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
        verts = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
        faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    except Exception as err:  # trimesh raises many types on bad input
        raise DataFileError(
            path, f"cannot be read ({type(err).__name__}: {err})", kind="PLY mesh", sample=index
        ) from err
    if len(verts) == 0 or len(faces) == 0 or faces.min() < 0 or faces.max() >= len(verts):
        raise DataFileError(
            path,
            f"{len(verts)} vertices, {len(faces)} faces (expected both > 0 with valid indices)",
            kind="PLY mesh",
            sample=index,
        )
    if not np.isfinite(verts).all():
        raise DataFileError(path, "non-finite vertex coordinates", kind="PLY mesh", sample=index)
    return verts, faces


def _read_table(path: Path, width: int, what: str) -> dict[int, np.ndarray]:
    """Rows ``frame v_1 .. v_width`` of a whitespace table -> {frame: (width,)}; an empty,
    undecodable or ragged table, or non-finite values, are errors."""
    require_file(path, "annotation", what)
    try:
        text = path.read_bytes().decode("ascii")
    except UnicodeDecodeError as err:
        raise DataFileError(
            path, f"not a text table ({err})", kind="annotation", sample=what
        ) from err
    rows: dict[int, np.ndarray] = {}
    for n, line in enumerate(text.splitlines()):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != width + 1:
            raise DataFileError(
                path,
                f"line {n + 1}: expected {width + 1} values, got {len(parts)}",
                kind="annotation",
                sample=what,
            )
        try:
            values = np.asarray(parts[1:], dtype=np.float64)
            rows[int(parts[0])] = values
        except ValueError as err:
            raise DataFileError(
                path, f"line {n + 1}: {err}", kind="annotation", sample=what
            ) from err
        if not np.isfinite(values).all():
            raise DataFileError(
                path, f"line {n + 1}: non-finite values", kind="annotation", sample=what
            )
    if not rows:
        raise DataFileError(path, "no rows", kind="annotation", sample=what)
    return rows


def _to_cam(points_world_mm: np.ndarray) -> np.ndarray:
    hom = np.concatenate([points_world_mm, np.ones((len(points_world_mm), 1))], axis=1)
    return (hom @ FHB_CAM_EXTR.T)[:, :3]


class FHBDataset(HandCropDataset):
    """FHB- samples as the shared sample dict (see :mod:`examples.dhanet.data`).

    Args:
        root: FHB root (see module doc).
        split: ``'train'`` (subjects 1, 3, 4), ``'test'`` (2, 5, 6) or ``'val'``.
        contact_mm: keep frames with an object vertex within this distance of a joint.
        ncomps: length of the (zero) PCA part of ``hand_pose``, as the other loaders.
        val_every: hold out every n-th training sequence as ``'val'`` (``None``: none).
        augment, flip_left, seed, out_size, scale_factor: see :func:`make_sample`.
        max_samples: keep only the first ``max_samples`` frames.
    """

    name = "fhb"

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        *,
        contact_mm: float = 10.0,
        ncomps: int = 30,
        val_every: int | None = None,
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
            no_val="FHB- has subjects 1,3,4 / 2,5,6 only",
            ncomps=ncomps,
            augment=augment,
            flip_left=flip_left,
            seed=seed,
            out_size=out_size,
            scale_factor=scale_factor,
        )
        video = require_dir(self.root / "Video_files", self.name, _LAYOUT)
        skel_root = require_dir(self.root / "Hand_pose_annotation_v1", self.name, _LAYOUT)
        obj_root = require_dir(self.root / "Object_6D_pose_annotation_v1_1", self.name, _LAYOUT)
        models_root = require_dir(self.root / "Object_models", self.name, _LAYOUT)
        self.video_root = video
        subjects = TEST_SUBJECTS if split == "test" else TRAIN_SUBJECTS
        self.models: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.frames: list[dict[str, Any]] = []
        seq_counter = 0
        for subject in subjects:
            sdir = obj_root / subject
            if not sdir.is_dir():
                continue
            for action_dir in sorted(p for p in sdir.iterdir() if p.is_dir()):
                obj_name = "_".join(action_dir.name.split("_")[1:])
                for seq_dir in sorted(p for p in action_dir.iterdir() if p.is_dir()):
                    seq_counter += 1
                    if split != "test" and val_every:
                        held = seq_counter % val_every == 0
                        if held != (split == "val"):
                            continue
                    tag = f"{subject}/{action_dir.name}/{seq_dir.name}"
                    poses = _read_table(seq_dir / "object_pose.txt", 16, tag)
                    skels = _read_table(
                        skel_root / subject / action_dir.name / seq_dir.name / "skeleton.txt",
                        63,
                        tag,
                    )
                    model = self._model(models_root, obj_name, tag)
                    for frame in sorted(set(poses) & set(skels)):
                        joints = _to_cam(skels[frame].reshape(21, 3)[list(FHB_TO_MANOPTH)])
                        T = poses[frame].reshape(4, 4).T
                        verts = _to_cam(model[0] * 1000.0 @ T[:3, :3].T + T[:3, 3])
                        d2 = ((verts[:, None] - joints[None]) ** 2).sum(-1).min()
                        if d2 > contact_mm**2:
                            continue
                        self.frames.append(
                            {"tag": tag, "frame": frame, "joints": joints, "T": T, "obj": obj_name}
                        )

        if max_samples is not None:
            self.frames = self.frames[:max_samples]

    def _model(
        self, models_root: Path, name: str, tag: str
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if name not in self.models:
            verts, faces = load_ply(models_root / f"{name}_model" / f"{name}_model.ply", tag)
            pts = sample_surface(verts, faces, 600, np.random.default_rng((self.seed, len(name))))
            self.models[name] = (verts, faces, pts.astype(np.float64))
        return self.models[name]

    def load_raw(self, index: int) -> RawSample:
        """The sample ``index`` in camera coordinates (mm, OpenCV axes), before cropping."""
        check_index(index, len(self))
        info = self.frames[index]
        path = self.video_root / info["tag"] / "color" / f"color_{info['frame']:04d}.jpeg"
        image = load_image(path, index)
        verts, faces, pts = self.models[info["obj"]]
        T = info["T"]

        def to_cam(x: np.ndarray) -> np.ndarray:
            return _to_cam(x * 1000.0 @ T[:3, :3].T + T[:3, 3])

        return RawSample(
            image=image,
            K=FHB_CAM_INTR.copy(),
            joints_cam=info["joints"],
            obj_verts_cam=to_cam(verts),
            obj_faces=faces,
            obj_points_cam=to_cam(pts),
            side="right",
            sample_id=f"{info['tag']}/{info['frame']:04d}",
            dataset=self.name,
        )
