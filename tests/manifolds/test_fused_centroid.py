"""The hyperboloid centroid's fused per-point and per-target Functions
(``manifolds/lorentz/centroid_fused.py``) equal the eager composition they replace: the same
values, gradients in the points and the weights equal to autograd through the eager
arithmetic (float64 to 1e-12 of the gradient's scale) on both graph layouts, weighted and
with empty neighbourhoods, on every tier; ``gradcheck``; ``gradgradcheck`` (through the
eager forms); float32 within its rounding of the float64 centroid and its gradients."""

from __future__ import annotations

import math

import pytest
import torch

from hypergeo.graph.neighbourhoods import DenseNeighbourhoods, EdgeList
from hypergeo.manifolds.lorentz import centroid_fused as CF
from hypergeo.manifolds.lorentz import kernels as LK

F32, F64 = torch.float32, torch.float64
C = 0.7
# largest cosh(s r) of each tier: float64 inputs; float32 inputs' float32 and float64 sums
C_F64 = LK.centroid_tiers(F64)[0][1]
C_F32, C_WIDE = (limit for _, limit in LK.centroid_tiers(F32))


def _points(n: int, D: int, C_max: float, dtype=F64, seed: int = 0) -> torch.Tensor:
    """``n`` points with ``cosh(s r)`` up to ``C_max`` (one at exactly that), in clusters."""
    g = torch.Generator().manual_seed(seed)
    d = torch.randn(n, D, generator=g, dtype=F64)
    d = d / d.norm(dim=-1, keepdim=True)
    rho = math.acosh(C_max) * torch.rand(n, 1, generator=g, dtype=F64)
    rho[0] = math.acosh(C_max) * (1 - 1e-9)
    xs = torch.sinh(rho) / math.sqrt(C) * d
    x0 = torch.sqrt(1 / C + (xs * xs).sum(-1, keepdim=True))
    return torch.cat([x0, xs], dim=-1).to(dtype)


