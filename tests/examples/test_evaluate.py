"""Evaluation: the metric table (text + JSON), best/worst PNGs and .obj meshes."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from examples.dhanet.data.tiny import TinyDataset
from examples.dhanet.evaluate import Evaluation, evaluate_model, format_table, write_report
from examples.dhanet.models import DHANet, DHANetConfig

pytestmark = pytest.mark.usefixtures("one_thread")


def test_evaluate_writes_table_json_pngs_and_meshes(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = DHANet(DHANetConfig(variant="dhgc-ihgc-h", width=8, k=4)).eval()
    with torch.no_grad():  # put the predicted object in front of the camera, hand-sized
        model.scale_head.fc2.bias.fill_(0.15)
    ds = TinyDataset(5, image=64)
    ev = evaluate_model(model, ds, image_size=64, batch_size=2, progress=False)
    assert ev.sample_ids == [f"tiny{i:04d}" for i in range(5)]
    for key in (
        "hand_error_mm",
        "object_error_mm2",
        "max_penetration_mm",
        "intersection_volume_cm3",
        "intersection_volume_surface_cm3",
    ):
        assert ev.values[key].shape == (5,) and np.isfinite(ev.values[key]).all(), key
    assert (ev.values["hand_error_mm"] > 0).all() and (ev.values["object_error_mm2"] > 0).all()
    rep = write_report(ev, model, ds, tmp_path, "Baseline+1+2(H)", 64, num_render=2)
    table = (tmp_path / "table.txt").read_text()
    assert "| Method | Hand error (mm) | Object error (mm^2) | Max. penetra. (mm) |" in table
    assert "| Baseline+1+2(H) | " in table and "surface-voxel" in table
    data = json.loads((tmp_path / "metrics.json").read_text())
    mean = data["summary"]["hand_error_mm"]["mean"]
    assert math.isclose(mean, float(ev.values["hand_error_mm"].mean()), rel_tol=1e-6)
    assert f"{mean:.1f}" in table
    assert len(data["per_sample"]["sample_id"]) == 5
    pngs = sorted((tmp_path / "renders").glob("*.png"))
    assert [p.name.split("_")[0] for p in pngs] == ["best", "best", "worst", "worst"]
    assert set(rep["renders"]) == {str(p) for p in pngs}
    img = np.asarray(Image.open(pngs[0]))
    assert img.shape == (128, 128, 3)  # prediction row and ground-truth row, two views each
    assert img.std() > 5  # not blank
    objs = sorted((tmp_path / "meshes").glob("*.obj"))
    assert len(objs) == 8
    hand = [ln for ln in objs[0].read_text().splitlines() if ln.startswith(("v ", "f "))]
    assert sum(ln.startswith("v ") for ln in hand) in (778, 642)
    # best really is better than worst on the ranking's criterion
    order = ev.ranking()
    assert ev.values["hand_error_mm"][order[0]] <= ev.values["hand_error_mm"][order[-1]] or (
        ev.values["object_error_mm2"][order[0]] <= ev.values["object_error_mm2"][order[-1]]
    )


def test_missing_ground_truth_is_left_out() -> None:
    ev = Evaluation(
        ["a", "b"],
        {
            k: np.array([1.0, math.nan])
            for k in (
                "hand_error_mm",
                "object_error_mm2",
                "max_penetration_mm",
                "intersection_volume_cm3",
            )
        },
    )
    s = ev.summary()
    assert s["hand_error_mm"] == {"mean": 1.0, "std": 0.0, "n": 1}
    table = format_table([("x", s), ("y", s)], spread=True)
    assert table.count("1.0 ± 0.0") == 8


def test_evaluate_command_on_a_generated_set(tmp_path: Path) -> None:
    """``train`` then ``evaluate`` through the CLI on a 4-frame generated set."""
    data, run = tmp_path / "data", tmp_path / "run"
    root = str(Path(__file__).resolve().parents[2])
    base = [sys.executable, "-m", "examples.dhanet"]
    env = {"PYTHONPATH": root, "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    subprocess.run(
        [
            *base,
            "generate-data",
            "--out",
            str(data),
            "--num",
            "4",
            "--seed",
            "0",
            "--image-size",
            "64",
            "--val-frac",
            "0.25",
            "--test-frac",
            "0.25",
        ],
        check=True,
        cwd=root,
        env=env,
        capture_output=True,
        timeout=240,
    )
    subprocess.run(
        [
            *base,
            "train",
            "--data",
            str(data),
            "--out",
            str(run),
            "--variant",
            "baseline",
            "--width",
            "8",
            "--image-size",
            "64",
            "--schedule",
            "joint",
            "--epochs",
            "1",
            "--batch-size",
            "2",
            "--no-progress",
        ],
        check=True,
        cwd=root,
        env=env,
        capture_output=True,
        timeout=240,
    )
    proc = subprocess.run(
        [
            *base,
            "evaluate",
            "--checkpoint",
            str(run / "best.pt"),
            "--data",
            str(data),
            "--split",
            "test",
            "--out",
            str(run / "eval"),
            "--num-render",
            "1",
            "--no-progress",
        ],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "| Baseline |" in proc.stdout
    assert (run / "eval" / "table.txt").is_file() and (run / "eval" / "metrics.json").is_file()
    assert len(list((run / "eval" / "meshes").glob("*.obj"))) == 4
