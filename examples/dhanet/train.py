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
(per-epoch means and validation metrics), ``notes.txt`` (the loss terms and what the data
set cannot provide). ``--resume`` restores the model, the optimiser state of the stage it
belongs to (a checkpoint written at a stage boundary starts the next stage with a fresh
optimiser, as an uninterrupted run does), the position, the running epoch means and every
RNG, cuts the logs back to that step, and continues the same loss curve bit for bit.

Units: :func:`fit` is the stage loop; :class:`Trainer` holds a run's model and logs, with
:meth:`Trainer.train_one_epoch`, :meth:`Trainer.train_step`, :meth:`Trainer.end_epoch`
(validation, records) and :meth:`Trainer.save` (checkpoint); :class:`~examples.dhanet.
train_state.TrainState` is the position and :class:`~examples.dhanet.train_log.RunLogger`
the logs.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Sampler

import hypergeo

from .files import DataFileError
from .losses import LossWeights, describe_terms, dhanet_loss, target_coverage, term_names
from .metrics import chamfer_distance, mean_joint_error
from .models import MANIFOLDS, VARIANTS, DHANet, DHANetConfig, load_pretrained, on_manifold
from .models.checkpoint import load_checkpoint, save_checkpoint
from .train_log import RunLogger
from .train_state import TrainState, rng_state, seed_everything, set_rng_state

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
    data: dict[str, Any] = field(default_factory=dict)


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
    *,
    shapenet_root: str | Path | None = None,
    ycb_root: str | Path | None = None,
    mano: str | Path | None = None,
    crop: str = "full",
) -> Dataset:
    """The data set ``name`` (one of :data:`DATASETS`) at ``root`` for ``split``; with
    ``augment`` the loaders' default training augmentations (per-sample seeds from
    ``(seed, index, epoch)`` once :func:`set_data_epoch` is called, so resumed runs see the
    same augmented frames). ``shapenet_root`` (ObMan's objects), ``crop`` (ObMan and the
    synthetic set: ``'full'`` or obman_train's ``'hand'`` crop), ``ycb_root`` (HO-3D's
    objects) and ``mano`` (an official MANO pickle, for HO-3D's hand vertices) are passed to
    the loaders that use them; giving one to another data set is an error."""
    from . import data

    classes = {
        "synthetic": data.SyntheticDataset,
        "obman": data.ObManDataset,
        "ho3d": data.HO3DDataset,
        "fhb": data.FHBDataset,
    }
    if name not in classes:
        raise ValueError(f"dataset: expected one of {DATASETS}, got {name!r}")
    kwargs: dict[str, Any] = {
        "augment": data.AugmentConfig() if augment else None,
        "max_samples": max_samples,
        "seed": seed,
    }
    given = {"shapenet_root": shapenet_root, "ycb_root": ycb_root, "crop": crop != "full"}
    uses = {"obman": {"shapenet_root", "crop"}, "synthetic": {"crop"}, "ho3d": {"ycb_root"}}
    wrong = [k for k, v in given.items() if v and k not in uses.get(name, set())]
    if wrong:
        raise ValueError(f"{wrong[0]}: not used by the {name!r} data set")
    if name in ("obman", "synthetic"):
        kwargs["crop"] = crop
    if shapenet_root is not None:
        kwargs["shapenet_root"] = shapenet_root
    if name == "ho3d":
        kwargs["ycb_root"] = ycb_root
        if mano is not None:
            from .hand import from_mano_pickle

            kwargs["hand_assets"] = from_mano_pickle(mano)
    return classes[name](root, split, **kwargs)


def add_data_arguments(parser: argparse.ArgumentParser, crop_default: str | None = "full") -> None:
    """Data set flags shared by ``train`` and ``evaluate`` (``evaluate``'s ``--crop``
    defaults to the one its checkpoint was trained with)."""
    parser.add_argument("--data", required=True, help="data set root")
    parser.add_argument("--dataset", choices=DATASETS, default="synthetic")
    parser.add_argument(
        "--shapenet-root", default=None, help="ShapeNetCore.v2 root of ObMan's objects (obman)"
    )
    parser.add_argument(
        "--ycb-root", default=None, help="folder with models/<objName>/textured_simple.obj (ho3d)"
    )
    parser.add_argument(
        "--crop",
        choices=("full", "hand"),
        default=crop_default,
        help="obman/synthetic: the full frame, or obman_train's crop around the hand "
        "(2.2 x the 2-D joints' extent)"
        + ("" if crop_default else "; default: the checkpoint's training crop"),
    )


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


