"""The CPU neighbourhood sum's backward: hypergeo's cached transpose against autograd's own.

Run: ``python benchmarks/bench_sparse_backward.py [--large] [--threads 1 0]``. One forward +
backward of ``out = A @ x`` (``A`` the weighted ``(N, N)`` matrix of an edge list, rows =
targets; ``x: (N, F)`` requires grad) in two ways, in the same process, interleaved over
``--rounds`` rounds:

- **autograd**: the CSR product as hypergeo computed it before (the sort by target kept, the
  CSR matrix built per call, ``torch``'s backward of ``sparse_csr @ dense``, which converts
  ``A^T`` to CSR, a sort of the entries, on every call);
- **hypergeo**: :meth:`hypergeo.graph.neighbourhoods.EdgeList.sum` (the transposed pattern built
  at the first backward and kept on the edge list).

Each per-call graph (``per call``: a fresh edge list, so both sides sort the edges by target
and hypergeo also builds its transpose) and a graph reused across calls (``cached``, a layer's
``cached=True``). Graphs: the 2665-node random tree of ``speed_targets.py`` (5328 edges) and,
with ``--large``, ``bench_large_graph.py``'s 2e5 nodes / 2e6 edges. Per case: the median ms of
each side and the ratio hypergeo / autograd (median of the per-round ratios, with their range).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_large_graph import synthetic_graph
from speed_targets import _tree

from hypergeo.graph.neighbourhoods import EdgeList


def _autograd_sum(graph: EdgeList, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """The sum as before: CSR matrix per call, autograd's backward of the product."""
    order, _, crow = graph.csr()
    if order is None:  # grouped by target already
        order = torch.arange(graph.src.numel())
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Ss]parse CSR.*", category=UserWarning)
        A = torch.sparse_csr_tensor(
            crow, graph.src[order], w[order], (graph.n, x.shape[0]), check_invariants=False
        )
        return A @ x


def _steps(e: torch.Tensor, n: int, f: int, dtype: torch.dtype) -> dict[str, Callable[[], None]]:
    g = torch.Generator().manual_seed(0)
    w = torch.rand(e.shape[1], generator=g, dtype=dtype)
    x = torch.randn(n, f, generator=g, dtype=dtype, requires_grad=True)
    kept = EdgeList(e[0], e[1], n, w)

    def run(out: torch.Tensor) -> None:
        out.sum().backward()
        x.grad = None

    return {
        "per call autograd": lambda: run(_autograd_sum(EdgeList(e[0], e[1], n, w), x, w)),
        "per call hypergeo": lambda: run(EdgeList(e[0], e[1], n, w).sum(x, w)),
        "cached autograd": lambda: run(_autograd_sum(kept, x, w)),
        "cached hypergeo": lambda: run(kept.sum(x, w)),
    }


def _time(step: Callable[[], None], repeat: int) -> float:
    t = time.perf_counter()
    for _ in range(repeat):
        step()
    return (time.perf_counter() - t) / repeat * 1e3


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--large", action="store_true", help="also the 2e5-node / 2e6-edge graph")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 0], help="0: torch's default")
    a = p.parse_args()
    default_threads = torch.get_num_threads()
    graphs = [("tree 2665 / 5328", _tree(2665, torch.Generator().manual_seed(0)), 2665, 100)]
    if a.large:
        graphs.append(("synthetic 2e5 / 2e6", synthetic_graph(200_000, 2_000_000), 200_000, 2))
    print(f"torch {torch.__version__}, {a.rounds} interleaved rounds, load {os.getloadavg()}\n")
    print("| graph | F, dtype | threads | graph use | autograd ms | hypergeo ms | ratio (range) |")
    print("|---|---|---|---|---|---|---|")
    for threads in a.threads:
        torch.set_num_threads(threads or default_threads)
        for name, e, n, repeat in graphs:
            for f, dtype in [(16, torch.float32), (18, torch.float64)]:
                steps = _steps(e, n, f, dtype)
                for s in steps.values():
                    s()  # warm-up (and the cached side's transpose)
                ms: dict[str, list[float]] = {k: [] for k in steps}
                for r in range(a.rounds):
                    keys = list(steps) if r % 2 == 0 else list(steps)[::-1]
                    for k in keys:
                        ms[k].append(_time(steps[k], repeat))
                for use in ("per call", "cached"):
                    old, new = ms[f"{use} autograd"], ms[f"{use} hypergeo"]
                    ratios = [b / o for b, o in zip(new, old, strict=True)]
                    print(
                        f"| {name} | {f}, {str(dtype)[6:]} | {torch.get_num_threads()} | {use} "
                        f"| {statistics.median(old):.2f} | {statistics.median(new):.2f} "
                        f"| {statistics.median(ratios):.2f} ({min(ratios):.2f}-"
                        f"{max(ratios):.2f}) |",
                        flush=True,
                    )
    print(f"\nload after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
