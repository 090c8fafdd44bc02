"""The one-product midpoints' precision tiers (issue 23, item 2): float32 sums near the origin.

``midpoint_ball`` (ball) and ``centroid_lorentz`` (hyperboloid) sum each neighbourhood in one
sparse product and take the spread through a cancelling shortcut. Their plans
(``midpoint_tiers``, ``centroid_tiers``) sum float32 inputs in float32 while the shortcut's
cancellation gain ``F`` (ball ``8 r^2 / (1 - r^4)``, ``r = s|x|``; hyperboloid ``2 C^2``,
``C = cosh(s rho)``) is at most ``FLOAT32_GAIN``, in float64 beyond, and edge by edge past the
float64 radius. Here:

- the tier actually switches (which dtype reaches the neighbourhood sums, or the per-edge
  gather of the exact path), for float32 and float64 inputs, dense and edge-list layouts;
- hypothesis: the float32 tier against the float64 evaluation of the same (float32) points,
  near the origin, straddling the threshold (the float64 tier beyond it), tight clusters,
  identical points, weights with zeros,
  both models, ``c`` log-uniform in ``[1e-6, 1e2]``, within the first-order bound of the
  docstrings: ``(F + 3) delta + 4 u`` in units of the largest point's norm (ulps of the output
  for a cluster), ``delta = (k + D + 6) u`` the worst-case relative rounding of a float32
  neighbourhood sum of ``k`` terms and its per-point values, plus, on the ball, the per-point
  weights ``1 / L`` (the rounding of ``c|x|^2``, amplified by ``r^2 / L``);
- the documented accuracy: tight clusters and identical points at the threshold within the
  16 ulps docs/numerics.md promises for tight-cluster midpoints.
"""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hypergeo.graph.neighbourhoods import DenseNeighbourhoods, EdgeList
from hypergeo.manifolds.ball import kernels as BK
from hypergeo.manifolds.lorentz import kernels as LK
from hypergeo.manifolds.numerics import FLOAT32_GAIN

F32, F64 = torch.float32, torch.float64
U = torch.finfo(F32).eps / 2  # float32 unit roundoff
R32 = BK.midpoint_tiers(F32)[0][1]  # largest s|x| of the ball's float32 tier
C32 = LK.centroid_tiers(F32)[0][1]  # largest cosh(s rho) of the hyperboloid's float32 tier
RHO_BALL = 2 * math.atanh(R32)  # the ball's threshold as a geodesic radius (2.12)
RHO_LORENTZ = math.acosh(C32)  # (1.32)


class _Recording:
    """Records the dtype of every neighbourhood sum and the number of per-edge gathers (the
    exact path's) of the layout it is mixed into."""

    def __init__(self, *args: object) -> None:
        super().__init__(*args)
        self.sums: list[torch.dtype] = []
        self.gathers = 0

    def sum(self, values: torch.Tensor, w: torch.Tensor | None) -> torch.Tensor:
        self.sums.append(values.dtype)
        return super().sum(values, w)

    def gather(self, values: torch.Tensor) -> torch.Tensor:
        self.gathers += 1
        return super().gather(values)


class Dense(_Recording, DenseNeighbourhoods):
    """Dense neighbourhoods ``(idx, w)``, recording (:class:`_Recording`)."""


class Edges(_Recording, EdgeList):
    """The edge-list layout ``(src, dst, n)``, unweighted, recording like :class:`Dense`."""

    def __init__(self, src: torch.Tensor, dst: torch.Tensor, n: int) -> None:
        super().__init__(src, dst, n, None)


def _route(nb: Dense | Edges) -> str:
    assert not (nb.sums and nb.gathers)
    return "exact" if nb.gathers else str(nb.sums[0]).removeprefix("torch.")


