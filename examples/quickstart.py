"""hypergeo quick start: node classification on a tree, hyperbolic GCN vs its Euclidean twin.

The graph is a tree whose node labels are inherited down the branches with noise and whose
features are noisy class means (``examples/hierarchy/data.py``, ``disease_tree``: HGCN's
Disease set in spirit). The model is ``exp_0 -> DHGC -> DHGC -> PoincareMLR`` on the given
``edge_index``, in a low dimension; ``manifold=`` is the only difference between the two runs.
Run: ``python examples/quickstart.py`` (well under a minute). The full study (more
dimensions, seeds, a high-delta control graph): ``python -m examples.hierarchy classify``.
"""

import argparse

import torch
from hierarchy.data import disease_tree
from tqdm import tqdm

import hypergeo
from hypergeo.graph import gromov_delta
from hypergeo.nn import DHGC, PoincareMLR
from hypergeo.optim import RiemannianAdam


class TreeGCN(torch.nn.Module):
    """``exp_0 -> DHGC(F, d) -> DHGC(d, d) -> PoincareMLR(d, classes)`` on any manifold."""

    def __init__(self, features: int, dim: int, classes: int, manifold: hypergeo.Manifold):
        super().__init__()
        self.manifold = manifold
        self.conv1 = DHGC(features, dim, None, manifold)  # k=None: given graphs only
        self.conv2 = DHGC(dim, dim, None, manifold)
        self.mlr = PoincareMLR(dim, classes, manifold)  # Euclidean(): an affine layer

    def forward(self, x: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor:
        h = self.conv1(self.manifold.expmap0(x), edge_index)  # points on the manifold
        return self.mlr(self.conv2(h, edge_index))  # logits (N, classes)


def accuracy(manifold: hypergeo.Manifold, data, args: argparse.Namespace) -> float:
    """Test accuracy at the epoch of best validation accuracy."""
    torch.manual_seed(args.seed)
    model = TreeGCN(data.features.shape[1], args.dim, data.num_classes, manifold)
    opt = RiemannianAdam(model.parameters(), lr=args.lr)
    best_val, test = -1.0, 0.0
    for _ in tqdm(range(args.epochs), desc=str(manifold), leave=False):
        opt.zero_grad()
        logits = model(data.features, data.edge_index)
        loss = torch.nn.functional.cross_entropy(logits[data.train], data.labels[data.train])
        loss.backward()
        opt.step()
        correct = logits.detach().argmax(-1) == data.labels
        if float(correct[data.val].float().mean()) > best_val:
            best_val = float(correct[data.val].float().mean())
            test = float(correct[data.test].float().mean())
    return test


def main() -> None:
    p = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--depth", type=int, default=5, help="tree depth (5: a few hundred nodes)")
    p.add_argument("--dim", type=int, default=2, help="embedding dimension")
    p.add_argument("--epochs", type=int, default=100)
    p.add_argument("--lr", type=float, default=0.01)
    p.add_argument("--c", type=float, default=1.0, help="the ball has curvature -c")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="CPU threads (small tensors: 1 is best)")
    torch.set_num_threads((args := p.parse_args()).threads)
    data = disease_tree(depth=args.depth, seed=args.seed)
    delta = gromov_delta(edge_index=data.edge_index)
    majority = torch.bincount(data.labels[data.test]).max() / data.test.sum()
    print(
        f"{data.name}: {data.num_classes} classes, Gromov delta {delta.delta:g}, "
        f"majority class {float(majority):.3f}"
    )
    for manifold in (hypergeo.PoincareBall(c=args.c), hypergeo.Euclidean()):
        print(f"{manifold}, d={args.dim}: test accuracy {accuracy(manifold, data, args):.3f}")


if __name__ == "__main__":
    main()
