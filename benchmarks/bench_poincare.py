"""pytest-benchmark: every ``PoincareBall`` op, hypergeo beside geoopt 0.5.1 on the same tensors.

Run: ``python -m pytest benchmarks/bench_poincare.py --benchmark-enable -q``. Each op has two
groups, ``<op> fwd`` (no graph) and ``<op> fwd+bwd`` (forward, then ``autograd.grad`` of the
sum with respect to every tensor input); within a group the hypergeo and geoopt rows share
the inputs: points ``(8, 778, 64)`` float32 (a batch of MANO-sized meshes with 64 features),
neighbourhoods ``(8, 778, 16, 64)`` for the midpoint. The conftest prints the ratio table.
"""

from __future__ import annotations

import pytest
import torch
from op_table import Ops, op_benchmarks
from torch import Tensor

import hypergeo

geoopt = pytest.importorskip("geoopt", reason="geoopt (extra 'test') is the speed baseline")

B, N, K, D = 8, 778, 16, 64


@pytest.fixture(scope="module")
def data() -> dict[str, Tensor]:
    gen = torch.Generator().manual_seed(0)
    ball = hypergeo.PoincareBall(1.0)

    def pts(*shape: int) -> Tensor:
        return ball.expmap0(0.5 * torch.randn(*shape, generator=gen) / D**0.5 * 4)

    return {
        "x": pts(B, N, D),
        "y": pts(B, N, D),
        "u": 0.3 * torch.randn(B, N, D, generator=gen),
        "v": 0.3 * torch.randn(B, N, D, generator=gen),
        "r": torch.full((B, N, 1), 0.7),
        "M": torch.randn(D, D, generator=gen) / D**0.5,
        "xs": pts(B, N, K, D),
        "w": torch.rand(B, N, K, generator=gen),
    }


_H = hypergeo.PoincareBall(1.0)
_G = geoopt.PoincareBall(1.0)

# op -> (argument names, hypergeo call, geoopt call or None where geoopt has no such op)
OPS: Ops = {
    "mobius_add": (("x", "y"), _H.mobius_add, _G.mobius_add),
    "mobius_scalar_mul": (("r", "x"), _H.mobius_scalar_mul, _G.mobius_scalar_mul),
    "mobius_matvec": (("M", "x"), _H.mobius_matvec, _G.mobius_matvec),
    "expmap": (("x", "u"), _H.expmap, _G.expmap),
    "logmap": (("x", "y"), _H.logmap, _G.logmap),
    "expmap0": (("u",), _H.expmap0, _G.expmap0),
    "logmap0": (("x",), _H.logmap0, _G.logmap0),
    "dist": (("x", "y"), _H.dist, _G.dist),
    "project": (("u",), _H.project, _G.projx),
    "lambda_x": (("x",), _H.lambda_x, _G.lambda_x),
    "inner": (
        ("x", "u", "v"),
        lambda x, u, v: _H.inner(x, u, v, keepdim=True),
        lambda x, u, v: _G.inner(x, u, v, keepdim=True),
    ),
    "norm": (("x", "u"), _H.norm, _G.norm),
    "gyration": (("x", "y", "u"), _H.gyration, _G.gyration),
    "transp": (("x", "y", "u"), _H.transp, _G.transp),
    "transp0": (("y", "u"), _H.transp0, _G.transp0),
    "egrad2rgrad": (("x", "u"), _H.egrad2rgrad, _G.egrad2rgrad),
    "einstein_midpoint": (
        ("xs", "w"),
        _H.einstein_midpoint,
        lambda xs, w: _G.weighted_midpoint(xs, w, reducedim=[-2]),
    ),
    "poincare_to_klein": (("x",), _H.poincare_to_klein, None),
    "klein_to_poincare": (("x",), _H.klein_to_poincare, None),
}

test_forward, test_forward_backward = op_benchmarks(OPS)
