"""Training-step time per image, DHANet variants vs the baseline, in one process.

Run: ``python -m pytest benchmarks/bench_dhanet.py --benchmark-enable -q -s`` (one torch
thread unless ``HYPERGEO_BENCH_THREADS`` says otherwise, see ``conftest.py``). Each
benchmark times one full training step (forward, the paper's losses, backward,
RiemannianAdam step) on a fixed batch; the last test prints the ratio of every variant's
median (and minimum) step to the baseline's at the same size (target for DHANet: <= 1.3x),
of each hyperbolic variant to its Euclidean twin (the cost of the geometry alone) and of
each hyperboloid variant (``-l``, ``hypergeo.Lorentz``) to its ball twin (``-h``). Five
rounds after a warm-up; on a shared machine compare the two ratios. Two sizes:
``cpu`` (width 16, 128x128, batch 8: what the quick run trains) and ``paper`` (ResNet-18,
256x256, batch 4: the paper's network, a small batch to fit the benchmark's time).

Two states of the weights: ``init`` (as built: the refiners' last layers are zero and every
Möbius bias is the origin, so the hyperbolic features sit well inside the ball and the
midpoint takes its fast path) and ``trained`` (the DHANet variants at paper size with the
refiners' weights scaled up and their Möbius biases moved to radius 0.99999, so that the
points DHGC aggregates reach radius >= 0.99 (checked; in fact beyond the midpoint's
fast-path radius, so the kernels take their exact paths: the worst case of a trained
model). The ratio table compares each state with the baseline.
"""

from __future__ import annotations

from typing import Any

import pytest
import torch

import hypergeo
from examples.dhanet.data import collate
from examples.dhanet.data.tiny import TinyDataset
from examples.dhanet.losses import dhanet_loss
from examples.dhanet.models import DHANet, DHANetConfig
from examples.dhanet.train import make_optimizer

SIZES = {
    "cpu": {"width": 16, "image": 128, "batch": 8, "k": 8},
    "paper": {"width": 64, "image": 256, "batch": 4, "k": 16},
}
VARIANTS = ("baseline", "dhgc-eu", "dhgc-h", "dhgc-l", "dhgc-ihgc-eu", "dhgc-ihgc-h", "dhgc-ihgc-l")
TRAINED = ("dhgc-ihgc-eu", "dhgc-ihgc-h", "dhgc-ihgc-l")  # away from init, paper size
STATS: dict[tuple[str, str], tuple[float, float]] = {}  # (min, median) seconds


def away_from_init(model: DHANet, image: torch.Tensor) -> float:
    """Scale the refiners' weights up (x4, Möbius x8), put their Möbius biases at radius
    0.99999 (on the hyperboloid: the same points, converted), and return the largest
    ``sqrt(c)|x|`` of the points DHGC aggregates (its Möbius layer's outputs, read on the
    ball) on ``image``: beyond the ball midpoint's fast-path radius (0.99996 in float32), so
    the step takes the exact kernels."""
    g = torch.Generator().manual_seed(1)
    radii: list[float] = []
    hooks = []
    with torch.no_grad():
        for refine in (model.hand_refine, model.obj_refine):
            if refine is None:
                continue
            for m in refine.modules():
                if isinstance(m, torch.nn.Linear | torch.nn.Conv1d):
                    m.weight.mul_(4.0)
                    if m.weight.abs().max() == 0:  # the zero-initialised offset layers
                        m.weight.normal_(0.0, 0.05, generator=g)
                M = getattr(m, "manifold", None)
                to_ball = getattr(M, "to_ball", lambda x: x)  # the hyperboloid's points
                if isinstance(m, hypergeo.nn.MobiusLinear):
                    m.weight.mul_(8.0)
                    if m.bias is not None and not M.is_flat:
                        v = torch.randn(m.out_features, generator=g)
                        r = 0.99999 / float(M.c.sqrt())
                        b = v / v.norm() * r
                        m.bias.copy_(M.from_ball(b) if hasattr(M, "from_ball") else b)
                if isinstance(m, hypergeo.nn.DHGC) and not M.is_flat:
                    s = float(M.c.sqrt())
                    hooks.append(
                        m.linear.register_forward_hook(
                            lambda mod, i, out, s=s, tb=to_ball: radii.append(
                                float(tb(out).norm(dim=-1).max()) * s
                            )
                        )
                    )
        model(image)
    for h in hooks:
        h.remove()
    return max(radii, default=0.0)


def _batch(size: dict[str, int]) -> dict[str, Any]:
    ds = TinyDataset(size["batch"], image=size["image"])
    return collate([ds[i] for i in range(size["batch"])])


CASES = [(v, size, "init") for size in SIZES for v in VARIANTS] + [
    (v, "paper", "trained") for v in TRAINED
]


@pytest.mark.parametrize(("variant", "size", "state"), CASES)
def test_train_step(benchmark: Any, variant: str, size: str, state: str) -> None:
    s = SIZES[size]
    torch.manual_seed(0)
    model = DHANet(DHANetConfig(variant=variant, width=s["width"], k=s["k"])).train()
    opt = make_optimizer(model, 1e-4)
    batch = _batch(s)
    if state == "trained":
        radius = away_from_init(model, batch["image"])
        benchmark.extra_info["dhgc_max_radius"] = radius
        assert variant.endswith("eu") or radius >= 0.99, radius
        variant = f"{variant} (trained)"

    def step() -> float:
        loss, _ = dhanet_loss(model(batch["image"]), batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return float(loss.detach())

    benchmark.group = f"train step, {size}: width {s['width']}, {s['image']}px, B={s['batch']}"
    benchmark.extra_info["state"] = state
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
        "| H / EU (median / min) | L / H (median / min) |",
        "|---|---|---|---|---|---|",
    ]

    def ratio(a: tuple[float, float], b: tuple[float, float] | None) -> str:
        return f"{a[1] / b[1]:.2f}x / {a[0] / b[0]:.2f}x" if b else ""

    for (size, variant), st in sorted(STATS.items()):
        h_variant = variant.replace(" (trained)", "")
        twin_name = h_variant[:-1] + "eu" + variant[len(h_variant) :]
        hyperbolic = h_variant.endswith(("-h", "-l"))
        twin = STATS.get((size, twin_name)) if hyperbolic else None
        ball = h_variant[:-1] + "h" + variant[len(h_variant) :]
        ball_twin = STATS.get((size, ball)) if h_variant.endswith("-l") else None
        ms = 1000 * st[1] / SIZES[size]["batch"]
        lines.append(
            f"| {size} | {variant} | {ms:.1f} | {ratio(st, STATS.get((size, 'baseline')))} "
            f"| {ratio(st, twin)} | {ratio(st, ball_twin)} |"
        )
    print("\n".join(lines))
