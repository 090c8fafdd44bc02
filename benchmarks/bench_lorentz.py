"""pytest-benchmark: the ``Lorentz`` ops, hypergeo beside geoopt 0.5.1's ``Lorentz`` on the same
tensors.

Run: ``python -m pytest benchmarks/bench_lorentz.py --benchmark-enable -q``. As
``bench_poincare.py``: each op has a ``<op> fwd`` and a ``<op> fwd+bwd`` group (forward, then
``autograd.grad`` of the sum with respect to every tensor input), hypergeo and geoopt on the
same inputs: points ``(8, 778, 65)`` float32 on the hyperboloid of curvature -1 (64 spatial
features, geodesic radii about 2), neighbourhoods ``(8, 778, 16, 65)`` for the centroid.
hypergeo runs with its value checks on (one reduction and host sync per point or tangent
argument), as a user calls it; ``HYPERGEO_BENCH_VALIDATE=0`` switches them off
(``hypergeo.set_default_validate_args(False)``) to time the kernels alone. The conftest prints
the ratio table.
"""

from __future__ import annotations

import os

import pytest
import torch
from op_table import Ops, op_benchmarks
from torch import Tensor

import hypergeo

if os.environ.get("HYPERGEO_BENCH_VALIDATE", "1") == "0":
    hypergeo.set_default_validate_args(False)

geoopt = pytest.importorskip("geoopt", reason="geoopt (extra 'test') is the speed baseline")

B, N, K, D = 8, 778, 16, 64

_H = hypergeo.Lorentz(1.0)
_G = geoopt.Lorentz(1.0)


@pytest.fixture(scope="module")
def data() -> dict[str, Tensor]:
    gen = torch.Generator().manual_seed(0)

    def pts(*shape: int) -> Tensor:
        return _H.random_normal(*shape, D + 1, std=2.0 / D**0.5, generator=gen)

    x = pts(B, N)
    return {
        "x": x,
        "y": pts(B, N),
        "u": _H.random_tangent(x, std=0.3, generator=gen),
        "v": _H.random_tangent(x, std=0.3, generator=gen),
        "u0": _H.transp0back(x, _H.random_tangent(x, std=0.3, generator=gen)),
        "g": torch.randn(B, N, D + 1, generator=gen),
        "xs": pts(B, N, K),
    }


# op -> (argument names, hypergeo call, geoopt call or None where geoopt has no such op)
OPS: Ops = {
    "dist": (("x", "y"), _H.dist, _G.dist),
    "dist0": (("x",), _H.dist0, _G.dist0),
    "expmap": (("x", "u"), _H.expmap, _G.expmap),
    "logmap": (("x", "y"), _H.logmap, _G.logmap),
    "expmap0": (("u0",), _H.expmap0, _G.expmap0),
    "logmap0": (("x",), _H.logmap0, _G.logmap0),
    "inner": (("x", "u", "v"), _H.inner, lambda x, u, v: _G.inner(x, u, v)),
    "norm": (("x", "u"), _H.norm, lambda x, u: _G.norm(u)),
    "transp": (("x", "y", "u"), _H.transp, _G.transp),
    "transp0": (("y", "u0"), _H.transp0, _G.transp0),
    "proju": (("x", "g"), _H.proju, _G.proju),
    "egrad2rgrad": (("x", "g"), _H.egrad2rgrad, lambda x, g: _G.egrad2rgrad(x, g.clone())),
    "project": (("x",), _H.project, _G.projx),
    "to_ball": (
        ("x",),
        _H.to_ball,
        # geoopt narrows axis -dim = 1 for x0: right for 2-d inputs only
        lambda x: geoopt.manifolds.lorentz.math.lorentz_to_poincare(x.reshape(-1, D + 1), _G.k),
    ),
    "centroid": (("xs",), _H.einstein_midpoint, None),
}

test_forward, test_forward_backward = op_benchmarks(OPS, allow_unused=True)
