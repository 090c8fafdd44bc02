"""Hypothesis strategies and samples for the hyperboloid tests.

Points are built in float64 from a geodesic radius ``rho = sqrt(c) d(o, x)`` and a direction,
``x = (cosh(rho), sinh(rho) dir) / sqrt(c)``, then cast to the test dtype, in three regimes:
near the origin (``rho`` in 1e-8..1e-2), the interior (``rho <= 3``) and far
(``rho`` up to ``FAR[dtype]``). Tangent vectors are Gaussians at the origin transported to the
point (metric-isotropic). Lorentz transformations (boosts composed with rotations) are the
isometries of the model. Point-valued identities are compared geodesically (with the accurate
``lorentz.dist``) against a tolerance that grows like the coordinates' own resolution,
``eps cosh(rho)``.
"""

from __future__ import annotations

import math

import torch
from hypothesis import settings
from hypothesis import strategies as st
from strategies import PROPERTY_SETTINGS, curvatures, directions
from torch import Tensor

from hypergeo import lorentz as L

#: The shared settings with 2/5 of the examples (12 by default; ``HYPERGEO_MAX_EXAMPLES``
#: scales both): the hyperboloid's properties run beside the ball's in the CI budget.
LORENTZ_SETTINGS = settings(
    PROPERTY_SETTINGS, max_examples=max(1, PROPERTY_SETTINGS.max_examples * 2 // 5)
)

#: Largest geodesic radius ``sqrt(c) d(o, x)`` drawn in the ``far`` regime per dtype.
FAR = {torch.float64: 12.0, torch.float32: 6.0}
REGIMES = ("origin", "interior", "far")


def point_from(rho: float, direction: list[float], c: float) -> list[float]:
    """The point at geodesic radius ``rho / sqrt(c)`` along ``direction`` (float64 list)."""
    s = math.sqrt(c)
    return [math.cosh(rho) / s] + [math.sinh(rho) / s * t for t in direction]


@st.composite
def radii(draw: st.DrawFn, dtype: torch.dtype, regimes: tuple[str, ...] = REGIMES) -> float:
    regime = draw(st.sampled_from(regimes))
    if regime == "origin":
        return 10.0 ** draw(st.floats(-8.0, -2.0))
    if regime == "interior":
        return draw(st.floats(0.0, 3.0))
    return draw(st.floats(3.0, FAR[dtype]))


@st.composite
def hyperboloid_points(
    draw: st.DrawFn,
    c: float,
    dtype: torch.dtype,
    n: int,
    dim: int,
    regimes: tuple[str, ...] = REGIMES,
) -> Tensor:
    """``n`` points ``(n, dim + 1)`` of the hyperboloid of curvature ``-c`` in ``dtype``."""
    rows = [point_from(draw(radii(dtype, regimes)), draw(directions(dim)), c) for _ in range(n)]
    return torch.tensor(rows, dtype=torch.float64).to(dtype)


@st.composite
def tangents_at(draw: st.DrawFn, x: Tensor, c: float, max_len: float = 3.0) -> Tensor:
    """Tangent vectors at the rows of ``x`` with ``sqrt(c)|u|_x`` in ``[0, max_len]``."""
    rows = []
    for _ in range(x.shape[0]):
        length = draw(st.one_of(st.just(0.0), st.floats(1e-6, max_len)))
        rows.append([0.0] + [length / math.sqrt(c) * t for t in draw(directions(x.shape[1] - 1))])
    u0 = torch.tensor(rows, dtype=torch.float64)
    return L.transp0(wide(x, c), u0, c=c).to(x.dtype)


@st.composite
def lorentz_cases(
    draw: st.DrawFn,
    dtype: torch.dtype,
    n: int = 3,
    regimes: tuple[str, ...] = REGIMES,
    max_len: float = 3.0,
) -> tuple[float, Tensor, Tensor]:
    """``(c, x, u)``: a curvature, ``n`` points and a tangent vector at each."""
    c = draw(curvatures())
    dim = draw(st.integers(2, 5))
    x = draw(hyperboloid_points(c, dtype, n, dim, regimes))
    u = draw(tangents_at(x, c, max_len))
    return c, x, u


def wide(x: Tensor, c: float) -> Tensor:
    """``x`` in float64, with ``x0`` recomputed (a float32 point is on the float64 hyperboloid
    only after that: hypergeo reads points from their spatial part)."""
    return L.project(x.double(), c=c)


def wide_tangent(x: Tensor, u: Tensor, c: float) -> Tensor:
    """A tangent vector at ``x`` in float64, with ``u0`` recomputed from ``u_1:``."""
    xw, us = wide(x, c), u[..., 1:].double()
    return torch.cat([(xw[..., 1:] * us).sum(-1, keepdim=True) / xw[..., :1], us], dim=-1)


def boost(rapidity: float, direction: Tensor) -> Tensor:
    """The Lorentz boost of ``rapidity`` along the unit spatial ``direction``: ``(D+1, D+1)``."""
    d = direction.shape[0]
    B = torch.eye(d + 1, dtype=torch.float64)
    n = direction.double() / direction.double().norm()
    ch, sh = math.cosh(rapidity), math.sinh(rapidity)
    B[0, 0] = ch
    B[0, 1:] = sh * n
    B[1:, 0] = sh * n
    B[1:, 1:] += (ch - 1.0) * torch.outer(n, n)
    return B


def rotation(d: int, gen: torch.Generator) -> Tensor:
    """A random rotation of the spatial axes, as a ``(D+1, D+1)`` Lorentz transformation."""
    q, r = torch.linalg.qr(torch.randn(d, d, generator=gen, dtype=torch.float64))
    q = q * torch.sign(torch.diagonal(r))
    out = torch.eye(d + 1, dtype=torch.float64)
    out[1:, 1:] = q
    return out


def geodesic_tol(dtype: torch.dtype, x: Tensor, c: float, k: float = 64.0) -> float:
    """``k eps cosh(rho_max) / sqrt(c)`` (plus ``k eps / sqrt(c)``): the geodesic resolution of
    ``dtype`` coordinates at the largest radius in ``x``, times ``k``."""
    rho = float(L.dist0(wide(x, c), c=c).max()) * math.sqrt(c)
    return k * torch.finfo(dtype).eps * (math.cosh(rho) + 1.0) / math.sqrt(c)


def random_points(
    gen: torch.Generator, shape: tuple[int, ...], c: float, rhos: tuple[float, ...]
) -> Tensor:
    """float64 points ``shape = (..., D + 1)`` at geodesic radii drawn from ``rhos``."""
    v = torch.randn((*shape[:-1], shape[-1] - 1), generator=gen, dtype=torch.float64)
    v = v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    r = torch.tensor(rhos, dtype=torch.float64)
    rho = r[torch.randint(len(rhos), (*shape[:-1], 1), generator=gen)]
    s = math.sqrt(c)
    return torch.cat([torch.cosh(rho) / s, torch.sinh(rho) / s * v], dim=-1)


def random_tangents(gen: torch.Generator, x: Tensor, c: float, scale: float = 1.0) -> Tensor:
    """float64 tangent vectors at ``x`` with Gaussian coordinates of size ``scale / sqrt(c)``."""
    g = torch.randn(x.shape, generator=gen, dtype=torch.float64) * scale / math.sqrt(c)
    g[..., 0] = 0
    return L.transp0(x, g, c=c)
