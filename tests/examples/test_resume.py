"""Exact resume from a checkpoint written anywhere: mid-epoch, at an epoch end and exactly at
every stage boundary, for every schedule preset, against an uninterrupted run (log.csv,
history.json, weights, optimiser state); the version-1 checkpoint format and its converter."""

from __future__ import annotations

import csv
import itertools
import json
import random
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from examples.dhanet.__main__ import main
from examples.dhanet.data.tiny import TinyDataset
from examples.dhanet.files import DataFileError
from examples.dhanet.models import DHANetConfig
from examples.dhanet.models.checkpoint import load_checkpoint
from examples.dhanet.train import PRESETS, TrainConfig, fit, schedule

pytestmark = pytest.mark.usefixtures("one_thread")

IMAGE = 32
#: per preset: epochs per stage (2 steps per epoch with 4 frames, batch 2), the steps after
#: which the chained run is interrupted (every stage boundary, mid-stage in every preset, an
#: epoch end inside a stage), the variant (``real`` keeps the same parameters across its
#: boundary, where stale Adam moments would not raise but change the numbers; DHANet there
#: puts manifold parameters into the optimiser state) and whether to validate
CASES = {
    "obman": ([1, 1], [1, 2, 3], "baseline", True),  # stage boundary at 2
    "real": ([1, 1], [1, 2], "dhgc-ihgc-h", False),  # stage boundary at 2
    "joint": ([2], [1, 2, 3], "baseline", False),  # epoch end at 2
}


def config(out: Path, preset: str, epochs: list[int], variant: str = "baseline", **kw: Any):
    image = 64 if variant != "baseline" else IMAGE
    return TrainConfig(
        out=str(out),
        model=DHANetConfig(variant=variant, width=4, k=4).as_dict(),
        stages=[asdict(s) for s in schedule(preset, epochs, 1e-3)],
        batch_size=2,
        image_size=image,
        seed=5,
        progress=False,
        **kw,
    )


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def stage_boundaries(epochs: list[int], steps_per_epoch: int = 2) -> list[int]:
    return list(np.cumsum([e * steps_per_epoch for e in epochs])[:-1])


def assert_same_run(a: Path, b: Path) -> None:
    ra, rb = rows(a / "log.csv"), rows(b / "log.csv")
    assert [r["step"] for r in rb] == [r["step"] for r in ra]
    for x, y in zip(ra, rb, strict=True):
        assert x == y, f"first differing step {x['step']}: {x} != {y}"
    assert json.loads((a / "history.json").read_text()) == json.loads(
        (b / "history.json").read_text()
    )
    ca, cb = load_checkpoint(a / "last.pt"), load_checkpoint(b / "last.pt")
    for k, v in ca["model"].items():
        assert torch.equal(v, cb["model"][k]), k
    assert ca["optimizer"]["stage"] == cb["optimizer"]["stage"]
    sa, sb = ca["optimizer"]["state"]["state"], cb["optimizer"]["state"]["state"]
    assert sa.keys() == sb.keys()
    for i in sa:
        for k, v in sa[i].items():
            assert torch.equal(torch.as_tensor(v), torch.as_tensor(sb[i][k])), (i, k)
    assert ca["position"] == cb["position"] and ca["history"] == cb["history"]
    assert ca["best"] == cb["best"]


@pytest.fixture(scope="module")
def data() -> tuple[TinyDataset, TinyDataset]:
    return TinyDataset(4, image=IMAGE), TinyDataset(2, seed=1, image=IMAGE)


@pytest.mark.parametrize("preset", sorted(CASES))
def test_resume_at_every_boundary_equals_the_uninterrupted_run(
    preset: str, tmp_path: Path, data: tuple[TinyDataset, TinyDataset]
) -> None:
    """One uninterrupted run; one run stopped after each step of ``cuts`` and resumed from
    its ``last.pt`` each time; both must agree bit for bit, step for step."""
    assert set(CASES) == set(PRESETS)
    epochs, cuts, variant, validate = CASES[preset]
    assert set(stage_boundaries(epochs)) <= set(cuts)
    train, val = data if variant == "baseline" else (TinyDataset(4, image=64), None)
    val = val if validate else None
    full = fit(config(tmp_path / "full", preset, epochs, variant), train, val)
    total = 2 * sum(epochs)
    assert full["global_step"] == total
    cut = tmp_path / "cut"
    done = fit(config(cut, preset, epochs, variant, max_steps=cuts[0]), train, val)
    for prev, step in itertools.pairwise(cuts):
        assert done["global_step"] == prev
        done = fit(config(cut, preset, epochs, variant, max_steps=step), train, val, resume=True)
    assert done["global_step"] == cuts[-1]
    result = fit(config(cut, preset, epochs, variant), train, val, resume=True)
    assert result["global_step"] == total
    assert_same_run(tmp_path / "full", cut)
    history = json.loads((cut / "history.json").read_text())
    assert len(history) == sum(epochs) and all(("val" in r) == validate for r in history)


