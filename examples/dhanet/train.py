"""``python -m examples.dhanet train``: staged training of DHANet and its ablation variants.

Schedules (paper, Sec. "Training details"): ``obman`` trains the object branch for 100 epochs
at 1e-4, then the hand branch for 100 epochs at 1e-4 with the object branch frozen (Hasson et
al.'s strategy); ``real`` (HO-3D, FHB-) trains both branches jointly for 300 epochs at 1e-4,
then 300 more at 1e-5. ``--epochs`` overrides the epochs per stage (e.g. ``--epochs 2,2``);
``--decay cosine|step`` and ``--warmup-steps N`` shape the rate within each stage (the
paper's is constant).
The optimiser is :class:`hypergeo.optim.RiemannianAdam` (plain Adam on Euclidean
parameters). Multi-process training: ``torchrun --nproc_per_node N -m examples.dhanet train
...`` (DDP; gloo on CPU, nccl on GPU; a DistributedSampler shards each epoch).

Outputs under ``--out``: ``last.pt`` (atomic, every epoch and every ``--checkpoint-every``
steps), ``best.pt`` (lowest validation loss), ``log.csv`` (one row per step), ``history.json``
(per-epoch means and validation metrics). ``--resume`` restores the model, optimiser, stage,
epoch, step within the epoch and every RNG, truncates the logs to that step, and continues
the same loss curve.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import random
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Sampler

import hypergeo

from .losses import LossWeights, dhanet_loss
from .metrics import chamfer_distance, mean_joint_error
from .models import VARIANTS, DHANet, DHANetConfig, load_pretrained
from .models.checkpoint import load_checkpoint, save_checkpoint

DATASETS = ("synthetic", "obman", "ho3d", "fhb")
#: running losses shown on the progress bar (all terms go to log.csv)
SHOWN = ("loss", "hand_joints", "hand_verts", "obj_chamfer", "obj_trans")


#: learning-rate decays of a stage (see :meth:`Stage.lr_at`)
DECAYS = ("constant", "cosine", "step")


@dataclass(frozen=True)
class Stage:
    """One training stage: which branch (``joint``, ``object``, ``hand``), epochs, rate, and
    the rate's schedule within the stage: ``warmup_steps`` of linear warm-up, then ``decay``
    (``constant``; ``cosine`` to 0 at the stage's last step; ``step``: x0.1 for the last
    third of the stage's steps). The defaults (constant, no warm-up) are the paper's."""

    branch: str
    epochs: int
    lr: float
    decay: str = "constant"
    warmup_steps: int = 0

    def __post_init__(self) -> None:
        if self.decay not in DECAYS:
            raise ValueError(f"decay: expected one of {DECAYS}, got {self.decay!r}")
        if self.warmup_steps < 0:
            raise ValueError(f"warmup_steps: expected >= 0, got {self.warmup_steps}")

    @property
    def loss_terms(self) -> str:
        """Loss terms of the stage: object terms only while training the object branch."""
        return "object" if self.branch == "object" else "all"

    def lr_at(self, step: int, total: int) -> float:
        """Rate of the stage's 0-based ``step`` out of ``total`` steps (all epochs):
        ``lr * min(1, (step + 1) / (warmup_steps + 1)) * decay(step / total)`` with
        ``decay(t)`` = 1 (constant), ``(1 + cos(pi t)) / 2`` (cosine) or 1 for ``t < 2/3``
        and 0.1 after (step). A function of the position only, so a resumed run continues
        the same rates."""
        warm = min(1.0, (step + 1) / (self.warmup_steps + 1))
        t = min(max(step / max(total, 1), 0.0), 1.0)
        if self.decay == "cosine":
            factor = 0.5 * (1.0 + math.cos(math.pi * t))
        elif self.decay == "step":
            factor = 1.0 if t < 2.0 / 3.0 else 0.1
        else:
            factor = 1.0
        return self.lr * warm * factor


def stage_dicts(stages: Sequence[Stage | dict[str, Any]]) -> list[dict[str, Any]]:
    """Stages (objects, or dicts as stored in checkpoints) as dicts with every field filled,
    so a checkpoint written before a field existed compares equal to its defaults."""
    return [asdict(s if isinstance(s, Stage) else Stage(**s)) for s in stages]


PRESETS: dict[str, tuple[Stage, ...]] = {
    "obman": (Stage("object", 100, 1e-4), Stage("hand", 100, 1e-4)),
    "real": (Stage("joint", 300, 1e-4), Stage("joint", 300, 1e-5)),
    "joint": (Stage("joint", 100, 1e-4),),
}


def schedule(
    preset: str,
    epochs: Sequence[int] | None = None,
    lr: float | None = None,
    decay: str | None = None,
    warmup_steps: int | None = None,
) -> list[Stage]:
    """The stages of ``preset``, epochs per stage replaced by ``epochs``, the rates scaled
    so that the first stage uses ``lr`` (later stages keep their ratio to the first), and,
    when given, every stage's ``decay`` and ``warmup_steps`` (see :class:`Stage`)."""
    if preset not in PRESETS:
        raise ValueError(f"schedule: expected one of {sorted(PRESETS)}, got {preset!r}")
    stages = list(PRESETS[preset])
    if epochs is not None:
        if len(epochs) != len(stages) or any(e < 0 for e in epochs):
            raise ValueError(
                f"epochs: expected {len(stages)} non-negative epoch counts for {preset!r}, "
                f"got {list(epochs)}"
            )
        stages = [replace(s, epochs=int(e)) for s, e in zip(stages, epochs, strict=True)]
    if lr is not None:
        ratio = lr / stages[0].lr
        stages = [replace(s, lr=s.lr * ratio) for s in stages]
    if decay is not None:
        stages = [replace(s, decay=decay) for s in stages]
    if warmup_steps is not None:
        stages = [replace(s, warmup_steps=int(warmup_steps)) for s in stages]
    return stages


@dataclass
class TrainConfig:
    """Everything a run depends on (stored in checkpoints, compared on ``--resume``)."""

    out: str
    model: dict[str, Any]
    stages: list[dict[str, Any]]
    batch_size: int = 32
    image_size: int = 256
    seed: int = 0
    workers: int = 0
    checkpoint_every: int = 0
    max_steps: int = 0
    grad_clip: float = 0.0
    loss_weights: dict[str, float] = field(default_factory=lambda: LossWeights().as_dict())
    pretrained: str | None = None
    init_from: str | None = None
    progress: bool = True


# ---- distributed helpers ---------------------------------------------------------------------


def _dist_on() -> bool:
    return dist.is_available() and dist.is_initialized()


def _rank() -> int:
    return dist.get_rank() if _dist_on() else 0


def _world() -> int:
    return dist.get_world_size() if _dist_on() else 1


def setup_distributed() -> torch.device:
    """Initialise torch.distributed from torchrun's environment (gloo on CPU, nccl on GPU)
    and return this process's device; without ``WORLD_SIZE`` > 1, a single process."""
    cuda = torch.cuda.is_available()
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not _dist_on():
        dist.init_process_group(backend="nccl" if cuda else "gloo")
    if cuda:
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        return torch.device("cuda", local)
    return torch.device("cpu")


def sync_buffers(model: nn.Module) -> None:
    """Broadcast rank 0's buffers (batch-norm statistics) to every rank. DDP does this at
    the start of each forward; doing it at epoch ends and at the end of training makes
    every rank hold exactly rank 0's model for validation and when training stops."""
    if not _dist_on():
        return
    for buf in model.buffers():
        dist.broadcast(buf.data, src=0)


def _all_mean(values: dict[str, float], device: torch.device) -> dict[str, float]:
    if not _dist_on() or not values:
        return values
    keys = sorted(values)
    t = torch.tensor([values[k] for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(t)
    return {k: float(v) / _world() for k, v in zip(keys, t.tolist(), strict=True)}


# ---- data --------------------------------------------------------------------------------------


class SkipSampler(Sampler[int]):
    """The indices of a :class:`DistributedSampler` epoch with the first ``skip`` dropped
    (mid-epoch resume continues with exactly the batches that were not yet seen)."""

    def __init__(self, base: DistributedSampler, skip: int = 0) -> None:
        self.base, self.skip = base, skip

    def __iter__(self) -> Iterator[int]:
        return iter(list(self.base)[self.skip :])

    def __len__(self) -> int:
        return max(0, len(self.base) - self.skip)


def build_dataset(
    name: str,
    root: str | Path,
    split: str,
    augment: bool = False,
    max_samples: int | None = None,
    seed: int = 0,
) -> Dataset:
    """The data set ``name`` (one of :data:`DATASETS`) at ``root`` for ``split``; with
    ``augment`` the loaders' default training augmentations (per-sample seeds from
    ``(seed, index)``, so resumed runs see the same augmented frames)."""
    from . import data

    classes = {
        "synthetic": data.SyntheticDataset,
        "obman": data.ObManDataset,
        "ho3d": data.HO3DDataset,
        "fhb": data.FHBDataset,
    }
    if name not in classes:
        raise ValueError(f"dataset: expected one of {DATASETS}, got {name!r}")
    aug = data.AugmentConfig() if augment else None
    return classes[name](root, split, augment=aug, max_samples=max_samples, seed=seed)


class CachedDataset(Dataset):
    """``base`` with every sample kept in memory after its first read (decoding a JPEG and
    an object mesh costs more than a small CPU model's step on it). Only for data sets
    without augmentation (a cached sample never changes) and loaders without worker
    processes (each worker would fill its own copy).

    Args:
        base: the data set to wrap (``augment`` off).
    """

    def __init__(self, base: Dataset) -> None:
        if getattr(base, "augment", None):
            raise ValueError("base: a CachedDataset needs a data set without augmentation")
        self.base = base
        self.cache: dict[int, dict[str, Any]] = {}

    def __len__(self) -> int:
        return len(self.base)  # type: ignore[arg-type]

    def __getitem__(self, index: int) -> dict[str, Any]:
        if index not in self.cache:
            self.cache[index] = self.base[index]
        return self.cache[index]


def collate_fn(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """The data sets' collate (object meshes padded or listed, see ``data.collate``)."""
    from .data import collate

    return collate(samples)


def to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    """Move every tensor (and tensors inside lists) of ``batch`` to ``device``."""
    out: dict[str, Any] = {}
    for k, v in batch.items():
        if isinstance(v, Tensor):
            out[k] = v.to(device, non_blocking=True)
        elif isinstance(v, list) and v and isinstance(v[0], Tensor):
            out[k] = [t.to(device) for t in v]
        else:
            out[k] = v
    return out


def prepare_image(image: Tensor, size: int) -> Tensor:
    """Resize ``image (B, 3, H, W)`` to ``size x size`` (bilinear, antialiased) if needed.

    Only the network input changes: targets are 3-D and root-relative, so they are unaffected.
    """
    if image.shape[-2:] == (size, size):
        return image
    return F.interpolate(
        image, size=(size, size), mode="bilinear", antialias=True, align_corners=False
    )


# ---- state -------------------------------------------------------------------------------------


def rng_state() -> dict[str, Any]:
    """Every RNG the run touches (python, numpy, torch CPU and CUDA)."""
    state = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore :func:`rng_state`."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def make_optimizer(model: nn.Module, lr: float) -> torch.optim.Optimizer:
    """RiemannianAdam over the trainable parameters (manifold parameters move on their
    manifold, plain ones get Adam)."""
    params = [p for p in model.parameters() if p.requires_grad]
    return hypergeo.optim.RiemannianAdam(params, lr=lr)


class Logger:
    """Rank-0 CSV (per step) and JSON (per epoch) logs, truncated to a step on resume."""

    def __init__(self, out: Path, resume_step: int | None, history: list[dict[str, Any]]):
        self.csv_path, self.json_path = out / "log.csv", out / "history.json"
        self.history = history
        self.fields: list[str] | None = None
        rows: list[dict[str, str]] = []
        if resume_step is not None and self.csv_path.is_file():
            with self.csv_path.open(newline="") as f:
                reader = csv.DictReader(f)
                self.fields = list(reader.fieldnames or [])
                rows = [r for r in reader if int(r["step"]) <= resume_step]
        if self.fields is not None:
            with self.csv_path.open("w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=self.fields)
                w.writeheader()
                w.writerows(rows)
        elif self.csv_path.exists():
            self.csv_path.unlink()

    def step(self, row: dict[str, Any]) -> None:
        """Append one row (the header is fixed by the first row)."""
        new = self.fields is None
        if new:
            self.fields = list(row)
        with self.csv_path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)

    def epoch(self, record: dict[str, Any]) -> None:
        """Append one epoch record and rewrite ``history.json`` atomically."""
        self.history.append(record)
        tmp = self.json_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.history, indent=1))
        os.replace(tmp, self.json_path)


# ---- the loop ----------------------------------------------------------------------------------


@torch.no_grad()
def validate(
    model: DHANet, loader: DataLoader, cfg: TrainConfig, device: torch.device, terms: str
) -> dict[str, float]:
    """Mean validation loss, hand joint error (mm) and object Chamfer (mm^2)."""
    was = model.training
    model.eval()
    sums = {"loss": 0.0, "hand_error_mm": 0.0, "obj_chamfer_mm2": 0.0}
    n = 0
    weights = LossWeights(**cfg.loss_weights)
    for batch in loader:
        batch = to_device(batch, device)
        out = model(prepare_image(batch["image"], cfg.image_size))
        loss, _ = dhanet_loss(out, batch, weights, terms)
        b = batch["image"].shape[0]
        sums["loss"] += float(loss) * b
        sums["hand_error_mm"] += float(
            mean_joint_error(out.hand_joints, batch["hand_joints3d"]).sum()
        )
        sums["obj_chamfer_mm2"] += float(
            chamfer_distance(out.obj_verts, batch["obj_points3d"]).sum()
        )
        n += b
    model.train(was)
    t = torch.tensor([*sums.values(), n], dtype=torch.float64, device=device)
    if _dist_on():
        dist.all_reduce(t)
    total = max(float(t[-1]), 1.0)
    return {k: float(v) / total for k, v in zip(sums, t[:-1].tolist(), strict=True)}


def build_model(cfg: TrainConfig, device: torch.device) -> DHANet:
    """The model of ``cfg`` with optional ImageNet encoders and initial weights (e.g. a
    trained baseline, as the paper initialises DHANet; only matching keys are taken)."""
    model = DHANet(DHANetConfig(**cfg.model))
    if cfg.pretrained:
        for enc in (model.hand_encoder, model.obj_encoder):
            load_pretrained(enc.backbone, cfg.pretrained)
    if cfg.init_from:
        src = load_checkpoint(cfg.init_from)["model"]
        own = model.state_dict()
        take = {k: v for k, v in src.items() if k in own and own[k].shape == v.shape}
        model.load_state_dict(take, strict=False)
    return model.to(device)


def fit(
    cfg: TrainConfig,
    train_set: Dataset,
    val_set: Dataset | None,
    resume: bool = False,
    device: torch.device | None = None,
) -> dict[str, Any]:
    """Train per ``cfg``; return ``history``, ``global_step``, ``position`` and ``model``.

    Every rank calls this; rank 0 writes logs and checkpoints. With ``resume`` the run
    continues from ``cfg.out/last.pt``.
    """
    device = device or torch.device("cpu")
    out = Path(cfg.out)
    rank, world = _rank(), _world()
    stages = [Stage(**s) for s in cfg.stages]
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    seed_everything(cfg.seed + rank)
    model = build_model(cfg, device)
    pos = {"stage": 0, "epoch": 0, "step_in_epoch": 0, "global_step": 0}
    history: list[dict[str, Any]] = []
    ckpt: dict[str, Any] | None = None
    best = math.inf
    if resume:
        ckpt = load_checkpoint(out / "last.pt", map_location="cpu")
        same_stages = stage_dicts(ckpt["train"]["stages"]) == stage_dicts(stages)
        if ckpt["model_config"] != cfg.model or not same_stages:
            raise ValueError(
                f"resume: {out / 'last.pt'} was written for model {ckpt['model_config']} and "
                f"stages {ckpt['train']['stages']}, not {cfg.model} / {cfg.stages}"
            )
        model.load_state_dict(ckpt["model"])
        pos = dict(ckpt["position"])
        history = list(ckpt["history"])
        best = float(ckpt.get("best", math.inf))
    logger = Logger(out, pos["global_step"] if resume else None, history) if rank == 0 else None
    weights = LossWeights(**cfg.loss_weights)
    per_rank = max(1, cfg.batch_size // world)
    stopped = False
    while pos["stage"] < len(stages) and not stopped:
        stage_index = pos["stage"]
        stage = stages[stage_index]
        model.set_stage(stage.branch)
        opt = make_optimizer(model, stage.lr)
        if ckpt is not None:
            opt.load_state_dict(ckpt["optimizer"])
            set_rng_state(ckpt["rng"][rank] if rank < len(ckpt["rng"]) else ckpt["rng"][0])
            ckpt = None
        net: nn.Module = model
        if world > 1:
            net = nn.parallel.DistributedDataParallel(
                model, device_ids=[device.index] if device.type == "cuda" else None
            )
        while pos["stage"] == stage_index and pos["epoch"] < stage.epochs and not stopped:
            sampler = DistributedSampler(
                train_set,
                num_replicas=world,
                rank=rank,
                shuffle=True,
                seed=cfg.seed,
                drop_last=True,
            )
            sampler.set_epoch(pos["stage"] * 100_000 + pos["epoch"])
            skip = pos["step_in_epoch"] * per_rank
            gen = torch.Generator().manual_seed(
                hash((cfg.seed, pos["stage"], pos["epoch"], rank)) % 2**62
            )
            loader = DataLoader(
                train_set,
                batch_size=per_rank,
                sampler=SkipSampler(sampler, skip),
                num_workers=cfg.workers,
                collate_fn=collate_fn,
                drop_last=True,
                generator=gen,
                persistent_workers=False,
            )
            steps_total = len(sampler) // per_rank
            stage_steps = steps_total * stage.epochs
            bar = None
            if rank == 0 and cfg.progress:
                from tqdm import tqdm

                bar = tqdm(
                    total=steps_total,
                    initial=pos["step_in_epoch"],
                    dynamic_ncols=True,
                    desc=f"stage {pos['stage'] + 1}/{len(stages)} ({stage.branch}) "
                    f"epoch {pos['epoch'] + 1}/{stage.epochs}",
                )
            running: dict[str, float] = {}
            net.train()
            for count, batch in enumerate(loader, start=1):
                lr_now = stage.lr_at(pos["epoch"] * steps_total + pos["step_in_epoch"], stage_steps)
                for group in opt.param_groups:
                    group["lr"] = lr_now
                batch = to_device(batch, device)
                result = net(prepare_image(batch["image"], cfg.image_size))
                loss, parts = dhanet_loss(result, batch, weights, stage.loss_terms)
                if not torch.isfinite(loss):
                    raise FloatingPointError(
                        f"loss is {float(loss)} at step {pos['global_step']}: {parts}"
                    )
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.grad_clip > 0:
                    nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                opt.step()
                pos["step_in_epoch"] += 1
                pos["global_step"] += 1
                vals = {
                    "loss": float(loss.detach()),
                    **{k: float(v.detach()) for k, v in parts.items()},
                }
                vals = _all_mean(vals, device)
                for k, v in vals.items():
                    running[k] = running.get(k, 0.0) + (v - running.get(k, 0.0)) / count
                if logger is not None:
                    logger.step(
                        {
                            "step": pos["global_step"],
                            "stage": pos["stage"],
                            "epoch": pos["epoch"],
                            "lr": lr_now,
                            **vals,
                        }
                    )
                if bar is not None:
                    bar.update(1)
                    shown = [k for k in SHOWN if k in running]
                    bar.set_postfix({k: f"{running[k]:.4g}" for k in shown})
                if cfg.checkpoint_every and pos["global_step"] % cfg.checkpoint_every == 0:
                    _save(out, cfg, model, opt, pos, history, best)
                if cfg.max_steps and pos["global_step"] >= cfg.max_steps:
                    stopped = True
                    break
            if bar is not None:
                bar.close()
            sync_buffers(model)
            if stopped and pos["step_in_epoch"] < steps_total:
                _save(out, cfg, model, opt, pos, history, best)
                break
            record: dict[str, Any] = {
                "stage": pos["stage"],
                "branch": stage.branch,
                "epoch": pos["epoch"],
                "global_step": pos["global_step"],
                "train": running,
            }
            if val_set is not None and len(val_set) > 0:
                vsampler = DistributedSampler(val_set, num_replicas=world, rank=rank, shuffle=False)
                vloader = DataLoader(
                    val_set,
                    batch_size=per_rank,
                    sampler=vsampler,
                    num_workers=cfg.workers,
                    collate_fn=collate_fn,
                )
                record["val"] = validate(model, vloader, cfg, device, stage.loss_terms)
                if rank == 0:
                    print(
                        f"[val] stage {pos['stage'] + 1} epoch {pos['epoch'] + 1}: "
                        + ", ".join(f"{k} {v:.4g}" for k, v in record["val"].items()),
                        flush=True,
                    )
            pos["epoch"] += 1
            pos["step_in_epoch"] = 0
            if logger is not None:
                logger.epoch(record)
            # best.pt: lowest validation loss of the last stage (earlier stages optimise
            # other terms, so their losses are not comparable); the last epoch without val
            improved = False
            if pos["stage"] == len(stages) - 1:
                score = record.get("val", {}).get("loss")
                improved = score is None or score < best
                best = min(best, score) if score is not None else best
            if pos["epoch"] >= stage.epochs:
                pos["stage"] += 1
                pos["epoch"] = 0
            _save(out, cfg, model, opt, pos, history, best, best_too=improved)
        if pos["stage"] == stage_index and pos["epoch"] >= stage.epochs:  # a 0-epoch stage
            pos["stage"] += 1
            pos["epoch"] = 0
    if world > 1:
        dist.barrier()
    return {"history": history, "global_step": pos["global_step"], "position": pos, "model": model}


def _save(
    out: Path,
    cfg: TrainConfig,
    model: DHANet,
    opt: torch.optim.Optimizer,
    pos: dict[str, int],
    history: list[dict[str, Any]],
    best: float,
    best_too: bool = False,
) -> None:
    rngs = [rng_state()]
    if _dist_on():
        rngs = [None] * _world()
        dist.all_gather_object(rngs, rng_state())
    if _rank() != 0:
        return
    state = {
        "model_config": cfg.model,
        "model": model.state_dict(),
        "optimizer": opt.state_dict(),
        "position": dict(pos),
        "rng": rngs,
        "history": list(history),
        "best": best,
        "train": asdict(cfg),
    }
    save_checkpoint(out / "last.pt", state)
    if best_too:
        save_checkpoint(out / "best.pt", state)


# ---- command line ------------------------------------------------------------------------------


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """Architecture flags shared by ``train``, ``quick`` and ``ablation``."""
    parser.add_argument(
        "--variant",
        choices=sorted(VARIANTS),
        default="dhgc-ihgc-h",
        help="ablation variant (dhgc-ihgc-h = DHANet)",
    )
    parser.add_argument(
        "--width",
        type=int,
        default=64,
        help="ResNet width (64 = ResNet-18 as in the paper; 16 for CPU runs)",
    )
    parser.add_argument(
        "--image-size",
        type=int,
        default=256,
        help="network input size (images are resized; 256 as in the paper)",
    )
    parser.add_argument("--k", type=int, default=16, help="DHGC/IHGC neighbourhood size")
    parser.add_argument(
        "--curvature",
        type=float,
        default=1.0,
        help="c of the hyperbolic variants (ball of curvature -c)",
    )
    parser.add_argument("--learnable-curvature", action="store_true")
    parser.add_argument(
        "--mano",
        default=None,
        help="official MANO_RIGHT.pkl for the hand layer (default: bundled hand)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of the ``train`` command."""
    parser.add_argument("--data", required=True, help="data set root")
    parser.add_argument("--dataset", choices=DATASETS, default="synthetic")
    parser.add_argument("--out", required=True, help="run folder (checkpoints and logs)")
    add_model_arguments(parser)
    parser.add_argument(
        "--schedule",
        choices=sorted(PRESETS),
        default="obman",
        help="obman: object then hand branch; real: joint, then 10x lower rate",
    )
    parser.add_argument(
        "--epochs", default=None, help="comma-separated epochs per stage, overriding the preset"
    )
    parser.add_argument(
        "--lr",
        type=float,
        default=None,
        help="first-stage learning rate (later stages keep the preset's ratio)",
    )
    parser.add_argument(
        "--decay",
        choices=DECAYS,
        default="constant",
        help="learning-rate decay within each stage (constant = the paper's)",
    )
    parser.add_argument(
        "--warmup-steps", type=int, default=0, help="linear warm-up steps at each stage start"
    )
    parser.add_argument("--batch-size", type=int, default=32, help="global batch size")
    parser.add_argument("--workers", type=int, default=0, help="data loader workers per rank")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--augment", action="store_true", help="training augmentations")
    parser.add_argument(
        "--max-samples", type=int, default=None, help="use only the first N frames of each split"
    )
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=0,
        help="also write last.pt every N steps (0: at epoch ends only)",
    )
    parser.add_argument("--max-steps", type=int, default=0, help="stop after N steps (0: never)")
    parser.add_argument("--grad-clip", type=float, default=0.0, help="max grad norm (0: off)")
    parser.add_argument(
        "--pretrained",
        default=None,
        help="torchvision-format ResNet-18 ImageNet state_dict for both encoders",
    )
    parser.add_argument(
        "--init-from",
        default=None,
        help="checkpoint whose matching weights initialise the model "
        "(e.g. a trained baseline, as the paper does)",
    )
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """A :class:`TrainConfig` from parsed ``train`` flags."""
    epochs = [int(e) for e in args.epochs.split(",")] if args.epochs else None
    stages = schedule(args.schedule, epochs, args.lr, args.decay, args.warmup_steps)
    model = DHANetConfig(
        variant=args.variant,
        width=args.width,
        k=args.k,
        curvature=args.curvature,
        learnable_curvature=args.learnable_curvature,
        mano=args.mano,
    ).as_dict()
    return TrainConfig(
        out=str(args.out),
        model=model,
        stages=[asdict(s) for s in stages],
        batch_size=args.batch_size,
        image_size=args.image_size,
        seed=args.seed,
        workers=args.workers,
        checkpoint_every=args.checkpoint_every,
        max_steps=args.max_steps,
        grad_clip=args.grad_clip,
        pretrained=args.pretrained,
        init_from=args.init_from,
        progress=not args.no_progress,
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Entry point of ``python -m examples.dhanet train``."""
    device = setup_distributed()
    cfg = config_from_args(args)
    train_set = build_dataset(
        args.dataset, args.data, "train", args.augment, args.max_samples, args.seed
    )
    val_set = build_dataset(args.dataset, args.data, "val", False, args.max_samples, args.seed)
    rank = _rank()
    try:
        result = fit(cfg, train_set, val_set, resume=args.resume, device=device)
    finally:
        if _dist_on():
            dist.destroy_process_group()
    if rank == 0:
        print(f"checkpoints and logs in {args.out}")
    return result
