"""Forward + backward of PoincareMLR against nn.Linear at 64 -> 10 classes, one run.

Run: ``python -m pytest benchmarks/bench_mlr.py --benchmark-enable``. Batch sizes 256 and
4096 points (the logits and ``F.cross_entropy`` included); ``PoincareMLR`` on the ball, its
``Euclidean()`` twin (an affine layer through the same module) and ``nn.Linear`` (the
baseline). The ratio table (median time / ``nn.Linear``'s median, same process, same
tensors) is printed at the end. ``HYPERGEO_BENCH_THREADS`` (default 1) sets the torch thread
count (``benchmarks/conftest.py``).
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

import hypergeo
from hypergeo.nn import PoincareMLR

IN, CLASSES = 64, 10
BATCHES = (256, 4096)
RESULTS: dict[tuple[int, str], float] = {}


def make_step(kind: str, batch: int) -> Callable[[], None]:
    """One forward + backward closure (cross-entropy on random labels), inputs fixed by seed."""
    torch.manual_seed(0)
    y = torch.randint(CLASSES, (batch,))
    if kind == "nn.Linear":
        layer: torch.nn.Module = torch.nn.Linear(IN, CLASSES)
        x = (0.3 * torch.randn(batch, IN)).requires_grad_()
    else:
        manifold = (
            hypergeo.PoincareBall(c=1.0) if kind == "PoincareMLR (ball)" else hypergeo.Euclidean()
        )
        layer = PoincareMLR(IN, CLASSES, manifold)
        with torch.no_grad():
            layer.offset.copy_(manifold.expmap0(0.3 * torch.randn(CLASSES, IN)))
        x = manifold.expmap0(0.3 * torch.randn(batch, IN)).requires_grad_()

    def step() -> None:
        torch.nn.functional.cross_entropy(layer(x), y).backward()

    return step


KINDS = ("nn.Linear", "PoincareMLR (ball)", "PoincareMLR (Euclidean)")


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("kind", KINDS)
def test_forward_backward(benchmark, kind: str, batch: int) -> None:
    step = make_step(kind, batch)
    benchmark.group = f"MLR {IN} -> {CLASSES}, batch {batch}"
    benchmark.extra_info["kind"] = kind
    benchmark.pedantic(step, rounds=30, iterations=5, warmup_rounds=3)
    RESULTS[(batch, kind)] = benchmark.stats.stats.median


def teardown_module() -> None:
    if not RESULTS:
        return
    print(f"\n| batch | {' | '.join(KINDS)} | ball / nn.Linear |")
    print("|---:|" + "---:|" * (len(KINDS) + 1))
    for batch in BATCHES:
        base = RESULTS.get((batch, "nn.Linear"))
        if base is None:
            continue
        cells = [f"{RESULTS[(batch, k)] * 1e3:.3f} ms" for k in KINDS if (batch, k) in RESULTS]
        ratio = RESULTS.get((batch, "PoincareMLR (ball)"), float("nan")) / base
        print(f"| {batch} | {' | '.join(cells)} | {ratio:.2f}x |")
