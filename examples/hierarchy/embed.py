"""``python -m examples.hierarchy embed``: trees into the 2-d Poincaré disk vs 2-d / 10-d
Euclidean space with the Nickel-Kiela ranking loss; reconstruction table and pictures.

Nickel & Kiela, *Poincaré Embeddings for Learning Hierarchical Representations* (NeurIPS
2017): for each (node, relative) pair of the tree's transitive closure, the loss is the
cross-entropy of ranking the relative first among ``negatives`` sampled non-relatives by
``-d(u, v)``. The same loss, initialisation (uniform in ``[-1e-3, 1e-3]``), optimiser
(``RiemannianAdam``; plain Adam on the Euclidean points), learning rate and budget in every
space; only ``manifold=`` changes.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from statistics import mean, stdev

import torch
from tqdm import tqdm

import hypergeo
from hypergeo.graph import gromov_delta, shortest_path_lengths
from hypergeo.optim import ManifoldParameter, RiemannianAdam

from .data import Tree, balanced_tree, icd10_tree, random_tree
from .draw import save_embedding_png
from .metrics import Reconstruction, reconstruction

#: name -> (manifold factory, dimension)
SPACES = {
    "ball-2": (lambda: hypergeo.PoincareBall(c=1.0), 2),
    "euclid-2": (hypergeo.Euclidean, 2),
    "euclid-10": (hypergeo.Euclidean, 10),
}


def train_embedding(
    tree: Tree,
    manifold: hypergeo.Manifold,
    dim: int,
    *,
    epochs: int,
    batch_size: int,
    negatives: int,
    lr: float,
    seed: int,
    bar: tqdm | None = None,
) -> torch.Tensor:
    """Nickel-Kiela embedding ``(N, dim)`` of ``tree`` on ``manifold``."""
    g = torch.Generator().manual_seed(seed)
    N = tree.num_nodes
    init = (torch.rand(N, dim, generator=g) * 2 - 1) * 1e-3
    z = ManifoldParameter(init, manifold) if not manifold.is_flat else torch.nn.Parameter(init)
    opt = RiemannianAdam([z], lr=lr)
    pairs = tree.closure()
    pairs = torch.cat([pairs, pairs.flip(0)], 1)  # both directions of the symmetric relation
    for _ in range(epochs):
        perm = torch.randperm(pairs.shape[1], generator=g)
        for lo in range(0, len(perm), batch_size):
            u, v = pairs[:, perm[lo : lo + batch_size]]
            neg = torch.randint(N, (len(u), negatives), generator=g)
            cand = torch.cat([v[:, None], neg], 1)
            bad = tree.related(u[:, None], neg)  # relatives (and u itself) are not negatives
            d = manifold.dist(z[u][:, None], z[cand])
            logits = (-d).masked_fill(torch.cat([torch.zeros_like(bad[:, :1]), bad], 1), -1e9)
            loss = torch.nn.functional.cross_entropy(logits, torch.zeros_like(u))
            opt.zero_grad()
            loss.backward()
            opt.step()
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{float(loss.detach()):.3f}")
    return z.detach()


def make_trees(args: argparse.Namespace) -> list[Tree]:
    """The trees named in ``--trees`` at the sizes of the flags."""
    out = []
    for name in args.trees.split(","):
        if name == "balanced":
            out.append(balanced_tree(args.branching, args.depth))
        elif name == "random":
            out.append(random_tree(args.random_nodes, seed=0))
        elif name == "icd10":
            out.append(icd10_tree(args.icd_depth))
        else:
            raise ValueError(f"--trees: unknown tree {name!r} (balanced, random, icd10)")
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of the ``embed`` command (defaults: about 2 minutes on 2 shared CPU cores)."""
    p.add_argument("--trees", default="balanced,random,icd10", help="balanced,random,icd10")
    p.add_argument("--spaces", default=",".join(SPACES), help=",".join(SPACES))
    p.add_argument("--branching", type=int, default=4)
    p.add_argument("--depth", type=int, default=5)
    p.add_argument("--random-nodes", type=int, default=1365)
    p.add_argument("--icd-depth", type=int, default=3, help="3: 1854 codes; 6: all 12543")
    p.add_argument("--epochs", type=int, default=50)
    p.add_argument("--batch-size", type=int, default=1024)
    p.add_argument("--negatives", type=int, default=20)
    p.add_argument("--lr", type=float, default=0.05)
    p.add_argument("--seeds", default="0", help="comma-separated training seeds")
    p.add_argument("--out", default="runs/hierarchy/embed", help="folder for pictures, table")
    p.add_argument("--threads", type=int, default=1, help="CPU threads (small tensors: 1)")
    p.add_argument("--no-progress", action="store_true")


