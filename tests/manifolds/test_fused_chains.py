"""The fused per-point chains (``manifolds/{ball,lorentz}/fused.py``) equal the eager kernels
they replace: the same values, gradients equal to autograd through the eager arithmetic
(float64 to 1e-12 of the gradient's scale), ``gradcheck``, float32 within its rounding, and
the eager fallback for a curvature that requires grad."""

from __future__ import annotations

import pytest
import torch

import hypergeo
from hypergeo.manifolds.ball import fused as BF
from hypergeo.manifolds.ball import kernels as BK
from hypergeo.manifolds.ball import math as P
from hypergeo.manifolds.lorentz import fused as LF
from hypergeo.manifolds.lorentz import kernels as LK
from hypergeo.manifolds.lorentz import math as L
from hypergeo.manifolds.numerics import norm as vnorm

F64 = torch.float64
SCALES = [0.0, 1e-8, 1e-3, 0.3, 1.0, 3.0, 10.0]


def _grads(f, inputs, g_seed=1):
    xs = [t.detach().clone().requires_grad_() for t in inputs]
    y = f(*xs)
    g = torch.randn(y.shape, generator=torch.Generator().manual_seed(g_seed), dtype=F64)
    g = g.to(y.dtype)  # the same draw in every dtype
    return y.detach(), torch.autograd.grad(y, xs, g)


def _assert_same(fused, eager, inputs, rel=1e-12):
    """Values equal to rounding; each gradient within ``rel`` of that gradient's largest
    entry (the closed forms reorder the eager arithmetic: differences are rounding)."""
    y1, g1 = _grads(fused, inputs)
    y2, g2 = _grads(eager, inputs)
    scale = max(1.0, float(y2.abs().max()))
    torch.testing.assert_close(y1, y2, rtol=0, atol=4 * torch.finfo(y2.dtype).eps * scale)
    for a, b in zip(g1, g2, strict=True):
        assert torch.isfinite(a).all()
        tol = rel * max(float(b.abs().max()), torch.finfo(b.dtype).tiny)
        torch.testing.assert_close(a, b, rtol=0, atol=tol)


def _u(scale, shape=(40, 6), dtype=F64, seed=0):
    return scale * torch.randn(shape, generator=torch.Generator().manual_seed(seed), dtype=dtype)


@pytest.mark.parametrize("scale", SCALES)
def test_ball_exp0_log0_equal_eager(scale) -> None:
    c = torch.tensor(0.7, dtype=F64)
    u = _u(scale)
    _assert_same(lambda u: BF.exp0(u, c), lambda u: P._expmap0(u, c), [u])
    y = P._expmap0(u, c)
    _assert_same(lambda y: BF.log0(y, c), lambda y: P._logmap0(y, c), [y])


@pytest.mark.parametrize("scale", SCALES[:-1])
@pytest.mark.parametrize("b_scale", [0.0, 0.3, 2.0])
def test_ball_exp0_add_equals_eager(scale, b_scale) -> None:
    """Below ``s|u| ~ 10``: beyond, ``exp_0(u)`` is projected to the boundary and the
    gradient in ``b`` is itself rounding (``~1e-15``), which both forms give as noise."""
    c = torch.tensor(0.7, dtype=F64)
    u = _u(scale)
    b = P._expmap0(_u(b_scale, (6,), seed=2), c)
    _assert_same(
        lambda u, b: BF.exp0_add(u, b, c), lambda u, b: BK.exp0_add(u, P._project(b, c), c), [u, b]
    )


