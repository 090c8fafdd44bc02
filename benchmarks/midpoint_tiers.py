"""The one-product midpoints' precision tiers (issue 23, item 2): accuracy and cost per tier.

``python benchmarks/midpoint_tiers.py`` prints three tables, each tier forced by replacing
the plan (``midpoint_tiers`` / ``centroid_tiers``) for the run:

- accuracy: the largest error (ulps of the output, ``|m - ref| / (eps |ref|)``, spatial part
  on the hyperboloid) of float32 inputs summed in float32 and in float64, against the float64
  evaluation of the same points, on tight clusters (spread 0, 1e-4, 1e-2) of ``k`` points at
  geodesic radius ``rho``, ``D = 16``, ``c = 1.3``, random weights with a zero, beside the
  cancellation gain ``F`` of the docstrings (ball ``2 (C - 1/C)``, hyperboloid ``2 C^2``);
- channels: the ball's error with one channel group in float32 and the rest in float64 (which
  channels need width);
- time: the midpoint's forward + backward over an edge list (``--nodes``, ``--edges``), the
  float32 tier against the float64 tier, interleaved in one process, at 1 thread and torch's
  default (median of ``--repeat`` calls per round, ``--rounds`` rounds).

``--radii`` prints instead, for each midpoint call of one step of ``speed_targets.py``'s
given-graph cases and of ``bench_large_graph.py``'s ``HGCN-midpoint`` cases (at ``--nodes`` /
``--edges``), the largest ``s|x|`` (ball) or ``cosh(s r)`` (hyperboloid) and the tier taken.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import torch

from hypergeo.graph.neighbourhoods import DenseNeighbourhoods, EdgeList
from hypergeo.manifolds.ball import kernels as BK
from hypergeo.manifolds.lorentz import kernels as LK

F32, F64 = torch.float32, torch.float64
EPS = torch.finfo(F32).eps


@contextmanager
def forced(work: torch.dtype) -> Iterator[None]:
    """Every float32 call of both kernels sums in ``work`` (any radius short of the exact
    path's)."""
    ball, lor = BK.midpoint_tiers, LK.centroid_tiers
    BK.midpoint_tiers = lambda d: ((work, 0.99996),) if d != F64 else ball(d)
    LK.centroid_tiers = lambda d: ((work, 1.1e4),) if d != F64 else lor(d)
    try:
        yield
    finally:
        BK.midpoint_tiers, LK.centroid_tiers = ball, lor


def clusters(model: str, n: int, k: int, rho: float, spread: float, c: float) -> torch.Tensor:
    """``n`` clusters of ``k`` float32 points at geodesic radius ``rho`` (``(n k, D [+1])``)."""
    g = torch.Generator().manual_seed(k + int(1e3 * rho))
    centre = torch.nn.functional.normalize(torch.randn(n, 1, 16, generator=g, dtype=F64), dim=-1)
    d = torch.nn.functional.normalize(centre + spread * torch.randn(n, k, 16, generator=g), dim=-1)
    radii = rho * (1 - 0.05 * spread * torch.rand(n, k, 1, generator=g, dtype=F64))
    s = math.sqrt(c)
    if model == "ball":
        return (torch.tanh(radii / 2) / s * d).reshape(n * k, 16).to(F32)
    xs = torch.sinh(radii) / s * d
    x0 = torch.sqrt(1 / c + (xs * xs).sum(-1, keepdim=True))
    return torch.cat([x0, xs], -1).reshape(n * k, 17).to(F32)


def midpoint(model: str, x: torch.Tensor, nb: object, c: float) -> torch.Tensor:
    ct = torch.tensor(c, dtype=x.dtype)
    return BK.midpoint_ball(x, nb, ct) if model == "ball" else LK.centroid_lorentz(x, nb, ct)


def accuracy_table() -> list[str]:
    c, n = 1.3, 1000
    rows = [
        "| model | rho | F | k | float32 sums (ulps) | float64 sums (ulps) |",
        "|---|---|---|---|---|---|",
    ]
    for model, radii in (
        ("ball", (0.5, 1.0, 1.5, 2.12, 2.5, 3.0)),
        ("hyperboloid", (0.5, 1.0, 1.32, 1.7, 2.0)),
    ):
        m = "ball" if model == "ball" else "lorentz"
        for rho in radii:
            C = math.cosh(rho)
            F = 2 * (C - 1 / C) if m == "ball" else 2 * C * C
            for k in (4, 16, 64):
                worst = {F32: 0.0, F64: 0.0}
                for spread in (0.0, 1e-4, 1e-2):
                    x = clusters(m, n, k, rho, spread, c)
                    idx = torch.arange(n * k).view(n, k)
                    w = torch.rand(n, k, generator=torch.Generator().manual_seed(k))
                    w[:, 0] = 0.0
                    ref = midpoint(m, x.double(), DenseNeighbourhoods(idx, w.double()), c)
                    col = slice(None) if m == "ball" else slice(1, None)
                    for work in (F32, F64):
                        with forced(work):
                            got = midpoint(m, x, DenseNeighbourhoods(idx, w), c)
                        e = (got.double() - ref)[:, col].norm(dim=-1) / ref[:, col].norm(dim=-1)
                        worst[work] = max(worst[work], float(e.max()) / EPS)
                rows.append(
                    f"| {model} | {rho} | {F:.1f} | {k} | {worst[F32]:.1f} | {worst[F64]:.1f} |"
                )
    return rows


def _channel_sums(x: torch.Tensor, nb: DenseNeighbourhoods, dt: torch.dtype) -> list[torch.Tensor]:
    """The ball's ``[x/L, 1/L, |x|^2/L]`` neighbourhood sums in ``dt`` (as float64)."""
    w = nb.w
    assert w is not None
    xx = x.to(dt)
    rd = x.norm(dim=-1, keepdim=True).to(dt)  # in float32 once, as the kernel's r
    invL = 1 / ((1 - rd) * (1 + rd))
    return [nb.sum(v, w.to(dt)).double() for v in (invL * xx, invL, invL * rd * rd)]


def _from_sums(sums: list[torch.Tensor], W: torch.Tensor) -> torch.Tensor:
    S, A, S2 = sums
    c = torch.tensor(1.0, dtype=F64)
    spread = (S2 - (S * S).sum(-1, keepdim=True) / A).clamp_min(0)
    return BK._midpoint_from_sums(S, A, A + c * S2, spread, W, c)


def channels_table() -> list[str]:
    """The ball's spread from ``[x/L | 1/L | |x|^2/L]`` sums, each group in float32 or 64."""
    n, k = 1000, 16
    rows = [
        "| r = s\\|x\\| | all float32 | x/L float32 | 1/L float32 | \\|x\\|^2/L float32 |",
        "|---|---|---|---|---|",
    ]
    for r in (0.5, 0.786, 0.9, 0.95):
        x = clusters("ball", n, k, 2 * math.atanh(r), 1e-4, 1.0)
        w = torch.rand(n, k, generator=torch.Generator().manual_seed(0))
        nb = DenseNeighbourhoods(torch.arange(n * k).view(n, k), w)
        lo, hi = _channel_sums(x, nb, F32), _channel_sums(x, nb, F64)
        W = w.double().sum(-1, keepdim=True)
        ref = _from_sums(hi, W)
        cells = []
        for pick in ((0, 1, 2), (0,), (1,), (2,)):
            m = _from_sums([lo[i] if i in pick else hi[i] for i in range(3)], W)
            cells.append(f"{float(((m - ref).norm(dim=-1) / ref.norm(dim=-1)).max()) / EPS:.1f}")
        rows.append(f"| {r} | " + " | ".join(cells) + " |")
    return rows


def _median_ms(fn: Callable[[], object], repeat: int) -> float:
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * sorted(ts)[len(ts) // 2]


def time_table(nodes: int, edges: int, rounds: int, repeat: int) -> list[str]:
    g = torch.Generator().manual_seed(0)
    src = torch.randint(0, nodes, (edges,), generator=g)
    dst = torch.randint(0, nodes, (edges,), generator=g)
    rows = [
        "| model | threads | float32 sums ms | float64 sums ms | float32 / float64 (range) |",
        "|---|---|---|---|---|",
    ]
    default = torch.get_num_threads()
    for model in ("ball", "lorentz"):
        x = clusters(model, nodes, 1, 1.0, 1.0, 1.0).requires_grad_()
        nb = EdgeList(src, dst, nodes, None)
        nb.csr()  # built once per graph, as a layer's cached edge list

        def step(x: torch.Tensor = x, nb: EdgeList = nb, model: str = model) -> None:
            midpoint(model, x, nb, 1.0).sum().backward()

        for threads in sorted({1, default}):
            torch.set_num_threads(threads)
            t = {F32: [], F64: []}
            for _ in range(rounds):
                for work in (F32, F64):
                    with forced(work):
                        t[work].append(_median_ms(step, repeat))
            ratios = sorted(a / b for a, b in zip(t[F32], t[F64], strict=True))
            a, b = sorted(t[F32])[rounds // 2], sorted(t[F64])[rounds // 2]
            rows.append(
                f"| {model} | {threads} | {a:.2f} | {b:.2f} | {a / b:.2f} "
                f"({ratios[0]:.2f}-{ratios[-1]:.2f}) |"
            )
        torch.set_num_threads(default)
    return rows


def _tier(work: torch.dtype | None) -> str:
    return "exact" if work is None else f"{str(work).removeprefix('torch.')} sums"


def radii_table(nodes: int, edges: int) -> list[str]:
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_large_graph
    import speed_targets

    calls: list[str] = []
    ball, lor = BK.midpoint_ball, LK.centroid_lorentz

    def ball_probe(x: torch.Tensor, nb: object, c: torch.Tensor, *steps: object) -> torch.Tensor:
        r = float((c.sqrt() * x.detach().norm(dim=-1)).max())
        calls.append(f"max s norm(x) = {r:.3f}: {_tier(BK.midpoint_work_dtype(x.dtype, r))}")
        return ball(x, nb, c, *steps)

    def lor_probe(x: torch.Tensor, nb: object, c: torch.Tensor) -> torch.Tensor:
        C = float(torch.sqrt(1 + c * x.detach()[..., 1:].double().square().sum(-1)).max())
        calls.append(f"max cosh(s r) = {C:.3f}: {_tier(LK.centroid_work_dtype(x.dtype, C))}")
        return lor(x, nb, c)

    BK.midpoint_ball, LK.centroid_lorentz = ball_probe, lor_probe
    rows = ["| case | midpoint calls of one step (largest radius: tier) |", "|---|---|"]
    try:
        for name, (hyp, _) in speed_targets.cases(False).items():
            if "given graph" in name:
                hyp()
                rows.append(f"| {name} | {'; '.join(calls)} |")
                calls.clear()
        e = bench_large_graph.synthetic_graph(nodes, edges)
        for name in ("HGCN-midpoint H", "HGCN-midpoint L"):
            bench_large_graph.make_step(name, e, nodes)()
            rows.append(f"| {name} (N={nodes}, E={edges}) | {'; '.join(calls)} |")
            calls.clear()
    finally:
        BK.midpoint_ball, LK.centroid_lorentz = ball, lor
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=100_000)
    parser.add_argument("--edges", type=int, default=1_000_000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--skip-accuracy", action="store_true")
    parser.add_argument("--radii", action="store_true", help="only the benchmarks' radii")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, default threads {torch.get_num_threads()}")
    if args.radii:
        print("\n".join(["", *radii_table(args.nodes, args.edges)]))
        return
    if not args.skip_accuracy:
        print("\n".join(["", *accuracy_table(), "", *channels_table()]))
    print("\n".join(["", *time_table(args.nodes, args.edges, args.rounds, args.repeat)]))


if __name__ == "__main__":
    main()