def set_data_epoch(dataset: Dataset, epoch: int) -> None:
    """Call ``set_epoch(epoch)`` on ``dataset`` (or the data set it wraps: ``Subset``,
    :class:`CachedDataset`) when it has one, so that augmentations depend on ``(seed, index,
    epoch)`` only and a resumed epoch, with or without worker processes, sees the same
    frames."""
    seen = set()
    while dataset is not None and id(dataset) not in seen:
        seen.add(id(dataset))
        if hasattr(dataset, "set_epoch"):
            dataset.set_epoch(epoch)  # type: ignore[attr-defined]
            return
        dataset = getattr(dataset, "dataset", None) or getattr(dataset, "base", None)


# ---- model and optimiser -----------------------------------------------------------------------


def make_optimizer(model: nn.Module, lr: float) -> torch.optim.Optimizer:
    """RiemannianAdam over the trainable parameters (manifold parameters move on their
    manifold, plain ones get Adam)."""
    params = [p for p in model.parameters() if p.requires_grad]
    return hypergeo.optim.RiemannianAdam(params, lr=lr)


def build_model(cfg: TrainConfig, device: torch.device) -> DHANet:
    """The model of ``cfg`` with optional ImageNet encoders and initial weights: a DHANet
    checkpoint (e.g. a trained baseline, as the paper initialises DHANet; only keys of the
    same name and shape are taken) or obman_train's released ``checkpoint.pth.tar`` (mapped by
    name, see :mod:`examples.dhanet.models.obman_train`)."""
    model = DHANet(DHANetConfig(**cfg.model))
    if cfg.pretrained:
        for enc in (model.hand_encoder, model.obj_encoder):
            load_pretrained(enc.backbone, cfg.pretrained)
    if cfg.init_from:
        from .models.obman_train import is_obman_train_checkpoint, load_obman_train

        if is_obman_train_checkpoint(cfg.init_from):
            load_obman_train(model, cfg.init_from)
        else:
            src = load_checkpoint(cfg.init_from)["model"]
            own = model.state_dict()
            take = {k: v for k, v in src.items() if k in own and own[k].shape == v.shape}
            model.load_state_dict(take, strict=False)
    return model.to(device)


@torch.no_grad()
def validate(
    model: DHANet, loader: DataLoader, cfg: TrainConfig, device: torch.device, terms: str
) -> dict[str, float]:
    """Mean validation loss, hand joint error (mm) and object Chamfer (mm^2)."""
    was = model.training
    model.eval()
    sums = {"loss": 0.0, "hand_error_mm": 0.0, "obj_chamfer_mm2": 0.0}
    n = 0
    weights = LossWeights.from_dict(cfg.loss_weights)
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


# ---- the run -----------------------------------------------------------------------------------


