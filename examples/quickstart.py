"""hypergeo quick start: the same DHGC point-cloud classifier on the Poincaré ball and in
Euclidean space (one argument), trained with RiemannianAdam on generated primitive shapes.
Prints the test accuracy of both. Run: ``python examples/quickstart.py`` (about a minute)."""

import argparse

import torch
from pointclouds import SHAPES, sample
from tqdm import tqdm

import hypergeo
from hypergeo.nn import DHGC
from hypergeo.optim import RiemannianAdam


class Classifier(torch.nn.Module):
    """``expmap0 -> DHGC -> DHGC -> logmap0 -> max-pool -> linear`` on any manifold."""

    def __init__(self, manifold: hypergeo.Manifold, width: int, k: int) -> None:
        super().__init__()
        self.manifold, self.head = manifold, torch.nn.Linear(width, len(SHAPES))
        self.conv1, self.conv2 = DHGC(3, width, k, manifold), DHGC(width, width, k, manifold)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        h = self.conv2(self.conv1(self.manifold.expmap0(0.5 * points)))  # exp_0 of the xyz
        return self.head(self.manifold.logmap0(h).amax(dim=1))


def accuracy(manifold: hypergeo.Manifold, x, y, args: argparse.Namespace) -> float:
    torch.manual_seed(args.seed)
    model, cut = Classifier(manifold, args.width, args.k).to(x.device), 2 * len(x) // 3
    opt = RiemannianAdam(model.parameters(), lr=args.lr)
    for _ in tqdm(range(args.epochs), desc=str(manifold), leave=False):
        for i in range(0, cut, 32):  # batches of 32 clouds
            b = slice(i, min(i + 32, cut))
            opt.zero_grad()
            torch.nn.functional.cross_entropy(model(x[b]), y[b]).backward()
            opt.step()
    with torch.no_grad():
        return float((model(x[cut:]).argmax(-1) == y[cut:]).float().mean())


def main() -> None:
    p = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--clouds", type=int, default=720, help="clouds (2/3 train, 1/3 test)")
    p.add_argument("--k", type=int, default=10, help="neighbours per point")
    p.add_argument("--width", type=int, default=32, help="DHGC feature width")
    p.add_argument("--epochs", type=int, default=15)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--c", type=float, default=1.0, help="the ball has curvature -c")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="CPU threads (small tensors: 1 is best)")
    torch.set_num_threads((args := p.parse_args()).threads)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    x, y = (t.to(device) for t in sample(args.clouds, 96, torch.Generator().manual_seed(0)))
    for manifold in (hypergeo.PoincareBall(c=args.c), hypergeo.Euclidean()):
        print(f"{manifold}: test accuracy {accuracy(manifold, x, y, args):.3f}")


if __name__ == "__main__":
    main()
