"""``cached=True`` on issue 23's given-graph case: the time with and without the prepared-graph
cache, per manifold, and each against the flat twin with the same setting.

Run: ``python benchmarks/bench_graph_cache.py [--threads N] [--repeat R]``. The case is
``speed_targets.py``'s ``DHGC given graph`` (two ``DHGC(16, 16, k=None)`` layers over a
2665-node tree, forward + backward, the same ``edge_index`` tensor every call). All six
closures are built in one process and timed interleaved, ``--repeat`` calls each after two
warm-up calls; the table gives the medians (ms) and the ratio to the flat twin with the same
``cached``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from speed_targets import _tree


def case(manifold: object, cached: bool) -> Callable[[], None]:
    from hypergeo.nn import DHGC

    g = torch.Generator().manual_seed(0)
    e = _tree(2665, g)
    x = manifold.expmap0_features(0.3 * torch.randn(2665, 16, generator=g)).requires_grad_()
    layers = torch.nn.Sequential(
        DHGC(16, 16, None, manifold, cached=cached), DHGC(16, 16, None, manifold, cached=cached)
    )

    def run() -> None:
        layers[1](layers[0](x, edge_index=e), edge_index=e).sum().backward()

    return run


def main() -> None:
    import hypergeo

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    manifolds = {
        "ball": hypergeo.PoincareBall(),
        "hyperboloid": hypergeo.Lorentz(),
        "flat": hypergeo.Euclidean(),
    }
    runs = {(n, c): case(M, c) for n, M in manifolds.items() for c in (False, True)}
    for run in runs.values():
        run()
        run()
    times: dict[tuple[str, bool], list[float]] = {k: [] for k in runs}
    for _ in range(args.repeat):
        for k, run in runs.items():
            t0 = time.perf_counter()
            run()
            times[k].append(time.perf_counter() - t0)
    med = {k: 1e3 * statistics.median(v) for k, v in times.items()}
    print(f"{args.threads} thread(s), median of {args.repeat} interleaved calls")
    print("| manifold | cached | ms | ratio / flat twin (same cached) |")
    print("|---|---|---|---|")
    for (name, cached), ms in med.items():
        print(f"| {name} | {cached} | {ms:.2f} | {ms / med[('flat', cached)]:.2f} |")


if __name__ == "__main__":
    main()