class Trainer:
    """One training run: the model, its logs and data, and the units of the loop.

    Every rank builds one; rank 0 writes logs and checkpoints. :meth:`restore` reads
    ``cfg.out/last.pt``; :func:`fit` drives the stages.
    """

    def __init__(
        self,
        cfg: TrainConfig,
        train_set: Dataset,
        val_set: Dataset | None,
        device: torch.device,
    ) -> None:
        self.cfg, self.train_set, self.val_set, self.device = cfg, train_set, val_set, device
        self.out = Path(cfg.out)
        self.rank, self.world = _rank(), _world()
        self.stages = [Stage(**s) for s in cfg.stages]
        self.weights = LossWeights.from_dict(cfg.loss_weights)
        self.per_rank = max(1, cfg.batch_size // self.world)
        if self.rank == 0:
            self.out.mkdir(parents=True, exist_ok=True)
        seed_everything(cfg.seed + self.rank)
        self.model = build_model(cfg, device)
        self.state = TrainState()
        self.saved_optimizer: dict[str, Any] | None = None  # {"stage": i, "state": ...}
        self.logger: RunLogger | None = None

    # -- checkpoint ------------------------------------------------------------------------

    def restore(self) -> None:
        """Continue from ``out/last.pt``: weights, position, history, running means, best
        score and every RNG (the optimiser state is loaded by :meth:`stage_optimizer` for
        the stage it belongs to)."""
        path = self.out / "last.pt"
        ckpt = load_checkpoint(path, map_location="cpu")
        model_cfg = DHANetConfig(**ckpt["model_config"]).as_dict()
        same_stages = stage_dicts(ckpt["train"]["stages"]) == stage_dicts(self.stages)
        if model_cfg != DHANetConfig(**self.cfg.model).as_dict() or not same_stages:
            raise ValueError(
                f"resume: {path} was written for model {ckpt['model_config']} and "
                f"stages {ckpt['train']['stages']}, not {self.cfg.model} / {self.cfg.stages}"
            )
        saved_weights = LossWeights.from_dict(ckpt["train"].get("loss_weights", {}))
        if saved_weights != self.weights:
            raise ValueError(
                f"resume: {path} was trained with the loss weights {saved_weights.as_dict()}, "
                f"not {self.weights.as_dict()}"
            )
        try:
            self.model.load_state_dict(ckpt["model"])
            self.state = TrainState.from_checkpoint(ckpt)
        except (RuntimeError, KeyError, TypeError, ValueError) as exc:
            raise DataFileError(path, f"cannot resume from it ({exc})", kind="checkpoint") from exc
        opt = ckpt.get("optimizer")
        self.saved_optimizer = opt if isinstance(opt, dict) and "stage" in opt else None
        rngs = ckpt["rng"]
        set_rng_state(rngs[self.rank] if self.rank < len(rngs) else rngs[0])

    def save(self, opt: torch.optim.Optimizer, stage_index: int, best_too: bool = False) -> None:
        """Write ``last.pt`` (and first ``best.pt`` with ``best_too``): weights, the
        optimiser state tagged with the stage it belongs to, the :class:`TrainState`, one RNG
        state per rank and the configuration; tensors and plain values only."""
        rngs: list[Any] = [rng_state()]
        if _dist_on():
            rngs = [None] * self.world
            dist.all_gather_object(rngs, rng_state())
        if self.rank != 0:
            return
        state = {
            "model_config": self.cfg.model,
            "model": self.model.state_dict(),
            "optimizer": {"stage": stage_index, "state": opt.state_dict()},
            **self.state.as_dict(),
            "rng": rngs,
            "train": asdict(self.cfg),
        }
        if best_too:  # best first: a crash in between leaves last.pt one epoch behind
            save_checkpoint(self.out / "best.pt", state)
        save_checkpoint(self.out / "last.pt", state)

    # -- stages ----------------------------------------------------------------------------

    def stage_optimizer(self, stage_index: int) -> torch.optim.Optimizer:
        """A fresh optimiser for the stage; when resuming inside this stage, with the saved
        state (a checkpoint written at the stage's start holds the previous stage's state,
        which is not used)."""
        stage = self.stages[stage_index]
        self.model.set_stage(stage.branch)
        opt = make_optimizer(self.model, stage.lr)
        saved, self.saved_optimizer = self.saved_optimizer, None
        if saved is not None and int(saved["stage"]) == stage_index:
            opt.load_state_dict(saved["state"])
        return opt

    def open_logs_note(self) -> None:
        """Prepare the note on the loss terms (rank 0): which terms the stages use and which
        the training data cannot provide, from its first sample (read with every RNG state
        put back afterwards, so the run is the same with or without this note)."""
        self._notes: list[str] = []
        if self.rank != 0 or len(self.train_set) == 0:  # type: ignore[arg-type]
            return
        refined = VARIANTS[self.cfg.model["variant"]][0]
        saved = rng_state()
        try:
            sample = self.train_set[0]
        finally:
            set_rng_state(saved)
        for terms in dict.fromkeys(s.loss_terms for s in self.stages):
            self._notes.append(
                f"stages with terms={terms!r}: "
                + describe_terms(self.weights, refined, terms, sample)
            )

    def open_logs(self, resumed: bool) -> None:
        """Rank 0's :class:`RunLogger` (cut back to the checkpoint's step on resume), with
        the notes of :meth:`open_logs_note`."""
        if self.rank != 0:
            return
        refined = VARIANTS[self.cfg.model["variant"]][0]
        names = term_names(self.weights, refined)
        columns = ["step", "stage", "epoch", "lr", "loss", *names]
        self.logger = RunLogger(
            self.out, columns, self.state.global_step if resumed else None, self.state.history
        )
        for note in getattr(self, "_notes", []):
            self.logger.note(note)

    # -- epochs and steps ------------------------------------------------------------------

    def epoch_loader(self, stage_index: int) -> tuple[DataLoader, int]:
        """The loader of the current epoch, from the current step on, and its step count."""
        pos = self.state
        sampler = DistributedSampler(
            self.train_set,
            num_replicas=self.world,
            rank=self.rank,
            shuffle=True,
            seed=self.cfg.seed,
            drop_last=True,
        )
        epoch_key = stage_index * 100_000 + pos.epoch
        sampler.set_epoch(epoch_key)
        set_data_epoch(self.train_set, epoch_key)
        gen = torch.Generator().manual_seed(
            hash((self.cfg.seed, stage_index, pos.epoch, self.rank)) % 2**62
        )
        loader = DataLoader(
            self.train_set,
            batch_size=self.per_rank,
            sampler=SkipSampler(sampler, pos.step_in_epoch * self.per_rank),
            num_workers=self.cfg.workers,
            collate_fn=collate_fn,
            drop_last=True,
            generator=gen,
            persistent_workers=False,
        )
        return loader, len(sampler) // self.per_rank

    def train_step(
        self,
        net: nn.Module,
        opt: torch.optim.Optimizer,
        batch: dict[str, Any],
        terms: str,
        lr: float,
    ) -> dict[str, float]:
        """One optimisation step on ``batch`` at rate ``lr``; returns the loss, its terms and
        the fractions of samples without each term's target (means over ranks)."""
        for group in opt.param_groups:
            group["lr"] = lr
        batch = to_device(batch, self.device)
        result = net(prepare_image(batch["image"], self.cfg.image_size))
        loss, parts = dhanet_loss(result, batch, self.weights, terms)
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"loss is {float(loss)} at step {self.state.global_step}: {parts}"
            )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
        opt.step()
        vals = {
            "loss": float(loss.detach()),
            **{k: float(v.detach()) for k, v in parts.items()},
            **target_coverage(batch, list(parts)),
        }
        return _all_mean(vals, self.device)

    def train_one_epoch(
        self, net: nn.Module, opt: torch.optim.Optimizer, stage_index: int
    ) -> tuple[bool, int]:
        """Train the current epoch from the current step; return ``(finished, steps)``:
        ``finished`` is False when ``max_steps`` stopped it before its last step."""
        stage, pos = self.stages[stage_index], self.state
        loader, steps_total = self.epoch_loader(stage_index)
        stage_steps = steps_total * stage.epochs
        bar = None
        if self.rank == 0 and self.cfg.progress:
            from tqdm import tqdm

            bar = tqdm(
                total=steps_total,
                initial=pos.step_in_epoch,
                dynamic_ncols=True,
                desc=f"stage {stage_index + 1}/{len(self.stages)} ({stage.branch}) "
                f"epoch {pos.epoch + 1}/{stage.epochs}",
            )
        net.train()
        finished = True
        for batch in loader:
            lr = stage.lr_at(pos.epoch * steps_total + pos.step_in_epoch, stage_steps)
            vals = self.train_step(net, opt, batch, stage.loss_terms, lr)
            pos.add_step(vals)
            if self.logger is not None:
                self.logger.step(
                    {
                        "step": pos.global_step,
                        "stage": stage_index,
                        "epoch": pos.epoch,
                        "lr": lr,
                        **vals,
                    }
                )
            if bar is not None:
                bar.update(1)
                shown = [k for k in SHOWN if k in pos.running]
                bar.set_postfix({k: f"{pos.running[k]:.4g}" for k in shown})
            if self.cfg.checkpoint_every and pos.global_step % self.cfg.checkpoint_every == 0:
                self.save(opt, stage_index)
            if self.cfg.max_steps and pos.global_step >= self.cfg.max_steps:
                finished = pos.step_in_epoch >= steps_total
                break
        if bar is not None:
            bar.close()
        sync_buffers(self.model)
        return finished, steps_total

    def end_epoch(self, opt: torch.optim.Optimizer, stage_index: int) -> None:
        """Validate, append the epoch record, move to the next epoch (or stage) and save;
        ``best.pt`` tracks the lowest validation loss of the last stage (earlier stages
        optimise other terms) or, without validation, its last epoch."""
        stage, pos = self.stages[stage_index], self.state
        record: dict[str, Any] = {
            "stage": stage_index,
            "branch": stage.branch,
            "epoch": pos.epoch,
            "global_step": pos.global_step,
            "train": dict(pos.running),
        }
        if self.val_set is not None and len(self.val_set) > 0:  # type: ignore[arg-type]
            vsampler = DistributedSampler(
                self.val_set, num_replicas=self.world, rank=self.rank, shuffle=False
            )
            vloader = DataLoader(
                self.val_set,
                batch_size=self.per_rank,
                sampler=vsampler,
                num_workers=self.cfg.workers,
                collate_fn=collate_fn,
            )
            record["val"] = validate(self.model, vloader, self.cfg, self.device, stage.loss_terms)
            if self.rank == 0:
                print(
                    f"[val] stage {stage_index + 1} epoch {pos.epoch + 1}: "
                    + ", ".join(f"{k} {v:.4g}" for k, v in record["val"].items()),
                    flush=True,
                )
        if self.logger is not None:
            self.logger.epoch(record)
        else:
            pos.history.append(record)
        improved = False
        if stage_index == len(self.stages) - 1:
            score = record.get("val", {}).get("loss")
            improved = score is None or score < pos.best
            pos.best = min(pos.best, score) if score is not None else pos.best
        pos.end_epoch(stage.epochs)
        self.save(opt, stage_index, best_too=improved)

    def net(self) -> nn.Module:
        """The model, wrapped in DDP when there are several ranks."""
        if self.world == 1:
            return self.model
        return nn.parallel.DistributedDataParallel(
            self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None
        )


