"""Where a training run is, as plain values: position, history, the running epoch means and
every random-number generator, so that a checkpoint (``torch.load(weights_only=True)``)
restores a run exactly, wherever it was written."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

__all__ = ["TrainState", "plain_rng_state", "rng_state", "seed_everything", "set_rng_state"]


@dataclass
class TrainState:
    """Position of a run and what it has accumulated.

    ``stage``, ``epoch`` (within the stage), ``step_in_epoch``, ``global_step``: the next step
    to run; ``history``: one record per finished epoch; ``best``: the lowest validation loss
    of the last stage so far; ``running`` / ``running_count``: the means of every logged
    value over the steps of the current epoch so far (kept across a mid-epoch resume, so the
    epoch's record averages all its steps).
    """

    stage: int = 0
    epoch: int = 0
    step_in_epoch: int = 0
    global_step: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    best: float = math.inf
    running: dict[str, float] = field(default_factory=dict)
    running_count: int = 0

    def position(self) -> dict[str, int]:
        """``stage, epoch, step_in_epoch, global_step`` as a dict."""
        return {
            "stage": self.stage,
            "epoch": self.epoch,
            "step_in_epoch": self.step_in_epoch,
            "global_step": self.global_step,
        }

    def add_step(self, values: dict[str, float]) -> None:
        """Count one finished step: advance the position and update the running means
        (incremental means, so a resumed run continues the same floating-point sums)."""
        self.step_in_epoch += 1
        self.global_step += 1
        self.running_count += 1
        for k, v in values.items():
            self.running[k] = self.running.get(k, 0.0) + (v - self.running.get(k, 0.0)) / (
                self.running_count
            )

    def end_epoch(self, stage_epochs: int) -> None:
        """Move to the next epoch, and to the next stage after its last epoch."""
        self.epoch += 1
        self.step_in_epoch = 0
        self.running, self.running_count = {}, 0
        if self.epoch >= stage_epochs:
            self.stage += 1
            self.epoch = 0

    def as_dict(self) -> dict[str, Any]:
        """Plain values for a checkpoint (``position``, ``history``, ``best``,
        ``epoch_means``)."""
        return {
            "position": self.position(),
            "history": [dict(r) for r in self.history],
            "best": float(self.best),
            "epoch_means": {"count": self.running_count, "means": dict(self.running)},
        }

    @classmethod
    def from_checkpoint(cls, ckpt: dict[str, Any]) -> TrainState:
        """The state stored by :meth:`as_dict` (a checkpoint without ``epoch_means``, from
        format version 1, starts the current epoch's means afresh)."""
        pos = ckpt["position"]
        means = ckpt.get("epoch_means", {"count": 0, "means": {}})
        return cls(
            stage=int(pos["stage"]),
            epoch=int(pos["epoch"]),
            step_in_epoch=int(pos["step_in_epoch"]),
            global_step=int(pos["global_step"]),
            history=list(ckpt.get("history", [])),
            best=float(ckpt.get("best", math.inf)),
            running=dict(means["means"]),
            running_count=int(means["count"]),
        )


def rng_state() -> dict[str, Any]:
    """Every RNG the run touches (python, numpy, torch CPU and CUDA) as tensors and plain
    values (``torch.load(weights_only=True)`` reads them)."""
    name, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    state: dict[str, Any] = {
        "python": {"version": version, "internal": list(internal), "gauss_next": gauss_next},
        "numpy": {
            "bit_generator": str(name),
            "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64).copy()),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        },
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def plain_rng_state(state: dict[str, Any]) -> dict[str, Any]:
    """A format-1 RNG state (python tuple, numpy ``get_state()`` tuple) as :func:`rng_state`
    writes it; a state already in that form is returned unchanged."""
    out = dict(state)
    py = state["python"]
    if not isinstance(py, dict):
        out["python"] = {"version": py[0], "internal": list(py[1]), "gauss_next": py[2]}
    npy = state["numpy"]
    if not isinstance(npy, dict):
        name, keys, pos, has_gauss, cached = npy
        out["numpy"] = {
            "bit_generator": str(name),
            "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64).copy()),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        }
    return out


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore :func:`rng_state`."""
    py = state["python"]
    random.setstate((py["version"], tuple(py["internal"]), py["gauss_next"]))
    npy = state["numpy"]
    keys = np.asarray(npy["keys"].numpy() if isinstance(npy["keys"], torch.Tensor) else npy["keys"])
    np.random.set_state(
        (
            npy["bit_generator"],
            keys.astype(np.uint32),
            npy["pos"],
            npy["has_gauss"],
            npy["cached_gaussian"],
        )
    )
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
