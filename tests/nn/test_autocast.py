"""Mixed precision: under ``torch.autocast("cpu", dtype=torch.bfloat16)`` the manifold math runs
in float32 islands, every layer runs without NaN forward and backward, and the outputs stay
within the documented tolerance of float32 (docs/numerics.md, "Mixed precision").

The manifold operations themselves (distances, midpoints, the kNN search) are float32
computations under autocast, so on float32 inputs they equal the float32 results exactly;
the layers differ from float32 only through their Euclidean products, which autocast runs in
bfloat16.
"""

from __future__ import annotations

import pytest
import torch
from layer_helpers import random_points, randomise_biases

import hypergeo
from hypergeo.nn import (
    DHGC,
    IHGC,
    HypAct,
    MobiusLinear,
    PoincareMLR,
    edge_midpoint,
    neighbour_midpoint,
)

BALL = hypergeo.PoincareBall(c=1.0)
BF16 = {"device_type": "cpu", "dtype": torch.bfloat16}
#: relative error ||out_bf16 - out_f32|| / ||out_f32|| allowed per layer (documented)
TOL = {
    "MobiusLinear": 0.01,
    "HypAct": 1e-6,
    "DHGC": 0.01,
    "DHGC-edges": 0.01,
    "IHGC": 0.03,
    "PoincareMLR": 1e-6,
    "L-MobiusLinear": 0.01,
    "L-DHGC": 0.01,
    "L-IHGC": 0.03,
    "L-PoincareMLR": 1e-6,
}


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    if a.shape[-1] != b.shape[-1] or not a.is_floating_point():
        raise AssertionError("shapes differ")
    return float((a.float() - b).detach().norm() / b.detach().norm())


def assert_float32_islands(ops: dict) -> None:
    """Each op gives under bfloat16 autocast exactly (dtype and bits) what it gives outside."""
    for name, op in ops.items():
        ref = op()
        with torch.autocast(**BF16):
            got = op()
        assert got.dtype == ref.dtype, name
        assert torch.equal(got, ref), name


def test_manifold_ops_are_float32_islands() -> None:
    x = random_points(BALL, 2, 200, 16, scale=1.5)  # out to s|x| ~ 0.999
    y = random_points(BALL, 2, 50, 16, scale=1.5, seed=1)
    ei = hypergeo.knn_graph(x[0], 6, manifold=BALL, loop=True)
    ops = {
        "cdist": lambda: BALL.cdist(x, y),
        "dist": lambda: hypergeo.poincare.dist(x[:, :50], y, c=1.0),
        "midpoint": lambda: BALL.einstein_midpoint(x),
        "knn": lambda: hypergeo.knn(x, 8, y, manifold=BALL).dist,
        "knn_indices": lambda: hypergeo.knn_indices(x, 8, manifold=BALL),
        "knn_graph": lambda: ei,
        "mobius_matvec": lambda: BALL.mobius_matvec(
            torch.randn(16, 16, generator=torch.Generator().manual_seed(0)), x
        ),
        "edge_midpoint": lambda: edge_midpoint(x[0], ei, manifold=BALL),
        "neighbour_midpoint": lambda: neighbour_midpoint(
            x, hypergeo.knn_indices(x, 6, manifold=BALL), manifold=BALL
        ),
    }
    assert_float32_islands(ops)


def test_half_inputs_under_autocast_are_computed_in_float32() -> None:
    x = random_points(BALL, 300, 8, scale=0.5)
    with torch.autocast(**BF16):
        d = BALL.dist(x.bfloat16(), x[:1].bfloat16())
        idx = hypergeo.knn_indices(x.bfloat16(), 5, x.to(torch.float16), manifold=BALL)
    assert d.dtype == torch.float32
    assert torch.equal(d, BALL.dist(x.bfloat16().float(), x[:1].bfloat16().float()))
    assert idx.shape == (300, 5)
    # near the boundary, bfloat16 rounding can put a point 0.2% past it: still accepted
    # there (the tolerance is the half dtype's), refused once it is float32
    edge = random_points(BALL, 300, 8, scale=3.0).bfloat16()
    assert float(edge.float().norm(dim=-1).max()) > 1.0005
    with torch.autocast(**BF16):
        assert torch.isfinite(BALL.logmap0(edge)).all()
    with pytest.raises(ValueError, match="must lie on the Poincaré ball"):
        BALL.logmap0(edge.float())