def fit(
    cfg: TrainConfig,
    train_set: Dataset,
    val_set: Dataset | None,
    resume: bool = False,
    device: torch.device | None = None,
) -> dict[str, Any]:
    """Train per ``cfg``: the stage loop over :class:`Trainer`'s units; return
    ``history``, ``global_step``, ``position`` and ``model``.

    Every rank calls this; rank 0 writes logs and checkpoints. With ``resume`` the run
    continues from ``cfg.out/last.pt``, wherever it was written (mid-epoch, at an epoch end,
    at a stage boundary), exactly as the uninterrupted run.
    """
    trainer = Trainer(cfg, train_set, val_set, device or torch.device("cpu"))
    trainer.open_logs_note()  # before restore: reading a sample must not move the RNGs
    if resume:
        trainer.restore()
    trainer.open_logs(resume)
    state, stages = trainer.state, trainer.stages
    stopped = False
    while state.stage < len(stages) and not stopped:
        stage_index = state.stage
        if stages[stage_index].epochs == 0:  # a 0-epoch stage
            state.stage, state.epoch = stage_index + 1, 0
            continue
        opt = trainer.stage_optimizer(stage_index)
        net = trainer.net()
        while state.stage == stage_index and not stopped:
            finished, _ = trainer.train_one_epoch(net, opt, stage_index)
            stopped = bool(cfg.max_steps and state.global_step >= cfg.max_steps)
            if not finished:
                trainer.save(opt, stage_index)
                break
            trainer.end_epoch(opt, stage_index)
    if _dist_on():
        dist.barrier()
    return {
        "history": state.history,
        "global_step": state.global_step,
        "position": state.position(),
        "model": trainer.model,
    }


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
        "--manifold",
        choices=MANIFOLDS,
        default="ball",
        help="model of hyperbolic space of the hyperbolic variants: the Poincaré ball (the "
        "paper's) or the hyperboloid (lorentz: dhgc-ihgc-h runs as dhgc-ihgc-l); the "
        "baseline and the Euclidean variants are unchanged",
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
        help="official MANO_RIGHT.pkl for the hand layer (default: bundled hand); also "
        "gives HO-3D its ground-truth hand vertices",
    )
    parser.add_argument(
        "--hand-hidden",
        default=None,
        help="comma-separated hidden sizes of the MANO-parameter MLP (default 2F,F/2 = "
        "1024,256; obman_train's --hidden_neurons to load its model)",
    )
    parser.add_argument(
        "--atlas-linear",
        action="store_true",
        help="AtlasNet output 200 * conv (obman_train's, unbounded) instead of 200 * tanh(conv)",
    )


