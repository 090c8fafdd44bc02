"""Hand layer and evaluation-metric timings for a batch of 32, with in-process baselines.

Run: ``python -m pytest benchmarks/bench_hand_metrics.py --benchmark-enable -q -s``. The
last test prints ratios of medians taken in the same run (the machine is shared, so absolute
times are noisy): the hand layer's forward + backward against its forward alone, and the
winding-number kernel (matrix-product expansion) against the direct pairwise formula.
The issue's target: all metrics for 32 predictions in under 2 s on the 2-core reference box;
they are timed as shipped (``METRIC_THREADS = 1``: the per-sample mesh kernels run with one
intra-op thread) and with torch's default threads (``METRIC_THREADS = None``).
"""

from __future__ import annotations

import math
from typing import Any

import pytest
import torch

from examples.dhanet import metrics as metrics_module
from examples.dhanet.geometry import winding_number
from examples.dhanet.hand import HandLayer, load_bundled_hand
from examples.dhanet.icosphere import icosphere
from examples.dhanet.metrics import (
    chamfer_distance,
    intersection_volume,
    max_penetration_depth,
    mean_joint_error,
    mean_vertex_error,
)

B = 32
MEDIANS: dict[str, float] = {}


@pytest.fixture(scope="module")
def batch() -> dict[str, Any]:
    torch.manual_seed(0)
    layer = HandLayer(load_bundled_hand())
    pose, betas = torch.randn(B, 33) * 0.5, torch.randn(B, 10)
    with torch.no_grad():
        pred, gt = layer(pose, betas), layer(pose + 0.1 * torch.randn(B, 33), betas)
    v, f = icosphere(3)
    v = torch.as_tensor(v)
    radius = torch.empty(B, 1, 1).uniform_(25.0, 40.0)
    obj = v[None] * radius + torch.tensor([50.0, -45.0, 0.0]) + 8.0 * torch.randn(B, 1, 3)
    gt_points = obj[:, torch.randperm(642)[:600]] + torch.randn(B, 600, 3)
    return {"layer": layer, "pose": pose, "betas": betas, "pred": pred, "gt": gt, "obj": obj,
            "obj_faces": torch.as_tensor(f), "gt_points": gt_points}  # fmt: skip


def _record(name: str, benchmark: Any) -> None:
    MEDIANS[name] = benchmark.stats.stats.median


def test_hand_forward(benchmark: Any, batch: dict[str, Any]) -> None:
    layer = batch["layer"]
    benchmark(lambda: layer(batch["pose"], batch["betas"]))
    _record("hand_forward", benchmark)


def test_hand_forward_backward(benchmark: Any, batch: dict[str, Any]) -> None:
    layer = batch["layer"]

    def step() -> None:
        pose = batch["pose"].clone().requires_grad_(True)
        betas = batch["betas"].clone().requires_grad_(True)
        out = layer(pose, betas)
        (out.verts.square().mean() + out.joints.square().mean()).backward()

    benchmark(step)
    _record("hand_forward_backward", benchmark)


@pytest.mark.parametrize("threads", ["metric_threads_1", "torch_default"])
def test_all_metrics_batch32(
    benchmark: Any, batch: dict[str, Any], threads: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    if threads == "torch_default":  # the mesh kernels with torch's intra-op threads
        monkeypatch.setattr(metrics_module, "METRIC_THREADS", None)

    def metrics() -> None:
        p, g, o, of = batch["pred"], batch["gt"], batch["obj"], batch["obj_faces"]
        mean_joint_error(p.joints, g.joints)
        mean_vertex_error(p.verts, g.verts)
        chamfer_distance(o, batch["gt_points"])
        max_penetration_depth(p.verts, o, of)
        intersection_volume(p.verts, batch["layer"].faces, o, of)

    benchmark.pedantic(metrics, rounds=3, iterations=1, warmup_rounds=1)
    _record(f"metrics_batch32_{threads}", benchmark)
    pen = max_penetration_depth(batch["pred"].verts, batch["obj"], batch["obj_faces"])
    print(f"\nhands penetrating their object: {int((pen > 0).sum())}/{B}, "
          f"median depth {pen.median():.1f} mm")  # fmt: skip


@pytest.mark.parametrize("impl", ["direct", "expanded"])
def test_winding_number(benchmark: Any, batch: dict[str, Any], impl: str) -> None:
    pts = batch["pred"].verts[0]
    verts, faces = batch["obj"][0], batch["obj_faces"]

    def direct() -> torch.Tensor:
        tri = verts[faces]
        a, b, c = (tri[None, :, k] - pts[:, None] for k in range(3))
        la, lb, lc = a.norm(dim=-1), b.norm(dim=-1), c.norm(dim=-1)
        det = (a * torch.cross(b, c, dim=-1)).sum(-1)
        den = la * lb * lc + (a * b).sum(-1) * lc + (a * c).sum(-1) * lb + (b * c).sum(-1) * la
        return torch.atan2(det, den).sum(1) / (2 * math.pi)

    fn = direct if impl == "direct" else (lambda: winding_number(pts, verts, faces))
    torch.testing.assert_close(direct(), winding_number(pts, verts, faces), atol=1e-4, rtol=0)
    benchmark(fn)
    _record(f"winding_{impl}", benchmark)


def test_print_ratios() -> None:
    need = ("hand_forward", "hand_forward_backward", "winding_direct", "winding_expanded")
    if not all(k in MEDIANS for k in need):
        pytest.skip("run with --benchmark-enable (benchmarks are disabled by default)")
    print("\nmedians (s): " + ", ".join(f"{k} {v:.4f}" for k, v in MEDIANS.items()))
    print(f"hand forward+backward / forward: "
          f"{MEDIANS['hand_forward_backward'] / MEDIANS['hand_forward']:.2f}x")  # fmt: skip
    print(f"winding number direct / expanded: "
          f"{MEDIANS['winding_direct'] / MEDIANS['winding_expanded']:.2f}x")  # fmt: skip
