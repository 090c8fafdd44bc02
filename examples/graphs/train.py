"""Training and evaluation in small functions (after torchvision's references):
:func:`prepare` builds the task, :func:`train_one_epoch` takes one full-batch step,
:func:`evaluate` scores a split, :func:`fit` runs HGCN's model selection (early stopping on
validation, test at the best validation epoch) for one seed.

Deterministic for a fixed seed on one machine (CPU ``index_add_`` is deterministic; the
negatives come from a seeded ``torch.Generator``). Across processes
(:mod:`examples.graphs.distributed`, ``world > 1``): the supervision targets of a step are
:func:`shard`-ed by ``(rank, world)``, each rank's loss is its shard's sum over the global
target count times ``world`` (:class:`Objective`), DDP averages the gradients, so the step
is the one-process step up to the summation order.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from hypergeo import Manifold
from hypergeo.graph import negative_sampling
from hypergeo.nn import FermiDiracDecoder
from hypergeo.optim import RiemannianAdam

from . import distributed
from .data import GraphData
from .metrics import accuracy, average_precision, f1, roc_auc
from .models import GCN_NORMS, Encoder, ModelSpec, build_model
from .protocols import (
    LinkTask,
    NodeTask,
    fixed_link_task,
    hgcn_features,
    hgcn_link_task,
    node_task,
)

__all__ = [
    "Config",
    "Objective",
    "Problem",
    "Result",
    "evaluate",
    "fit",
    "param_groups",
    "prepare",
    "shard",
    "train_one_epoch",
]


@dataclass(frozen=True)
class Config:
    """One training run. Defaults are HGCN's ``config.py``."""

    task: str = "lp"
    protocol: str = "hgcn"
    model: str = "dhgc-ball"
    seed: int = 1234
    split_seed: int = 1234
    epochs: int = 5000
    patience: int = 100
    min_epochs: int = 100
    lr: float = 0.01
    weight_decay: float = 0.0
    dropout: float = 0.0
    dim: int = 16
    num_layers: int = 2
    c: float = 1.0
    r: float = 2.0
    t: float = 1.0
    normalize_feats: bool = True
    val_prop: float = 0.05
    test_prop: float = 0.1
    rank: int = 0
    world: int = 1
    #: ``"row"`` / ``"sym"`` (:data:`~examples.graphs.models.GCN_NORMS`); None: the
    #: protocol's (``"row"`` under ``hgcn``, ``"sym"`` under ``fixed``)
    gcn_norm: str | None = None

    def __post_init__(self) -> None:
        if self.world < 1:
            raise ValueError(f"world must be >= 1, got {self.world}")
        if not 0 <= self.rank < self.world:
            raise ValueError(f"rank must be in [0, world) = [0, {self.world}), got {self.rank}")
        if self.gcn_norm is not None and self.gcn_norm not in GCN_NORMS:
            raise ValueError(f"gcn_norm must be one of {GCN_NORMS} or None, got {self.gcn_norm!r}")

    def graph_norm(self) -> str:
        """The normalisation the weighted layers use: ``gcn_norm`` or the protocol's."""
        if self.gcn_norm is not None:
            return self.gcn_norm
        return "row" if self.protocol == "hgcn" else "sym"


@dataclass
class Problem:
    """A prepared task: features ``x``, the link or node task, and the model's spec."""

    x: Tensor
    link: LinkTask | None
    node: NodeTask | None
    labels: Tensor | None
    num_classes: int


@dataclass
class Result:
    """One run: metrics at the best validation epoch, epochs run, seconds per epoch (train
    step + evaluation) and per training step; ``losses`` the training loss of every epoch
    (the global loss, the same on every rank)."""

    config: dict[str, Any]
    best_epoch: int
    epochs: int
    val: dict[str, float]
    test: dict[str, float]
    sec_per_epoch: float
    sec_per_step: float
    extra: dict[str, Any] = field(default_factory=dict)
    losses: list[float] = field(default_factory=list)


def shard(t: Tensor, rank: int, world: int, dim: int = -1) -> Tensor:
    """The ``rank``-th of ``world`` interleaved parts of ``t`` along ``dim``."""
    if world == 1:
        return t
    idx = torch.arange(rank, t.shape[dim], world)
    return t.index_select(dim, idx)


def prepare(data: GraphData, cfg: Config) -> Problem:
    """The task of ``cfg`` on ``data``: the split (HGCN's or the fixed one) and HGCN's feature
    processing on the encoder's graph."""
    if cfg.task == "lp":
        if cfg.protocol == "hgcn":
            link = hgcn_link_task(data, cfg.val_prop, cfg.test_prop, cfg.split_seed)
        else:
            link = fixed_link_task(data, cfg.val_prop, cfg.test_prop, cfg.split_seed)
        x = hgcn_features(data, link.edge_index, cfg.normalize_feats, "lp")
        return Problem(x, link, None, None, 0)
    if cfg.task != "nc":
        raise ValueError(f"task must be 'lp' or 'nc', got {cfg.task!r}")
    node = node_task(data, cfg.protocol, cfg.split_seed)
    x = hgcn_features(data, node.edge_index, cfg.normalize_feats, "nc")
    return Problem(x, None, node, data.y, data.num_classes)