def add_loss_arguments(parser: argparse.ArgumentParser) -> None:
    """Loss flags shared by ``train`` and ``quick``."""
    parser.add_argument(
        "--fit-mano-params",
        action="store_true",
        help="synthetic-set additions: also fit the ground-truth betas and pose "
        "(hand_betas_fit, hand_pose_fit at 0.167); not in the paper",
    )
    parser.add_argument(
        "--loss-weight",
        action="append",
        default=[],
        metavar="TERM=W",
        help="set one loss term's weight (repeatable), e.g. hand_pose_reg=0",
    )


def loss_weights_from_args(
    args: argparse.Namespace, base: LossWeights | None = None
) -> LossWeights:
    """``base`` (default: the paper's weights) with ``--fit-mano-params`` and every
    ``--loss-weight TERM=W`` applied."""
    weights = base or LossWeights()
    if getattr(args, "fit_mano_params", False):
        weights = weights.with_fits()
    d = weights.as_dict()
    for item in getattr(args, "loss_weight", []) or []:
        name, sep, value = item.partition("=")
        if not sep or name not in d:
            raise ValueError(f"loss_weight: expected TERM=W with TERM in {sorted(d)}, got {item!r}")
        d[name] = float(value)
    return LossWeights(**d)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of the ``train`` command."""
    add_data_arguments(parser)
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
        help="checkpoint whose matching weights initialise the model: a DHANet checkpoint "
        "(e.g. a trained baseline, as the paper does) or obman_train's released "
        "checkpoint.pth.tar (keys mapped by name; needs --atlas-linear)",
    )
    add_loss_arguments(parser)
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """A :class:`TrainConfig` from parsed ``train`` flags."""
    epochs = [int(e) for e in args.epochs.split(",")] if args.epochs else None
    stages = schedule(args.schedule, epochs, args.lr, args.decay, args.warmup_steps)
    model = DHANetConfig(
        variant=on_manifold(args.variant, args.manifold),
        width=args.width,
        k=args.k,
        curvature=args.curvature,
        learnable_curvature=args.learnable_curvature,
        mano=args.mano,
        atlas_tanh=not args.atlas_linear,
        hand_hidden=tuple(int(h) for h in args.hand_hidden.split(","))
        if args.hand_hidden
        else None,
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
        loss_weights=loss_weights_from_args(args).as_dict(),
        progress=not args.no_progress,
        data={
            "dataset": args.dataset,
            "root": str(args.data),
            "crop": args.crop,
            "augment": bool(args.augment),
            "shapenet_root": args.shapenet_root,
            "ycb_root": args.ycb_root,
        },
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Entry point of ``python -m examples.dhanet train``."""
    device = setup_distributed()
    cfg = config_from_args(args)
    options = {
        "shapenet_root": args.shapenet_root,
        "ycb_root": args.ycb_root,
        "mano": args.mano,
        "crop": args.crop,
    }
    train_set = build_dataset(
        args.dataset, args.data, "train", args.augment, args.max_samples, args.seed, **options
    )
    val_set = build_dataset(
        args.dataset, args.data, "val", False, args.max_samples, args.seed, **options
    )
    rank = _rank()
    try:
        result = fit(cfg, train_set, val_set, resume=args.resume, device=device)
    finally:
        if _dist_on():
            dist.destroy_process_group()
    if rank == 0:
        print(f"checkpoints and logs in {args.out}")
    return result
