"""The quick run's pieces: the bounded wrist rotation of its easier synthetic set, the
mean-hand and mean-object reference predictors, the consistency of the hand targets with
the model; the whole ``quick`` command on tiny settings, and ``demo`` on its checkpoint."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from examples.dhanet import demo
from examples.dhanet.data import SyntheticDataset, collate
from examples.dhanet.data.io import load_pickle
from examples.dhanet.generate import generate
from examples.dhanet.grasp import random_rotation
from examples.dhanet.icosphere import icosphere
from examples.dhanet.metrics import mean_joint_error
from examples.dhanet.models import DHANet, DHANetConfig
from examples.dhanet.models.checkpoint import load_checkpoint
from examples.dhanet.quick import add_arguments, mean_hand_error, mean_object_error, run

SIZE = 64


def _angle_axis(R: np.ndarray) -> tuple[float, np.ndarray]:
    angle = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return angle, axis / max(np.linalg.norm(axis), 1e-12)


def test_wrist_rotation_bound_scales_the_angle_about_the_same_axis() -> None:
    full_rng, bound_rng = np.random.default_rng(5), np.random.default_rng(5)
    angles = []
    for _ in range(200):
        R_full = random_rotation(full_rng)
        R = random_rotation(bound_rng, 45.0)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        a_full, ax_full = _angle_axis(R_full)
        a, ax = _angle_axis(R)
        assert a == pytest.approx(a_full * 45.0 / 180.0, abs=1e-6)
        if 1.0 < a_full < 179.0:
            np.testing.assert_allclose(ax, ax_full, atol=1e-6)
        angles.append(a)
    assert max(angles) <= 45.0 + 1e-9 and max(angles) > 35.0
    # the bound does not change how far the generator advances (frames stay seed-stable)
    assert full_rng.random() == bound_rng.random()


def test_bounded_set_records_the_bound_and_stays_close_to_rest(tmp_path: Path) -> None:
    generate(
        tmp_path,
        3,
        seed=1,
        image_size=SIZE,
        val_frac=0.0,
        test_frac=0.0,
        progress=False,
        max_wrist_angle=10.0,
    )
    for i in range(3):
        meta = load_pickle(tmp_path / "train" / "meta" / f"{i:08d}.pkl", i)
        assert meta["max_wrist_angle_deg"] == 10.0
        assert np.degrees(np.linalg.norm(meta["hand_global_rot"])) <= 10.0 + 1e-6
    with pytest.raises(ValueError, match="max_wrist_angle"):
        generate(tmp_path, 3, max_wrist_angle=0.0, progress=False)


@pytest.fixture(scope="module")
def tiny_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("quick_set")
    generate(root, 10, seed=2, image_size=SIZE, val_frac=0.2, test_frac=0.2, progress=False)
    return root


def test_mean_hand_error_is_the_constant_mean_predictor(tiny_set: Path) -> None:
    train, test = SyntheticDataset(tiny_set, "train"), SyntheticDataset(tiny_set, "test")
    joints = np.stack([train[i]["hand_joints3d"].numpy() for i in range(len(train))])
    gt = np.stack([test[i]["hand_joints3d"].numpy() for i in range(len(test))])
    mean = joints.mean(0)
    expect = np.linalg.norm((mean - mean[:1])[None] - (gt - gt[:, :1]), axis=-1).mean()
    assert mean_hand_error(train, test) == pytest.approx(float(expect), rel=1e-5)
    with pytest.raises(ValueError, match="train_set, test_set"):
        mean_hand_error(train, [])  # type: ignore[arg-type]


def test_mean_object_error_is_the_constant_sphere_predictor(tiny_set: Path) -> None:
    train, test = SyntheticDataset(tiny_set, "train"), SyntheticDataset(tiny_set, "test")
    pts = np.stack([train[i]["obj_points3d"].numpy() for i in range(len(train))]).astype(float)
    cent = pts.mean(1, keepdims=True)
    radius = np.sqrt(((pts - cent) ** 2).sum(-1).mean(1)).mean()
    sphere = icosphere(3)[0].astype(float) * radius + cent.mean(0)
    errs = []
    for i in range(len(test)):
        gt = test[i]["obj_points3d"].numpy().astype(float)
        d2 = ((sphere[:, None] - gt[None]) ** 2).sum(-1)
        errs.append(d2.min(1).mean() + d2.min(0).mean())
    assert mean_object_error(train, test) == pytest.approx(float(np.mean(errs)), rel=1e-4)


def test_hand_targets_are_in_the_model_frame(tiny_set: Path) -> None:
    """Regression guard of the target pipeline: the model's MANO layer fed the sample's own
    ``hand_pose`` (global rotation + 30 PCA) and ``hand_betas`` reproduces the root-relative
    ``hand_joints3d`` / ``hand_verts3d`` targets (same frame, axes, units, joint order) up to
    the PCA truncation; without the global rotation it does not."""
    ds = SyntheticDataset(tiny_set, "train")
    batch = collate([ds[i] for i in range(len(ds))])
    layer = DHANet(DHANetConfig(variant="baseline", width=8, k=4)).hand_layer
    with torch.no_grad():
        out = layer(batch["hand_pose"].float(), batch["hand_betas"].float())
        pose0 = batch["hand_pose"].float().clone()
        pose0[:, :3] = 0
        out0 = layer(pose0, batch["hand_betas"].float())
    assert bool(batch["has_hand_pose"].all())
    assert float(batch["hand_joints3d"][:, 0].abs().max()) == 0.0
    assert float(mean_joint_error(out.joints, batch["hand_joints3d"]).max()) < 3.0
    assert float((out.verts - batch["hand_verts3d"]).norm(dim=-1).mean()) < 3.0
    assert float(mean_joint_error(out0.joints, batch["hand_joints3d"]).mean()) > 20.0


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    """The whole ``quick`` command on tiny settings: 10 frames at 128 px (8 train, 1 val,
    1 test), both variants, one epoch each (DHANet from the baseline, as the default)."""
    root = tmp_path_factory.mktemp("quick_e2e")
    data, out = root / "data", root / "runs"
    generate(data, 10, seed=0, image_size=128, progress=False, max_wrist_angle=45.0)
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(
        [
            *("--data", str(data), "--out", str(out), "--num", "10", "--epochs", "1"),
            *("--batch-size", "4", "--warmup-steps", "1", "--refine-frames", "0"),
            "--no-progress",
        ]
    )
    before = torch.get_num_threads()
    try:
        text = run(args)
    finally:
        torch.set_num_threads(before)
    return data, out, text


def test_quick_command_writes_the_table_summary_and_renders(
    quick_run: tuple[Path, Path, str],
) -> None:
    data, out, text = quick_run
    assert "Baseline" in text and "Baseline+1+2(H)" in text and "mean training hand" in text
    assert (out / "table.txt").read_text() == text
    summary = json.loads((out / "summary.json").read_text())
    assert [label for label, _ in summary["rows"]] == ["Baseline", "Baseline+1+2(H)"]
    train, test = SyntheticDataset(data, "train"), SyntheticDataset(data, "test")
    assert summary["mean_hand_error_mm"] == pytest.approx(mean_hand_error(train, test))
    assert summary["mean_object_error_mm2"] == pytest.approx(mean_object_error(train, test))
    assert summary["recipe"]["decay"] == "cosine"
    for variant in ("baseline", "dhgc-ihgc-h"):
        assert (out / variant / "best.pt").is_file()
        assert list((out / variant / "eval" / "renders").glob("*.png"))
        assert list((out / variant / "eval" / "meshes").glob("*.obj"))
    # DHANet started from the trained baseline: its run records the checkpoint
    state = load_checkpoint(out / "dhgc-ihgc-h" / "best.pt")
    assert state["train"]["init_from"] == str(out / "baseline" / "best.pt")
    assert state["train"]["stages"][0]["decay"] == "cosine"


def test_demo_writes_meshes_and_picture(quick_run: tuple[Path, Path, str], tmp_path: Path) -> None:
    data, out, _ = quick_run
    image = sorted((data / "train" / "rgb").glob("*.jpg"))[0]
    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    args = parser.parse_args(
        [
            *("--checkpoint", str(out / "dhgc-ihgc-h" / "best.pt"), "--image", str(image)),
            *("--out", str(tmp_path / "demo"), "--device", "cpu"),
        ]
    )
    result = demo.run(args)
    assert [Path(m).name for m in result["meshes"]] == [
        f"{image.stem}_hand.obj",
        f"{image.stem}_object.obj",
    ]
    for m in result["meshes"]:
        lines = Path(m).read_text().splitlines()
        assert sum(line.startswith("v ") for line in lines) in (778, 642)
        assert any(line.startswith("f ") for line in lines)
    assert Path(result["png"]).is_file() and Path(result["png"]).stat().st_size > 0
    with pytest.raises(FileNotFoundError, match="image"):
        demo.run(parser.parse_args(["--checkpoint", args.checkpoint, "--image", str(tmp_path)]))


def test_ablation_command_writes_mean_and_spread_per_variant(
    quick_run: tuple[Path, Path, str], tmp_path: Path
) -> None:
    from examples.dhanet import ablation

    data, _, _ = quick_run
    parser = argparse.ArgumentParser()
    ablation.add_arguments(parser)
    results_md = tmp_path / "results.md"
    args_list = [
        *("--data", str(data), "--out", str(tmp_path / "abl"), "--results", str(results_md)),
        *("--num", "10", "--epochs", "1", "--batch-size", "4", "--warmup-steps", "1"),
        *("--refine-frames", "0", "--seeds", "0,1"),
        *("--variants", "baseline,dhgc-h,dhgc-ihgc-l"),
        "--no-progress",
    ]
    args = parser.parse_args(args_list)
    before = torch.get_num_threads()
    try:
        results = ablation.run(args)
    finally:
        torch.set_num_threads(before)
    assert sorted(results) == ["baseline", "dhgc-h", "dhgc-ihgc-l"]
    assert [r["seed"] for r in results["dhgc-h"]] == [0, 1]
    text = results_md.read_text()
    assert "## Ablation" in text and "Hardware:" in text and "Command:" in text
    assert "Baseline+1(H)" in text and "±" in text and "mean training hand" in text
    assert "Baseline+1+2(L)" in text  # DHANet on the hyperboloid: its own row
    # every row was fine-tuned from its seed's trained baseline
    for seed in (0, 1):
        state = load_checkpoint(tmp_path / "abl" / f"seed{seed}" / "dhgc-h" / "best.pt")
        assert state["train"]["init_from"] == str(
            tmp_path / "abl" / f"seed{seed}" / "base" / "best.pt"
        )

    # a second ablation fine-tunes from the first one's baselines, which must match its recipe
    again = [*args_list, "--baselines", str(tmp_path / "abl"), "--variants", "dhgc-h"]
    again[again.index("--out") + 1] = str(tmp_path / "abl2")
    reused = ablation.run(parser.parse_args(again))
    assert [r["seed"] for r in reused["dhgc-h"]] == [0, 1]
    assert not (tmp_path / "abl2" / "seed0" / "base").exists()
    again[again.index("--epochs") + 1] = "2"
    with pytest.raises(ValueError, match="baselines"):
        ablation.run(parser.parse_args(again))
