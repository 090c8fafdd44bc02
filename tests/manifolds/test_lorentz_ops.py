"""``hypergeo.lorentz`` op by op: float64 against the 50-digit oracle, ``gradcheck`` (inputs and
``c``), shapes, broadcasting, per-row tensor ``c``, and the structural errors.

Oracle inputs span geodesic radii ``sqrt(c) d(o, x)`` from 0 to 10 (coordinates up to
``cosh(10) = 1.1e4`` times the radius ``1/sqrt(c)``) at ``c`` in {1e-3, 1, 30}; the oracle reads
points and tangent vectors from their spatial parts, as hypergeo does (``mp_oracle.py``).
Point-valued ops and distances agree to ``1e-13``; ops that read a tangent vector ``u`` at a
point ``x`` far from the origin to ``TAN`` = a few ``eps cosh(10)``: ``u``'s radial spatial
coordinate is ``cosh(rho)`` times its Riemannian one, and separating it costs that rounding
(the resolution of the tangent vector's own float64 coordinates).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mp_oracle as O
import pytest
import torch
from lorentz_strategies import random_points, random_tangents
from torch import Tensor

import hypergeo
from hypergeo import lorentz as L
from hypergeo import poincare as P

D = 4  # spatial dimension: points (..., 5)
RHOS = (0.0, 1e-6, 0.3, 1.0, 3.0, 6.0, 10.0)
#: Bound of the ops reading tangent vectors: 4 eps cosh(10) = 1.0e-11.
TAN = 4 * torch.finfo(torch.float64).eps * math.cosh(10.0)
CURVATURES = (1e-3, 1.0, 30.0)


def _sample(c: float, n: int = 12, seed: int = 0) -> dict[str, Tensor]:
    gen = torch.Generator().manual_seed(seed)
    x = random_points(gen, (n, D + 1), c, RHOS)
    y = random_points(gen, (n, D + 1), c, RHOS)
    # close partners of x (geodesic distance ~1e-4 / sqrt(c)) exercise the cancellation-free paths
    y[: n // 3] = L.expmap(x[: n // 3], 1e-4 * random_tangents(gen, x[: n // 3], c), c=c)
    return {
        "x": x,
        "y": y,
        "u": random_tangents(gen, x, c),
        "v": random_tangents(gen, x, c),
        "g": torch.randn(n, D + 1, generator=gen, dtype=torch.float64),
        "u0": L.transp0back(x, random_tangents(gen, x, c), c=c),  # tangent at the origin
    }


def _rel(out: Tensor, ref: Tensor) -> Tensor:
    """Norm-wise relative error per row (elementwise for scalars), with an absolute floor."""
    if out.dim() == 1:
        return (out - ref).abs() / ref.abs().clamp_min(1e-300)
    num = torch.linalg.vector_norm(out - ref, dim=-1)
    return num / torch.linalg.vector_norm(ref, dim=-1).clamp_min(1e-300)


#: name -> (hypergeo call, oracle, argument names, bound on the relative error)
CASES: dict[str, tuple[Callable[..., Tensor], Callable, tuple[str, ...], float]] = {
    "dist": (lambda x, y, c: L.dist(x, y, c=c), O.lorentz_dist, ("x", "y"), 1e-13),
    "dist0": (lambda x, c: L.dist0(x, c=c), O.lorentz_dist0, ("x",), 1e-13),
    "norm": (lambda x, u, c: L.norm(x, u, c=c), O.lorentz_norm, ("x", "u"), TAN),
    "inner": (lambda x, u, v, c: L.inner(x, u, v, c=c), O.lorentz_inner, ("x", "u", "v"), TAN),
    "expmap": (lambda x, u, c: L.expmap(x, u, c=c), O.lorentz_expmap, ("x", "u"), TAN),
    "expmap0": (lambda u, c: L.expmap0(u, c=c), O.lorentz_expmap0, ("u0",), 1e-13),
    "logmap": (lambda x, y, c: L.logmap(x, y, c=c), O.lorentz_logmap, ("x", "y"), 1e-13),
    "logmap0": (lambda x, c: L.logmap0(x, c=c), O.lorentz_logmap0, ("x",), 1e-13),
    "transp": (lambda x, y, v, c: L.transp(x, y, v, c=c), O.lorentz_transp, ("x", "y", "v"), TAN),
    "proju": (lambda x, g, c: L.proju(x, g, c=c), O.lorentz_proju, ("x", "g"), 1e-12),
    "egrad2rgrad": (
        lambda x, g, c: L.egrad2rgrad(x, g, c=c),
        O.lorentz_egrad2rgrad,
        ("x", "g"),
        1e-12,
    ),
    "project": (lambda x, c: L.project(x, c=c), O.lorentz_point, ("x",), 1e-14),
    "lorentz_to_poincare": (
        lambda x, c: L.lorentz_to_poincare(x, c=c),
        O.lorentz_to_poincare,
        ("x",),
        1e-14,
    ),
}


@pytest.mark.parametrize("c", CURVATURES)
@pytest.mark.parametrize("name", list(CASES))
def test_against_oracle(name: str, c: float) -> None:
    fn, oracle, names, bound = CASES[name]
    s = _sample(c)
    args = [s[n] for n in names]
    out = fn(*args, c)
    ref = O.evaluate(oracle, *args, c=c)
    rel = _rel(out, ref)
    assert float(rel.max()) < bound, f"{name}: {float(rel.max()):.2e}"


@pytest.mark.parametrize("c", CURVATURES)
def test_transports_from_and_to_the_origin_against_oracle(c: float) -> None:
    s = _sample(c)
    o = L.origin(*s["x"].shape, c=c, dtype=torch.float64)
    ref = O.evaluate(O.lorentz_transp, o, s["x"], s["u0"], c=c)
    assert float(_rel(L.transp0(s["x"], s["u0"], c=c), ref).max()) < 1e-13
    ref = O.evaluate(O.lorentz_transp, s["x"], o, s["u"], c=c)
    assert float(_rel(L.transp0back(s["x"], s["u"], c=c), ref).max()) < TAN


@pytest.mark.parametrize("c", CURVATURES)
def test_cdist_against_oracle(c: float) -> None:
    s = _sample(c)
    x, y = s["x"][:8], s["y"]
    out = L.cdist(x, y, c=c)
    ref = torch.stack([O.evaluate(O.lorentz_dist, x, yj.expand_as(x), c=c) for yj in y], dim=-1)
    assert out.shape == (8, 12)
    torch.testing.assert_close(out, ref, rtol=1e-12, atol=1e-14 / math.sqrt(c))
    d = L.cdist(x, x, c=c)
    assert float(d.diagonal().abs().max()) == 0.0


@pytest.mark.parametrize("c", CURVATURES)
def test_centroid_against_oracle(c: float) -> None:
    s = _sample(c)
    xs = s["x"].reshape(3, 4, D + 1)
    w = torch.rand(3, 4, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    w[0, 1] = 0.0  # a masked point
    out = L.centroid(xs, w, c=c)
    ref = torch.stack(
        [
            torch.tensor(
                [
                    float(t)
                    for t in O.lorentz_centroid(
                        [O.vec(p) for p in xs[i]], [O.mpf(float(t)) for t in w[i]], O.mpf(c)
                    )
                ],
                dtype=torch.float64,
            )
            for i in range(3)
        ]
    )
    assert float(_rel(out, ref).max()) < 1e-12


@pytest.mark.parametrize("c", CURVATURES)
def test_poincare_to_lorentz_against_oracle(c: float) -> None:
    gen = torch.Generator().manual_seed(3)
    p = P.expmap0(torch.randn(12, D, generator=gen, dtype=torch.float64) * 2 / math.sqrt(c), c=c)
    ref = O.evaluate(O.poincare_to_lorentz, p, c=c)
    assert float(_rel(L.poincare_to_lorentz(p, c=c), ref).max()) < 1e-12


# --------------------------------------------------------------------------------------------
# gradients (float64): inputs through their spatial parts, and the curvature
# --------------------------------------------------------------------------------------------


def _on(xs: Tensor, c: Tensor) -> Tensor:
    """A point from free spatial coordinates (gradcheck perturbs them; ``x0`` follows)."""
    return L._project(torch.cat([torch.ones_like(xs[..., :1]), xs], dim=-1), c)


def _tan(x: Tensor, us: Tensor) -> Tensor:
    return L._tangent_at(x[..., 1:], x[..., :1], us)


GRAD_OPS: dict[str, Callable[..., Tensor]] = {
    "dist": lambda xs, ys, us, c: L._dist(_on(xs, c), _on(ys, c), c),
    "logmap": lambda xs, ys, us, c: L._logmap(_on(xs, c), _on(ys, c), c),
    "expmap": lambda xs, ys, us, c: L._expmap(_on(xs, c), _tan(_on(xs, c), us), c),
    "expmap0": lambda xs, ys, us, c: L._expmap0(torch.cat([0 * us[..., :1], us], -1), c),
    "logmap0": lambda xs, ys, us, c: L._logmap0(_on(xs, c), c),
    "transp": lambda xs, ys, us, c: L._transp(_on(xs, c), _on(ys, c), _tan(_on(xs, c), us), c),
    "norm": lambda xs, ys, us, c: L._tangent_norm(_on(xs, c), _tan(_on(xs, c), us), c),
    "centroid": lambda xs, ys, us, c: L._centroid(
        torch.stack([_on(xs, c), _on(ys, c)], -2), None, c, -2, False
    ),
    "egrad2rgrad": lambda xs, ys, us, c: L._egrad2rgrad(
        _on(xs, c), torch.cat([us, ys], -1)[..., :5], c
    ),
    "to_ball": lambda xs, ys, us, c: L._to_ball(_on(xs, c), c),
    "from_ball": lambda xs, ys, us, c: L._from_ball(P._expmap0(xs, c), c),
}


@pytest.mark.parametrize("name", list(GRAD_OPS))
def test_gradcheck(name: str) -> None:
    gen = torch.Generator().manual_seed(0)
    xs, ys, us = (torch.randn(3, D, generator=gen, dtype=torch.float64) for _ in range(3))
    c = torch.tensor(0.7, dtype=torch.float64, requires_grad=True)
    leaves = [t.requires_grad_() for t in (xs, ys, us)]
    assert torch.autograd.gradcheck(lambda a, b, u, cc: GRAD_OPS[name](a, b, u, cc), (*leaves, c))


def test_cdist_gradcheck_and_equals_dist() -> None:
    gen = torch.Generator().manual_seed(0)
    c = torch.tensor(0.7, dtype=torch.float64, requires_grad=True)
    xs = torch.randn(4, D, generator=gen, dtype=torch.float64).requires_grad_()
    ys = torch.randn(5, D, generator=gen, dtype=torch.float64).requires_grad_()
    f = lambda a, b, cc: L._cdist(_on(a, cc), _on(b, cc), cc)  # noqa: E731
    assert torch.autograd.gradcheck(f, (xs, ys, c))
    x, y = _on(xs, c), _on(ys, c)
    torch.testing.assert_close(L.cdist(x, y, c=c), L.dist(x.unsqueeze(-2), y.unsqueeze(-3), c=c))


# --------------------------------------------------------------------------------------------
# shapes, dtypes, tensor curvature, errors
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_shapes_broadcasting_and_tensor_c(dtype: torch.dtype) -> None:
    gen = torch.Generator().manual_seed(0)
    c = torch.tensor([[0.5], [2.0]], dtype=dtype)  # per-row curvature (2, 1)
    x = torch.stack(
        [
            L.random_normal(3, D + 1, c=float(ci), generator=gen, dtype=torch.float64)
            for ci in c[:, 0]
        ]
    ).to(dtype)  # (2, 3, D+1), built in float64 then rounded onto the hyperboloid of dtype
    y = x.flip(-2)
    cc = c.unsqueeze(-1)  # (2, 1, 1) broadcasts against (2, 3, 1)
    assert L.dist(x, y, c=cc).shape == (2, 3) and L.dist(x, y, c=cc, keepdim=True).shape == (
        2,
        3,
        1,
    )
    assert L.logmap(x, y, c=cc).shape == (2, 3, D + 1) and L.logmap(x, y, c=cc).dtype == dtype
    u = L.logmap(x[:, :1], y, c=cc)  # x broadcast over the points axis
    assert u.shape == (2, 3, D + 1)
    for i in range(2):
        torch.testing.assert_close(L.dist(x[i], y[i], c=float(c[i])), L.dist(x, y, c=cc)[i])
    assert L.cdist(x, y, c=cc).shape == (2, 3, 3)
    assert L.centroid(x, c=cc).shape == (2, D + 1)
    assert L.lorentz_to_poincare(x, c=cc).shape == (2, 3, D)
    assert L.origin(2, 3, c=1.0).tolist() == [[1.0, 0.0, 0.0]] * 2
    assert L.origin((4,), c=4.0).tolist() == [0.5, 0.0, 0.0, 0.0]
    assert L.random_normal(5, 3, c=0.3, dtype=dtype).dtype == dtype


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "1", torch.tensor([1, 2])])
def test_bad_curvature(bad: object) -> None:
    x = L.origin(3, c=1.0)
    with pytest.raises(ValueError, match=r"^c must"):
        L.dist(x, x, c=bad)  # type: ignore[arg-type]
    if isinstance(bad, float):
        with pytest.raises(ValueError, match=r"the hyperboloid of curvature -c"):
            hypergeo.Lorentz(bad)


def test_structural_errors() -> None:
    x = L.origin(2, 4, c=1.0)
    with pytest.raises(ValueError, match=r"x and y must share.*\(2, 4\).*\(2, 5\)"):
        L.dist(x, L.origin(2, 5, c=1.0), c=1.0)
    with pytest.raises(
        ValueError, match=r"x must have shape \(\.\.\., D\+1\) with D >= 1.*\(2, 1\)"
    ):
        L.dist0(torch.ones(2, 1), c=1.0)
    with pytest.raises(ValueError, match=r"must be a floating-point"):
        L.logmap0(torch.ones(2, 3, dtype=torch.int64), c=1.0)
    with pytest.raises(ValueError, match=r"x must have shape \(\.\.\., N, D\)"):
        L.cdist(x[0], x, c=1.0)
    with pytest.raises(ValueError, match=r"dim must not be the last"):
        L.centroid(x, c=1.0, dim=-1)
    with pytest.raises(ValueError, match=r"size must"):
        L.origin(2, 1, c=1.0)
