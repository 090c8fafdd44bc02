"""The loss terms are the paper's with obman_train's weights, the synthetic-set fits are
named and behind a flag, object targets come from the sampled surface points, and the terms
a data set cannot provide are logged, never dropped silently."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from examples.dhanet.data import FHBDataset, HO3DDataset, ObManDataset, collate
from examples.dhanet.data.tiny import TinyDataset, write_tiny_fhb, write_tiny_ho3d, write_tiny_obman
from examples.dhanet.losses import (
    LossWeights,
    describe_terms,
    dhanet_loss,
    object_centroid_radius,
    target_coverage,
    term_names,
)
from examples.dhanet.models import DHANet, DHANetConfig
from examples.dhanet.train import TrainConfig, fit, schedule

pytestmark = pytest.mark.usefixtures("one_thread")

PAPER = ["hand_verts", "hand_joints", "hand_shape", "hand_pose_reg"]
OBJECT = ["obj_chamfer", "obj_trans", "obj_scale"]


@pytest.fixture(scope="module")
def batch_and_output() -> tuple[dict[str, Any], Any]:
    torch.manual_seed(0)
    model = DHANet(DHANetConfig(variant="baseline", width=4, k=4)).eval()
    batch = collate([TinyDataset(3, image=32)[i] for i in range(3)])
    with torch.no_grad():
        out = model(batch["image"])
    return batch, out


def test_default_terms_are_the_papers_with_obman_train_weights(batch_and_output) -> None:
    batch, out = batch_and_output
    w = LossWeights()
    assert {k: v for k, v in w.as_dict().items() if k != "init"} == {
        **dict.fromkeys(PAPER + OBJECT, 0.167),
        "hand_betas_fit": 0.0,
        "hand_pose_fit": 0.0,
    }
    total, parts = dhanet_loss(out, batch, w)
    assert list(parts) == PAPER + OBJECT == term_names(w, refined=False)
    # the shape and pose terms are regularisers towards zero, not fits to the ground truth
    torch.testing.assert_close(parts["hand_shape"], out.hand_betas.square().mean())
    torch.testing.assert_close(parts["hand_pose_reg"], out.hand_pose[:, 3:].square().mean())
    v = (out.hand_verts - batch["hand_verts3d"]).square().mean()
    torch.testing.assert_close(parts["hand_verts"], v)  # obman_train's mse_loss
    torch.testing.assert_close(total, sum(0.167 * p for p in parts.values()))
    _, fits = dhanet_loss(out, batch, w.with_fits())
    assert set(fits) == set(parts) | {"hand_betas_fit", "hand_pose_fit"}
    torch.testing.assert_close(
        fits["hand_betas_fit"], (out.hand_betas - batch["hand_betas"]).square().mean()
    )
    _, obj_only = dhanet_loss(out, batch, w, terms="object")
    assert list(obj_only) == OBJECT


def test_object_targets_are_the_sampled_surface_points(batch_and_output) -> None:
    """Translation and scale targets come from ``obj_points3d`` (obman_train's AtlasLoss),
    not from the mesh vertices: with the vertices moved away, the loss is unchanged."""
    batch, out = batch_and_output
    points = batch["obj_points3d"]
    cent, radius = object_centroid_radius(points)
    torch.testing.assert_close(cent, points.mean(1))
    torch.testing.assert_close(radius, (points - cent[:, None]).norm(dim=-1).amax(1))
    moved = dict(batch, obj_verts3d=batch["obj_verts3d"] + 100.0)
    _, a = dhanet_loss(out, batch)
    _, b = dhanet_loss(out, moved)
    for k in OBJECT:
        torch.testing.assert_close(a[k], b[k])
    exact = out._replace(obj_trans=cent, obj_scale=radius)
    _, c = dhanet_loss(exact, batch)
    assert float(c["obj_trans"]) == 0.0 and float(c["obj_scale"]) == 0.0


def test_old_weight_names_are_read_as_the_fits() -> None:
    w = LossWeights.from_dict({"hand_betas": 0.5, "hand_pose": 0.25})
    assert (w.hand_betas_fit, w.hand_pose_fit) == (0.5, 0.25)
    with pytest.raises(ValueError, match="unknown terms"):
        LossWeights.from_dict({"hand_contact": 1.0})


def test_each_data_set_says_which_terms_it_cannot_provide(tmp_path: Path) -> None:
    write_tiny_obman(tmp_path / "obman", n=1)
    obman = ObManDataset(
        tmp_path / "obman", "train", shapenet_root=tmp_path / "obman" / "ShapeNetCore.v2"
    )
    write_tiny_fhb(tmp_path / "fhb", frames=3)
    fhb = FHBDataset(tmp_path / "fhb", "train")
    write_tiny_ho3d(tmp_path / "ho3d", tmp_path / "ycb", frames=1)
    ho3d = HO3DDataset(tmp_path / "ho3d", "train", ycb_root=tmp_path / "ycb", val_every=None)
    w = LossWeights()
    assert "every term has its target in 'obman'" in describe_terms(w, False, "all", obman[0])
    line = describe_terms(w, False, "all", fhb[0])
    assert "not provided by 'fhb'" in line and "hand_verts (has_hand_verts False)" in line
    assert "hand_joints (" not in line
    line = describe_terms(w, False, "all", ho3d[0])  # no MANO assets given: no vertices
    assert "hand_verts (has_hand_verts False)" in line
    # the fits, when asked for: ObMan's meta has no wrist rotation, so no pose to fit
    line = describe_terms(w.with_fits(), False, "all", obman[0])
    assert "synthetic-set fits on" in line and "hand_pose_fit (has_hand_pose False)" in line
    cov = target_coverage(collate([fhb[0], fhb[1]]), term_names(w, False))
    assert cov["missing_hand_verts"] == 1.0 and cov["missing_hand_joints"] == 0.0


class NoVertices(TinyDataset):
    def __getitem__(self, i: int) -> dict[str, Any]:
        s = super().__getitem__(i)
        return {**s, "has_hand_verts": i % 2 == 0, "dataset": "half-vertices"}


def test_training_logs_the_missing_terms(tmp_path: Path) -> None:
    cfg = TrainConfig(
        out=str(tmp_path),
        model=DHANetConfig(variant="baseline", width=4, k=4).as_dict(),
        stages=[asdict(s) for s in schedule("joint", [1], 1e-3)],
        batch_size=4,
        image_size=32,
        seed=1,
        progress=False,
    )
    fit(cfg, NoVertices(4, image=32), None)
    notes = (tmp_path / "notes.txt").read_text()
    assert "loss terms: hand_verts 0.167" in notes and "every term has its target" in notes
    (record,) = json.loads((tmp_path / "history.json").read_text())
    assert record["train"]["missing_hand_verts"] == pytest.approx(0.5)
    assert np.isfinite(record["train"]["hand_verts"])
