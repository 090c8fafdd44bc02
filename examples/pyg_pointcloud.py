"""DHGC inside a PyTorch Geometric pipeline: clouds of different sizes, a PyG ``DataLoader``,
ragged ``batch`` vectors, ``global_max_pool``; ``DHGC`` stands where PyG's
``DynamicEdgeConv`` would (which needs pyg-lib for its kNN). Needs ``torch_geometric``
(``pip install torch_geometric``, pure Python). Prints the test accuracy on the Poincaré
ball and in Euclidean space. Run: ``python examples/pyg_pointcloud.py`` (about a minute)."""

import argparse

import torch
from pointclouds import SHAPES, sample
from torch_geometric.data import Data
from torch_geometric.loader import DataLoader
from torch_geometric.nn import global_max_pool

import hypergeo
from hypergeo.nn import DHGC
from hypergeo.optim import RiemannianAdam


def clouds(n: int, lo: int, hi: int, seed: int) -> list[Data]:
    """``n`` shapes with ``lo..hi`` points each, as PyG ``Data(pos=..., y=...)``."""
    g = torch.Generator().manual_seed(seed)
    sizes = torch.randint(lo, hi + 1, (n,), generator=g).tolist()
    return [Data(pos=p[0], y=y) for p, y in (sample(1, s, g) for s in sizes)]


class Net(torch.nn.Module):
    """``expmap0 -> DHGC(batch) -> DHGC(batch) -> logmap0 -> global max pool -> linear``."""

    def __init__(self, manifold: hypergeo.Manifold, width: int, k: int) -> None:
        super().__init__()
        self.manifold, self.head = manifold, torch.nn.Linear(width, len(SHAPES))
        self.conv1, self.conv2 = DHGC(3, width, k, manifold), DHGC(width, width, k, manifold)

    def forward(self, data: Data) -> torch.Tensor:
        x = self.manifold.expmap0(0.5 * data.pos)  # (P, 3) points of all clouds
        x = self.conv2(self.conv1(x, batch=data.batch), batch=data.batch)  # kNN per cloud
        return self.head(global_max_pool(self.manifold.logmap0(x), data.batch))


def accuracy(manifold: hypergeo.Manifold, train: list[Data], test: list[Data], args) -> float:
    torch.manual_seed(args.seed)
    model = Net(manifold, args.width, args.k)
    opt = RiemannianAdam(model.parameters(), lr=args.lr)
    loader = DataLoader(train, batch_size=32, shuffle=True)
    for _ in range(args.epochs):
        for data in loader:
            opt.zero_grad()
            torch.nn.functional.cross_entropy(model(data), data.y).backward()
            opt.step()
    model.eval()
    with torch.no_grad():
        hits = [(model(d).argmax(-1) == d.y).sum() for d in DataLoader(test, batch_size=64)]
    return float(sum(hits)) / len(test)


def main() -> None:
    p = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--clouds", type=int, default=600, help="clouds (2/3 train, 1/3 test)")
    p.add_argument("--points", type=int, nargs=2, default=(48, 128), help="points per cloud")
    p.add_argument("--k", type=int, default=10, help="neighbours per point")
    p.add_argument("--width", type=int, default=32)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--lr", type=float, default=1e-2)
    p.add_argument("--seed", type=int, default=0)
    torch.set_num_threads(1)  # small tensors: one thread is fastest
    args = p.parse_args()
    data = clouds(args.clouds, *args.points, seed=0)
    cut = 2 * len(data) // 3
    for manifold in (hypergeo.PoincareBall(c=1.0), hypergeo.Euclidean()):
        print(f"{manifold}: test accuracy {accuracy(manifold, data[:cut], data[cut:], args):.3f}")


if __name__ == "__main__":
    main()
