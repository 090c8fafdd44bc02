"""Compiled (inductor) vs eager on the CPU: DHGC and MobiusLinear forward + backward.

Run: ``python -m pytest benchmarks/bench_compile.py --benchmark-enable -q -s``
(``HYPERGEO_BENCH_THREADS`` sets the thread count, default 1). DHGC(64, 64) at DHANet size
(B = 8, N = 778) on a given graph (the dynamic kNN graph as ``edge_index``: no graph break,
``fullgraph=True``) and with the dynamic graph (one graph break: the search runs eagerly);
MobiusLinear(64, 64) on the same points. Compile time is excluded (two warm-up rounds).
"""

from __future__ import annotations

import pytest
import torch
from report import write_lines

import hypergeo
from hypergeo.nn import DHGC, MobiusLinear

B, N, DIM, K = 8, 778, 64, 16
RESULTS: dict[tuple[str, str], float] = {}


def _cases() -> dict[str, tuple[torch.nn.Module, tuple, bool]]:
    torch.manual_seed(0)
    ball = hypergeo.PoincareBall(c=1.0)
    x = ball.expmap0(0.3 * torch.randn(B, N, DIM))
    flat = x.reshape(B * N, DIM)
    batch = torch.arange(B).repeat_interleave(N)
    edges = hypergeo.knn_graph(flat, K, batch, True, manifold=ball)

    class Given(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.conv = DHGC(DIM, DIM, None, ball)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.conv(x, edges)

    return {
        "MobiusLinear": (MobiusLinear(DIM, DIM, ball), (x,), True),
        "DHGC edge_index": (Given(), (flat,), True),
        "DHGC dynamic": (DHGC(DIM, DIM, K, ball), (x,), False),
    }


CASES = list(_cases())


@pytest.mark.parametrize("mode", ["eager", "compiled"])
@pytest.mark.parametrize("name", CASES)
def test_compiled_vs_eager(benchmark, name: str, mode: str) -> None:
    torch._dynamo.reset()
    module, args, fullgraph = _cases()[name]
    leaves = [a.detach().clone().requires_grad_() for a in args]
    fn = torch.compile(module, fullgraph=fullgraph) if mode == "compiled" else module

    def step() -> None:
        fn(*leaves).sum().backward()

    benchmark.group = name
    benchmark.pedantic(step, rounds=5, warmup_rounds=2)
    if benchmark.stats is not None:
        RESULTS[(name, mode)] = benchmark.stats.stats.median * 1e3


@pytest.fixture(scope="module", autouse=True)
def _table(pytestconfig: pytest.Config):
    yield
    if not RESULTS:
        return
    lines = [
        "",
        f"forward+backward, B={B}, N={N}, {DIM}-d, float32, {torch.get_num_threads()} thread(s)",
        "| layer | eager (ms) | compiled (ms) | compiled / eager |",
        "|---|---|---|---|",
    ]
    for name in CASES:
        e, c = RESULTS.get((name, "eager")), RESULTS.get((name, "compiled"))
        if e and c:
            lines.append(f"| {name} | {e:.1f} | {c:.1f} | {c / e:.2f} |")
    write_lines(pytestconfig, lines)
