"""Cross-check against geoopt 0.5.1's ``PoincareBall`` in float64: a peer as an independent
reference. Inputs stay away from the boundary (geoopt clips at ``1 - 1e-5`` in float64 and
its ``artanh`` at ``1 - 1e-7``), where both must agree to ``1e-10``.

geoopt has no Klein-model maps; those are covered by the mpmath oracle in ``test_poincare_ops``.
"""

from __future__ import annotations

import pytest
import torch
from strategies import INTERIOR, random_points, random_tangents
from torch import Tensor

from hypergeo import poincare as P

geoopt = pytest.importorskip("geoopt", reason="geoopt (extra 'test') is the cross-check peer")

TOL = {"rtol": 1e-10, "atol": 1e-10}
CURVATURES = (0.1, 1.0, 3.0)


def _inputs(c: float, seed: int = 0) -> dict[str, Tensor]:
    gen = torch.Generator().manual_seed(seed)
    shape = (64, 5)
    return {
        "x": random_points(gen, shape, c, fractions=INTERIOR),
        "y": random_points(gen, shape, c, fractions=INTERIOR),
        "u": random_tangents(gen, shape, c, scale=0.5),
        "v": random_tangents(gen, shape, c, scale=0.5),
        "M": torch.randn(3, 5, generator=gen, dtype=torch.float64),
        "r": torch.rand(64, 1, generator=gen, dtype=torch.float64) * 4 - 2,
        "w": torch.rand(8, 8, generator=gen, dtype=torch.float64),
    }


# op name -> (hypergeo call, geoopt call), both taking the inputs dict and the curvature.
PAIRS = {
    "mobius_add": (
        lambda t, c: P.mobius_add(t["x"], t["y"], c=c),
        lambda t, m: m.mobius_add(t["x"], t["y"]),
    ),
    "mobius_scalar_mul": (
        lambda t, c: P.mobius_scalar_mul(t["r"], t["x"], c=c),
        lambda t, m: m.mobius_scalar_mul(t["r"], t["x"]),
    ),
    "mobius_matvec": (
        lambda t, c: P.mobius_matvec(t["M"], t["x"], c=c),
        lambda t, m: m.mobius_matvec(t["M"], t["x"]),
    ),
    # Short steps: geoopt projects results beyond 1 - 1e-5 of the radius.
    "expmap": (
        lambda t, c: P.expmap(t["x"], 0.1 * t["u"], c=c),
        lambda t, m: m.expmap(t["x"], 0.1 * t["u"]),
    ),
    "logmap": (lambda t, c: P.logmap(t["x"], t["y"], c=c), lambda t, m: m.logmap(t["x"], t["y"])),
    "expmap0": (lambda t, c: P.expmap0(t["u"], c=c), lambda t, m: m.expmap0(t["u"])),
    "logmap0": (lambda t, c: P.logmap0(t["x"], c=c), lambda t, m: m.logmap0(t["x"])),
    "dist": (lambda t, c: P.dist(t["x"], t["y"], c=c), lambda t, m: m.dist(t["x"], t["y"])),
    "project": (lambda t, c: P.project(t["x"], c=c), lambda t, m: m.projx(t["x"])),
    "lambda_x": (lambda t, c: P.lambda_x(t["x"], c=c), lambda t, m: m.lambda_x(t["x"])),
    "inner": (
        lambda t, c: P.inner(t["x"], t["u"], t["v"], c=c),
        # geoopt 0.5.1's inner broadcasts (N, 1) against (N,) without keepdim: keep and squeeze.
        lambda t, m: m.inner(t["x"], t["u"], t["v"], keepdim=True).squeeze(-1),
    ),
    "norm": (lambda t, c: P.norm(t["x"], t["u"], c=c), lambda t, m: m.norm(t["x"], t["u"])),
    "gyration": (
        lambda t, c: P.gyration(t["x"], t["y"], t["u"], c=c),
        lambda t, m: m.gyration(t["x"], t["y"], t["u"]),
    ),
    "transp": (
        lambda t, c: P.transp(t["x"], t["y"], t["u"], c=c),
        lambda t, m: m.transp(t["x"], t["y"], t["u"]),
    ),
    "transp0": (
        lambda t, c: P.transp0(t["y"], t["u"], c=c),
        lambda t, m: m.transp0(t["y"], t["u"]),
    ),
    "egrad2rgrad": (
        lambda t, c: P.egrad2rgrad(t["x"], t["u"], c=c),
        lambda t, m: m.egrad2rgrad(t["x"], t["u"]),
    ),
    "einstein_midpoint": (
        lambda t, c: P.einstein_midpoint(t["x"].reshape(8, 8, 5), t["w"], c=c),
        lambda t, m: m.weighted_midpoint(t["x"].reshape(8, 8, 5), t["w"], reducedim=[-2]),
    ),
}


@pytest.mark.parametrize("c", CURVATURES)
@pytest.mark.parametrize("op", sorted(PAIRS))
def test_matches_geoopt(op: str, c: float) -> None:
    ours, theirs = PAIRS[op]
    t = _inputs(c)
    ball = geoopt.PoincareBall(c=torch.tensor(c, dtype=torch.float64))
    expected = theirs(t, ball)
    if op == "einstein_midpoint":
        expected = expected.squeeze(-2)  # geoopt keeps the reduced axis
    torch.testing.assert_close(ours(t, c), expected, **TOL)


@pytest.mark.parametrize("c", CURVATURES)
def test_gradients_match_geoopt(c: float) -> None:
    """The input gradients of ``dist`` and of ``expmap``/``logmap`` agree too."""
    t = _inputs(c, seed=1)
    ball = geoopt.PoincareBall(c=torch.tensor(c, dtype=torch.float64))
    grads = []
    for fn in (
        lambda x, y, u: (
            P.dist(x, y, c=c) + P.logmap(x, y, c=c).sum(-1) + P.expmap(x, 0.1 * u, c=c).sum(-1)
        ),
        lambda x, y, u: (
            ball.dist(x, y) + ball.logmap(x, y).sum(-1) + ball.expmap(x, 0.1 * u).sum(-1)
        ),
    ):
        args = [t[k].clone().requires_grad_() for k in ("x", "y", "u")]
        fn(*args).sum().backward()
        grads.append([a.grad for a in args])
    for ours, theirs in zip(*grads, strict=True):
        torch.testing.assert_close(ours, theirs, rtol=1e-9, atol=1e-9)
