"""The ball midpoint's fused steps (``ball/fused.py``: ``_MidpointPoints``, ``_MidpointFinish``)
equal their eager forms (``ball/kernels.py``: ``midpoint_points``, ``midpoint_finish``): the
same values, gradients equal to autograd through the eager arithmetic (float64 to 1e-12 of
the gradient's scale) for both graph layouts, weighted (weights with gradients included) or
not, empty neighbourhoods, both one-product tiers of float32 inputs; ``gradcheck``; the double
backward through the eager form; the eager path for a curvature that requires grad."""

from __future__ import annotations

import pytest
import torch

import hypergeo
from hypergeo.graph.neighbourhoods import DenseNeighbourhoods, EdgeList
from hypergeo.manifolds.ball import fused as BF
from hypergeo.manifolds.ball import kernels as BK

F32, F64 = torch.float32, torch.float64


def _points(n: int, d: int, radius: float, dtype=F64, seed=0) -> torch.Tensor:
    """``n`` points of the unit-curvature ball with ``|x|`` up to ``radius``."""
    g = torch.Generator().manual_seed(seed)
    u = torch.randn(n, d, generator=g, dtype=F64)
    r = radius * torch.rand(n, 1, generator=g, dtype=F64) ** 0.5
    return (r * u / u.norm(dim=-1, keepdim=True)).to(dtype)


def _graphs(n: int, weighted: bool, grad_w: bool, dtype=F64):
    """A dense kNN-style layout and an edge list (with a target without edges)."""
    g = torch.Generator().manual_seed(1)
    idx = torch.randint(0, n, (n, 5), generator=g)
    src = torch.randint(0, n, (4 * n,), generator=g)
    dst = torch.randint(1, n, (4 * n,), generator=g)  # target 0 has no edges
    wd = we = None
    if weighted:
        wd = torch.rand(n, 5, generator=g, dtype=dtype)
        we = torch.rand(4 * n, generator=g, dtype=dtype)
        wd[0, 1] = we[3] = 0.0
        wd.requires_grad_(grad_w)
        we.requires_grad_(grad_w)
    return {"dense": DenseNeighbourhoods(idx, wd), "edges": EdgeList(src, dst, n, we)}


def _grad_inputs(x: torch.Tensor, nb) -> list[torch.Tensor]:
    return [x] + ([nb.w] if nb.w is not None and nb.w.requires_grad else [])


def _run(x, nb, c, steps, seed=3):
    """The midpoint and its gradients wrt ``x`` (and the weights, where they need grad)."""
    out = BK.midpoint_ball(x, nb, c, steps)
    g = torch.randn(out.shape, generator=torch.Generator().manual_seed(seed), dtype=F64)
    return out.detach(), torch.autograd.grad(out, _grad_inputs(x, nb), g.to(out.dtype))


def _assert_same(x, nb, c, rel=1e-12):
    y1, g1 = _run(x, nb, c, BF.MIDPOINT)
    y2, g2 = _run(x, nb, c, None)
    eps = torch.finfo(y2.dtype).eps
    torch.testing.assert_close(y1, y2, rtol=0, atol=8 * eps)
    for a, b in zip(g1, g2, strict=True):
        assert torch.isfinite(a).all()
        tol = rel * max(float(b.abs().max()), torch.finfo(b.dtype).tiny)
        torch.testing.assert_close(a, b, rtol=0, atol=tol)


@pytest.mark.parametrize("layout", ["dense", "edges"])
@pytest.mark.parametrize("weighted, grad_w", [(False, False), (True, False), (True, True)])
@pytest.mark.parametrize("radius", [1e-6, 0.3, 0.9, 0.98])
def test_float64_equals_eager(layout, weighted, grad_w, radius) -> None:
    c = torch.tensor(0.8, dtype=F64)
    x = _points(60, 5, radius / c.sqrt().item()).requires_grad_()
    nb = _graphs(60, weighted, grad_w)[layout]
    _assert_same(x, nb, c)


def test_identical_points_and_batch_axes_equal_eager() -> None:
    c = torch.tensor(1.0, dtype=F64)
    x = _points(30, 4, 0.95).expand(3, 30, 4).clone()
    x[1] = x[1, :1]  # one batch of identical points: spread clamped at 0
    x.requires_grad_()
    idx = torch.randint(0, 30, (3, 30, 4), generator=torch.Generator().manual_seed(2))
    _assert_same(x, DenseNeighbourhoods(idx, None), c)