def _cell(values: list[float], fmt: str) -> str:
    if len(values) == 1:
        return format(values[0], fmt)
    return f"{format(mean(values), fmt)} ± {format(stdev(values), fmt)}"


def run(args: argparse.Namespace) -> dict[str, dict[str, list[Reconstruction]]]:
    """Entry point: train every (tree, space, seed), print the table, write the pictures."""
    torch.set_num_threads(args.threads)
    spaces = args.spaces.split(",")
    for s in spaces:
        if s not in SPACES:
            raise ValueError(f"--spaces: unknown space {s!r} ({', '.join(SPACES)})")
    seeds = [int(s) for s in args.seeds.split(",")]
    trees = make_trees(args)
    out = Path(args.out)
    total = len(trees) * len(spaces) * len(seeds) * args.epochs
    bar = tqdm(total=total, desc="embed", disable=args.no_progress, leave=False)
    results: dict[str, dict[str, list[Reconstruction]]] = {}
    lines = [
        "| tree | N | delta (rel.) | space | MAP | mean rank | distortion |",
        "|---|---:|---|---|---:|---:|---:|",
    ]
    t0 = time.time()
    pictures = []
    for tree in trees:
        delta = gromov_delta(edge_index=tree.edge_index, num_nodes=tree.num_nodes)
        tdist = shortest_path_lengths(tree.edge_index, tree.num_nodes)
        results[tree.name] = {}
        panels = []
        for space in spaces:
            factory, dim = SPACES[space]
            runs = []
            for seed in seeds:
                manifold = factory()
                bar.set_description(f"{tree.name[:12]} {space} seed {seed}")
                z = train_embedding(
                    tree,
                    manifold,
                    dim,
                    epochs=args.epochs,
                    batch_size=args.batch_size,
                    negatives=args.negatives,
                    lr=args.lr,
                    seed=seed,
                    bar=bar,
                )
                runs.append(reconstruction(z, tree, manifold, tdist))
                if dim == 2 and seed == seeds[0]:
                    c = 1.0 if not manifold.is_flat else None
                    panels.append((z, f"{tree.name}: {space}", c))
            results[tree.name][space] = runs
            kind = "exact" if delta.exact else "sampled"
            lines.append(
                f"| {tree.name} | {tree.num_nodes} | {delta.delta:g} ({delta.relative:.2f}, "
                f"{kind}) | {space} | {_cell([r.mean_ap for r in runs], '.3f')} | "
                f"{_cell([r.mean_rank for r in runs], '.1f')} | "
                f"{_cell([r.distortion for r in runs], '.3f')} |"
            )
        if panels:
            slug = tree.name.split(" ")[0].lower().replace("-", "")
            pictures.append(
                save_embedding_png(out / f"{slug}.png", panels, tree.edge_index, tree.depth)
            )
    bar.close()
    table = "\n".join(lines)
    setting = (
        f"seeds {seeds}, {args.epochs} epochs, batch {args.batch_size} pairs, "
        f"{args.negatives} negatives, RiemannianAdam lr {args.lr}; {time.time() - t0:.0f} s"
    )
    print(table)
    print(setting)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(table + "\n\n" + setting + "\n", encoding="utf-8")
    print("pictures: " + ", ".join(str(p) for p in pictures))
    return results