def test_hyperboloid_ops_are_float32_islands() -> None:
    H = hypergeo.Lorentz(c=1.0)
    x = random_points(H, 2, 200, 16, scale=1.5)  # out to s r ~ 8
    y = random_points(H, 2, 50, 16, scale=1.5, seed=1)
    ops = {
        "cdist": lambda: H.cdist(x, y),
        "knn": lambda: hypergeo.knn(x, 8, y, manifold=H).dist,
        "knn_indices": lambda: hypergeo.knn_indices(x, 8, manifold=H),
        "knn_graph": lambda: hypergeo.knn_graph(x[0], 6, manifold=H, loop=True),
        "neighbour_midpoint": lambda: neighbour_midpoint(
            x, hypergeo.knn_indices(x, 6, manifold=H), manifold=H
        ),
        "expmap0_features": lambda: H.expmap0_features(y[0, :5, 1:]),
    }
    assert_float32_islands(ops)
    with torch.autocast(**BF16):  # half inputs: searched in float32
        idx = hypergeo.knn_indices(x.bfloat16(), 5, manifold=H)
    assert idx.shape == (2, 200, 5)


def _layer_cases():
    torch.manual_seed(0)
    x = random_points(BALL, 2, 120, 16, scale=1.0)
    ei = hypergeo.knn_graph(x[0], 8, manifold=BALL, loop=True)
    lin = MobiusLinear(16, 16, BALL)
    dhgc = DHGC(16, 16, 8, BALL)
    given = DHGC(16, 16, None, BALL)
    ihgc = IHGC(16, 4, 5, 6, 7, k=4, manifold=BALL)
    for m in (lin, dhgc, given, ihgc):
        randomise_biases(m)
    maps = (torch.randn(2, 4, 8, 8), torch.randn(2, 5, 4, 4), torch.randn(2, 6, 4, 4))
    H = hypergeo.Lorentz(c=1.0)
    xh = random_points(H, 2, 120, 16, scale=1.0)
    lin_h, dhgc_h, ihgc_h = MobiusLinear(16, 16, H), DHGC(16, 16, 8, H), IHGC(16, 4, 5, 6, 7, 4, H)
    for m in (lin_h, dhgc_h, ihgc_h):
        randomise_biases(m)
    return {
        "L-MobiusLinear": (lin_h, (xh,)),
        "L-DHGC": (dhgc_h, (xh,)),
        "L-IHGC": (ihgc_h, (xh, *maps)),
        "L-PoincareMLR": (PoincareMLR(16, 5, H), (xh,)),
        "MobiusLinear": (lin, (x,)),
        "HypAct": (HypAct(torch.nn.Tanh(), BALL), (x,)),
        "DHGC": (dhgc, (x,)),
        "DHGC-edges": (given, (x[0], ei)),
        "IHGC": (ihgc, (x, *maps)),
        "PoincareMLR": (PoincareMLR(16, 5, BALL), (x,)),
    }


@pytest.mark.parametrize("name", list(TOL))
def test_layers_under_bfloat16_autocast(name: str) -> None:
    layer, args = _layer_cases()[name]
    ref = layer(*args)
    leaves = [a.detach().clone().requires_grad_() if a.is_floating_point() else a for a in args]
    with torch.autocast(**BF16):
        out = layer(*leaves)
    # points and MLR logits come out as float32 (the manifold step is the island); IHGC's
    # features are a Euclidean attention output and follow autocast
    assert out.dtype == (torch.bfloat16 if name.endswith("IHGC") else torch.float32)
    assert torch.isfinite(out).all()
    assert _rel(out, ref) <= TOL[name]
    out.float().square().sum().backward()
    for t in [*leaves, *layer.parameters()]:
        if t.grad is not None:
            assert torch.isfinite(t.grad).all()
    if name.startswith("L-") and not name.endswith(("IHGC", "MLR")):
        layer.manifold.check_point(out.detach(), "out")  # still points of the hyperboloid
    elif not name.endswith(("IHGC", "PoincareMLR")):
        assert bool((out.norm(dim=-1) < 1).all())  # still points of the ball


def test_dhanet_forward_backward_under_autocast() -> None:
    from examples.dhanet.models import DHANet, DHANetConfig

    torch.manual_seed(0)
    model = DHANet(DHANetConfig(variant="dhgc-ihgc-h", width=8, k=4))
    for m in model.modules():  # weights away from init: the refiners are active
        if isinstance(m, torch.nn.Linear | torch.nn.Conv1d):
            torch.nn.init.normal_(m.weight, std=0.2)
    image = torch.rand(2, 3, 128, 128, generator=torch.Generator().manual_seed(1)) - 0.5
    with torch.autocast(**BF16):
        out = model(image)
    loss = out.hand_verts.float().square().mean() + out.obj_verts.float().square().mean()
    assert torch.isfinite(loss)
    loss.backward()
    for name, p in model.named_parameters():
        if p.grad is not None:
            assert torch.isfinite(p.grad).all(), name