def _decode_logits(
    model: Encoder, dec: FermiDiracDecoder, z: Tensor, e: Tensor, link: LinkTask
) -> Tensor:
    if link.normalize_flat and model.manifold.is_flat:  # HGCN's Euclidean.normalize
        z = z.renorm(2, 0, 1.0)
    return dec.logits(z, e)


def _link_negatives(link: LinkTask, num_nodes: int, count: int, gen: torch.Generator) -> Tensor:
    if link.train_neg_pool is not None:  # HGCN: with replacement from its pool
        pick = torch.randint(link.train_neg_pool.shape[1], (count,), generator=gen)
        return link.train_neg_pool[:, pick]
    return negative_sampling(link.edge_index, num_nodes, count, generator=gen)


def param_groups(model: nn.Module, weight_decay: float) -> list[dict[str, Any]]:
    """The optimiser's groups: weight decay on every parameter but the manifolds' own (a
    learnable curvature's ``raw_c``), which get none. Decay pulls ``raw_c`` to 0, i.e.
    ``c = softplus(0) = ln 2``, whatever the loss wants (HGCN's code never trains its
    curvatures, so it never decays them either)."""
    own = {id(p) for m in model.modules() if isinstance(m, Manifold) for p in m.parameters()}
    decayed = [p for p in model.parameters() if id(p) not in own]
    free = [p for p in model.parameters() if id(p) in own]
    groups = [{"params": decayed, "weight_decay": weight_decay}]
    return groups + ([{"params": free, "weight_decay": 0.0}] if free else [])


def _reduction(count: int, world: int) -> tuple[str, float]:
    """How a rank reduces a mean over ``count`` targets: ``("mean", 1)`` for one process
    (unchanged); ``("sum", world / count)`` otherwise, this rank's share ``world * S_r /
    count``: DDP averages the ranks' gradients, so the average of the shares is the global
    mean ``S / count`` whatever the shard sizes (a mean per shard would not be)."""
    return ("mean", 1.0) if world == 1 else ("sum", world / count)


class Objective(nn.Module):
    """The training loss of one full-batch step, as a module so that DDP sees every
    parameter used (encoder, NC head, the decoder's manifold) inside one ``forward``.

    ``forward(gen) -> ()``: this rank's share (:func:`_reduction`) of HGCN's loss on its
    :func:`shard` of the targets: LP ``BCE(pos, 1) + BCE(neg, 0)``, each a mean over all the
    step's positives / negatives (the negatives drawn from ``gen``, all of them on every rank
    so that the stream stays the one-process stream); NC the cross-entropy, a mean over the
    training nodes."""

    def __init__(
        self, model: Encoder, dec: FermiDiracDecoder | None, prob: Problem, cfg: Config
    ) -> None:
        super().__init__()
        self.model, self.dec = model, dec
        self.prob, self.rank, self.world = prob, cfg.rank, cfg.world

    def forward(self, gen: torch.Generator) -> Tensor:
        prob, model, rank, world = self.prob, self.model, self.rank, self.world
        if prob.link is not None:
            assert self.dec is not None
            link = prob.link
            z = model(prob.x, link.edge_index)
            count = link.train_pos.shape[1]
            pos = shard(link.train_pos, rank, world)
            neg = shard(_link_negatives(link, prob.x.shape[0], count, gen), rank, world)
            lp = _decode_logits(model, self.dec, z, pos, link)
            ln = _decode_logits(model, self.dec, z, neg, link)
            # HGCN's loss: BCE(pos, 1) + BCE(neg, 0), each a mean (here from the logits: stable)
            red, scale = _reduction(count, world)
            bce = F.binary_cross_entropy_with_logits
            loss = bce(lp, torch.ones_like(lp), reduction=red) * scale
            return loss + bce(ln, torch.zeros_like(ln), reduction=red) * scale
        assert prob.node is not None and prob.labels is not None
        node = prob.node
        z = model(prob.x, node.edge_index)
        idx = shard(node.train, rank, world)
        logits = model.classify(z, node.edge_index)[idx]
        red, scale = _reduction(node.train.numel(), world)
        return F.cross_entropy(logits, prob.labels[idx], reduction=red) * scale


def train_one_epoch(
    model: Encoder,
    dec: FermiDiracDecoder | None,
    prob: Problem,
    optimizer: torch.optim.Optimizer,
    gen: torch.Generator,
    cfg: Config,
    objective: nn.Module | None = None,
) -> float:
    """One full-batch step on this rank's shard of the targets; returns the global loss
    (the mean of the ranks' shares). ``objective``: the :class:`Objective` to call, maybe
    DDP-wrapped (default: a new one on ``model``, ``dec``)."""
    objective = Objective(model, dec, prob, cfg) if objective is None else objective
    model.train()
    optimizer.zero_grad()
    loss = objective(gen)
    loss.backward()
    optimizer.step()
    return distributed.global_mean(loss)


