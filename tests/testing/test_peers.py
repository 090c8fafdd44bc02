"""geoopt's Poincaré ball through the kit (an adapter to hypergeo's method names).

geoopt clips points to ``1 - 4e-3`` of the radius in float32 and ``1 - 1e-5`` in float64 and
computes distances through Möbius addition: the kit reports where that breaks identities.
Its ``weighted_midpoint`` reduces with other broadcasting rules, so ``midpoint`` is skipped.
docs/testing.md quotes the lists this test checks.
"""

from __future__ import annotations

import pytest
import torch

from hypergeo.testing import PoincareBallModel, check_manifold

geoopt = pytest.importorskip("geoopt")


class GeooptBall:
    """geoopt's ``PoincareBall(c)`` under hypergeo's names (both: curvature ``-c``)."""

    def __init__(self, c: float = 1.0) -> None:
        self.c = c
        self.g = geoopt.PoincareBall(c=c)

    def __repr__(self) -> str:
        return f"GeooptBall(c={self.c:g})"

    def expmap(self, x, u):
        return self.g.expmap(x, u)

    def logmap(self, x, y):
        return self.g.logmap(x, y)

    def expmap0(self, u):
        return self.g.expmap0(u)

    def logmap0(self, y):
        return self.g.logmap0(y)

    def dist(self, x, y, keepdim=False):
        return self.g.dist(x, y, keepdim=keepdim)

    def inner(self, x, u, v, keepdim=False):
        return self.g.inner(x, u, v, keepdim=keepdim)

    def transp(self, x, y, v):
        return self.g.transp(x, y, v)

    def project(self, x):
        return self.g.projx(x)

    def egrad2rgrad(self, x, g):
        return self.g.egrad2rgrad(x, g)


#: What docs/testing.md says geoopt 0.5.1 fails.
EXPECTED = {
    torch.float32: ["exp_log", "dist_maps", "dist_axioms", "isometry"],
    torch.float64: [
        "exp_log",
        "origin_maps",
        "dist_maps",
        "dist_axioms",
        "triangle",
        "isometry",
        "transport",
        "projection",
    ],
}


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["f32", "f64"])
def test_geoopt_ball_through_the_kit(dtype: torch.dtype) -> None:
    report = check_manifold(
        GeooptBall(1.0),
        model=PoincareBallModel(),
        dtype=dtype,
        skip=["midpoint", "gradients"],
        shrink_budget=0,
        raise_on_failure=False,
    )
    assert report.failed_identities() == EXPECTED[dtype], str(report)
    text = (__import__("pathlib").Path(__file__).parents[2] / "docs" / "testing.md").read_text()
    assert ", ".join(f"`{n}`" for n in EXPECTED[dtype]) in text