def test_ball_exp0_add_projected_rows_equal_eager() -> None:
    """Rows whose sum the projection clamps (``|u|`` large, ``b`` near the boundary): the
    projection's part of the backward; the ``u`` gradient, the one above rounding there."""
    c = torch.tensor(1.0, dtype=F64)
    u = _u(12.0, (30, 5))
    b = P._expmap0(_u(1.0, (5,), seed=3), c)
    y1, (gu1,) = _grads(lambda u: BF.exp0_add(u, b, c), [u])
    y2, (gu2,) = _grads(lambda u: BK.exp0_add(u, P._project(b, c), c), [u])
    assert bool((c.sqrt() * y2.norm(dim=-1) > 1 - 4 * torch.finfo(F64).eps).any())
    torch.testing.assert_close(y1, y2, rtol=0, atol=1e-15)
    torch.testing.assert_close(gu1, gu2, rtol=0, atol=1e-12 * float(gu2.abs().max()))


def test_ball_bias_outside_the_ball_is_projected_as_eager() -> None:
    """A bias beyond the boundary (a learnable curvature that grew): its projection, folded
    into the Function, and that projection's gradient."""
    c = torch.tensor(1.0, dtype=F64)
    u = _u(0.5, (10, 5))
    b = 1.3 * _u(1.0, (5,), seed=7) / _u(1.0, (5,), seed=7).norm()
    _assert_same(
        lambda u, b: BF.exp0_add(u, b, c), lambda u, b: BK.exp0_add(u, P._project(b, c), c), [u, b]
    )


def test_ball_exp0_add_nearly_opposite_equals_eager() -> None:
    """``exp_0(u)`` nearly cancels ``b``: the explicit ``w = y + b`` path of both forms."""
    c = torch.tensor(1.0, dtype=F64)
    b = P._expmap0(_u(1.0, (6,), seed=4), c)
    jitter = 1 + 1e-9 * _u(1.0, (8, 1), seed=5)
    u = -P._logmap0(b, c).expand(8, 6) * jitter
    _assert_same(
        lambda u, b: BF.exp0_add(u, b, c), lambda u, b: BK.exp0_add(u, P._project(b, c), c), [u, b]
    )


def test_ball_gradcheck() -> None:
    c = torch.tensor(0.6, dtype=F64)
    u = _u(0.8, (5, 4)).requires_grad_()
    b = P._expmap0(_u(0.5, (4,), seed=6), c).requires_grad_()
    assert torch.autograd.gradcheck(lambda u, b: BF.exp0_add(u, b, c), (u, b))
    assert torch.autograd.gradcheck(lambda u: BF.exp0(u, c), (u,))
    y = P._expmap0(u.detach(), c).requires_grad_()
    assert torch.autograd.gradcheck(lambda y: BF.log0(y, c), (y,))


@pytest.mark.parametrize("scale", [*SCALES, 100.0])
def test_lorentz_features_equal_eager(scale) -> None:
    c = torch.tensor(0.7, dtype=F64)
    v = _u(scale)
    _assert_same(
        lambda v: LF.exp0_features(v, c),
        lambda v: L._expmap0(torch.cat([torch.zeros_like(v[..., :1]), v], -1), c),
        [v],
    )
    x = L._expmap0(torch.cat([torch.zeros_like(v[..., :1]), v], -1), c)

    def eager_log(x):
        S = c.sqrt() * vnorm(x[..., 1:])
        return torch.asinh(S) / S * x[..., 1:]

    _assert_same(lambda x: LF.log0_features(x, c), eager_log, [x])


@pytest.mark.parametrize("scale", [*SCALES, 100.0])
@pytest.mark.parametrize("b_scale", [0.0, 0.3, 3.0])
def test_lorentz_transport_equals_eager(scale, b_scale) -> None:
    """To 1e-12 up to ``s|u| ~ 20``; at ``|u| = 100`` (``rho = s|u|`` up to 390, coordinates
    ~1e150) the derivatives of ``sinh(rho) / rho`` amplify rounding by ``~rho^2`` in both
    forms, which agree to 1e-10 there. (Beyond, where the output is clamped to the
    representable range, the gradient in ``b`` is rounding amplified by ``cosh(rho)`` in both
    forms: not compared.)"""
    c = torch.tensor(0.7, dtype=F64)
    u = _u(scale)
    b = L._expmap0(torch.cat([torch.zeros(1, dtype=F64), _u(b_scale, (6,), seed=2)]), c)
    _assert_same(
        lambda u, b: LF.exp0_transport(u, b, c),
        lambda u, b: LK.exp0_transport(u, L._project(b, c), c),
        [u, b],
        rel=1e-12 if scale <= 10 else 1e-10,
    )