@torch.no_grad()
def evaluate(
    model: Encoder, dec: FermiDiracDecoder | None, prob: Problem, split: str
) -> dict[str, float]:
    """Metrics of ``split`` (``"val"`` / ``"test"``): LP ``roc``, ``ap``; NC ``acc``, ``f1``,
    ``f1_macro`` (``f1`` is HGCN's: binary for two classes, micro otherwise)."""
    model.eval()
    if prob.link is not None:
        assert dec is not None
        link = prob.link
        graph = link.edge_index if split == "val" else link.test_edge_index
        pos, neg = (
            (link.val_pos, link.val_neg) if split == "val" else (link.test_pos, link.test_neg)
        )
        z = model(prob.x, graph)
        score = torch.sigmoid(_decode_logits(model, dec, z, torch.cat([pos, neg], 1), link))
        y = np.r_[np.ones(pos.shape[1]), np.zeros(neg.shape[1])]
        s = score.double().numpy()
        return {"roc": roc_auc(y, s), "ap": average_precision(y, s)}
    assert prob.node is not None and prob.labels is not None
    node = prob.node
    idx = getattr(node, split)
    z = model(prob.x, node.edge_index)
    pred = model.classify(z, node.edge_index)[idx].argmax(1).numpy()
    y = prob.labels[idx].numpy()
    k = prob.num_classes
    return {
        "acc": accuracy(y, pred),
        "f1": f1(y, pred, node.f1_average, k),
        "f1_macro": f1(y, pred, "macro", k),
    }


def _score(metrics: dict[str, float], task: str) -> float:
    """HGCN's model selection: mean of ROC AUC and AP for LP, F1 for NC."""
    return 0.5 * (metrics["roc"] + metrics["ap"]) if task == "lp" else metrics["f1"]


def fit(data: GraphData, cfg: Config, prob: Problem | None = None) -> Result:
    """Train one seed with early stopping on validation (HGCN's ``train.py``: evaluate every
    epoch, keep the test metrics of the best validation epoch, stop after ``patience``
    epochs without improvement once past ``min_epochs``). With ``cfg.world > 1`` (an
    initialised process group of that size,
    :func:`~examples.graphs.distributed.process_group`) every rank calls it with its
    ``cfg.rank`` and the same seed: DDP over the shards of the targets, model selection on
    rank 0's validation score."""
    prob = prepare(data, cfg) if prob is None else prob
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    spec = ModelSpec(
        in_dim=prob.x.shape[1],
        dim=cfg.dim,
        num_classes=prob.num_classes,
        task=cfg.task,
        num_layers=cfg.num_layers,
        dropout=cfg.dropout,
        c=cfg.c,
        gcn_norm=cfg.graph_norm(),
    )
    model = build_model(cfg.model, spec)
    dec = FermiDiracDecoder(model.manifold, cfg.r, cfg.t) if cfg.task == "lp" else None
    optimizer = RiemannianAdam(param_groups(model, cfg.weight_decay), lr=cfg.lr)
    # one process: the Objective itself; world > 1: in DDP (gradients averaged over ranks)
    objective = distributed.wrap(Objective(model, dec, prob, cfg), cfg.world)
    best, best_val, best_test, best_epoch, counter = -1.0, {}, {}, 0, 0
    step_time = epoch_time = 0.0
    epoch = 0
    losses: list[float] = []
    for epoch in range(1, cfg.epochs + 1):
        t0 = time.perf_counter()
        loss = train_one_epoch(model, dec, prob, optimizer, gen, cfg, objective)
        t1 = time.perf_counter()
        losses.append(loss)
        if not np.isfinite(loss):  # the global loss: every rank raises together
            raise FloatingPointError(f"{cfg.model}: non-finite loss {loss} at epoch {epoch}")
        val = evaluate(model, dec, prob, "val")
        score = distributed.agree(_score(val, cfg.task))  # rank 0's decides on every rank
        if score > best:
            best, best_val, best_epoch, counter = score, val, epoch, 0
            best_test = evaluate(model, dec, prob, "test")
        else:
            counter += 1
        step_time += t1 - t0
        epoch_time += time.perf_counter() - t0
        if counter >= cfg.patience and epoch > cfg.min_epochs:
            break
    # the curvatures a learnable-c model ended with (per layer, in model order)
    curv = [float(m.c.detach()) for m in model.modules() if getattr(m, "learnable", False)]
    return Result(
        asdict(cfg),
        best_epoch,
        epoch,
        best_val,
        best_test,
        epoch_time / epoch,
        step_time / epoch,
        {"c": curv} if curv else {},
        losses,
    )