def test_stage_boundary_checkpoint_tags_the_finished_stage(
    tmp_path: Path, data: tuple[TinyDataset, TinyDataset]
) -> None:
    train, _ = data
    fit(config(tmp_path, "obman", [1, 1], max_steps=2), train, None)
    ckpt = load_checkpoint(tmp_path / "last.pt")
    assert ckpt["position"] == {"stage": 1, "epoch": 0, "step_in_epoch": 0, "global_step": 2}
    assert ckpt["optimizer"]["stage"] == 0  # stage 1 starts with a fresh optimiser
    torch.load(tmp_path / "last.pt", weights_only=True)  # plain values and tensors only


def _as_version_1(path: Path) -> None:
    """Rewrite a checkpoint as the first release wrote it: numpy/python RNG tuples, the
    optimiser state without its stage, no running epoch means, version 1."""
    state = load_checkpoint(path)
    for r in state["rng"]:
        npy = r["numpy"]
        r["numpy"] = (
            npy["bit_generator"],
            npy["keys"].numpy().astype(np.uint32),
            npy["pos"],
            npy["has_gauss"],
            npy["cached_gaussian"],
        )
        py = r["python"]
        r["python"] = (py["version"], tuple(py["internal"]), py["gauss_next"])
    state["optimizer"] = state["optimizer"]["state"]
    del state["epoch_means"]
    state["version"] = 1
    torch.save(state, path)


def test_version_1_checkpoint_names_the_converter_and_converts(
    tmp_path: Path, data: tuple[TinyDataset, TinyDataset]
) -> None:
    train, _ = data
    val = None
    fit(config(tmp_path / "full", "obman", [1, 1]), train, val)
    cut = tmp_path / "cut"
    fit(config(cut, "obman", [1, 1], max_steps=2), train, val)  # at the stage boundary
    _as_version_1(cut / "last.pt")
    with pytest.raises(DataFileError, match=r"last\.pt: written in the first checkpoint format"):
        load_checkpoint(cut / "last.pt")
    with pytest.raises(DataFileError, match=r"convert-checkpoint .*last\.pt"):
        fit(config(cut, "obman", [1, 1]), train, val, resume=True)
    main(["convert-checkpoint", str(cut / "last.pt")])
    assert (cut / "last.pt.v1").is_file()
    converted = load_checkpoint(cut / "last.pt")
    assert converted["version"] == 2 and converted["optimizer"]["stage"] == 0
    fit(config(cut, "obman", [1, 1]), train, val, resume=True)
    assert_same_run(tmp_path / "full", cut)


def test_resume_refuses_other_loss_weights_and_a_damaged_log(
    tmp_path: Path, data: tuple[TinyDataset, TinyDataset]
) -> None:
    train, _ = data
    fit(config(tmp_path, "joint", [2], max_steps=3), train, None)
    weights = {"hand_pose_reg": 0.0}
    cfg = config(tmp_path, "joint", [2])
    cfg.loss_weights = {**cfg.loss_weights, **weights}
    with pytest.raises(ValueError, match=r"resume: .* loss weights"):
        fit(cfg, train, None, resume=True)
    log = tmp_path / "log.csv"
    lines = log.read_text().splitlines()
    log.write_text("\n".join([lines[0], lines[1], lines[3]]) + "\n")  # row 2 lost
    with pytest.raises(DataFileError, match=r"log\.csv: lacks some of the rows 1\.\.3"):
        fit(config(tmp_path, "joint", [2]), train, None, resume=True)
    log.write_bytes(bytes(random.Random(0).randrange(256) for _ in range(300)))
    with pytest.raises(DataFileError, match=r"log\.csv"):
        fit(config(tmp_path, "joint", [2]), train, None, resume=True)
