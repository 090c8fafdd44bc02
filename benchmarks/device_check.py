"""One-command accelerator check: correctness smoke tests and the headline benchmarks.

Run on a machine with a GPU (under 5 minutes at the default size)::

    python benchmarks/device_check.py            # CUDA if present, else the CPU
    python benchmarks/device_check.py --size tiny --device cpu   # what the test suite runs

Prints one markdown table. Correctness: exact kNN on the device against a float64 brute force
on the CPU (random points, points packed near the boundary, clusters of near-duplicates);
finite forward and backward of MobiusLinear / DHGC / IHGC from the origin to the boundary;
float32 on the device against float64 on the CPU; autocast (bfloat16, and float16 on CUDA)
without NaN. Benchmarks (synchronised, median of rounds): ``knn_indices`` against
``cdist + topk`` (Euclidean), DHGC and IHGC forward + backward on the ball against their
Euclidean versions, and the DHANet training step (forward, a loss on every output, backward,
Adam) of the baseline against DHANet. Exit status 1 if a correctness check fails.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import hypergeo
from hypergeo.nn import DHGC, IHGC, MobiusLinear

SIZES = {
    # B, N (points per cloud), D, k, image size of the DHANet step, DHANet width, rounds
    "tiny": dict(B=1, N=96, D=8, k=4, image=64, width=4, rounds=1),  # the test suite's
    "full": dict(B=8, N=778, D=64, k=16, image=256, width=64, rounds=10),
}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def median_ms(
    fn: Callable[[], object], device: torch.device, rounds: int, warmup: bool = True
) -> float:
    """Median wall time of ``rounds`` synchronised calls (after one warm-up call)."""
    if warmup:
        fn()
    _sync(device)
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append((time.perf_counter() - t0) * 1e3)
    return sorted(times)[len(times) // 2]


def _points(ball, shape, regime: str, gen: torch.Generator) -> torch.Tensor:
    if regime == "random":
        return ball.expmap0(0.8 * torch.randn(shape, generator=gen, dtype=torch.float64))
    if regime == "boundary":  # s|x| in [0.999, 0.99999]
        v = torch.randn(shape, generator=gen, dtype=torch.float64)
        r = 1 - 10 ** -(3 + 2 * torch.rand((*shape[:-1], 1), generator=gen, dtype=torch.float64))
        return v / v.norm(dim=-1, keepdim=True) * r
    centres = ball.expmap0(
        torch.randn((*shape[:-2], 4, shape[-1]), generator=gen, dtype=torch.float64)
    )
    idx = torch.randint(0, 4, shape[:-1], generator=gen)
    base = torch.gather(centres, -2, idx.unsqueeze(-1).expand(*shape))
    return ball.project(base + 1e-6 * torch.randn(shape, generator=gen, dtype=torch.float64))


def check_knn(device: torch.device, s: dict) -> list[tuple[str, bool, str]]:
    """Device kNN (float32) against a float64 CPU brute force: the k-th distances must agree
    to float32 rounding of the inputs (the neighbour sets may differ only between ties)."""
    ball = hypergeo.PoincareBall(c=1.0)
    gen = torch.Generator().manual_seed(0)
    rows = []
    for regime in ("random", "boundary", "clusters"):
        x64 = _points(ball, (s["B"], s["N"], s["D"]), regime, gen)
        x32 = x64.float()
        idx = hypergeo.knn_indices(x32.to(device), s["k"], manifold=ball).cpu()
        ref = ball.cdist(x32.double(), x32.double())
        d_ref = ref.topk(s["k"], dim=-1, largest=False).values
        d_got = ref.gather(-1, idx).sort(dim=-1).values
        worst = float(((d_got - d_ref).abs() / d_ref.clamp_min(1e-30)).max())
        rows.append((f"kNN exact, {regime} points", worst <= 1e-9, f"max rel. gap {worst:.1e}"))
    return rows


def _layers(s: dict, manifold) -> dict[str, tuple[torch.nn.Module, Callable]]:
    B, D, k = s["B"], s["D"], s["k"]
    lin = MobiusLinear(D, D, manifold)
    dhgc = DHGC(D, D, k, manifold)
    ihgc = IHGC(D, 8, 8, 8, 8, k, manifold)
    for m in (lin, dhgc, ihgc):
        for mod in m.modules():
            if isinstance(mod, MobiusLinear) and mod.bias is not None:
                with torch.no_grad():
                    mod.bias.copy_(manifold.expmap0(0.3 * torch.randn(mod.bias.shape)))
    side = max(math.isqrt(k) + 1, 4)
    maps = lambda dev, dt: tuple(  # noqa: E731
        torch.randn(B, 8, side * 2, side * 2, generator=torch.Generator().manual_seed(i)).to(
            dev, dt
        )
        for i in range(3)
    )
    return {
        "MobiusLinear": (lin, lambda x, dev, dt: (x,)),
        "DHGC": (dhgc, lambda x, dev, dt: (x,)),
        "IHGC": (ihgc, lambda x, dev, dt: (x, *maps(dev, dt))),
    }


def check_layers(device: torch.device, s: dict) -> list[tuple[str, bool, str]]:
    rows = []
    torch.manual_seed(0)
    ball = hypergeo.PoincareBall(c=1.0)
    for name, (layer, args) in _layers(s, ball).items():
        worst_fin, worst_err = True, 0.0
        for scale in (1e-6, 1.0, 20.0):  # origin, interior, boundary
            x64 = ball.expmap0(scale * torch.randn(s["B"], s["N"], s["D"], dtype=torch.float64))
            ref = layer.double()(*args(x64, "cpu", torch.float64))
            lay = layer.float().to(device)
            x = x64.float().to(device).requires_grad_()
            out = lay(x, *args(x, device, torch.float32)[1:])
            out.square().sum().backward()
            grads = [x.grad, *(p.grad for p in lay.parameters() if p.grad is not None)]
            worst_fin &= bool(torch.isfinite(out).all()) and all(
                bool(torch.isfinite(g).all()) for g in grads
            )
            if scale == 1.0:
                worst_err = float((out.detach().double().cpu() - ref.detach()).norm() / ref.norm())
            lay.zero_grad(set_to_none=True)
            layer.cpu()
        rows.append((f"{name} finite fwd+bwd (origin..boundary)", worst_fin, ""))
        rows.append(
            (f"{name} float32 vs float64", worst_err <= 1e-4, f"rel. error {worst_err:.1e}")
        )
        dtypes = [torch.bfloat16] + ([torch.float16] if device.type == "cuda" else [])
        for dt in dtypes:
            lay = layer.float().to(device)
            x = ball.expmap0(torch.randn(s["B"], s["N"], s["D"], device=device))
            with torch.autocast(device.type, dtype=dt):
                out = lay(x, *args(x, device, torch.float32)[1:])
            rows.append(
                (f"{name} autocast {str(dt).split('.')[-1]}", bool(torch.isfinite(out).all()), "")
            )
            layer.cpu()
    return rows


def bench(device: torch.device, s: dict) -> list[tuple[str, str, str]]:
    """(benchmark, ms, ratio) rows."""
    B, N, D, k, rounds = s["B"], s["N"], s["D"], s["k"], s["rounds"]
    ball, flat = hypergeo.PoincareBall(c=1.0), hypergeo.Euclidean()
    x = ball.expmap0(0.3 * torch.randn(B, N, D, device=device))
    rows = []
    t_knn = median_ms(lambda: hypergeo.knn_indices(x, k, manifold=ball), device, rounds)
    t_ref = median_ms(lambda: torch.cdist(x, x).topk(k, largest=False), device, rounds)
    rows.append(
        (
            f"knn_indices B={B} N={N} D={D} k={k}",
            f"{t_knn:.2f}",
            f"{t_knn / t_ref:.2f}x cdist+topk ({t_ref:.2f} ms)",
        )
    )
    torch.manual_seed(0)
    for name in ("DHGC", "IHGC"):
        times = {}
        for tag, manifold in (("H", ball), ("EU", flat)):
            layer, args = _layers(s, manifold)[name]
            layer = layer.to(device)
            xm = manifold.expmap0(0.3 * torch.randn(B, N, D, device=device)).requires_grad_()
            extra = args(xm, device, torch.float32)[1:]
            times[tag] = median_ms(lambda: layer(xm, *extra).sum().backward(), device, rounds)  # noqa: B023
        rows.append(
            (
                f"{name}({D}, {D}) fwd+bwd, ball",
                f"{times['H']:.2f}",
                f"{times['H'] / times['EU']:.2f}x Euclidean ({times['EU']:.2f} ms)",
            )
        )
    rows += dhanet_step(device, s)
    return rows


def dhanet_step(device: torch.device, s: dict) -> list[tuple[str, str, str]]:
    try:
        from examples.dhanet.models import DHANet, DHANetConfig
    except ImportError as e:  # the example is not installed beside the library
        return [("DHANet step", "-", f"skipped: {e}")]
    image = torch.rand(min(s["B"], 4), 3, s["image"], s["image"], device=device) - 0.5
    times = {}
    for variant in ("baseline", "dhgc-ihgc-h"):
        torch.manual_seed(0)
        model = DHANet(DHANetConfig(variant=variant, width=s["width"], k=s["k"])).to(device)
        opt = hypergeo.optim.RiemannianAdam(model.parameters(), lr=1e-4)

        def step(model: torch.nn.Module = model, opt: torch.optim.Optimizer = opt) -> None:
            opt.zero_grad(set_to_none=True)
            out = model(image)
            loss = out.hand_verts.square().mean() + out.obj_verts.square().mean()
            loss = loss + out.hand_joints.square().mean() + out.obj_scale.square().mean()
            loss.backward()
            opt.step()

        times[variant] = median_ms(step, device, max(1, s["rounds"] // 2), s["rounds"] > 1)
    b, h = times["baseline"], times["dhgc-ihgc-h"]
    return [
        (
            f"DHANet step B={image.shape[0]} {s['image']}px width {s['width']}",
            f"{h:.1f}",
            f"{h / b:.2f}x baseline ({b:.1f} ms)",
        )
    ]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--size", choices=sorted(SIZES), default="full")
    p.add_argument("--no-bench", action="store_true", help="correctness checks only")
    args = p.parse_args(argv)
    device = torch.device(args.device)
    s = SIZES[args.size]
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    print(f"hypergeo {hypergeo.__version__}, torch {torch.__version__}, {name}, size {args.size}")
    checks = check_knn(device, s) + check_layers(device, s)
    print("\n| check | result | detail |\n|---|---|---|")
    for label, ok, detail in checks:
        print(f"| {label} | {'ok' if ok else 'FAIL'} | {detail} |")
    if not args.no_bench:
        print("\n| benchmark | median (ms) | ratio |\n|---|---|---|")
        for label, ms, ratio in bench(device, s):
            print(f"| {label} | {ms} | {ratio} |")
    return 0 if all(ok for _, ok, _ in checks) else 1


if __name__ == "__main__":
    raise SystemExit(main())
