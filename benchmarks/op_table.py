"""The op-table benchmarks shared by ``bench_poincare.py`` and ``bench_lorentz.py``.

A module defines a ``data`` fixture (named tensors) and ``OPS``: op -> (argument names,
hypergeo call, geoopt call or ``None``), and takes its tests from :func:`op_benchmarks`:
each op gets a ``<op> fwd`` and a ``<op> fwd+bwd`` group, hypergeo and geoopt on the same
inputs (``extra_info["impl"]`` feeds the conftest's ratio table).
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch
from torch import Tensor

Ops = dict[str, tuple[tuple[str, ...], Callable[..., Tensor], Callable[..., Tensor] | None]]


def op_benchmarks(ops: Ops, allow_unused: bool = False) -> tuple[Callable, Callable]:
    """``(test_forward, test_forward_backward)`` over every op of ``ops`` and each
    implementation it has; ``allow_unused`` lets an input have no gradient (``None``)."""
    cases = [
        pytest.param(op, impl, id=f"{op}-{impl}")
        for op in ops
        for impl in ("hypergeo", "geoopt")
        if impl == "hypergeo" or ops[op][2] is not None
    ]

    def setup(benchmark, data: dict[str, Tensor], op: str, impl: str, mode: str, grad: bool):
        names, ours, theirs = ops[op]
        fn = ours if impl == "hypergeo" else theirs
        args = [data[n].clone().requires_grad_(grad) for n in names]
        benchmark.group = f"{op} {mode}"
        benchmark.extra_info["impl"] = impl
        return fn, args

    @pytest.mark.parametrize(("op", "impl"), cases)
    def test_forward(benchmark, data: dict[str, Tensor], op: str, impl: str) -> None:
        fn, args = setup(benchmark, data, op, impl, "fwd", grad=False)
        out = benchmark(fn, *args)
        assert bool(torch.isfinite(out).all())

    @pytest.mark.parametrize(("op", "impl"), cases)
    def test_forward_backward(benchmark, data: dict[str, Tensor], op: str, impl: str) -> None:
        fn, args = setup(benchmark, data, op, impl, "fwd+bwd", grad=True)

        def step() -> tuple[Tensor | None, ...]:
            return torch.autograd.grad(fn(*args).sum(), args, allow_unused=allow_unused)

        grads = benchmark(step)
        assert all(g is None or bool(torch.isfinite(g).all()) for g in grads)
        assert allow_unused or all(g is not None for g in grads)

    return test_forward, test_forward_backward
