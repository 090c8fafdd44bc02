"""HO-3D v2 loader on tiny data sets written in the real layout and keys."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from examples.dhanet.data import HO3DDataset
from examples.dhanet.data.io import CorruptFileError, LayoutError, MissingFileError
from examples.dhanet.data.tiny import write_tiny_ho3d
from examples.dhanet.data.transforms import project
from examples.dhanet.hand import HandLayer, load_bundled_hand


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[dict]]:
    root = tmp_path_factory.mktemp("ho3d")
    truth = write_tiny_ho3d(root / "HO3D_v2", root / "ycb", seqs=("ABF10", "MC1"), frames=2)
    return root / "HO3D_v2", root / "ycb", truth


def test_train_targets_opengl_to_opencv_mm(tiny: tuple[Path, Path, list[dict]]) -> None:
    root, ycb, truth = tiny
    assets = load_bundled_hand()
    ds = HO3DDataset(root, "train", ycb_root=ycb, hand_assets=assets, val_every=None)
    assert len(ds) == 4
    for i, t in enumerate(truth):
        s = ds[i]
        r = t["joints"][0]
        np.testing.assert_allclose(s["root_joint_cam"], r, atol=1e-3)
        np.testing.assert_allclose(s["hand_joints3d"], t["joints"] - r, atol=1e-3)
        # Vertices from the hand layer driven by handPose/handBeta/handTrans (GL axes).
        np.testing.assert_allclose(s["hand_verts3d"], t["verts"] - r, atol=1e-2)
        np.testing.assert_allclose(s["obj_verts3d"], t["obj_verts"] - r, atol=1e-3)
        assert s["has_hand_verts"] and s["has_hand_pose"] and s["has_hand_joints3d"]
        assert s["image"].shape == (3, 256, 256)
        # Hand crop: the joints land inside the 256 x 256 crop, consistent with K.
        uv = project(s["hand_joints3d"].numpy() + s["root_joint_cam"].numpy(), s["K"].numpy())
        np.testing.assert_allclose(uv, s["hand_joints2d"], atol=1e-3)
        assert (uv > 0).all() and (uv < 255).all()
        # hand_pose = (global rotation in OpenCV axes, PCA coefficients) reproduces the hand.
        layer = HandLayer(assets, ncomps=45, flat_hand_mean=True)
        ds45 = HO3DDataset(
            root, "train", ycb_root=ycb, hand_assets=assets, ncomps=45, val_every=None
        )
        pose = ds45[i]["hand_pose"][None]
        out = layer(pose, torch.as_tensor(t["betas"][None], dtype=torch.float32))
        np.testing.assert_allclose(out.verts[0], t["verts"] - r, atol=1e-2)
        break


def test_without_mano_assets_no_vertices(tiny: tuple[Path, Path, list[dict]]) -> None:
    root, _, _ = tiny
    s = HO3DDataset(root, "train", val_every=None)[0]
    assert not s["has_hand_verts"] and not s["has_obj_verts"] and not s["has_hand_pose"]
    assert s["obj_verts3d"].shape == (0, 3) and s["hand_verts3d"].abs().sum() == 0


def test_val_holds_out_training_sequences(tiny: tuple[Path, Path, list[dict]]) -> None:
    root, _, _ = tiny
    train = HO3DDataset(root, "train", val_every=2)
    val = HO3DDataset(root, "val", val_every=2)
    assert len(train) == 2 and len(val) == 2
    assert {s.split("/")[0] for s in (train[0]["sample_id"], val[0]["sample_id"])} == {
        "ABF10",
        "MC1",
    }
    with pytest.raises(ValueError, match="val_every"):
        HO3DDataset(root, "val", val_every=None)


def test_evaluation_split_has_root_only(tmp_path: Path) -> None:
    truth = write_tiny_ho3d(tmp_path, tmp_path / "ycb", seqs=("SM1",), frames=2, split="test")
    ds = HO3DDataset(tmp_path, "test", ycb_root=tmp_path / "ycb", hand_assets=load_bundled_hand())
    s = ds[0]
    assert not s["has_hand_joints3d"] and not s["has_hand_verts"] and s["has_obj_verts"]
    np.testing.assert_allclose(s["root_joint_cam"], truth[0]["joints"][0], atol=1e-3)
    assert s["hand_joints3d"].abs().sum() == 0
    np.testing.assert_allclose(
        s["obj_verts3d"], truth[0]["obj_verts"] - truth[0]["joints"][0], atol=1e-3
    )


def test_bad_data(tmp_path: Path) -> None:
    with pytest.raises(LayoutError, match="train"):
        HO3DDataset(tmp_path, "train")
    write_tiny_ho3d(tmp_path, tmp_path / "ycb", seqs=("AB1",), frames=2)
    (tmp_path / "train" / "AB1" / "rgb" / "0001.png").unlink()
    ds = HO3DDataset(tmp_path, "train", ycb_root=tmp_path / "ycb", val_every=None)
    with pytest.raises(MissingFileError, match=r"sample 1: missing image .*0001\.png"):
        ds[1]
    (tmp_path / "train" / "AB1" / "meta" / "0000.pkl").write_bytes(b"junk")
    with pytest.raises(
        CorruptFileError, match=r"sample 0: meta pickle .*0000\.pkl: not a complete pickle"
    ):
        ds[0]
    (tmp_path / "ycb" / "models" / "003_cracker_box" / "textured_simple.obj").write_text("v 1 x\n")
    write_tiny_ho3d(tmp_path, tmp_path / "ycb2", seqs=("AB2",), frames=1)
    ds = HO3DDataset(tmp_path, "train", ycb_root=tmp_path / "ycb", val_every=None)
    with pytest.raises(CorruptFileError, match=r"textured_simple\.obj"):
        ds[len(ds) - 1]
