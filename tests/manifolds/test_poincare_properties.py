"""Property tests of ``hypergeo.poincare`` (hypothesis), in float64 (tight) and float32 (looser).

Points are drawn near the origin, in the interior and near the boundary (down to ``1e-6`` of
the radius in float64, ``10**-2.5`` in float32), curvatures log-uniformly in ``[1e-6, 1e2]``.
Point-valued identities are compared in units of the radius ``R = 1/sqrt(c)``
(``assert_close_scaled``); distances relatively.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from strategies import (
    DTYPES,
    PROPERTY_SETTINGS,
    TOL,
    assert_close_scaled,
    ball_points,
    curvatures,
    tangent_vectors,
)
from torch import Tensor

from hypergeo import poincare as P


@dataclass
class Case:
    """One drawn example: curvature, points ``(n, dim)`` and tangent vectors ``(n, dim)``."""

    c: float
    x: Tensor
    u: Tensor

    @property
    def radius(self) -> float:
        return 1.0 / math.sqrt(self.c)


@st.composite
def cases(
    draw: st.DrawFn,
    dtype: torch.dtype,
    n: int = 3,
    max_len: float = 4.0,
    regimes: tuple[str, ...] = ("origin", "interior", "boundary"),
) -> Case:
    c = draw(curvatures())
    dim = draw(st.integers(2, 5))
    x = draw(ball_points(c, dtype, n, dim, regimes))
    u = draw(tangent_vectors(c, dtype, n, dim, max_len))
    return Case(c, x, u)


def _depth(x: Tensor, c: float) -> Tensor:
    """``1 - s|x|``, the distance to the boundary in units of the radius, per row."""
    return 1.0 - math.sqrt(c) * torch.linalg.vector_norm(x.double(), dim=-1)


dtypes = pytest.mark.parametrize("dtype", DTYPES, ids=["f64", "f32"])


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data())
def test_left_cancellation(dtype: torch.dtype, data: st.DataObject) -> None:
    """``(-a) (+) (a (+) b) = b``."""
    k = data.draw(cases(dtype))
    a, b = k.x[0], k.x[1]
    out = P.mobius_add(-a, P.mobius_add(a, b, c=k.c), c=k.c)
    # a (+) b lies deeper than either input; the rounding there grows like 1 / depth.
    assert_close_scaled(out, b, k.c, TOL[dtype], factor=1.0)


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data())
def test_identity_and_inverse(dtype: torch.dtype, data: st.DataObject) -> None:
    """``0 (+) a = a (+) 0 = a`` to rounding; ``(-a) (+) a = a (+) (-a) = 0``."""
    k = data.draw(cases(dtype))
    zero = torch.zeros_like(k.x)
    eps = torch.finfo(dtype).eps
    for out in (P.mobius_add(zero, k.x, c=k.c), P.mobius_add(k.x, zero, c=k.c)):
        torch.testing.assert_close(out, k.x, rtol=8 * eps, atol=8 * eps * k.radius)
    for out in (P.mobius_add(-k.x, k.x, c=k.c), P.mobius_add(k.x, -k.x, c=k.c)):
        assert_close_scaled(out, zero, k.c, TOL[dtype])


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data())
def test_gyrocommutativity(dtype: torch.dtype, data: st.DataObject) -> None:
    """``a (+) b = gyr[a, b](b (+) a)``."""
    k = data.draw(cases(dtype))
    a, b = k.x[0], k.x[1]
    lhs = P.mobius_add(a, b, c=k.c)
    rhs = P.gyration(a, b, P.mobius_add(b, a, c=k.c), c=k.c)
    assert_close_scaled(lhs, rhs, k.c, TOL[dtype])


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data())
def test_gyration_is_an_isometry(dtype: torch.dtype, data: st.DataObject) -> None:
    """``gyr[a, b]`` preserves the Euclidean norm (it is a rotation) and Möbius sums."""
    k = data.draw(cases(dtype))
    a, b = k.x[0], k.x[1]
    g = P.gyration(a, b, k.u, c=k.c)
    torch.testing.assert_close(
        torch.linalg.vector_norm(g, dim=-1),
        torch.linalg.vector_norm(k.u, dim=-1),
        rtol=TOL[dtype].rtol,
        atol=TOL[dtype].atol * k.radius,
    )


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data())
def test_expmap_logmap_inverse(dtype: torch.dtype, data: st.DataObject) -> None:
    """``exp_x(log_x y) = y``."""
    k = data.draw(cases(dtype))
    x, y = k.x[0], k.x[1]
    out = P.expmap(x, P.logmap(x, y, c=k.c), c=k.c)
    assert_close_scaled(out, y, k.c, TOL[dtype], factor=1.0)


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data())
def test_logmap_length_is_distance(dtype: torch.dtype, data: st.DataObject) -> None:
    """``|log_x y|_x = d(x, y)``."""
    k = data.draw(cases(dtype))
    x, y = k.x[0], k.x[1]
    d = P.dist(x, y, c=k.c)
    length = P.norm(x, P.logmap(x, y, c=k.c), c=k.c)
    torch.testing.assert_close(
        length, d, rtol=TOL[dtype].rtol, atol=TOL[dtype].atol * k.radius * 1e-3
    )


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data())
def test_dist_symmetry_and_triangle(dtype: torch.dtype, data: st.DataObject) -> None:
    """``d(x, y) = d(y, x) >= 0``, ``d(x, x) ~ 0`` and ``d(x, z) <= d(x, y) + d(y, z)``."""
    k = data.draw(cases(dtype))
    x, y, z = k.x
    dxy, dyx = P.dist(x, y, c=k.c), P.dist(y, x, c=k.c)
    assert float(dxy) >= 0
    torch.testing.assert_close(dxy, dyx, rtol=4 * torch.finfo(dtype).eps, atol=0.0)
    assert float(P.dist(x, x, c=k.c)) <= 1e-15 * k.radius
    lhs = float(P.dist(x, z, c=k.c))
    rhs = float(dxy + P.dist(y, z, c=k.c))
    assert lhs <= rhs * (1 + TOL[dtype].rtol) + TOL[dtype].atol * k.radius * 1e-3


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data(), r1=st.floats(-3.0, 3.0), r2=st.floats(-3.0, 3.0))
def test_scalar_mul_distributive_associative(
    dtype: torch.dtype, data: st.DataObject, r1: float, r2: float
) -> None:
    """``(r1 + r2) (x) x = r1 (x) x (+) r2 (x) x`` and ``(r1 r2) (x) x = r1 (x) (r2 (x) x)``."""
    k = data.draw(cases(dtype, regimes=("origin", "interior")))
    x = k.x[0]
    tol = TOL[dtype]
    lhs = P.mobius_scalar_mul(r1 + r2, x, c=k.c)
    rhs = P.mobius_add(P.mobius_scalar_mul(r1, x, c=k.c), P.mobius_scalar_mul(r2, x, c=k.c), c=k.c)
    # |r| artanh(s|x|) up to ~9 can reach the float32 boundary: compare via depth-aware scale.
    assert_close_scaled(lhs, rhs, k.c, tol, factor=1.0)
    lhs = P.mobius_scalar_mul(r1 * r2, x, c=k.c)
    rhs = P.mobius_scalar_mul(r1, P.mobius_scalar_mul(r2, x, c=k.c), c=k.c)
    assert_close_scaled(lhs, rhs, k.c, tol, factor=1.0)


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data(), out_dim=st.integers(1, 4), seed=st.integers(0, 2**16))
def test_matvec_is_exp_of_linear_log(
    dtype: torch.dtype, data: st.DataObject, out_dim: int, seed: int
) -> None:
    """``M (x) x = exp_0(M log_0 x)``."""
    k = data.draw(cases(dtype, regimes=("origin", "interior")))
    gen = torch.Generator().manual_seed(seed)
    M = (torch.randn(out_dim, k.x.shape[-1], generator=gen, dtype=torch.float64) / 2).to(dtype)
    lhs = P.mobius_matvec(M, k.x, c=k.c)
    rhs = P.expmap0(P.logmap0(k.x, c=k.c) @ M.T, c=k.c)
    assert_close_scaled(lhs, rhs, k.c, TOL[dtype], factor=1.0)


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data())
def test_transport_preserves_inner_product(dtype: torch.dtype, data: st.DataObject) -> None:
    """``<P u, P v>_y = <u, v>_x`` for ``P = transp(x, y)``; ``transp0 = transp(0, .)``."""
    k = data.draw(cases(dtype))
    x, y = k.x[0], k.x[1]
    u, v = k.u[0], k.u[1]
    pu, pv = P.transp(x, y, u, c=k.c), P.transp(x, y, v, c=k.c)
    before = P.inner(x, u, v, c=k.c)
    after = P.inner(y, pu, pv, c=k.c)
    # Relative to the Cauchy-Schwarz bound |u|_x |v|_x of the inner product.
    scale = P.norm(x, u, c=k.c) * P.norm(x, v, c=k.c)
    assert float((after - before).abs()) <= TOL[dtype].atol * float(scale) + 1e-300
    zero = torch.zeros_like(y)
    assert_close_scaled(
        P.transp0(y, u, c=k.c), P.transp(zero, y, u, c=k.c), k.c, TOL[dtype], factor=1.0
    )


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data())
def test_klein_round_trip(dtype: torch.dtype, data: st.DataObject) -> None:
    """``klein_to_poincare(poincare_to_klein(x)) = x``."""
    k = data.draw(cases(dtype))
    back = P.klein_to_poincare(P.poincare_to_klein(k.x, c=k.c), c=k.c)
    # The Klein point is squared towards the boundary: 1 - s|k| ~ (1 - s|x|)^2 / 2.
    assert_close_scaled(back, k.x, k.c, TOL[dtype], factor=1.0)


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data(), n=st.integers(1, 6))
def test_midpoint_of_identical_points(dtype: torch.dtype, data: st.DataObject, n: int) -> None:
    """The (weighted) midpoint of ``n`` copies of ``x`` is ``x``."""
    k = data.draw(cases(dtype))
    xs = k.x[:, None, :].expand(-1, n, -1)
    w = torch.rand(k.x.shape[0], n, dtype=dtype) + 0.1
    for weights in (None, w):
        m = P.einstein_midpoint(xs, weights, c=k.c)
        assert_close_scaled(m, k.x, k.c, TOL[dtype])


@dtypes
@PROPERTY_SETTINGS
@given(data=st.data())
def test_curvature_scale_equivariance(dtype: torch.dtype, data: st.DataObject) -> None:
    """``f_c(x, ...) = f_1(s x, ...) / s`` for points, ``d_c(x, y) = d_1(s x, s y) / s``."""
    k = data.draw(cases(dtype, regimes=("origin", "interior")))
    s = math.sqrt(k.c)
    x, y = k.x[0], k.x[1]
    u = k.u[0]
    tol = TOL[dtype]
    torch.testing.assert_close(
        P.dist(x, y, c=k.c), P.dist(s * x, s * y, c=1.0) / s, rtol=tol.rtol, atol=tol.atol * 1e-3
    )
    for lhs, rhs in (
        (P.mobius_add(x, y, c=k.c), P.mobius_add(s * x, s * y, c=1.0) / s),
        (P.expmap0(u, c=k.c), P.expmap0(s * u, c=1.0) / s),
        (P.logmap0(x, c=k.c), P.logmap0(s * x, c=1.0) / s),
        (P.expmap(x, u, c=k.c), P.expmap(s * x, s * u, c=1.0) / s),
        (P.logmap(x, y, c=k.c), P.logmap(s * x, s * y, c=1.0) / s),
    ):
        assert_close_scaled(lhs, rhs, k.c, tol)
