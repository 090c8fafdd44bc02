"""Training: one step lowers the loss, exact resume, corrupt checkpoints, 2-process DDP."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

import hypergeo
from examples.dhanet.data import collate
from examples.dhanet.data.tiny import TinyDataset
from examples.dhanet.files import DataFileError
from examples.dhanet.losses import dhanet_loss
from examples.dhanet.models import DHANet, DHANetConfig
from examples.dhanet.models.checkpoint import load_checkpoint, save_checkpoint
from examples.dhanet.train import CachedDataset, Stage, TrainConfig, fit, make_optimizer, schedule

IMAGE = 64
SMALL = {"width": 8, "k": 4}


pytestmark = pytest.mark.usefixtures("one_thread")


def make_config(out: Path, variant: str = "dhgc-ihgc-h", **kw: Any) -> TrainConfig:
    base = dict(
        out=str(out),
        model=DHANetConfig(variant=variant, **SMALL).as_dict(),
        stages=[asdict(s) for s in schedule("obman", [1, 1], 1e-3)],
        batch_size=2,
        image_size=IMAGE,
        seed=3,
        progress=False,
    )
    base.update(kw)
    return TrainConfig(**base)


@pytest.mark.parametrize("variant", ["baseline", "dhgc-ihgc-h", "dhgc-ihgc-l"])
def test_one_step_lowers_the_loss(variant: str) -> None:
    torch.manual_seed(0)
    batch = collate([TinyDataset(4)[i] for i in range(4)])
    model = DHANet(DHANetConfig(variant=variant, **SMALL)).train()
    opt = make_optimizer(model, lr=1e-4)
    before, parts = dhanet_loss(model(batch["image"]), batch)
    assert set(parts) >= {
        "hand_verts",
        "hand_joints",
        "hand_shape",
        "hand_pose_reg",
        "obj_chamfer",
        "obj_trans",
        "obj_scale",
    }
    opt.zero_grad()
    before.backward()
    opt.step()
    after, _ = dhanet_loss(model(batch["image"]), batch)
    assert torch.isfinite(after) and after < before


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_corrupt_checkpoint_gives_a_clear_error(tmp_path: Path) -> None:
    run = tmp_path / "run"
    cfg = make_config(run, variant="baseline", max_steps=1)
    fit(cfg, TinyDataset(4), None)
    data = (run / "last.pt").read_bytes()
    (run / "last.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFileError, match=r"checkpoint .*last\.pt: corrupt or truncated"):
        fit(make_config(run, variant="baseline"), TinyDataset(4), None, resume=True)
    torch.save({"weights": 1}, run / "other.pt")
    with pytest.raises(ValueError, match="not a DHANet checkpoint"):
        load_checkpoint(run / "other.pt")
    save_checkpoint(run / "partial.pt", {"model_config": {}})
    with pytest.raises(ValueError, match=r"lacks the entries \['model'\]"):
        load_checkpoint(run / "partial.pt")
    with pytest.raises(FileNotFoundError, match=r"missing checkpoint .*absent\.pt"):
        load_checkpoint(run / "absent.pt")


def test_resume_refuses_another_configuration(tmp_path: Path) -> None:
    fit(make_config(tmp_path, variant="baseline", max_steps=1), TinyDataset(4), None)
    with pytest.raises(ValueError, match="resume"):
        fit(make_config(tmp_path, variant="dhgc-h"), TinyDataset(4), None, resume=True)


def test_schedules_follow_the_paper() -> None:
    obman = schedule("obman")
    assert [(s.branch, s.epochs, s.lr) for s in obman] == [
        ("object", 100, 1e-4),
        ("hand", 100, 1e-4),
    ]
    real = schedule("real")
    assert [(s.branch, s.epochs, s.lr) for s in real] == [
        ("joint", 300, 1e-4),
        ("joint", 300, 1e-5),
    ]
    assert [s.lr for s in schedule("real", lr=1e-3)] == pytest.approx([1e-3, 1e-4])
    with pytest.raises(ValueError, match="epochs"):
        schedule("obman", [1])


DDP_SCRIPT = """
import sys, torch, torch.distributed as dist
from pathlib import Path
from examples.dhanet.data.tiny import TinyDataset
from examples.dhanet.files import DataFileError
from examples.dhanet.train import fit, setup_distributed, TrainConfig, schedule
from examples.dhanet.models import DHANetConfig
from dataclasses import asdict
device = setup_distributed()
out = Path({out!r})
cfg = TrainConfig(out=str(out), model=DHANetConfig(variant="dhgc-ihgc-h", width=8, k=4).as_dict(),
                  stages=[dict(branch="joint", epochs=1, lr=1e-3)], batch_size=4,
                  image_size=64, seed=3, progress=False, max_steps=2)
result = fit(cfg, TinyDataset(8), None, device=device)
rank = dist.get_rank()
torch.save({{"world": dist.get_world_size(), "state": result["model"].state_dict()}},
           out / f"rank{{rank}}.pt")
