"""Training-step time per image, DHANet variants vs the baseline, in one process.

Run: ``python -m pytest benchmarks/bench_dhanet.py --benchmark-enable -q -s`` (one torch
thread unless ``HYPERGEO_BENCH_THREADS`` says otherwise, see ``conftest.py``). Each
benchmark times one full training step (forward, the paper's losses, backward,
RiemannianAdam step) on a fixed batch; the last test prints the ratio of every variant's
median step to the baseline's at the same size (target for DHANet: <= 1.3x) and of each
hyperbolic variant to its Euclidean twin (the cost of the geometry alone). Two sizes:
``cpu`` (width 16, 128x128, batch 8: what the quick run trains) and ``paper`` (ResNet-18,
256x256, batch 4: the paper's network, a small batch to fit the benchmark's time).
"""

from __future__ import annotations

from typing import Any

import pytest
import torch

from examples.dhanet.data import collate
from examples.dhanet.losses import dhanet_loss
from examples.dhanet.models import DHANet, DHANetConfig
from examples.dhanet.train import make_optimizer

SIZES = {
    "cpu": {"width": 16, "image": 128, "batch": 8, "k": 8},
    "paper": {"width": 64, "image": 256, "batch": 4, "k": 16},
}
VARIANTS = ("baseline", "dhgc-eu", "dhgc-h", "dhgc-ihgc-eu", "dhgc-ihgc-h")
MEDIANS: dict[tuple[str, str], float] = {}


def _batch(size: dict[str, int]) -> dict[str, Any]:
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "examples"))
    from test_train import TinyDataset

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
    rounds = 3 if size == "cpu" else 2
    benchmark.pedantic(step, rounds=rounds, iterations=1, warmup_rounds=1)
    if benchmark.stats is not None:
        median = benchmark.stats.stats.median
        MEDIANS[(size, variant)] = median
        benchmark.extra_info["ms_per_image"] = 1000 * median / s["batch"]


def test_ratio_to_baseline(benchmark: Any) -> None:
    """Print per-image step times and the ratio to the baseline (run after the others)."""
    if not MEDIANS:
        pytest.skip("benchmarks disabled (run with --benchmark-enable)")
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)
    lines = [
        "",
        "| size | variant | ms / image | ratio to baseline | H / EU |",
        "|---|---|---|---|---|",
    ]
    for (size, variant), t in sorted(MEDIANS.items()):
        base = MEDIANS.get((size, "baseline"))
        ratio = f"{t / base:.2f}x" if base else "-"
        twin = MEDIANS.get((size, variant[:-2] + "eu")) if variant.endswith("-h") else None
        h_eu = f"{t / twin:.2f}x" if twin else ""
        ms = 1000 * t / SIZES[size]["batch"]
        lines.append(f"| {size} | {variant} | {ms:.1f} | {ratio} | {h_eu} |")
    print("\n".join(lines))
