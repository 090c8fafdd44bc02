"""Contention A/B between two checkouts: ``python benchmarks/contention_ab.py PATH``.

Imports ``hypergeo`` from the checkout at ``PATH`` (e.g. an earlier release made with
``git worktree add /tmp/old 16d5aba``) and prints, for ``knn_indices``, ``cdist + topk`` and
DHGC(64, 64) forward + backward (B = 8, N = 1024, 64-d, k = 16), the median time at one
thread and at torch's default thread count while a busy-loop process spins on CPU 1. Run it
for both checkouts in the same minutes to compare them under the same conditions.
"""

import os
import subprocess
import sys
import time

sys.path.insert(0, sys.argv[1] if len(sys.argv) > 1 else ".")

import torch

import hypergeo
from hypergeo.nn import DHGC

B, N, D, K = 8, 1024, 64, 16


def med(f, rounds: int = 7) -> float:
    f()
    ts = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return sorted(ts)[rounds // 2] * 1e3


def main() -> None:
    torch.manual_seed(0)
    ball = hypergeo.PoincareBall()
    x = ball.expmap0(0.3 * torch.randn(B, N, D))
    dhgc, mesh = DHGC(D, D, K, ball), x.clone().requires_grad_()
    ops = {
        "knn_indices": lambda: hypergeo.knn_indices(x, K, manifold=ball, sort=False),
        "cdist+topk": lambda: torch.cdist(x, x).topk(K, largest=False),
        "DHGC fwd+bwd": lambda: dhgc(mesh).sum().backward(),
    }
    default = torch.get_num_threads()
    torch.set_num_threads(1)
    idle = {k: med(f) for k, f in ops.items()}
    torch.set_num_threads(default)
    cpu = max(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    busy = subprocess.Popen(
        [sys.executable, "-c", f"import os\nos.sched_setaffinity(0, {{{cpu}}})\nwhile True: pass"]
    )
    time.sleep(0.5)
    try:
        loaded = {k: med(f) for k, f in ops.items()}
    finally:
        busy.kill()
        busy.wait()
    print(hypergeo.__file__)
    for k in ops:
        print(f"  {k}: {idle[k]:.0f} ms -> {loaded[k]:.0f} ms ({loaded[k] / idle[k]:.2f}x)")


if __name__ == "__main__":
    main()
