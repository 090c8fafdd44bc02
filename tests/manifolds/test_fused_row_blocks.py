"""The fused chains in row blocks (:func:`hypergeo.manifolds.fusion.by_rows`): the values and
gradients of one call, for every Function that runs in blocks, with blocks forced small (a
ragged last block included) and across leading batch axes; and ``by_rows`` itself."""

from __future__ import annotations

import pytest
import torch

from hypergeo.manifolds import fusion
from hypergeo.manifolds.ball import fused as BF
from hypergeo.manifolds.ball import kernels as BK
from hypergeo.manifolds.ball import math as P
from hypergeo.manifolds.lorentz import centroid_fused as CF
from hypergeo.manifolds.lorentz import fused as LF

F64 = torch.float64


def _run(f, inputs, seed=1):
    xs = [t.detach().clone().requires_grad_() for t in inputs]
    y = f(*xs)
    g = torch.randn(y.shape, generator=torch.Generator().manual_seed(seed), dtype=y.dtype)
    return [y.detach(), *torch.autograd.grad(y, xs, g)]


def _blocked_equals_one_call(monkeypatch, f, inputs, rel=1e-14):
    """``f``'s value and gradients with 5-row blocks equal those of one call to ``rel`` of
    their scale: the same operations on the same rows (a kernel's vector tail may fall
    elsewhere in a block: rounding), the bias's gradient a sum over blocks, reordered."""
    one = _run(f, inputs)
    width = max(t.shape[-1] for t in inputs if t.dim())
    monkeypatch.setattr(fusion, "ROW_BLOCK_ELEMS", 5 * (width + 2))
    blocked = _run(f, inputs)
    monkeypatch.undo()
    for a, b in zip(blocked, one, strict=True):
        assert torch.isfinite(a).all()
        tol = max(rel, 4 * torch.finfo(b.dtype).eps) * max(float(b.abs().max()), 1e-300)
        torch.testing.assert_close(a, b, rtol=0, atol=tol)


def _u(scale, shape, seed=0):
    return scale * torch.randn(shape, generator=torch.Generator().manual_seed(seed), dtype=F64)


C = torch.tensor(0.7, dtype=F64)


@pytest.mark.parametrize("scale", [1e-3, 0.5, 3.0, 30.0])
@pytest.mark.parametrize("shape", [(43, 6), (3, 17, 6)])
def test_radial_maps_in_blocks(monkeypatch, scale, shape) -> None:
    u = _u(scale, shape)
    _blocked_equals_one_call(monkeypatch, lambda u: BF.exp0(u, C), [u])
    y = P._expmap0(u, C)
    _blocked_equals_one_call(monkeypatch, lambda y: BF.log0(y, C), [y])
    xs = _u(scale, shape, seed=3)
    _blocked_equals_one_call(monkeypatch, lambda x: LF.log0_features(x, C), [xs])


@pytest.mark.parametrize("scale", [1e-3, 0.5, 3.0])
@pytest.mark.parametrize("b_scale", [0.0, 0.3, 40.0])  # 40: the bias projected
def test_bias_step_in_blocks(monkeypatch, scale, b_scale) -> None:
    u = _u(scale, (43, 6))
    b = P._expmap0(_u(b_scale, (6,), seed=2), C) if b_scale < 10 else _u(b_scale, (6,), seed=2)
    _blocked_equals_one_call(monkeypatch, lambda u, b: BF.exp0_add(u, b, C), [u, b], rel=1e-13)


@pytest.mark.parametrize("radius", [0.3, 0.99])
@pytest.mark.parametrize("work", [torch.float32, F64])
def test_midpoint_steps_in_blocks(monkeypatch, radius, work) -> None:
    x = P._expmap0(_u(1.0, (2, 23, 5)), C)
    x = x * (radius / (C.sqrt() * x.norm(dim=-1, keepdim=True)))
    x = x.to(work) if work == torch.float32 else x
    _blocked_equals_one_call(
        monkeypatch, lambda x: BF._MidpointPoints.apply(x, C.to(x.dtype), F64), [x]
    )
    sums = BK.midpoint_points(x.to(F64), C, F64).detach() * 3.0
    W = sums[..., -2:-1].abs() + 0.5  # weights per row
    for dtype in (torch.float32, F64):

        def finish(s, w, dtype=dtype):
            return BF._MidpointFinish.apply(s, w, C, dtype)

        _blocked_equals_one_call(monkeypatch, finish, [sums, W])
        _blocked_equals_one_call(
            monkeypatch, lambda s, dtype=dtype: BF._MidpointFinish.apply(s, 2.0, C, dtype), [sums]
        )


