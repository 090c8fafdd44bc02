"""The synthetic generator: round trip through the ObMan loader, grasp quality, determinism,
resume, CLI and preview."""

from __future__ import annotations

import hashlib
import pickle
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from examples.dhanet.__main__ import main
from examples.dhanet.data import SyntheticDataset
from examples.dhanet.data.transforms import project
from examples.dhanet.generate import SPLITS, _worker_state, generate, make_scene
from examples.dhanet.grasp import grasp_object
from examples.dhanet.hand import HandLayer, load_bundled_hand
from examples.dhanet.raster import concat_meshes, render
from examples.dhanet.shapes import CATEGORIES, random_shape

SIZE = 128


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "preview.png"
    }


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    """The generator's ops are tiny: one torch thread is faster (and restored afterwards)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _dilate(mask: np.ndarray) -> np.ndarray:
    """3 x 3 binary dilation."""
    p = np.pad(mask, 1)
    h, w = mask.shape
    return np.any([p[i : i + h, j : j + w] for i in range(3) for j in range(3)], axis=0)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("synthetic")
    stats = generate(root, 5, seed=3, image_size=SIZE, val_frac=0.2, test_frac=0.2, progress=False)
    assert stats["written"] == 5 and stats["splits"] == {"train": 3, "val": 1, "test": 1}
    return root


def test_round_trip_targets_land_on_the_rendered_hand(dataset: Path) -> None:
    layer30 = HandLayer(load_bundled_hand(), ncomps=30)
    hand_layer, components = _worker_state()
    for split in SPLITS:
        ds = SyntheticDataset(dataset, split)
        for i in range(len(ds)):
            s = ds[i]
            assert s["image"].shape == (3, SIZE, SIZE) and s["has_hand_pose"]
            # Re-create the scene from its seed to get the generator's own face ids.
            rng = np.random.default_rng((3, SPLITS.index(split), i))
            scene = make_scene(
                hand_layer,
                components,
                rng,
                image_size=SIZE,
                sample_name=f"{split}_{i:08d}",
            )
            fid = scene.face_id
            hand = (fid >= 0) & (fid < scene.n_hand_faces)
            # The stored ObMan-style segmentation is the render's face-id partition.
            with Image.open(dataset / split / "segm" / f"{i:08d}.png") as im:
                seg = np.array(im)[..., 2]
            np.testing.assert_array_equal(seg == 22, hand)
            np.testing.assert_array_equal(seg == 100, fid >= scene.n_hand_faces)
            root = s["root_joint_cam"].numpy()
            K = s["K"].numpy()
            uv = np.round(project(s["hand_joints3d"].numpy() + root, K)).astype(int)
            assert ((uv >= 0) & (uv < SIZE)).all(), "hand off-screen"
            # Fingertip joints are surface vertices: allow one pixel of silhouette rounding.
            on_hand = _dilate(hand)[uv[:, 1], uv[:, 0]]
            on_any = _dilate(fid >= 0)[uv[:, 1], uv[:, 0]]
            assert on_any.all() and on_hand.mean() >= 0.3, on_hand
            # The loaded geometry re-renders to the silhouettes of the stored frame.
            v, f, c = concat_meshes(
                [
                    (
                        (s["hand_verts3d"].numpy() + root) / 1000,
                        hand_layer.faces.numpy(),
                        np.ones((778, 3)),
                    ),
                    (
                        (s["obj_verts3d"].numpy() + root) / 1000,
                        s["obj_faces"].numpy(),
                        np.ones((len(s["obj_verts3d"]), 3)),
                    ),
                ]
            )
            r = render(v, f, c, K, (SIZE, SIZE))
            iou = (r.mask & (fid >= 0)).sum() / (r.mask | (fid >= 0)).sum()
            assert iou > 0.99
            same_part = (r.face_id < scene.n_hand_faces) == (fid < scene.n_hand_faces)
            assert same_part[r.mask & (fid >= 0)].mean() > 0.99
            # The visible surface at each joint's pixel lies in front of the joint (joints are
            # inside the hand or on its skin), so a joint off the hand is hidden, not misplaced.
            z = (s["hand_joints3d"].numpy() + root)[:, 2] / 1000
            d = np.min(
                [
                    r.depth[np.clip(uv[:, 1] + a, 0, SIZE - 1), np.clip(uv[:, 0] + b, 0, SIZE - 1)]
                    for a in (-1, 0, 1)
                    for b in (-1, 0, 1)
                ],
                axis=0,
            )
            assert (d < z + 0.005).all(), d - z
            # Every joint lands on hand pixels unless the object is in front of it there.
            occluded = (fid[uv[:, 1], uv[:, 0]] >= scene.n_hand_faces) & (
                r.depth[uv[:, 1], uv[:, 0]] < z
            )
            assert (on_hand | occluded).all(), (on_hand, occluded)
            # The stored JPEG is the scene's image; the hand pose drives the hand layer.
            img = ((s["image"].permute(1, 2, 0).numpy() + 0.5) * 255).astype(np.float64)
            assert np.abs(img - scene.image).mean() < 8.0  # JPEG of a noisy image; unrelated ~50
            out = layer30(s["hand_pose"][None], s["hand_betas"][None])
            err = (out.verts[0] - s["hand_verts3d"]).norm(dim=1).mean()
            assert err < 5.0  # mm: 30 of 45 PCA components kept
            # The surface points lie on the object mesh's bounding box.
            lo, hi = s["obj_verts3d"].min(0).values, s["obj_verts3d"].max(0).values
            assert ((s["obj_points3d"] >= lo - 1e-2) & (s["obj_points3d"] <= hi + 1e-2)).all()


def test_deterministic_for_a_seed_and_resumable(dataset: Path, tmp_path: Path) -> None:
    generate(
        tmp_path / "a", 5, seed=3, image_size=SIZE, val_frac=0.2, test_frac=0.2, progress=False
    )
    assert _digest(tmp_path / "a") == _digest(dataset)
    # Resume: remove a frame's meta (the commit marker); only that frame is made again.
    (tmp_path / "a" / "train" / "meta" / "00000001.pkl").unlink()
    stats = generate(
        tmp_path / "a", 5, seed=3, image_size=SIZE, val_frac=0.2, test_frac=0.2, progress=False
    )
    assert stats["written"] == 1 and stats["skipped"] == 4
    assert _digest(tmp_path / "a") == _digest(dataset)
    assert not list((tmp_path / "a").rglob("*.tmp"))
    other = generate(
        tmp_path / "b", 1, seed=4, image_size=SIZE, val_frac=0, test_frac=0, progress=False
    )
    assert other["written"] == 1
    a = (dataset / "train" / "rgb" / "00000000.jpg").read_bytes()
    assert (tmp_path / "b" / "train" / "rgb" / "00000000.jpg").read_bytes() != a


def test_cli_with_preview_and_workers(tmp_path: Path) -> None:
    stats = main(
        [
            "generate-data",
            "--out",
            str(tmp_path),
            "--num",
            "3",
            "--seed",
            "1",
            "--image-size",
            "64",
            "--val-frac",
            "0",
            "--test-frac",
            "0",
            "--workers",
            "2",
            "--preview",
        ]
    )
    assert stats["written"] == 3
    with Image.open(tmp_path / "preview.png") as im:
        assert im.size == (64 * 6, 64)  # 3 frames, plain and annotated
    serial = generate(
        tmp_path / "serial", 3, seed=1, image_size=64, val_frac=0, test_frac=0, progress=False
    )
    assert serial["written"] == 3
    assert _digest(tmp_path / "serial") == {
        k: v for k, v in _digest(tmp_path).items() if not k.startswith("serial")
    }


@pytest.mark.parametrize("category", CATEGORIES)
def test_grasp_touches_with_little_penetration(category: str) -> None:
    layer = HandLayer(load_bundled_hand(), use_pca=False, center_idx=0)
    fingers = []
    for k in range(3):
        rng = np.random.default_rng((CATEGORIES.index(category), k))
        shape = random_shape(category, rng)
        g = grasp_object(layer, np.clip(rng.normal(0, 1, 10), -2.5, 2.5), shape, rng)
        local = (g.verts - g.center) @ g.R / 1000.0
        d = shape.sdf(local) * 1000.0
        assert g.penetration_mm == pytest.approx(max(0.0, -d.min()), abs=1e-6)
        assert g.penetration_mm < 3.0  # the contact threshold is a 1 mm squeeze
        assert (d < 2.0).sum() >= 3  # real contact, not a floating object
        fingers.append(g.contact_fingers)
    assert min(fingers) >= 1 and max(fingers) >= 3, fingers


def test_invalid_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="num"):
        generate(tmp_path, 0)
    with pytest.raises(ValueError, match="image_size"):
        generate(tmp_path, 1, image_size=8)
    with pytest.raises(ValueError, match="val_frac"):
        generate(tmp_path, 1, val_frac=0.6, test_frac=0.5)


def test_ground_truth_penetration_agrees_with_the_mesh_metric(dataset: Path) -> None:
    # Independent oracle: the evaluation metric works on the meshes (point-in-mesh), the
    # generator on analytic signed distances.
    from examples.dhanet.metrics import max_penetration_depth

    ds = SyntheticDataset(dataset, "train")
    for i in range(len(ds)):
        s = ds[i]
        got = float(
            max_penetration_depth(s["hand_verts3d"][None], s["obj_verts3d"][None], s["obj_faces"])
        )
        with open(dataset / "train" / "meta" / f"{i:08d}.pkl", "rb") as f:
            meta = pickle.load(f)
        assert got == pytest.approx(meta["grasp_penetration_mm"], abs=0.3)
        assert got < 3.0
