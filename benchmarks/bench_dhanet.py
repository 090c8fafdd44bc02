"""Training-step time per image, DHANet variants vs the baseline, in one process.

Run: ``python -m pytest benchmarks/bench_dhanet.py --benchmark-enable -q -s`` (one torch
thread unless ``HYPERGEO_BENCH_THREADS`` says otherwise, see ``conftest.py``). Each
benchmark times one full training step (forward, the paper's losses, backward,
RiemannianAdam step) on a fixed batch; the last test prints the ratio of every variant's
median (and minimum) step to the baseline's at the same size (target for DHANet: <= 1.3x)
and of each hyperbolic variant to its Euclidean twin (the cost of the geometry alone). Five
rounds after a warm-up; on a shared machine compare the two ratios. Two sizes:
``cpu`` (width 16, 128x128, batch 8: what the quick run trains) and ``paper`` (ResNet-18,
256x256, batch 4: the paper's network, a small batch to fit the benchmark's time).
"""

from __future__ import annotations

from typing import Any

import pytest
import torch

from examples.dhanet.data import collate
from examples.dhanet.data.tiny import TinyDataset
from examples.dhanet.losses import dhanet_loss
from examples.dhanet.models import DHANet, DHANetConfig
from examples.dhanet.train import make_optimizer

SIZES = {
    "cpu": {"width": 16, "image": 128, "batch": 8, "k": 8},
    "paper": {"width": 64, "image": 256, "batch": 4, "k": 16},
}
VARIANTS = ("baseline", "dhgc-eu", "dhgc-h", "dhgc-ihgc-eu", "dhgc-ihgc-h")
STATS: dict[tuple[str, str], tuple[float, float]] = {}  # (min, median) seconds


def _batch(size: dict[str, int]) -> dict[str, Any]:
    ds = TinyDataset(size["batch"], image=size["image"])
    return collate([ds[i] for i in range(size["batch"])])


@pytest.mark.parametrize("size", list(SIZES))
@pytest.mark.parametrize("variant", VARIANTS)
def test_train_step(benchmark: Any, variant: str, size: str) -> None:
    s = SIZES[size]
    torch.manual_seed(0)
    model = DHANet(DHANetConfig(variant=variant, width=s["width"], k=s["k"])).train()
    opt = make_optimizer(model, 1e-4)
    batch = _batch(s)

    def step() -> float:
        loss, _ = dhanet_loss(model(batch["image"]), batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return float(loss.detach())

    benchmark.group = f"train step, {size}: width {s['width']}, {s['image']}px, B={s['batch']}"
    benchmark.pedantic(step, rounds=5, iterations=1, warmup_rounds=1)
    if benchmark.stats is not None:
        st = benchmark.stats.stats
        STATS[(size, variant)] = (st.min, st.median)
        benchmark.extra_info["ms_per_image"] = 1000 * st.median / s["batch"]


def test_ratio_to_baseline(benchmark: Any) -> None:
    """Print per-image step times and the ratios to the baseline and to the Euclidean twin
    (run after the others), from the medians and from the minima of the rounds."""
    if not STATS:
        pytest.skip("benchmarks disabled (run with --benchmark-enable)")
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)
    lines = [
        "",
        "| size | variant | ms / image (median) | ratio to baseline (median / min) "
        "| H / EU (median / min) |",
        "|---|---|---|---|---|",
    ]

    def ratio(a: tuple[float, float], b: tuple[float, float] | None) -> str:
        return f"{a[1] / b[1]:.2f}x / {a[0] / b[0]:.2f}x" if b else ""

    for (size, variant), st in sorted(STATS.items()):
        twin = STATS.get((size, variant[:-1] + "eu")) if variant.endswith("-h") else None
        ms = 1000 * st[1] / SIZES[size]["batch"]
        lines.append(
            f"| {size} | {variant} | {ms:.1f} | {ratio(st, STATS.get((size, 'baseline')))} "
            f"| {ratio(st, twin)} |"
        )
    print("\n".join(lines))