dist.destroy_process_group()
"""


def test_torchrun_two_processes_end_with_identical_weights(tmp_path: Path) -> None:
    script = tmp_path / "ddp_train.py"
    script.write_text(DDP_SCRIPT.format(out=str(tmp_path)))
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "PYTHONPATH": str(Path(__file__).resolve().parents[2]),
    }
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        str(script),
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    assert r0["world"] == r1["world"] == 2
    for k, v in r0["state"].items():
        assert torch.equal(v, r1["state"][k]), k
    torch.manual_seed(3)  # fit seeds rank 0 with cfg.seed + 0 before building the model
    fresh = DHANet(DHANetConfig(variant="dhgc-ihgc-h", **SMALL)).state_dict()
    assert not torch.equal(fresh["atlas.conv1.weight"], r0["state"]["atlas.conv1.weight"])
    assert torch.equal(
        fresh["hand_encoder.backbone.fc.weight"], r0["state"]["hand_encoder.backbone.fc.weight"]
    )  # frozen, untouched
    ckpt = load_checkpoint(tmp_path / "last.pt")
    assert ckpt["position"]["global_step"] == 2
    assert len(ckpt["rng"]) == 2  # one RNG state per rank
    rows = _rows(tmp_path / "log.csv")
    assert [r["step"] for r in rows] == ["1", "2"]


def test_stage_rates_warm_up_and_decay() -> None:
    const = Stage("joint", 2, 1e-3)
    assert [const.lr_at(i, 10) for i in (0, 5, 9)] == [1e-3] * 3
    warm = Stage("joint", 2, 1e-3, warmup_steps=3)
    assert [warm.lr_at(i, 10) for i in range(5)] == pytest.approx(
        [2.5e-4, 5e-4, 7.5e-4, 1e-3, 1e-3]
    )
    cos = Stage("joint", 2, 1e-3, decay="cosine")
    assert cos.lr_at(0, 10) == pytest.approx(1e-3)
    assert cos.lr_at(5, 10) == pytest.approx(5e-4)
    assert cos.lr_at(9, 10) == pytest.approx(1e-3 * 0.5 * (1 + np.cos(np.pi * 0.9)))
    step = Stage("joint", 2, 1e-3, decay="step")
    assert [step.lr_at(i, 9) for i in (0, 5, 6, 8)] == pytest.approx([1e-3, 1e-3, 1e-4, 1e-4])
    with pytest.raises(ValueError, match="decay"):
        Stage("joint", 1, 1e-3, decay="linear")
    with pytest.raises(ValueError, match="warmup_steps"):
        Stage("joint", 1, 1e-3, warmup_steps=-1)
    stages = schedule("real", [2, 2], 1e-3, "cosine", 4)
    assert [(s.decay, s.warmup_steps) for s in stages] == [("cosine", 4)] * 2
    assert [s.lr for s in stages] == pytest.approx([1e-3, 1e-4])
    assert [(s.decay, s.warmup_steps) for s in schedule("obman")] == [("constant", 0)] * 2


def test_fit_applies_the_stage_rates_per_step(tmp_path: Path) -> None:
    stage = Stage("joint", 2, 1e-3, decay="cosine", warmup_steps=1)
    cfg = make_config(tmp_path, variant="baseline", stages=[asdict(stage)])
    fit(cfg, TinyDataset(4), None)  # 2 steps per epoch, 4 in all
    with (tmp_path / "log.csv").open() as f:
        lrs = [float(r["lr"]) for r in csv.DictReader(f)]
    assert lrs == pytest.approx([stage.lr_at(i, 4) for i in range(4)])
    assert lrs[0] == pytest.approx(5e-4)  # warm-up 1 of 2, cosine at t = 0
    assert lrs[1] == pytest.approx(1e-3 * 0.5 * (1 + np.cos(np.pi / 4)))
    assert load_checkpoint(tmp_path / "last.pt")["train"]["stages"] == [asdict(stage)]


def test_checkpoint_without_schedule_fields_resumes(tmp_path: Path) -> None:
    """Checkpoints written before ``decay``/``warmup_steps`` existed mean the defaults."""
    cfg = make_config(tmp_path, variant="baseline", max_steps=1)
    fit(cfg, TinyDataset(4), None)
    state = load_checkpoint(tmp_path / "last.pt")
    for s in state["train"]["stages"]:
        del s["decay"], s["warmup_steps"]
    save_checkpoint(tmp_path / "last.pt", state)
    result = fit(make_config(tmp_path, variant="baseline"), TinyDataset(4), None, resume=True)
    assert result["position"]["stage"] == 2


def test_cached_dataset_reads_each_sample_once() -> None:
    class Counting(TinyDataset):
        reads = 0

        def __getitem__(self, i: int) -> dict[str, Any]:
            Counting.reads += 1
            return super().__getitem__(i)

    cached = CachedDataset(Counting(3))
    first = [cached[i] for i in range(3)]
    again = [cached[i] for i in range(3)]
    assert len(cached) == 3 and Counting.reads == 3
    assert all(a is b for a, b in zip(first, again, strict=True))
    aug = TinyDataset(2)
    aug.augment = True  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="augmentation"):
        CachedDataset(aug)


def test_manifold_flag_builds_the_hyperbolic_variants_on_the_hyperboloid(tmp_path: Path) -> None:
    import argparse

    from examples.dhanet import train

    parser = argparse.ArgumentParser()
    train.add_arguments(parser)
    base = ["--data", str(tmp_path), "--out", str(tmp_path / "run")]
    for variant, manifold, want in [
        ("dhgc-ihgc-h", "lorentz", "dhgc-ihgc-l"),
        ("dhgc-h", "lorentz", "dhgc-l"),
        ("dhgc-eu", "lorentz", "dhgc-eu"),
        ("baseline", "lorentz", "baseline"),
        ("dhgc-ihgc-h", "ball", "dhgc-ihgc-h"),
    ]:
        args = parser.parse_args([*base, "--variant", variant, "--manifold", manifold])
        assert train.config_from_args(args).model["variant"] == want
    model = DHANet(DHANetConfig(variant="dhgc-ihgc-l", **SMALL))
    assert isinstance(model.hand_refine.manifold, hypergeo.Lorentz)
