"""ObMan loader on tiny data sets written in the real layout and keys."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from examples.dhanet.data import ObManDataset, collate
from examples.dhanet.data.io import CorruptFileError, LayoutError, MissingFileError
from examples.dhanet.data.tiny import write_tiny_obman
from examples.dhanet.data.transforms import project

KEYS = {
    "image",
    "hand_verts3d",
    "hand_joints3d",
    "hand_joints2d",
    "hand_betas",
    "hand_pose",
    "obj_verts3d",
    "obj_faces",
    "obj_points3d",
    "root_joint_cam",
    "K",
    "side",
    "sample_id",
    "dataset",
    "has_hand_pose",
    "has_hand_betas",
    "has_hand_verts",
    "has_hand_joints3d",
    "has_obj_verts",
}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    root = tmp_path_factory.mktemp("obman")
    return root, write_tiny_obman(root, n=4, left_every=2)


def _mirror(x: np.ndarray, side: str) -> np.ndarray:
    return x * np.array([-1.0, 1.0, 1.0]) if side == "left" else x


def test_targets_match_what_was_written(tiny: tuple[Path, list[dict]]) -> None:
    root, truth = tiny
    ds = ObManDataset(root, "train", shapenet_root=root / "ShapeNetCore.v2")
    assert len(ds) == 4
    for i, t in enumerate(truth):
        s = ds[i]
        assert set(s) == KEYS
        root_cam = _mirror(t["joints"][0], t["side"])
        # Metres in OpenGL axes on disk -> mm, OpenCV axes, wrist-relative in the sample.
        np.testing.assert_allclose(s["root_joint_cam"], root_cam, atol=1e-3)
        np.testing.assert_allclose(
            s["hand_joints3d"], _mirror(t["joints"], t["side"]) - root_cam, atol=1e-3
        )
        np.testing.assert_allclose(
            s["hand_verts3d"], _mirror(t["verts"], t["side"]) - root_cam, atol=1e-3
        )
        np.testing.assert_allclose(
            s["obj_verts3d"], _mirror(t["obj_verts"], t["side"]) - root_cam, atol=1e-3
        )
        assert s["image"].shape == (3, 256, 256) and s["image"].dtype == torch.float32
        assert float(s["image"].min()) >= -0.5 and float(s["image"].max()) <= 0.5
        assert s["obj_points3d"].shape == (600, 3) and s["obj_faces"].dtype == torch.int64
        assert s["side"] == "right" and s["dataset"] == "obman"
        assert s["has_hand_verts"] and s["has_obj_verts"] and not s["has_hand_pose"]
        # Real ObMan meta has no wrist rotation: only the PCA part of hand_pose is filled.
        with open(root / "train" / "meta" / f"{i:08d}.pkl", "rb") as f:
            pca = pickle.load(f)["pca_pose"]
        np.testing.assert_allclose(s["hand_pose"][3:], pca[:30], atol=1e-5)
        assert s["hand_pose"].shape == (33,) and not s["hand_pose"][:3].any()
        # The 2-D joints are the projections of the 3-D ones (also after the left flip).
        uv = project(s["hand_joints3d"].numpy() + s["root_joint_cam"].numpy(), s["K"].numpy())
        np.testing.assert_allclose(uv, s["hand_joints2d"], atol=1e-3)


def test_left_hands_are_mirrored_like_obman_train(tiny: tuple[Path, list[dict]]) -> None:
    root, truth = tiny
    i = next(k for k, t in enumerate(truth) if t["side"] == "left")
    flipped = ObManDataset(root, "train", shapenet_root=root / "ShapeNetCore.v2")[i]
    kept = ObManDataset(root, "train", shapenet_root=root / "ShapeNetCore.v2", flip_left=False)[i]
    assert kept["side"] == "left" and flipped["side"] == "right"
    torch.testing.assert_close(flipped["image"], kept["image"].flip(-1))
    torch.testing.assert_close(flipped["hand_joints2d"][:, 0], 255 - kept["hand_joints2d"][:, 0])
    torch.testing.assert_close(flipped["hand_verts3d"][:, 0], -kept["hand_verts3d"][:, 0])
    # Faces are reversed so that the mirrored object stays outward-oriented.
    torch.testing.assert_close(flipped["obj_faces"], kept["obj_faces"].flip(-1))


def test_obj_path_relative_to_root_and_point_fallback(tmp_path: Path) -> None:
    truth = write_tiny_obman(tmp_path, n=2, shapenet=False)
    ds = ObManDataset(tmp_path, "train")
    s = ds[1]
    root = truth[1]["joints"][0]
    np.testing.assert_allclose(s["obj_verts3d"], truth[1]["obj_verts"] - root, atol=1e-3)
    # No surface_points.pkl: 600 points sampled from the mesh, deterministically.
    assert s["obj_points3d"].shape == (600, 3)
    torch.testing.assert_close(s["obj_points3d"], ds[1]["obj_points3d"])


def test_collate_pads_objects_with_masks(tiny: tuple[Path, list[dict]]) -> None:
    root, _ = tiny
    ds = ObManDataset(root, "train", shapenet_root=root / "ShapeNetCore.v2")
    a, b = ds[0], ds[1]
    b["obj_verts3d"], b["obj_faces"] = b["obj_verts3d"][:10], b["obj_faces"][:4]
    batch = collate([a, b])
    assert batch["image"].shape == (2, 3, 256, 256)
    n = a["obj_verts3d"].shape[0]
    assert batch["obj_verts3d"].shape == (2, n, 3)
    assert batch["obj_verts_mask"].sum(1).tolist() == [n, 10]
    assert batch["obj_faces_mask"].sum(1).tolist() == [a["obj_faces"].shape[0], 4]
    torch.testing.assert_close(batch["obj_verts3d"][1, :10], b["obj_verts3d"])
    assert batch["side"] == ["right", "right"] and batch["has_obj_verts"].dtype == torch.bool
    with pytest.raises(ValueError, match="samples"):
        collate([])


def test_wrong_layout_names_the_expected_folder(tmp_path: Path) -> None:
    with pytest.raises(LayoutError, match=r"train"):
        ObManDataset(tmp_path, "train")
    (tmp_path / "train" / "meta").mkdir(parents=True)
    with pytest.raises(LayoutError, match=r"train/rgb"):
        ObManDataset(tmp_path, "train")
    with pytest.raises(ValueError, match="split"):
        ObManDataset(tmp_path, "training")


def test_missing_and_corrupt_files_name_file_and_index(tmp_path: Path) -> None:
    write_tiny_obman(tmp_path, n=3)
    ds = ObManDataset(tmp_path, "train", shapenet_root=tmp_path / "ShapeNetCore.v2")
    img = tmp_path / "train" / "rgb" / "00000001.jpg"
    img.unlink()
    with pytest.raises(
        MissingFileError, match=r"sample 1: missing image .*00000001\.jpg: no such file"
    ):
        ds[1]
    img.write_bytes(b"not a jpeg")
    with pytest.raises(
        CorruptFileError, match=r"sample 1: image .*00000001\.jpg: cannot be decoded"
    ):
        ds[1]
    meta = tmp_path / "train" / "meta" / "00000002.pkl"
    meta.write_bytes(b"\x80\x04garbage")
    with pytest.raises(
        CorruptFileError, match=r"sample 2: meta pickle .*00000002\.pkl: not a complete pickle"
    ):
        ds[2]
    with open(meta, "wb") as f:
        pickle.dump({"coords_3d": np.zeros((21, 3))}, f)
    with pytest.raises(
        CorruptFileError, match=r"sample 2: meta pickle .*00000002\.pkl: lacks the key"
    ):
        ds[2]
    model = (
        tmp_path / "ShapeNetCore.v2" / "02876657" / f"{0:032x}" / "models" / "model_normalized.pkl"
    )
    model.unlink()
    with pytest.raises(
        MissingFileError,
        match=r"sample 0: missing mesh pickle .*model_normalized\.pkl: no such file, nor "
        r"model_normalized\.obj",
    ):
        ds[0]


def test_hand_crop_as_obman_train(tiny: tuple[Path, list[dict]]) -> None:
    """``crop='hand'``: a square of 2.2 x the larger side of the 2-D joints' box, centred on
    the box centre truncated to whole pixels (obman_train's get_annot_center/scale)."""
    root, _ = tiny
    full = ObManDataset(root, "train", shapenet_root=root / "ShapeNetCore.v2")
    hand = ObManDataset(root, "train", shapenet_root=root / "ShapeNetCore.v2", crop="hand")
    for i in range(2):
        a, b = full[i], hand[i]
        assert b["image"].shape == (3, 256, 256)
        j = a["hand_joints2d"].double().numpy()  # full frame: the stored 256 x 256 pixels
        lo, hi = j.min(0), j.max(0)
        centre, side = np.trunc((lo + hi) / 2), 2.2 * (hi - lo).max()
        expected = (j - centre) * (256 / side) + 255 / 2
        np.testing.assert_allclose(b["hand_joints2d"].double().numpy(), expected, atol=1e-3)
        torch.testing.assert_close(b["hand_joints3d"], a["hand_joints3d"])  # 3-D unchanged
        K = b["K"].double().numpy()
        np.testing.assert_allclose(
            project(b["hand_joints3d"].double().numpy() + b["root_joint_cam"].double().numpy(), K),
            b["hand_joints2d"].double().numpy(),
            atol=1e-2,
        )
    with pytest.raises(ValueError, match="crop"):
        ObManDataset(root, "train", crop="box")