def test_projected_midpoints_in_blocks(monkeypatch) -> None:
    """rows that the float32 finish projects beside rows it does not."""
    x = P._expmap0(_u(1.0, (40, 5)), C)
    x = x * ((1 - 1e-9) / (C.sqrt() * x.norm(dim=-1, keepdim=True)))  # projected in float32
    x[::7] *= 0.5
    sums = BK.midpoint_points(x, C, F64).detach()
    _blocked_equals_one_call(
        monkeypatch, lambda s: BF._MidpointFinish.apply(s, 0.0, C, torch.float32), [sums]
    )


def test_by_rows_blocks_sums_and_broadcast(monkeypatch) -> None:
    calls = []

    def fn(a, b, k):
        calls.append(a.shape[0])
        return a * k + b, (a * b).sum(-1, keepdim=True), a.sum(0)

    a, b = _u(1.0, (2, 11, 3)), _u(1.0, (2, 11, 3), seed=1)
    ref = fn(a, b, 2.0)
    monkeypatch.setattr(fusion, "ROW_BLOCK_ELEMS", 12)  # 4 rows per block
    calls.clear()
    out = fusion.by_rows(fn, (a, b), 2.0, reduced=1)
    assert calls == [4, 4, 4, 4, 4, 2]
    torch.testing.assert_close(out[0], ref[0], rtol=0, atol=0)
    torch.testing.assert_close(out[1], ref[1], rtol=0, atol=0)
    torch.testing.assert_close(out[2], ref[2].sum(0), rtol=1e-15, atol=1e-15)
    calls.clear()  # a broadcast operand: one call
    fusion.by_rows(fn, (a, b[:1]), 2.0, reduced=1)
    assert calls == [2]
    calls.clear()  # off the CPU (here the meta device): one call
    fusion.by_rows(fn, (a.to("meta"), b.to("meta")), 2.0, reduced=1)
    assert calls == [2]


@pytest.mark.parametrize("scale", [1e-3, 0.5, 3.0])
@pytest.mark.parametrize("b_scale", [0.0, 0.3, 3.0])
def test_hyperboloid_features_and_bias_step_in_blocks(monkeypatch, scale, b_scale) -> None:
    u = _u(scale, (43, 6))
    _blocked_equals_one_call(monkeypatch, lambda v: LF.exp0_features(v, C), [u])
    b = LF.exp0_features(_u(b_scale, (6,), seed=2), C).detach()
    _blocked_equals_one_call(
        monkeypatch, lambda u, b: LF.exp0_transport(u, b, C), [u, b], rel=1e-13
    )


@pytest.mark.parametrize("work", [torch.float32, F64])
def test_hyperboloid_centroid_steps_in_blocks(monkeypatch, work) -> None:
    x = LF.exp0_features(_u(0.7, (2, 23, 5)), C).detach().to(work)
    C64 = CF.cosh64(x[..., 1:], C)
    _blocked_equals_one_call(
        monkeypatch, lambda x: CF.CentroidValues.apply(x, C64, C.to(x.dtype), F64), [x]
    )
    vals = CF.values_eager(x.to(F64), C, F64).detach()
    sums, W = vals * 2.5, vals[..., :1].abs() * 0 + 2.5
    for dtype in (torch.float32, F64):

        def point(s, w, dtype=dtype):
            return CF.CentroidPoint.apply(s, w, C.to(dtype), dtype)  # c in the points dtype

        _blocked_equals_one_call(monkeypatch, point, [sums, W])