def test_lorentz_gradcheck() -> None:
    c = torch.tensor(0.6, dtype=F64)
    u = _u(0.8, (5, 4)).requires_grad_()
    b = L._expmap0(torch.cat([torch.zeros(1, dtype=F64), _u(0.5, (4,), seed=6)]), c)
    b.requires_grad_()
    assert torch.autograd.gradcheck(lambda u, b: LF.exp0_transport(u, b, c), (u, b))
    assert torch.autograd.gradcheck(lambda u: LF.exp0_features(u, c), (u,))
    x = LF.exp0_features(u.detach(), c).requires_grad_()
    assert torch.autograd.gradcheck(lambda x: LF.log0_features(x, c), (x,))


@pytest.mark.parametrize("manifold", ["ball", "lorentz"])
def test_float32_gradients_within_rounding(manifold) -> None:
    """float32 fused gradients against the float64 eager ones: within 32 float32 ulps of the
    gradient's scale at these radii (the eager float32 chain's own error is 1-6 ulps here)."""
    if manifold == "ball":
        fused = BF.exp0_add

        def eager(u, b, c):
            return BK.exp0_add(u, P._project(b, c), c)

        b64 = P._expmap0(_u(0.5, (6,), seed=2), torch.tensor(0.7, dtype=F64))
    else:
        fused = LF.exp0_transport

        def eager(u, b, c):
            return LK.exp0_transport(u, L._project(b, c), c)

        b64 = L._expmap0(
            torch.cat([torch.zeros(1, dtype=F64), _u(0.5, (6,), seed=2)]),
            torch.tensor(0.7, dtype=F64),
        )
    u64 = _u(1.0)
    c32, c64 = torch.tensor(0.7), torch.tensor(0.7, dtype=F64)
    y32, g32 = _grads(lambda u, b: fused(u, b, c32), [u64.float(), b64.float()])
    y64, g64 = _grads(lambda u, b: eager(u, b, c64), [u64, b64])
    eps = torch.finfo(torch.float32).eps
    torch.testing.assert_close(y32.double(), y64, rtol=0, atol=64 * eps)
    for a, b in zip(g32, g64, strict=True):
        tol = 32 * eps * float(b.abs().max())
        torch.testing.assert_close(a.double(), b, rtol=0, atol=tol)


@pytest.mark.parametrize(
    "manifold", [hypergeo.PoincareBall(0.8), hypergeo.Lorentz(0.8)], ids=["ball", "lorentz"]
)
def test_layer_hooks_take_the_fused_path(manifold) -> None:
    """The linear hook and the features maps record the fused Functions (one node each)."""
    x = manifold.expmap0_features(0.3 * torch.randn(7, 4)).requires_grad_()
    lin = hypergeo.nn.MobiusLinear(4, 3, manifold)
    with torch.no_grad():
        lin.bias.copy_(manifold.expmap0_features(0.2 * torch.randn(3)))
    names = []
    node = lin(x).grad_fn
    while node is not None:  # the chain back to x
        names.append(type(node).__name__)
        nxt = [f for f, _ in node.next_functions if f is not None]
        node = nxt[0] if nxt else None
    assert any("Transport" in n or "Exp0Add" in n for n in names), names


