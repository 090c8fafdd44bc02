"""Forward + backward of DHGC and IHGC at DHANet sizes: ball, hyperboloid, Euclidean, one run.

Run: ``python -m pytest benchmarks/bench_layers.py --benchmark-enable``. Sizes: B = 8,
N = 778 (hand) / 642 (object), 64-d features, k = 16; IHGC gets a 32x64x64 shallow map and
64x8x8 deep maps (the paper's). H = ``PoincareBall(c=1)``, L = ``Lorentz(c=1)`` (the same
points on the hyperboloid, ``D + 1`` coordinates), EU = ``Euclidean()``. The ratio table
(H / EU and L / H median times, and the activation memory saved for backward) is printed at
the end of the module; ratios come from one process, so machine load affects all sides
alike. Set ``HYPERGEO_BENCH_THREADS``
(default 1) for the torch thread count.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import pytest
import torch
from report import write_lines

import hypergeo
from hypergeo.nn import DHGC, IHGC

B, DIM, K = 8, 64, 16
SIZES = {"hand": 778, "object": 642}
RESULTS: dict[tuple[str, str, str], dict[str, float]] = {}


def _manifold(kind: str) -> hypergeo.Manifold:
    if kind == "L":
        return hypergeo.Lorentz(c=1.0)
    return hypergeo.PoincareBall(c=1.0) if kind == "H" else hypergeo.Euclidean()


def make_step(layer_name: str, n: int, kind: str) -> Callable[[], None]:
    """One forward + backward closure; inputs and weights fixed by seed."""
    torch.manual_seed(0)
    manifold = _manifold(kind)
    v = 0.3 * torch.randn(B, n, DIM)
    if kind == "L":  # the ball's points: the origin tangents differ by the factor 2
        v = 2 * v
    mesh = manifold.expmap0_features(v).requires_grad_()
    if layer_name == "DHGC":
        layer = DHGC(DIM, DIM, K, manifold)

        def step() -> None:
            layer(mesh).sum().backward()

    else:
        layer = IHGC(DIM, 32, 64, 64, DIM, K, manifold)
        maps = (torch.randn(B, 32, 64, 64), torch.randn(B, 64, 8, 8), torch.randn(B, 64, 8, 8))

        def step() -> None:
            layer(mesh, *maps).sum().backward()

    return step


def saved_activation_bytes(step: Callable[[], None]) -> int:
    """Bytes of the distinct storages autograd saves for backward during one step."""
    seen: dict[int, int] = {}

    def pack(t: torch.Tensor) -> torch.Tensor:
        parts = (
            [t] if t.layout == torch.strided else [t.crow_indices(), t.col_indices(), t.values()]
        )
        for part in parts:
            s = part.untyped_storage()
            seen[s.data_ptr()] = s.nbytes()
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        step()
    return sum(seen.values())


CASES = [(layer, mesh, kind) for layer in ("DHGC", "IHGC") for mesh in SIZES for kind in "HLE"]


@pytest.mark.parametrize(("layer_name", "mesh", "kind"), CASES)
def test_forward_backward(benchmark, layer_name: str, mesh: str, kind: str) -> None:
    step = make_step(layer_name, SIZES[mesh], kind)
    benchmark.group = f"{layer_name} {mesh} (N={SIZES[mesh]})"
    benchmark.extra_info["manifold"] = type(_manifold(kind)).__name__
    mem = saved_activation_bytes(step)
    benchmark.extra_info["saved_MiB"] = mem / 2**20
    benchmark.pedantic(step, rounds=5, warmup_rounds=1)
    if benchmark.stats is not None:  # None when benchmarks are disabled
        RESULTS[(layer_name, mesh, kind)] = {
            "median_ms": benchmark.stats.stats.median * 1e3,
            "saved_MiB": mem / 2**20,
        }


@pytest.fixture(scope="module", autouse=True)
def _ratio_table(pytestconfig: pytest.Config):
    # One thread by default: on a shared machine OpenMP threads contend and distort both sides;
    # HYPERGEO_BENCH_THREADS overrides it.
    before = torch.get_num_threads()
    threads = int(os.environ.get("HYPERGEO_BENCH_THREADS", "1"))
    torch.set_num_threads(threads)
    yield
    torch.set_num_threads(before)
    if not RESULTS:
        return
    lines = [
        "",
        "| layer | mesh | H median (ms) | L median (ms) | EU median (ms) | H / EU | L / H "
        "| saved MiB H / L / EU |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for layer_name in ("DHGC", "IHGC"):
        for mesh in SIZES:
            h, e = RESULTS.get((layer_name, mesh, "H")), RESULTS.get((layer_name, mesh, "E"))
            lo = RESULTS.get((layer_name, mesh, "L"))
            if h and e:
                lm = f"{lo['median_ms']:.1f}" if lo else "-"
                lh = f"{lo['median_ms'] / h['median_ms']:.2f}" if lo else "-"
                ls = f"{lo['saved_MiB']:.1f}" if lo else "-"
                lines.append(
                    f"| {layer_name} | {mesh} (N={SIZES[mesh]}) | {h['median_ms']:.1f} | {lm} | "
                    f"{e['median_ms']:.1f} | {h['median_ms'] / e['median_ms']:.2f} | {lh} | "
                    f"{h['saved_MiB']:.1f} / {ls} / {e['saved_MiB']:.1f} |"
                )
    lines.append(f"torch {torch.__version__}, {threads} thread(s), B={B}, k={K}, float32")
    write_lines(pytestconfig, lines)
