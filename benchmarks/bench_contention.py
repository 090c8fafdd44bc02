"""Speed where users run it: torch's default thread count while another process keeps one
core busy, against one thread on an idle machine.

Run: ``python -m pytest benchmarks/bench_contention.py --benchmark-enable -q -s``

For each op (B = 8 clouds of N = 1024 points, 64-d, k = 16): the median of rounds at one
thread with nothing else running (the baseline), then the median at torch's default thread
count (``torch.get_num_threads()`` at start) while a busy-loop process started by this
benchmark spins on one core (pinned to the last CPU where the platform allows). The table
gives both and their ratio (targets: <= 2x; ``cdist + topk`` <= 1.5x). Only meaningful on a
machine with nothing else running: the baseline assumes the other cores are idle.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable

import pytest
import torch
from report import write_lines

import hypergeo
from hypergeo.nn import DHGC, IHGC

B, N, DIM, K = 8, 1024, 64, 16
#: torch's default thread count (recorded by conftest.py before it sets the benchmarks' own)
DEFAULT_THREADS = int(os.environ.get("HYPERGEO_TORCH_DEFAULT_THREADS", torch.get_num_threads()))
ROUNDS = 7
RESULTS: dict[str, dict[str, float]] = {}


def _ops() -> dict[str, Callable[[], object]]:
    torch.manual_seed(0)
    ball = hypergeo.PoincareBall(c=1.0)
    x = ball.expmap0(0.3 * torch.randn(B, N, DIM))
    flat = x.reshape(B * N, DIM)
    batch = torch.arange(B).repeat_interleave(N)
    dhgc = DHGC(DIM, DIM, K, ball)
    ihgc = IHGC(DIM, 32, 64, 64, DIM, K, ball)
    maps = (torch.randn(B, 32, 32, 32), torch.randn(B, 64, 8, 8), torch.randn(B, 64, 8, 8))
    xe = x.clone()
    mesh = x.detach().clone().requires_grad_()
    return {
        "knn_indices": lambda: hypergeo.knn_indices(x, K, manifold=ball, sort=False),
        "knn_graph (flat, batch)": lambda: hypergeo.knn_graph(flat, K, batch, True, manifold=ball),
        "cdist + topk (Euclidean)": lambda: torch.cdist(xe, xe).topk(K, largest=False),
        "DHGC(64, 64) fwd+bwd": lambda: dhgc(mesh).sum().backward(),
        "IHGC fwd+bwd": lambda: ihgc(mesh, *maps).sum().backward(),
    }


def _median_ms(fn: Callable[[], object]) -> float:
    fn()
    times = []
    for _ in range(ROUNDS):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return sorted(times)[len(times) // 2]


def _busy_core() -> subprocess.Popen:
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    code = "import os\n"
    if len(cpus) > 1:
        code += f"os.sched_setaffinity(0, {{{cpus[-1]}}})\n"
    code += "while True:\n    pass\n"
    return subprocess.Popen([sys.executable, "-c", code])


@pytest.fixture(scope="module")
def measured() -> dict[str, dict[str, float]]:
    before = torch.get_num_threads()
    ops = _ops()
    try:
        torch.set_num_threads(1)
        idle = {name: _median_ms(fn) for name, fn in ops.items()}
        torch.set_num_threads(DEFAULT_THREADS)
        busy = _busy_core()
        try:
            time.sleep(0.5)
            loaded = {name: _median_ms(fn) for name, fn in ops.items()}
        finally:
            busy.kill()
            busy.wait()
    finally:
        torch.set_num_threads(before)
    for name in ops:
        RESULTS[name] = {"idle_1": idle[name], "busy_default": loaded[name]}
    return RESULTS


@pytest.mark.parametrize("name", list(_ops()))
def test_contention(benchmark, measured, name: str) -> None:
    r = measured[name]
    benchmark.group = "contention"
    benchmark.extra_info.update(r)
    benchmark.pedantic(lambda: None, rounds=1)


@pytest.fixture(scope="module", autouse=True)
def _table(pytestconfig: pytest.Config):
    yield
    if not RESULTS:
        return
    lines = [
        "",
        f"B={B}, N={N}, {DIM}-d, k={K}, float32; default threads {DEFAULT_THREADS}; "
        f"torch {torch.__version__}",
        "| op | 1 thread idle (ms) | default threads, one core busy (ms) | slowdown |",
        "|---|---|---|---|",
    ]
    for name, r in RESULTS.items():
        lines.append(
            f"| {name} | {r['idle_1']:.1f} | {r['busy_default']:.1f} | "
            f"{r['busy_default'] / r['idle_1']:.2f}x |"
        )
    write_lines(pytestconfig, lines)