@pytest.mark.parametrize("radius, work", [(0.5, F32), (0.95, F64)])
@pytest.mark.parametrize("layout", ["dense", "edges"])
def test_float32_tiers_within_rounding(radius, work, layout) -> None:
    """float32 points on each one-product tier: the fused steps within a few float32 ulps of
    the eager steps (both within the tiers' documented bound of the exact midpoint)."""
    c = torch.tensor(1.0, dtype=F32)
    x = _points(80, 6, radius, F32).requires_grad_()
    assert BK.midpoint_work_dtype(F32, radius) == work
    nb = _graphs(80, True, False, F32)[layout]
    y1, (g1,) = _run(x, nb, c, BF.MIDPOINT)
    y2, (g2,) = _run(x, nb, c, None)
    eps = torch.finfo(F32).eps
    torch.testing.assert_close(y1, y2, rtol=0, atol=16 * eps)
    torch.testing.assert_close(g1, g2, rtol=0, atol=64 * eps * float(g2.abs().max()))


def test_gradcheck() -> None:
    c = torch.tensor(0.6, dtype=F64)
    x = _points(12, 3, 0.9).requires_grad_()
    S = (torch.rand(12, 5, dtype=F64) + 0.5).requires_grad_()
    W = (torch.rand(12, 1, dtype=F64) + 0.5).requires_grad_()
    assert torch.autograd.gradcheck(lambda x: BF._MidpointPoints.apply(x, c, F64), (x,))
    sums = BK.midpoint_points(x.detach(), c, F64) @ S.detach()[:5, :5].abs()  # valid sums
    sums = sums[:, :5].clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda s, w: BF._MidpointFinish.apply(s, w, c, F64), (sums, W))
    nb = _graphs(12, True, True)["edges"]
    assert torch.autograd.gradcheck(
        lambda x, w: BK.midpoint_ball(x, EdgeList(nb.src, nb.dst, 12, w), c, BF.MIDPOINT),
        (x, nb.w),
    )


def test_double_backward_is_the_eager_one() -> None:
    c = torch.tensor(0.9, dtype=F64)
    x = _points(20, 3, 0.9).requires_grad_()
    nb = _graphs(20, True, False)["dense"]
    assert torch.autograd.gradgradcheck(lambda x: BK.midpoint_ball(x, nb, c, BF.MIDPOINT), (x,))


def test_manifold_hook_takes_the_fused_steps_unless_c_needs_grad() -> None:
    x = _points(20, 3, 0.5).requires_grad_()
    nb = _graphs(20, False, False)["edges"]
    fixed = hypergeo.PoincareBall(c=0.7).neighbourhood_midpoint(x, nb)
    assert type(fixed.grad_fn).__name__ == "_MidpointFinishBackward"
    learnable = hypergeo.PoincareBall(c=0.7, learnable=True)
    m = learnable.neighbourhood_midpoint(x, nb)
    assert type(m.grad_fn).__name__ != "_MidpointFinishBackward"
    (gc,) = torch.autograd.grad(m.sum(), [p for p in learnable.parameters()])
    assert torch.isfinite(gc).all() and gc.abs() > 0
    # the same midpoint (the learnable c is stored in float32: its rounding)
    torch.testing.assert_close(m, fixed, rtol=1e-6, atol=0)


@pytest.mark.parametrize("dtype", [F32, F64])
def test_projected_rows_equal_eager(dtype) -> None:
    """Sums whose midpoint lands outside ``s|m| <= 1 - eps`` (rounding's case, here forced:
    ``S`` scaled up) are projected as the eager form projects them, gradients included."""
    c = torch.tensor(0.5, dtype=dtype)
    g = torch.Generator().manual_seed(4)
    sums = torch.rand(16, 6, generator=g, dtype=F64) + 0.5
    sums[::2, :4] *= 40.0  # every other row projected
    W = torch.rand(16, 1, generator=g, dtype=F64) + 0.5
    out = torch.randn(16, 4, generator=g, dtype=F64).to(dtype)
    res = []
    for finish in (BF._MidpointFinish.apply, BK.midpoint_finish):
        s, w = sums.clone().requires_grad_(), W.clone().requires_grad_()
        m = finish(s, w, c, dtype)
        res.append((m.detach(), *torch.autograd.grad(m, [s, w], out)))
    (m1, gs1, gw1), (m2, gs2, gw2) = res
    r = c.sqrt() * m1.double().norm(dim=-1)
    assert ((r[::2] - 1).abs() <= 4 * torch.finfo(dtype).eps).all()  # projected rows
    torch.testing.assert_close(m1, m2, rtol=0, atol=4 * torch.finfo(dtype).eps)
    # both gradients at the scale of the larger (float32: the output's rounding reaches them)
    tol = (1e-12 if dtype == F64 else 1e-5) * float(gs2.abs().max())
    for a, b in ((gs1, gs2), (gw1, gw2)):
        torch.testing.assert_close(a, b, rtol=0, atol=tol)
