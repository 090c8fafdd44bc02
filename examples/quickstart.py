"""hypergeo quick start: points on the Poincaré ball, geodesic distances, one argument for
hyperbolic vs Euclidean. Run: ``python examples/quickstart.py``."""

import argparse

import torch

import hypergeo
from hypergeo import poincare


def main() -> None:
    parser = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--c", type=float, default=1.0, help="ball curvature is -c")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.manual_seed(args.seed)

    v = torch.randn(6, 3)
    for manifold in (hypergeo.PoincareBall(c=args.c), hypergeo.Euclidean()):
        x = manifold.expmap0(v)
        mid = manifold.einstein_midpoint(x)
        print(
            f"{manifold}: |x| max {x.norm(dim=-1).max():.4f}, "
            f"d(x0, x1) = {manifold.dist(x[0], x[1]):.4f}, midpoint {mid.tolist()}"
        )
    x = poincare.expmap0(torch.tensor([5.0, 0.0]), c=args.c)
    print(f"log0(exp0(5 e1)) = {poincare.logmap0(x, c=args.c).tolist()} (float32)")


if __name__ == "__main__":
    main()
