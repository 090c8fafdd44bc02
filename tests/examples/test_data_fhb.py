"""FHB- loader on tiny data sets written in the real layout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from examples.dhanet.data import FHBDataset
from examples.dhanet.data.io import CorruptFileError, LayoutError
from examples.dhanet.data.tiny import write_tiny_fhb
from examples.dhanet.data.transforms import project


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    root = tmp_path_factory.mktemp("fhb")
    return root, write_tiny_fhb(root, frames=3)


@pytest.mark.parametrize(("split", "subject"), [("train", "Subject_1"), ("test", "Subject_2")])
def test_subject_split_and_contact_filter(
    tiny: tuple[Path, list[dict]], split: str, subject: str
) -> None:
    root, truth = tiny
    ds = FHBDataset(root, split)
    expected = [t for t in truth if t["subject"] == subject and t["contact"]]
    assert len(ds) == len(expected) == 2  # the far-object frame is filtered out (10 mm)
    assert len(FHBDataset(root, split, contact_mm=1e9)) == 3
    for i, t in enumerate(expected):
        s = ds[i]
        assert s["sample_id"].startswith(subject) and s["dataset"] == "fhb"
        np.testing.assert_allclose(s["root_joint_cam"], t["joints"][0], atol=1e-3)
        np.testing.assert_allclose(s["hand_joints3d"], t["joints"] - t["joints"][0], atol=1e-3)
        assert not s["has_hand_verts"] and not s["has_hand_pose"] and s["has_obj_verts"]
        uv = project(s["hand_joints3d"].numpy() + s["root_joint_cam"].numpy(), s["K"].numpy())
        np.testing.assert_allclose(uv, s["hand_joints2d"], atol=1e-3)
        # The object is in contact: some vertex within 10 mm of a joint.
        d = np.linalg.norm(
            s["obj_verts3d"].numpy()[:, None] - s["hand_joints3d"].numpy()[None], axis=-1
        )
        assert d.min() <= 10.0


def test_val_needs_holdout_and_layout_errors(tmp_path: Path, tiny: tuple[Path, list[dict]]) -> None:
    with pytest.raises(ValueError, match="val_every"):
        FHBDataset(tiny[0], "val")
    with pytest.raises(LayoutError, match="Video_files"):
        FHBDataset(tmp_path, "train")


def test_corrupt_annotation_names_the_file(tmp_path: Path) -> None:
    write_tiny_fhb(tmp_path, frames=2)
    skel = tmp_path / "Hand_pose_annotation_v1" / "Subject_1" / "open_juice_bottle" / "1"
    (skel / "skeleton.txt").write_text("0 1 2 3\n")
    with pytest.raises(CorruptFileError, match=r"skeleton\.txt: line 1: expected 64 values"):
        FHBDataset(tmp_path, "train")
