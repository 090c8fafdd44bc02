"""Geodesic kNN: hypergeo against Euclidean ``torch.cdist + topk`` and geoopt's broadcast.

Run (one process, so the ratios share the machine state)::

    python -m pytest benchmarks/bench_knn.py --benchmark-enable -s

On a shared machine, CPU time of one thread is the reproducible measure of the work done::

    HYPERGEO_BENCH_THREADS=1 python -m pytest benchmarks/bench_knn.py --benchmark-enable \
        --benchmark-timer=time.process_time -s

Cases: the DHANet sizes (B=8, N=778, D in {3, 64}, k in {16, 20}) and single clouds of
N in {2048, 8192, 30000} points (D=64, k=16). Methods, all forward without autograd on the
same points of the unit ball:

- ``hypergeo``: ``hypergeo.knn(x, k, manifold=PoincareBall())`` (exact geodesic kNN);
- ``lorentz``: ``hypergeo.knn(xl, k, manifold=Lorentz())`` on the same points on the
  hyperboloid (``xl = Lorentz().from_ball(x)``, ``D + 1`` coordinates; same neighbours);
- ``euclidean``: ``torch.cdist(x, x).topk(k, largest=False)`` (the Euclidean baseline);
- ``geoopt``: ``geoopt.PoincareBall().dist(x[..., :, None, :], x[..., None, :, :])`` then
  ``topk`` (skipped where its ``(B, N, N, D)`` broadcast needs more than 6 GiB).

Peak memory: the growth of the peak RSS of a fresh subprocess during one call over its RSS
just before (Linux ``/proc/self/status`` ``VmHWM``, reset through ``/proc/self/clear_refs``),
after a warm-up call on 64 points. The last test prints the table of median times,
ratios and peak memories (Markdown; copied into docs/performance.md).
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

import hypergeo

DHANET = [(8, 778, d, k) for d in (3, 64) for k in (16, 20)]
LARGE = [(1, n, 64, 16) for n in (2048, 8192, 30000)]
CASES = DHANET + LARGE
METHODS = ("hypergeo", "lorentz", "euclidean", "geoopt")
#: geoopt's broadcast holds several (B, N, N, D) float32 tensors; skip it above this size.
GEOOPT_MAX_BYTES = 6 * 2**30

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")  # geoopt's torch.jit

#: Intra-op threads for every method (and the memory subprocesses); default: torch's own.
THREADS = os.environ.get("HYPERGEO_BENCH_THREADS")
if THREADS:
    torch.set_num_threads(int(THREADS))

RESULTS: dict[tuple[tuple[int, int, int, int], str], dict[str, float]] = {}

SETUP = """
import torch, hypergeo
if {threads}:
    torch.set_num_threads({threads})
torch.manual_seed(0)
B, N, D, k = {case}
x = hypergeo.PoincareBall().expmap0(0.5 * torch.randn(B, N, D))
xl = hypergeo.Lorentz().from_ball(x)
"""

CALLS = {
    "hypergeo": "hypergeo.knn(x, k, manifold=hypergeo.PoincareBall())",
    "lorentz": "hypergeo.knn(xl, k, manifold=hypergeo.Lorentz())",
    "euclidean": "torch.cdist(x, x).topk(k, dim=-1, largest=False)",
    "geoopt": (
        "torch.topk(__import__('geoopt').PoincareBall()"
        ".dist(x[..., :, None, :], x[..., None, :, :]), k, dim=-1, largest=False)"
    ),
}


def points(case: tuple[int, int, int, int]) -> torch.Tensor:
    B, N, D, _ = case
    torch.manual_seed(0)
    return hypergeo.PoincareBall().expmap0(0.5 * torch.randn(B, N, D))


def skip_reason(case: tuple[int, int, int, int], method: str) -> str | None:
    B, N, D, _ = case
    if method == "geoopt" and B * N * N * D * 4 > GEOOPT_MAX_BYTES:
        return f"geoopt's (B, N, N, D) broadcast is {B * N * N * D * 4 / 2**30:.0f} GiB"
    return None


def run(method: str, x: torch.Tensor, k: int, xl: torch.Tensor | None = None):
    scope = {"torch": torch, "hypergeo": hypergeo, "x": x, "xl": xl, "k": k}
    return eval(CALLS[method], scope)  # the same string the memory subprocess runs


PEAK = """
def kib(key):
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(key))
with torch.no_grad():
    x_, x, xl_, xl = x, x[:, :64], xl, xl[:, :64]
    {call}
    x, xl = x_, xl_
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # reset the peak RSS (VmHWM) to the current RSS
    base = kib("VmRSS")
    {call}
    print((kib("VmHWM") - base) / 1024)
"""


def peak_rss_growth(case: tuple[int, int, int, int], method: str) -> float:
    """MiB by which one call raises the peak RSS of a fresh process over its current RSS."""
    code = SETUP.format(case=case, threads=int(THREADS or 0)) + PEAK.format(call=CALLS[method])
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=900, check=True
    )
    return float(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case", CASES, ids=lambda c: "B{}-N{}-D{}-k{}".format(*c))
def test_knn(benchmark, case: tuple[int, int, int, int], method: str) -> None:
    reason = skip_reason(case, method)
    if reason:
        pytest.skip(reason)
    x = points(case)
    xl = hypergeo.Lorentz().from_ball(x) if method == "lorentz" else None
    k = case[-1]
    rounds = 20 if case[1] <= 2048 else 3 if case[1] <= 8192 else 1
    with torch.no_grad():
        run(method, x, k, xl)  # warm-up
        benchmark.pedantic(run, args=(method, x, k, xl), rounds=rounds, iterations=1)
    if benchmark.disabled:
        return
    mem = peak_rss_growth(case, method)
    benchmark.extra_info["peak_rss_growth_mib"] = mem
    RESULTS[(case, method)] = {"median": benchmark.stats.stats.median, "mem": mem}


def test_print_table() -> None:
    """Markdown table of the run: medians, ratios to the baselines, peak RSS growth."""
    if not RESULTS:
        pytest.skip("benchmarks disabled (run with --benchmark-enable)")
    lines = [
        "| B | N | D | k | ball ms | Lorentz ms | cdist+topk ms | geoopt ms | ball / cdist "
        "| Lorentz / ball | geoopt / ball | peak MiB ball / Lorentz / cdist / geoopt |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case in CASES:
        r = {m: RESULTS.get((case, m)) for m in METHODS}

        def ms(m: str, r=r) -> str:
            return f"{1e3 * r[m]['median']:.1f}" if r[m] else "skipped"

        def mem(m: str, r=r) -> str:
            return f"{r[m]['mem']:.0f}" if r[m] else "-"

        hyp, lor, euc, geo = r["hypergeo"], r["lorentz"], r["euclidean"], r["geoopt"]
        ratio = f"{hyp['median'] / euc['median']:.2f}x" if hyp and euc else "-"
        lratio = f"{lor['median'] / hyp['median']:.2f}x" if hyp and lor else "-"
        speedup = f"{geo['median'] / hyp['median']:.1f}x" if hyp and geo else "-"
        lines.append(
            "| {} | {} | {} | {} | ".format(*case)
            + f"{ms('hypergeo')} | {ms('lorentz')} | {ms('euclidean')} | {ms('geoopt')} | "
            + f"{ratio} | {lratio} | {speedup} | "
            + f"{mem('hypergeo')} / {mem('lorentz')} / {mem('euclidean')} / {mem('geoopt')} |"
        )
    print("\n" + "\n".join(lines))
