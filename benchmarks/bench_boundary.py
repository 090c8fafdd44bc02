"""The library's boundary: the cost of the value checks, and DHGC in PyG's layouts.

Run: ``python -m pytest benchmarks/bench_boundary.py --benchmark-enable -s``
(``HYPERGEO_BENCH_THREADS`` sets the torch thread count, default 1).

1. **Validation cost** at DHANet size (B = 8 clouds of N = 778 points, 64-d, k = 16):
   DHGC(64, 64) forward + backward with the value checks on and off
   (``hypergeo.set_default_validate_args``), rounds interleaved in one process so that load
   affects both alike, and the check alone (``PoincareBall.check_point`` on the input) timed
   against the step. Target: <= 3% of the step.
2. **Layouts**: the same clouds through DHGC as a dense batch ``(B, N, D)``, as a flat PyG
   batch ``(P, D)`` with ``batch=``, as a padded batch with ``point_mask=`` (ragged sizes),
   and with the kNN graph given as ``edge_index``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
import torch
from report import write_lines

import hypergeo
from hypergeo.nn import DHGC

B, N, DIM, K = 8, 778, 64, 16
RESULTS: dict[str, float] = {}


def _inputs(seed: int = 0):
    torch.manual_seed(seed)
    ball = hypergeo.PoincareBall(c=1.0)
    x = ball.expmap0(0.3 * torch.randn(B, N, DIM))
    layer = DHGC(DIM, DIM, K, ball)
    return ball, x, layer


def _median_ms(fn: Callable[[], object], rounds: int) -> list[float]:
    out = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def test_validation_cost_interleaved(benchmark) -> None:
    ball, x, layer = _inputs()
    x = x.requires_grad_()

    def step() -> None:
        layer(x).sum().backward()

    on, off = [], []
    step()  # warm-up
    for _ in range(15):  # interleaved: on, off, on, off, ...
        on += _median_ms(step, 1)
        hypergeo.set_default_validate_args(False)
        try:
            off += _median_ms(step, 1)
        finally:
            hypergeo.set_default_validate_args(True)
    check = _median_ms(lambda: ball.check_point(x.detach()), 30)
    med = lambda v: sorted(v)[len(v) // 2]  # noqa: E731
    RESULTS.update(
        step_on_ms=med(on),
        step_off_ms=med(off),
        check_ms=med(check),
        on_over_off=med(on) / med(off),
        check_share=med(check) / med(off),
    )
    benchmark.extra_info.update(RESULTS)
    benchmark.group = "validation"
    benchmark.pedantic(step, rounds=3, warmup_rounds=0)


def _layouts() -> dict[str, Callable[[], None]]:
    ball, x, layer = _inputs(1)
    g = torch.Generator().manual_seed(2)
    sizes = torch.randint(N // 2, N + 1, (B,), generator=g)
    mask = torch.arange(N) < sizes.unsqueeze(1)  # ragged clouds, padded
    flat_full = x.reshape(B * N, DIM)
    batch_full = torch.arange(B).repeat_interleave(N)
    edges = hypergeo.knn_graph(flat_full, K, batch_full, True, manifold=ball)
    given = DHGC(DIM, DIM, None, ball)
    given.load_state_dict(layer.state_dict())
    leaves = {n: t.detach().clone().requires_grad_() for n, t in [("d", x), ("f", flat_full)]}
    flat_ragged = x[mask].detach().clone().requires_grad_()
    batch_ragged = torch.arange(B).unsqueeze(1).expand(B, N)[mask]
    return {
        "dense (B, N, D)": lambda: layer(leaves["d"]).sum().backward(),
        "flat + batch (P, D)": lambda: layer(leaves["f"], batch=batch_full).sum().backward(),
        "edge_index (kNN graph given)": lambda: given(leaves["f"], edges).sum().backward(),
        "ragged: flat + batch": lambda: layer(flat_ragged, batch=batch_ragged).sum().backward(),
        "ragged: dense + point_mask": lambda: layer(leaves["d"], point_mask=mask).sum().backward(),
    }


LAYOUTS = list(_layouts())


@pytest.mark.parametrize("layout", LAYOUTS)
def test_dhgc_layouts(benchmark, layout: str) -> None:
    step = _layouts()[layout]
    benchmark.group = "DHGC layouts"
    benchmark.pedantic(step, rounds=5, warmup_rounds=1)
    if benchmark.stats is not None:
        RESULTS[layout] = benchmark.stats.stats.median * 1e3


@pytest.fixture(scope="module", autouse=True)
def _table(pytestconfig: pytest.Config):
    yield
    if "step_on_ms" not in RESULTS:
        return
    lines = [
        "",
        f"DHGC({DIM}, {DIM}, k={K}) forward+backward, B={B}, N={N}, float32, "
        f"{torch.get_num_threads()} thread(s), torch {torch.__version__}",
        "| measurement | value |",
        "|---|---|",
        f"| step, checks on (median of 15 interleaved) | {RESULTS['step_on_ms']:.1f} ms |",
        f"| step, checks off | {RESULTS['step_off_ms']:.1f} ms |",
        f"| on / off | {RESULTS['on_over_off']:.3f} |",
        f"| check_point(x) alone | {RESULTS['check_ms']:.2f} ms "
        f"({100 * RESULTS['check_share']:.1f}% of the step) |",
    ]
    dense = RESULTS.get(LAYOUTS[0])
    if dense:
        lines += ["", "| layout | median (ms) | / dense |", "|---|---|---|"]
        for name in LAYOUTS:
            if name in RESULTS:
                lines.append(f"| {name} | {RESULTS[name]:.1f} | {RESULTS[name] / dense:.2f} |")
    write_lines(pytestconfig, lines)
