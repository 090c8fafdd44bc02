"""Hypothesis strategies and tolerances shared by the manifold tests.

Points are drawn in the ball of radius ``R = 1/sqrt(c)`` in three regimes (near the origin,
the interior, near the boundary), curvatures log-uniformly in ``[1e-6, 1e2]``. Points and
curvatures come from the public kit (``hypergeo.testing.strategies``), so these tests and
``check_manifold`` draw from the same regimes. Every test uses ``PROPERTY_SETTINGS`` (modest
``max_examples``, no deadline); set ``HYPERGEO_MAX_EXAMPLES`` to run more examples locally.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import torch
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from torch import Tensor

from hypergeo import PoincareBall
from hypergeo.testing import strategies as kit

PROPERTY_SETTINGS = settings(
    max_examples=int(os.environ.get("HYPERGEO_MAX_EXAMPLES", "30")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

DTYPES = (torch.float64, torch.float32)


@dataclass(frozen=True)
class Tol:
    """Tolerances of one dtype: ``rtol``/``atol`` for values in units of the ball radius."""

    rtol: float
    atol: float


#: Tight in float64, looser in float32 (inputs near the boundary amplify rounding).
TOL = {torch.float64: Tol(rtol=1e-9, atol=1e-9), torch.float32: Tol(rtol=1e-3, atol=1e-3)}

REGIMES = ("origin", "interior", "boundary")

#: Curvature magnitudes ``c``, log-uniform in ``[lo, hi]`` (the kit's strategy).
curvatures = kit.curvatures


@st.composite
def directions(draw: st.DrawFn, dim: int) -> list[float]:
    """A unit vector of ``R^dim`` (as a list of floats)."""
    v = draw(st.lists(st.floats(-1.0, 1.0), min_size=dim, max_size=dim))
    n = math.sqrt(sum(t * t for t in v))
    if n < 1e-3:
        return [1.0] + [0.0] * (dim - 1)
    return [t / n for t in v]


def ball_points(
    c: float,
    dtype: torch.dtype,
    n: int,
    dim: int,
    regimes: tuple[str, ...] = REGIMES,
) -> st.SearchStrategy[Tensor]:
    """``n`` points of the ball of curvature ``-c`` as a ``(n, dim)`` tensor of ``dtype``:
    ``sqrt(c)|x|`` in ``1e-8..1e-2`` (origin), ``0..0.9`` (interior) or down to
    ``10**-k`` inside the boundary, ``k = hypergeo.testing.boundary_depth(dtype)`` (6 in
    float64, 2.5 in float32), from ``hypergeo.testing.strategies.points``.
    """
    return kit.points(PoincareBall(c), n=n, dim=dim, dtype=dtype, regimes=regimes)


@st.composite
def tangent_vectors(
    draw: st.DrawFn, c: float, dtype: torch.dtype, n: int, dim: int, max_len: float = 4.0
) -> Tensor:
    """``n`` tangent vectors ``(n, dim)`` with ``sqrt(c)|u|`` in ``[0, max_len]``."""
    radius = 1.0 / math.sqrt(c)
    rows = []
    for _ in range(n):
        # Zero, or a length the norms resolve (squares of 1e-200 underflow to zero).
        length = draw(st.one_of(st.just(0.0), st.floats(1e-6, max_len)))
        rows.append([radius * length * t for t in draw(directions(dim))])
    return torch.tensor(rows, dtype=dtype)


def assert_close_scaled(
    actual: Tensor, expected: Tensor, c: float, tol: Tol, factor: float = 1.0, msg: str = ""
) -> None:
    """``|actual - expected| <= factor (atol R + rtol |expected|)`` with ``R = 1/sqrt(c)``."""
    radius = 1.0 / math.sqrt(c)
    torch.testing.assert_close(
        actual,
        expected,
        rtol=factor * tol.rtol,
        atol=factor * tol.atol * radius,
        msg=(lambda m: f"{msg}\n{m}") if msg else None,
    )


# --------------------------------------------------------------------------------------------
# deterministic samples for the non-property tests
# --------------------------------------------------------------------------------------------

#: ``|x| / R`` of the sample points: the origin, near it, the interior, close to the boundary.
FRACTIONS = (0.0, 1e-6, 0.3, 0.7, 0.9, 0.99, 0.999, 1.0 - 1e-5)
#: The same without the boundary layer (for gradcheck and cross-checks with clipping peers).
INTERIOR = (1e-3, 0.1, 0.3, 0.5, 0.7, 0.85)


def random_points(
    gen: torch.Generator,
    shape: tuple[int, ...],
    c: float,
    dtype: torch.dtype = torch.float64,
    fractions: tuple[float, ...] = FRACTIONS,
) -> Tensor:
    """Points ``shape + ... = (..., D)`` with ``|x| / R`` drawn from ``fractions``."""
    v = torch.randn(shape, generator=gen, dtype=torch.float64)
    v = v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    f = torch.tensor(fractions, dtype=torch.float64)
    pick = torch.randint(len(fractions), (*shape[:-1], 1), generator=gen)
    return (v * f[pick] / math.sqrt(c)).to(dtype)


def random_tangents(
    gen: torch.Generator,
    shape: tuple[int, ...],
    c: float,
    dtype: torch.dtype = torch.float64,
    scale: float = 1.0,
) -> Tensor:
    """Gaussian tangent vectors ``(..., D)`` of typical length ``scale * sqrt(D) / sqrt(c)``."""
    return (scale * torch.randn(shape, generator=gen, dtype=torch.float64) / math.sqrt(c)).to(dtype)
