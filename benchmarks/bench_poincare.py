"""pytest-benchmark: every ``PoincareBall`` op, hypergeo beside geoopt 0.5.1 on the same tensors.

Run: ``python -m pytest benchmarks/bench_poincare.py --benchmark-enable -q``. Each op has two
groups, ``<op> fwd`` (no graph) and ``<op> fwd+bwd`` (forward, then ``autograd.grad`` of the
sum with respect to every tensor input); within a group the hypergeo and geoopt rows share
the inputs: points ``(8, 778, 64)`` float32 (a batch of MANO-sized meshes with 64 features),
neighbourhoods ``(8, 778, 16, 64)`` for the midpoint. The conftest prints the ratio table.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch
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
OPS: dict[str, tuple[tuple[str, ...], Callable[..., Tensor], Callable[..., Tensor] | None]] = {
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

CASES = [
    pytest.param(op, impl, id=f"{op}-{impl}")
    for op in OPS
    for impl in ("hypergeo", "geoopt")
    if impl == "hypergeo" or OPS[op][2] is not None
]


def _setup(benchmark, data: dict[str, Tensor], op: str, impl: str, mode: str, grad: bool):
    names, ours, theirs = OPS[op]
    fn = ours if impl == "hypergeo" else theirs
    args = [data[n].clone().requires_grad_(grad) for n in names]
    benchmark.group = f"{op} {mode}"
    benchmark.extra_info["impl"] = impl
    return fn, args


@pytest.mark.parametrize(("op", "impl"), CASES)
def test_forward(benchmark, data: dict[str, Tensor], op: str, impl: str) -> None:
    fn, args = _setup(benchmark, data, op, impl, "fwd", grad=False)
    out = benchmark(fn, *args)
    assert bool(torch.isfinite(out).all())


@pytest.mark.parametrize(("op", "impl"), CASES)
def test_forward_backward(benchmark, data: dict[str, Tensor], op: str, impl: str) -> None:
    fn, args = _setup(benchmark, data, op, impl, "fwd+bwd", grad=True)

    def step() -> tuple[Tensor, ...]:
        return torch.autograd.grad(fn(*args).sum(), args)

    grads = benchmark(step)
    assert all(bool(torch.isfinite(g).all()) for g in grads)