def _dense(M: int, N: int, k: int, weighted: bool, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(0, M, (N, k), generator=g)
    w = torch.rand(N, k, generator=g, dtype=F64) + 0.1 if weighted else None
    return lambda w: DenseNeighbourhoods(idx, w), w


def _edges(M: int, N: int, E: int, weighted: bool, seed: int = 2):
    """An edge list whose targets ``N - 3 .. N - 1`` receive no edges (empty)."""
    g = torch.Generator().manual_seed(seed)
    src = torch.randint(0, M, (E,), generator=g)
    dst = torch.randint(0, N - 3, (E,), generator=g)
    w = torch.rand(E, generator=g, dtype=F64) + 0.1 if weighted else None
    return lambda w: EdgeList(src, dst, N, w), w


LAYOUTS = {
    "dense": lambda w: _dense(30, 20, 5, w),
    "edges": lambda w: _edges(30, 20, 90, w),
}
SMALL = {  # for the numerical (grad)gradchecks
    "dense": lambda: _dense(12, 8, 4, True),
    "edges": lambda: _edges(12, 8, 30, True),
}


def _run(x, make, w, c, g_seed=3):
    """The centroid and its gradients in ``x`` (and ``w`` if weighted)."""
    x = x.detach().clone().requires_grad_()
    inputs = [x]
    if w is not None:
        w = w.to(x.dtype).detach().clone().requires_grad_()
        inputs.append(w)
    y = LK.centroid_lorentz(x, make(w), c)
    g = torch.randn(y.shape, generator=torch.Generator().manual_seed(g_seed), dtype=F64)
    return y.detach(), torch.autograd.grad(y, inputs, g.to(y.dtype))


def _fused_and_eager(x, make, w):
    """``(fused, eager)`` runs: a curvature without gradient takes the Functions, one that
    requires it the eager composition (the same tier: the choice reads only the points)."""
    c = torch.tensor(C, dtype=x.dtype)
    return _run(x, make, w, c), _run(x, make, w, c.clone().requires_grad_())


def _close(a: torch.Tensor, b: torch.Tensor, rel: float) -> None:
    """``a`` within ``rel`` of ``b``'s largest entry (rounding differences only)."""
    assert torch.isfinite(a).all()
    tol = rel * max(float(b.abs().max()), torch.finfo(b.dtype).tiny)
    torch.testing.assert_close(a, b, rtol=0, atol=tol)


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("C_max", [1.0, 1.5, C_F64])
def test_float64_equals_eager(layout, weighted, C_max) -> None:
    make, w = LAYOUTS[layout](weighted)
    x = _points(30, 6, C_max)
    (y1, g1), (y2, g2) = _fused_and_eager(x, make, w)
    _close(y1, y2, 4 * torch.finfo(F64).eps)
    for a, b in zip(g1, g2, strict=True):
        _close(a, b, 1e-12)
    assert not g1[0][:, 0].any()  # the time coordinate is not read


def test_empty_neighbourhoods_are_the_origin_with_zero_gradients() -> None:
    make, w = _edges(30, 20, 90, weighted=True)
    (y, (gx, gw)), (_, (gx2, gw2)) = _fused_and_eager(_points(30, 6, 1.5), make, w)
    origin = torch.tensor([1 / math.sqrt(C)] + [0.0] * 6, dtype=F64)
    torch.testing.assert_close(y[-3:], origin.expand(3, 7), rtol=0, atol=0)
    # no edge reaches them: gradients come only from the non-empty rows, as eager's
    _close(gx, gx2, 1e-12)
    _close(gw, gw2, 1e-12)


def test_the_per_target_step_has_eager_zeros_at_its_clamps() -> None:
    """``M < 0`` (``clamp_min``) and ``W`` below ``tiny`` (replaced): the Function's
    derivatives vanish exactly where autograd's through the eager form do."""
    g = torch.Generator().manual_seed(4)
    D = 4
    Sx = torch.randn(6, D, generator=g, dtype=F64)
    W = torch.rand(6, 1, generator=g, dtype=F64) + 0.5
    Cp = torch.sqrt(1 + C * (Sx / W).square().sum(-1, keepdim=True))
    SC = W * Cp * torch.tensor([[1.3], [0.9], [1.1], [1.2], [0.5], [2.0]], dtype=F64)
    sums = torch.cat([Sx, SC], -1)
    W[3] = 0.0  # an empty neighbourhood's weight
    sums[3] = 0.0
    c = torch.tensor(C, dtype=F64)
    gout = torch.randn(6, D + 1, generator=g, dtype=F64)
    grads = []
    for f in (CF.CentroidPoint.apply, CF.point_eager):
        s_, W_ = sums.clone().requires_grad_(), W.clone().requires_grad_()
        y = f(s_, W_, c, F64)
        grads.append(torch.autograd.grad(y, (s_, W_), gout))
    (gs1, gW1), (gs2, gW2) = grads
    # (S, W) -> (S / W) is scale-free, so <grad S, S> + grad W W = 0: gW cancels to rounding
    # in some rows, hence its tolerance from the gradient in S; exact zeros at the clamps
    _close(gs1[[0, 1, 2, 4, 5]], gs2[[0, 1, 2, 4, 5]], 1e-12)
    _close(gW1, gW2, 1e-12 * float(gs2[[0, 1, 2, 4, 5]].abs().max()) / float(gW2.abs().max()))
    assert not gs1[[1, 3, 4], D:].any() and not gs2[[1, 3, 4], D:].any()  # M clamped at 0
    assert gs1[[0, 2, 5], D:].all()
    assert not gW1[3].any() and not gW2[3].any()  # W replaced by tiny


@pytest.mark.parametrize(
    "check",
    [torch.autograd.gradcheck, torch.autograd.gradgradcheck],
    ids=["gradcheck", "gradgradcheck-through-the-eager-forms"],
)
@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_gradchecks(layout, check) -> None:
    make, w = SMALL[layout]()
    x = _points(12, 3, 2.0).requires_grad_()
    w = w.clone().requires_grad_()
    c = torch.tensor(C, dtype=F64)
    assert check(lambda x, w: LK.centroid_lorentz(x, make(w), c), (x, w))


@pytest.mark.parametrize("C_max", [1.5, C_F32, 4.0, 100.0])
@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_float32_within_rounding_of_float64(layout, C_max) -> None:
    """Both float32 tiers (float32 sums up to ``C_F32``, float64 beyond): the fused and the
    eager float32 runs agree to float32 rounding, and both are the float64 centroid and
    gradients within the tier's error bound (``F(C) = 2 C^2`` times the sums' rounding, on
    the float32 tier; the inputs' and output's own rounding on the float64 one)."""
    make, w = LAYOUTS[layout](True)
    x64 = _points(30, 6, C_max)
    x32 = x64.to(F32)
    (y1, g1), (y2, g2) = _fused_and_eager(x32, make, w)
    y64, g64 = _run(x32.double(), make, w.to(F32).double(), torch.tensor(C, dtype=F64))
    eps = torch.finfo(F32).eps
    wide = C_max > C_F32
    # relative rounding of the sums (k = 5 terms / ~5 edges, D = 6) amplified by F(C), plus
    # the weighted mean's and the output's own few ulps
    bound = (0.0 if wide else 2 * C_max**2 + 3) * (12 + 6) * eps + 8 * eps
    _close(y1, y2, 8 * eps)
    _close(y1[:, 1:].double(), y64[:, 1:], bound)
    for a, b, ref in zip(g1, g2, g64, strict=True):
        _close(a, b, 16 * eps * max(1.0, 2 * C_max**2))
        _close(a.double(), ref, 4 * bound)


def test_the_output_clamp_equals_eager() -> None:
    """Centroids beyond the output dtype's representable range (float32 output of float64
    sums, ``|xbar| = 1e17 > 3.6e16``; a cluster at one point: ``M = 0``) are clamped to it
    (``_with_time``); the Function's backward through the clamp equals autograd's."""
    g = torch.Generator().manual_seed(5)
    d = torch.randn(4, 5, generator=g, dtype=F64)
    Sx = d / d.norm(dim=-1, keepdim=True) * torch.tensor([[1e17], [2e17], [1e16], [1.0]])
    c = torch.tensor(C, dtype=F64)
    Cp = torch.sqrt(1 + (c.sqrt() * Sx.norm(dim=-1, keepdim=True)) ** 2)  # the kernel's C_p
    sums, W = torch.cat([Sx, Cp], -1), torch.ones(4, 1, dtype=F64)
    gout = torch.randn(4, 6, generator=g, dtype=F32)
    out, grads = [], []
    for f in (CF.CentroidPoint.apply, CF.point_eager):
        s_, W_ = sums.clone().requires_grad_(), W.clone().requires_grad_()
        y = f(s_, W_, c.to(F32), F32)
        out.append(y.detach())
        grads.append(torch.autograd.grad(y, (s_, W_), gout))
    spatial = out[0][:, 1:].double().norm(dim=-1)
    assert bool((spatial[:2] < 3.7e16).all()) and bool((spatial[2:] < 3.6e16).all())
    _close(out[0], out[1], 4 * torch.finfo(F32).eps)
    (gs1, gW1), (gs2, gW2) = grads
    eps = torch.finfo(F32).eps
    for row in range(4):  # each row at its own scale
        _close(gs1[row], gs2[row], 16 * eps)
    # grad W = -<grad xbar, xbar> / W: where the clamp acts, the float32 rounding of the
    # tangential grad mu, |g| |xbar| eps (its exact value is 0)
    scale = Sx.norm(dim=-1, keepdim=True) * gout.double().norm(dim=-1, keepdim=True)
    assert bool(((gW1 - gW2).abs() <= 16 * eps * scale).all())