def _cluster(
    g: torch.Generator, n: int, k: int, dim: int, rho: float, spread: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """``n * k`` unit directions and geodesic radii in float64: ``n`` clusters of ``k`` points
    around a random direction at radius ``rho`` (``spread`` 0: identical points; up to 1: a
    wide neighbourhood), radii in ``[rho (1 - spread), rho]``."""
    centre = torch.nn.functional.normalize(torch.randn(n, 1, dim, generator=g, dtype=F64), dim=-1)
    d = centre + spread * torch.randn(n, k, dim, generator=g, dtype=F64)
    d = torch.nn.functional.normalize(d, dim=-1).reshape(n * k, dim)
    radii = rho * (1 - spread * torch.rand(n * k, 1, generator=g, dtype=F64))
    return d, radii


def _ball_points(d: torch.Tensor, radii: torch.Tensor, c: float) -> torch.Tensor:
    return (torch.tanh(radii / 2) / math.sqrt(c) * d).to(F32)


def _lorentz_points(d: torch.Tensor, radii: torch.Tensor, c: float) -> torch.Tensor:
    xs = torch.sinh(radii) / math.sqrt(c) * d
    x0 = torch.sqrt(1 / c + (xs * xs).sum(-1, keepdim=True))
    return torch.cat([x0, xs], dim=-1).to(F32)


def _bound(model: str, x: torch.Tensor, c: float, k: int, wide: bool) -> tuple[float, float]:
    """``(error bound, unit)``: the first-order bound of the tier's docstring in units of the
    largest point's norm ``unit`` (``|x|`` on the ball, ``|x_s|`` on the hyperboloid; floored
    at ``1e-30 / s``, so points all at the origin must come back exact); ``wide``: float64
    sums, whose cancellation term ``F delta_64`` is negligible."""
    s = math.sqrt(c)
    D = x.shape[-1] - (model == "lorentz")
    delta = (k + D + 6) * U
    if model == "ball":
        r = float(s * x.double().norm(dim=-1).max())
        F = 0.0 if wide else 8 * r * r / (1 - r**4)
        # the weights a = w / L carry the rounding of c|x|^2 (a sum of D squares, ~(D + 1) u,
        # amplified by r^2 / L), within (D / 2 + 3) u amplified by 2 r^2 / L
        weights = 2 * (1 + 2 * r * r / (1 - r * r)) * (D / 2 + 3) * U
        return (F + 3) * delta + weights + 4 * U, max(
            float(x.double().norm(dim=-1).max()), 1e-30 / s
        )
    C = float(torch.sqrt(1 + c * x[:, 1:].double().square().sum(-1)).max())
    F = 0.0 if wide else 2 * C * C
    return (F + 3) * delta + 4 * U, max(float(x[:, 1:].double().norm(dim=-1).max()), 1e-30 / s)


def _midpoint(model: str, x: torch.Tensor, nb: Dense | Edges, c: float) -> torch.Tensor:
    ct = torch.tensor(c, dtype=x.dtype)
    if model == "ball":
        return BK.midpoint_ball(x, nb, ct)
    return LK.centroid_lorentz(x, nb, ct)


def test_the_float32_tiers_sit_at_the_gain_bound() -> None:
    assert math.isclose(8 * R32**2 / (1 - R32**4), FLOAT32_GAIN, rel_tol=1e-12)
    assert math.isclose(2 * C32**2, FLOAT32_GAIN, rel_tol=1e-12)
    # float64 inputs have no float32 tier, and the widest tiers are those of before
    assert [w for w, _ in BK.midpoint_tiers(F64)] == [F64]
    assert [w for w, _ in LK.centroid_tiers(F64)] == [F64]
    assert BK.fast_midpoint_plan(F32) == BK.midpoint_tiers(F32)[-1]
    assert LK.fast_centroid_limit(F32) == LK.centroid_tiers(F32)[-1]


@pytest.mark.parametrize("layout", ["dense", "edges"])
@pytest.mark.parametrize("model", ["ball", "lorentz"])
def test_the_tier_switches_with_the_largest_point(model: str, layout: str) -> None:
    """The farthest point (in a neighbourhood or not) picks the tier: float32 sums inside
    the float32 threshold, float64 sums beyond it, the per-edge path past the float64 radius;
    float64 inputs never reach float32 sums."""
    g = torch.Generator().manual_seed(0)
    d, _ = _cluster(g, 4, 5, 3, 1.0, 1.0)
    far = {  # geodesic radius -> the expected float32-input route
        0.9 * (RHO_BALL if model == "ball" else RHO_LORENTZ): "float32",
        1.1 * (RHO_BALL if model == "ball" else RHO_LORENTZ): "float64",
        12.0 if model == "ball" else 11.0: "exact",  # s|x| = 1 - 1.2e-5; cosh = 3e4
    }
    make = _ball_points if model == "ball" else _lorentz_points
    idx = torch.randint(0, 19, (20, 3), generator=g)  # the last point is in no neighbourhood
    for rho, route in far.items():
        radii = torch.full((20, 1), 0.5, dtype=F64)
        radii[-1] = rho
        x = make(d, radii, 0.7)
        for dtype in (F32, F64):
            nb = Dense(idx, None) if layout == "dense" else Edges(idx[:, 0], idx[:, 1], 20)
            _midpoint(model, x.to(dtype), nb, 0.7)
            want = route if dtype == F32 else ("exact" if rho > 8 else "float64")
            assert _route(nb) == want, (rho, dtype)


@settings(max_examples=60, deadline=None)
@given(
    model=st.sampled_from(["ball", "lorentz"]),
    log_c=st.floats(-6.0, 2.0),
    where=st.one_of(st.floats(0.0, 1.3), st.floats(0.99, 1.01), st.just(1e-4)),
    spread=st.sampled_from([0.0, 1e-6, 1e-3, 0.1, 1.0]),
    k=st.integers(1, 8),
    dim=st.integers(1, 8),
    zeros=st.sampled_from(["none", "some", "a row"]),
    seed=st.integers(0, 2**16),
)
def test_float32_tier_within_its_bound(
    model: str, log_c: float, where: float, spread: float, k: int, dim: int, zeros: str, seed: int
) -> None:
    c = 10.0**log_c
    g = torch.Generator().manual_seed(seed)
    n = 6
    rho = where * (RHO_BALL if model == "ball" else RHO_LORENTZ)
    d, radii = _cluster(g, n, k, dim, rho, spread)
    x = (_ball_points if model == "ball" else _lorentz_points)(d, radii, c)
    idx = torch.arange(n * k).view(n, k)
    w = torch.rand(n, k, generator=g, dtype=F64)
    if zeros == "some":
        w[torch.rand(n, k, generator=g) < 0.3] = 0.0
    elif zeros == "a row":
        w[0] = 0.0
    nb = Dense(idx, w.to(F32))
    got = _midpoint(model, x, nb, c)
    # the rounded points' own largest radius decides (beyond the threshold: float64 sums;
    # within 1e-5 of it, the kernel's float32 rounding of r or c may go either way)
    if model == "ball":
        edge = float(math.sqrt(c) * x.double().norm(dim=-1).max()) / R32
    else:
        edge = float(torch.sqrt(1 + c * x[:, 1:].double().square().sum(-1)).max()) / C32
    route = _route(nb)
    if abs(edge - 1) > 1e-5:
        assert route == ("float32" if edge < 1 else "float64")
    ref = _midpoint(model, x.double(), DenseNeighbourhoods(idx, w.to(F32).double()), c)
    bound, unit = _bound(model, x, c, k, wide=route == "float64")
    col = slice(None) if model == "ball" else slice(1, None)
    err = (got.double() - ref)[:, col].norm(dim=-1) / unit
    assert float(err.max()) <= bound, (float(err.max()) / (2 * U), bound / (2 * U))
    if zeros == "a row":  # a zero-weight neighbourhood: exactly the origin
        assert float(got[0, col].abs().max()) == 0.0


@pytest.mark.parametrize("c", [1e-3, 1.0, 30.0])
@pytest.mark.parametrize("k", [3, 8, 16])
@pytest.mark.parametrize("model", ["ball", "lorentz"])
def test_tight_clusters_at_the_threshold_within_16_ulps(model: str, k: int, c: float) -> None:
    """The documented promise at the float32 tier's edge (``0.999`` of its radius): identical
    points and clusters within ``1e-6`` / ``1e-3`` relative, weights random with zeros."""
    g = torch.Generator().manual_seed(k)
    rho = 0.999 * (RHO_BALL if model == "ball" else RHO_LORENTZ)
    col = slice(None) if model == "ball" else slice(1, None)
    for spread in (0.0, 1e-6, 1e-3):
        d, radii = _cluster(g, 200, k, 16, rho, spread)
        x = (_ball_points if model == "ball" else _lorentz_points)(d, radii, c)
        idx = torch.arange(200 * k).view(200, k)
        w = torch.rand(200, k, generator=g)
        w[:, 0] = 0.0
        nb = Dense(idx, w)
        got = _midpoint(model, x, nb, c)
        assert _route(nb) == "float32"
        ref = _midpoint(model, x.double(), DenseNeighbourhoods(idx, w.double()), c)
        ulps = (got.double() - ref)[:, col].norm(dim=-1) / ref[:, col].norm(dim=-1) / (2 * U)
        assert float(ulps.max()) < 16, (spread, float(ulps.max()))