@pytest.mark.parametrize("cls", [hypergeo.PoincareBall, hypergeo.Lorentz])
def test_learnable_curvature_takes_the_eager_path(cls) -> None:
    """A curvature that requires grad gets its gradient (the eager kernels), and the layer's
    outputs equal the fused ones of the same fixed curvature."""
    learn, fixed = cls(0.8, learnable=True), cls(0.8)
    torch.manual_seed(0)
    a = hypergeo.nn.MobiusLinear(4, 3, learn)
    b = hypergeo.nn.MobiusLinear(4, 3, fixed)
    b.load_state_dict({k: v for k, v in a.state_dict().items() if "raw" not in k}, strict=False)
    with torch.no_grad():
        b.weight.copy_(a.weight)
        a.bias.copy_(learn.expmap0_features(0.2 * torch.randn(3)))
        b.bias.copy_(a.bias)
    x = fixed.expmap0_features(0.3 * torch.randn(7, 4))
    ya, yb = a(x), b(x)
    torch.testing.assert_close(ya, yb, rtol=1e-5, atol=1e-6)
    ya.sum().backward()
    grads = [p.grad for n, p in learn.named_parameters()]
    assert grads and all(g is not None and torch.isfinite(g).all() for g in grads)


def _second(f, inputs, seed=2):
    """A Hessian-vector product through ``f``: the gradient of ``<grad f . g, v>``."""
    xs = [t.detach().clone().requires_grad_() for t in inputs]
    y = f(*xs)
    gen = torch.Generator().manual_seed(seed)
    g = torch.randn(y.shape, generator=gen, dtype=y.dtype)
    first = torch.autograd.grad(y, xs, g, create_graph=True)
    vs = [torch.randn(t.shape, generator=gen, dtype=t.dtype) for t in first]
    total = sum((a * v).sum() for a, v in zip(first, vs, strict=True))
    return [t.detach() for t in first], torch.autograd.grad(total, xs)


@pytest.mark.parametrize("scale", [1e-3, 0.3, 1.0, 3.0])
def test_double_backward_is_the_eager_one(scale) -> None:
    """The closed-form backwards work on per-row scalars saved without a graph: a
    differentiable backward (``create_graph=True``) goes through the eager kernels, so
    Hessian-vector products are the eager composition's (they were silently wrong: 0.24 off
    on a Möbius linear layer's). ``gradgradcheck`` on the fused Functions too."""
    c = torch.tensor(0.7, dtype=F64)
    u = _u(scale, (7, 4))
    b = 0.3 * _u(1.0, (4,), seed=1)
    bl = torch.cat([torch.zeros(1, dtype=F64), b])
    x = L._expmap0(torch.cat([torch.zeros(7, 1, dtype=F64), u], dim=-1), c)
    cases = [
        (lambda u: BF.exp0(u, c), lambda u: P._expmap0(u, c), [u]),
        (lambda y: BF.log0(y, c), lambda y: P._logmap0(y, c), [P._expmap0(u, c)]),
        (
            lambda u, b: BF.exp0_add(u, b, c),
            lambda u, b: BK.exp0_add(u, P._project(b, c), c),
            [u, b],
        ),
        (lambda v: LF.exp0_features(v, c), lambda v: LF._exp0_features_eager(v, c), [u]),
        (lambda x: LF.log0_features(x, c), lambda x: LF._log0_features_eager(x[..., 1:], c), [x]),
        (
            lambda u, b: LF.exp0_transport(u, b, c),
            lambda u, b: LK.exp0_transport(u, L._project(b, c), c),
            [u, bl],
        ),
    ]
    for fused, eager, inputs in cases:
        f1, h1 = _second(fused, inputs)
        f2, h2 = _second(eager, inputs)
        for a, e in zip(f1 + list(h1), f2 + list(h2), strict=True):
            tol = 1e-10 * max(1.0, float(e.abs().max()))
            torch.testing.assert_close(a, e, rtol=0, atol=tol)
        if scale <= 1.0:  # farther out, finite differences straddle the ball's clamps
            leaves = [t.detach().clone().requires_grad_() for t in inputs]
            assert torch.autograd.gradgradcheck(fused, leaves)
