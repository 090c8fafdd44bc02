"""Exact geodesic kNN against faiss, the strongest exact CPU engine, with recall.

Run: ``python -m pytest benchmarks/bench_knn_faiss.py --benchmark-enable -q -s`` (needs
``pip install faiss-cpu``, the ``bench`` extra; skipped without it). One torch thread and
one faiss thread unless ``HYPERGEO_BENCH_THREADS`` says otherwise.

Geodesic kNN on the ball is an exact maximum-inner-product search after lifting the points
to the hyperboloid: ``d(x, y) = arcosh(x0 y0 - <x_s, y_s>)`` is increasing in
``x0 y0 - <x_s, y_s>``, so the ``k`` nearest of ``x`` are the largest inner products of the
query ``(x0, x_s)`` with the database ``(-y0, y_s)`` (faiss ``IndexFlatIP``, one index per
cloud). The table gives the minimum time of the rounds for ``hypergeo.knn_indices``, faiss
and (small cases) ``cdist + topk`` on the same points, and each engine's recall against a
float64 brute force (on up to 512 queries; a neighbour counts as found when its float64
distance is within ``1e-6`` relative of the true ``k``-th, so ties do not count as misses).
Points: ``expmap0`` of ``N(0, std^2)`` tangents per coordinate: std 0.5 (radii about 0.999
at 64-d, 0.7 at 3-d) and, in the last case, std 3 at 3-d (radii about 0.9999, where faiss's
float32 inner products of the lifted coordinates, of size ``cosh r``, lose their digits).
"""

from __future__ import annotations

import math
import os

import pytest
import torch

import hypergeo

faiss = pytest.importorskip("faiss")

THREADS = int(os.environ.get("HYPERGEO_BENCH_THREADS", "1"))
CASES = {  # name: (B, N, D, k, tangent std per coordinate)
    "B=8 N=778 D=64 k=20": (8, 778, 64, 20, 0.5),
    "B=8 N=778 D=3 k=20": (8, 778, 3, 20, 0.5),
    "N=30000 D=3 k=16": (1, 30000, 3, 16, 0.5),
    "N=20000 D=64 k=16": (1, 20000, 64, 16, 0.5),
    "B=8 N=778 D=3 k=20, near the boundary": (8, 778, 3, 20, 3.0),
}
RESULTS: dict[str, dict[str, float]] = {}


def _points(B: int, N: int, D: int, std: float) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    ball = hypergeo.PoincareBall()
    return ball.expmap0(std * torch.randn(B, N, D, generator=g, dtype=torch.float64)).float()


def _lift(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Queries ``(x0, x_s)`` and database ``(-y0, y_s)`` of the hyperboloid lift (float32)."""
    x64 = x.double()
    n2 = (x64 * x64).sum(-1, keepdim=True)
    L = (1 - n2).clamp_min(1e-300)
    x0, xs = (1 + n2) / L, 2 * x64 / L
    return torch.cat([x0, xs], -1).float(), torch.cat([-x0, xs], -1).float()


def faiss_knn(x: torch.Tensor, k: int) -> torch.Tensor:
    q, db = _lift(x)
    out = []
    for b in range(x.shape[0]):
        index = faiss.IndexFlatIP(q.shape[-1])
        index.add(db[b].numpy())
        _, idx = index.search(q[b].numpy(), k)
        out.append(torch.from_numpy(idx))
    return torch.stack(out)


def recall(x: torch.Tensor, idx: torch.Tensor, k: int) -> float:
    """Fraction of the returned neighbours within 1e-6 (relative) of the true k-th distance."""
    ball = hypergeo.PoincareBall()
    x64 = x.double()
    q = min(512, x.shape[1])
    d = ball.cdist(x64[:, :q], x64)  # (B, q, N) float64
    kth = d.topk(k, dim=-1, largest=False).values[..., -1:]
    got = d.gather(-1, idx[:, :q].clamp_min(0))
    return float((got <= kth * (1 + 1e-6)).double().mean())


def _time(benchmark, fn, rounds: int) -> float:
    benchmark.pedantic(fn, rounds=rounds, warmup_rounds=1)
    return benchmark.stats.stats.min * 1e3 if benchmark.stats is not None else math.nan


@pytest.fixture(scope="module", autouse=True)
def _threads(pytestconfig: pytest.Config):
    before = torch.get_num_threads()
    torch.set_num_threads(THREADS)
    faiss.omp_set_num_threads(THREADS)
    yield
    torch.set_num_threads(before)
    if not RESULTS:
        return
    from report import write_lines

    lines = [
        "",
        f"min of rounds (ms), {THREADS} thread(s), float32, torch {torch.__version__}, "
        f"faiss {faiss.__version__}",
        "| case | knn_indices | faiss (Lorentz MIPS) | cdist+topk (EU) | recall hypergeo / faiss |",
        "|---|---|---|---|---|",
    ]
    for name in CASES:
        r = RESULTS.get(name, {})
        if "hypergeo" not in r:
            continue
        cd = f"{r['cdist']:.1f}" if "cdist" in r else "-"
        lines.append(
            f"| {name} | {r['hypergeo']:.1f} | {r.get('faiss', math.nan):.1f} | {cd} | "
            f"{r.get('recall_hypergeo', math.nan):.4f} / {r.get('recall_faiss', math.nan):.4f} |"
        )
    write_lines(pytestconfig, lines)


@pytest.mark.parametrize("engine", ["hypergeo", "faiss", "cdist"])
@pytest.mark.parametrize("name", list(CASES))
def test_knn_engines(benchmark, name: str, engine: str) -> None:
    B, N, D, k, std = CASES[name]
    if engine == "cdist" and N > 2000:
        pytest.skip("cdist + topk builds the (N, N) matrix")
    x = _points(B, N, D, std)
    ball = hypergeo.PoincareBall()
    rounds = 5 if N < 2000 else 3
    benchmark.group = name
    r = RESULTS.setdefault(name, {})
    if engine == "hypergeo":
        r["hypergeo"] = _time(benchmark, lambda: hypergeo.knn_indices(x, k, manifold=ball), rounds)
        r["recall_hypergeo"] = recall(x, hypergeo.knn_indices(x, k, manifold=ball), k)
    elif engine == "faiss":
        r["faiss"] = _time(benchmark, lambda: faiss_knn(x, k), rounds)
        r["recall_faiss"] = recall(x, faiss_knn(x, k), k)
    else:
        r["cdist"] = _time(benchmark, lambda: torch.cdist(x, x).topk(k, largest=False), rounds)
