"""Augmentation keeps image, intrinsics, 2-D and 3-D targets consistent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from examples.dhanet.data import HO3DDataset
from examples.dhanet.data.tiny import write_tiny_ho3d
from examples.dhanet.data.transforms import (
    AugmentConfig,
    RawSample,
    axis_angle_matrix,
    make_sample,
    matrix_axis_angle,
    project,
)
from examples.dhanet.hand import HandLayer, load_bundled_hand

K = np.array([[480.0, 0.0, 128.0], [0.0, 470.0, 126.0], [0.0, 0.0, 1.0]])


def _dot_sample(rng: np.random.Generator, side: str = "right", size: int = 256) -> RawSample:
    """21 points in front of the camera, drawn as bright 5 x 5 squares on a dark image."""
    joints = np.stack(
        [rng.uniform(-60, 60, 21), rng.uniform(-60, 60, 21), rng.uniform(450, 550, 21)], 1
    )
    uv = project(joints, K)
    img = np.full((size, size, 3), 20, np.uint8)
    for u, v in np.round(uv).astype(int):
        img[max(v - 2, 0) : v + 3, max(u - 2, 0) : u + 3] = 250
    obj = joints[:8] + rng.normal(0, 10, (8, 3))
    return RawSample(
        image=img,
        K=K,
        joints_cam=joints,
        side=side,
        sample_id="x",
        dataset="test",
        obj_verts_cam=obj,
        obj_faces=np.array([[0, 1, 2]]),
        obj_points_cam=np.repeat(obj, 75, axis=0),
    )


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("side", ["right", "left"])
def test_projected_3d_matches_2d_after_augmentation(seed: int, side: str) -> None:
    rng = np.random.default_rng(seed)
    raw = _dot_sample(rng, side)
    s = make_sample(raw, augment=AugmentConfig(), rng=rng, crop="full")
    root = s["root_joint_cam"].numpy()
    uv = project(s["hand_joints3d"].numpy() + root, s["K"].numpy())
    np.testing.assert_allclose(uv, s["hand_joints2d"].numpy(), atol=1e-3)
    # Rigid in 3-D: bone lengths and the root depth (rotation about the optical axis) are kept.
    j = raw.joints_cam
    np.testing.assert_allclose(
        np.linalg.norm(s["hand_joints3d"].numpy(), axis=1),
        np.linalg.norm(j - j[0], axis=1),
        rtol=1e-5,
    )
    assert root[2] == pytest.approx(j[0, 2], rel=1e-6)
    Kn = s["K"].numpy()
    assert Kn[0, 1] == 0 and Kn[1, 0] == 0 and Kn[2].tolist() == [0, 0, 1]


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("crop", ["full", "hand"])
def test_image_content_follows_the_targets(seed: int, crop: str) -> None:
    rng = np.random.default_rng(seed)
    raw = _dot_sample(rng, "left" if seed % 2 else "right")
    cfg = AugmentConfig(brightness=0.1, contrast=0.1, saturation=0.1)
    s = make_sample(raw, augment=cfg, rng=rng, crop=crop, out_size=128)
    img = (s["image"].numpy() + 0.5).mean(0)  # (H, W) in [0, 1]
    uv = np.round(s["hand_joints2d"].numpy()).astype(int)
    inside = (uv >= 0).all(1) & (uv < 128).all(1)
    assert inside.sum() >= 5
    vals = img[uv[inside, 1], uv[inside, 0]]
    assert (vals > 0.5).mean() >= 0.9, vals  # every visible dot is under its 2-D target
    assert img.mean() < 0.3


def test_no_augmentation_is_identity_on_a_256_image() -> None:
    raw = _dot_sample(np.random.default_rng(0))
    s = make_sample(raw)
    np.testing.assert_array_equal(
        ((s["image"] + 0.5) * 255).round().byte().permute(1, 2, 0), raw.image
    )
    np.testing.assert_allclose(s["K"], K, atol=1e-4)
    np.testing.assert_allclose(s["hand_joints2d"], project(raw.joints_cam, K), atol=1e-3)


def test_augmentation_varies_but_follows_torch_seed(tmp_path: Path) -> None:
    write_tiny_ho3d(tmp_path, tmp_path / "ycb", seqs=("A",), frames=1)
    assets = load_bundled_hand()
    ds = HO3DDataset(
        tmp_path,
        "train",
        ycb_root=tmp_path / "ycb",
        hand_assets=assets,
        ncomps=45,
        val_every=None,
        augment=AugmentConfig(),
    )
    torch.manual_seed(0)
    a, b = ds[0], ds[0]
    torch.manual_seed(0)
    c = ds[0]
    assert not torch.allclose(a["hand_joints2d"], b["hand_joints2d"])
    torch.testing.assert_close(a["hand_joints2d"], c["hand_joints2d"])
    # The rotated global pose still drives the hand layer onto the rotated vertices.
    layer = HandLayer(assets, ncomps=45)
    for s in (a, b):
        out = layer(s["hand_pose"][None], s["hand_betas"][None])
        torch.testing.assert_close(out.verts[0], s["hand_verts3d"], atol=2e-2, rtol=0)


def test_axis_angle_round_trip() -> None:
    rng = np.random.default_rng(0)
    for aa in [*rng.normal(0, 1, (20, 3)), np.array([np.pi - 1e-7, 0, 0]), np.zeros(3)]:
        R = axis_angle_matrix(aa)
        np.testing.assert_allclose(axis_angle_matrix(matrix_axis_angle(R)), R, atol=1e-6)


def test_invalid_arguments() -> None:
    raw = _dot_sample(np.random.default_rng(0))
    with pytest.raises(ValueError, match="crop"):
        make_sample(raw, crop="centre")
    with pytest.raises(ValueError, match="rng"):
        make_sample(raw, augment=AugmentConfig())


def test_set_epoch_makes_augmentation_a_function_of_seed_index_epoch(tmp_path: Path) -> None:
    write_tiny_ho3d(tmp_path, tmp_path / "ycb", seqs=("A",), frames=1)
    ds = HO3DDataset(tmp_path, "train", val_every=None, augment=AugmentConfig(), seed=7)
    ds.set_epoch(3)
    a = ds[0]["hand_joints2d"]
    torch.manual_seed(123)  # the global generator no longer matters
    torch.testing.assert_close(ds[0]["hand_joints2d"], a)
    ds.set_epoch(4)
    assert not torch.allclose(ds[0]["hand_joints2d"], a)


def test_all_loaders_share_the_constructor_options(tmp_path: Path) -> None:
    from examples.dhanet.data import FHBDataset, ObManDataset, SyntheticDataset
    from examples.dhanet.data.tiny import write_tiny_fhb, write_tiny_obman

    write_tiny_obman(tmp_path / "ob", n=3, shapenet=False)
    write_tiny_ho3d(tmp_path / "ho", tmp_path / "ycb", seqs=("A",), frames=3)
    write_tiny_fhb(tmp_path / "fhb", frames=3)
    kw = {"augment": AugmentConfig(), "max_samples": 1, "seed": 1}
    sets = [
        ObManDataset(tmp_path / "ob", "train", **kw),
        SyntheticDataset(tmp_path / "ob", "train", **kw),
        HO3DDataset(tmp_path / "ho", "train", val_every=None, **kw),
        FHBDataset(tmp_path / "fhb", "train", **kw),
    ]
    for ds in sets:
        assert len(ds) == 1
        s = ds[0]
        assert s["hand_pose"].shape == (33,)  # 3 + ncomps everywhere, zeros where unknown
        uv = project(s["hand_joints3d"].numpy() + s["root_joint_cam"].numpy(), s["K"].numpy())
        np.testing.assert_allclose(uv, s["hand_joints2d"].numpy(), atol=1e-3)
