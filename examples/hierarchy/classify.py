"""``python -m examples.hierarchy classify``: node classification on a tree-structured graph
(HGCN's Disease in spirit) and a grid (the high-delta control), hyperbolic GCN vs its
Euclidean twin at several dimensions and seeds.

Model: ``exp_0(features) -> DHGC(F, d) -> DHGC(d, d) -> PoincareMLR(d, C)`` on the given graph
(``DHGC(x, edge_index)``: Möbius linear map, Einstein midpoint over each node's neighbours and
itself, tangent LeakyReLU), the same with ``manifold=Euclidean()`` (a mean-aggregation GCN
with an affine classifier). Full-batch RiemannianAdam, the epoch of best validation accuracy
is the one reported (its test accuracy).
"""

from __future__ import annotations

import argparse
import time
from itertools import pairwise
from pathlib import Path
from statistics import mean, stdev

import torch
from torch import Tensor, nn
from tqdm import tqdm

import hypergeo
from hypergeo.graph import gromov_delta
from hypergeo.nn import DHGC, PoincareMLR
from hypergeo.optim import RiemannianAdam

from .data import NodeData, disease_tree, grid_graph


class HyperbolicGCN(nn.Module):
    """``exp_0 -> DHGC x layers -> PoincareMLR`` on a fixed graph, on any manifold."""

    def __init__(
        self, in_dim: int, dim: int, num_classes: int, manifold: hypergeo.Manifold, layers: int = 2
    ) -> None:
        super().__init__()
        self.manifold = manifold
        sizes = [in_dim] + [dim] * layers
        self.convs = nn.ModuleList(DHGC(a, b, None, manifold) for a, b in pairwise(sizes))
        self.mlr = PoincareMLR(dim, num_classes, manifold)

    def forward(self, x: Tensor, edge_index: Tensor) -> Tensor:
        """Logits ``(N, C)`` of Euclidean node features ``x: (N, F)``."""
        h = self.manifold.expmap0(x)
        for conv in self.convs:
            h = conv(h, edge_index)
        return self.mlr(h)


def train_and_test(
    data: NodeData, manifold: hypergeo.Manifold, dim: int, *, epochs: int, lr: float, seed: int
) -> float:
    """Test accuracy at the epoch of best validation accuracy (the first such epoch)."""
    torch.manual_seed(seed)
    model = HyperbolicGCN(data.features.shape[1], dim, data.num_classes, manifold)
    opt = RiemannianAdam(model.parameters(), lr=lr)
    best_val, best_test = -1.0, 0.0
    for _ in range(epochs):
        opt.zero_grad()
        logits = model(data.features, data.edge_index)  # full batch: every node's logits
        nn.functional.cross_entropy(logits[data.train], data.labels[data.train]).backward()
        opt.step()
        # accuracies of the parameters before this step (no dropout: the same forward)
        correct = logits.detach().argmax(-1) == data.labels
        val = float(correct[data.val].float().mean())
        if val > best_val:
            best_val, best_test = val, float(correct[data.test].float().mean())
    return best_test


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of the ``classify`` command (defaults: about 2 minutes on 2 shared CPU cores)."""
    p.add_argument("--dims", default="2,4,16", help="embedding dimensions d")
    p.add_argument("--seeds", default="0,1,2", help="seeds (data set, split and init)")
    p.add_argument("--tree-depth", type=int, default=6, help="depth of the disease-like tree")
    p.add_argument("--grid-side", type=int, default=32)
    p.add_argument("--classes", type=int, default=4)
    p.add_argument("--flip", type=float, default=0.1, help="label noise per node / edge")
    p.add_argument("--feature-dim", type=int, default=16)
    p.add_argument("--noise", type=float, default=2.0, help="feature noise / class signal")
    p.add_argument("--epochs", type=int, default=100)
    p.add_argument("--lr", type=float, default=0.01)
    p.add_argument("--c", type=float, default=1.0, help="the ball has curvature -c")
    p.add_argument("--out", default="runs/hierarchy/classify", help="folder for the table")
    p.add_argument("--threads", type=int, default=1, help="CPU threads (small tensors: 1)")
    p.add_argument("--no-progress", action="store_true")


def datasets(args: argparse.Namespace, seed: int) -> list[NodeData]:
    """The two graphs of one seed at the sizes of the flags."""
    common = dict(
        num_classes=args.classes, flip=args.flip, dim=args.feature_dim, noise=args.noise, seed=seed
    )
    return [disease_tree(args.tree_depth, **common), grid_graph(args.grid_side, **common)]


def _cell(v: list[float]) -> str:
    return f"{mean(v):.3f}" if len(v) == 1 else f"{mean(v):.3f} ± {stdev(v):.3f}"


def run(args: argparse.Namespace) -> dict[tuple[str, int, str], list[float]]:
    """Entry point: every (graph, dimension, space, seed); the table; returns the accuracies."""
    torch.set_num_threads(args.threads)
    dims = [int(d) for d in args.dims.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    spaces = {"H": lambda: hypergeo.PoincareBall(c=args.c), "EU": hypergeo.Euclidean}
    data = {s: datasets(args, s) for s in seeds}
    names = [d.name.split(" (")[0] for d in data[seeds[0]]]
    deltas = [gromov_delta(edge_index=d.edge_index) for d in data[seeds[0]]]
    acc: dict[tuple[str, int, str], list[float]] = {}
    t0 = time.time()
    runs = len(names) * len(dims) * len(spaces) * len(seeds)
    with tqdm(total=runs, desc="classify", disable=args.no_progress, leave=False) as bar:
        for g, name in enumerate(names):
            for d in dims:
                for space, factory in spaces.items():
                    for s in seeds:
                        bar.set_description(f"{name[:10]} d={d} {space} seed {s}")
                        a = train_and_test(
                            data[s][g], factory(), d, epochs=args.epochs, lr=args.lr, seed=s
                        )
                        acc.setdefault((name, d, space), []).append(a)
                        bar.update(1)
    lines = [
        "| graph | N | delta (relative) | d | H (PoincareBall) | EU (Euclidean) |",
        "|---|---:|---|---:|---:|---:|",
    ]
    for g, name in enumerate(names):
        dl = deltas[g]
        kind = "exact" if dl.exact else "sampled lower bound"
        for d in dims:
            lines.append(
                f"| {name} | {data[seeds[0]][g].labels.numel()} | {dl.delta:g} ({dl.relative:.2f}, "
                f"{kind}) | {d} | {_cell(acc[(name, d, 'H')])} | {_cell(acc[(name, d, 'EU')])} |"
            )
    chance = [  # the majority class of each test split, averaged over the seeds
        mean(
            float(torch.bincount(data[s][g].labels[data[s][g].test]).max())
            / int(data[s][g].test.sum())
            for s in seeds
        )
        for g in range(len(names))
    ]
    setting = (
        f"test accuracy at the best validation epoch, mean ± std over seeds {seeds}; "
        f"{args.epochs} epochs, RiemannianAdam lr {args.lr}, c = {args.c}; majority class "
        "of the test split (mean over seeds): "
        + ", ".join(f"{n} {c:.3f}" for n, c in zip(names, chance, strict=True))
        + f"; {time.time() - t0:.0f} s"
    )
    table = "\n".join(lines)
    print(table)
    print(setting)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(table + "\n\n" + setting + "\n", encoding="utf-8")
    return acc
