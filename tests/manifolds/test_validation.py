"""Points off the manifold, NaN and inf are refused at every public entry point, by name.

A finite answer to an invalid question is a bug: ``dist(3 e1, 3 e2)`` used to return 33.7.
Each entry point that takes points must raise ``ValueError`` naming the argument, the largest
``sqrt(c)|x|`` and the limit; boundary points (``project``'s output, rounding) stay valid;
one switch (``hypergeo.set_default_validate_args``) turns the value checks off.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import hypergeo
from hypergeo import poincare as P
from hypergeo.manifolds import validation as V

C = 0.7
S = math.sqrt(C)


def _pt(r: float, d: int = 3, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """A point at ``sqrt(c)|x| = r`` along a fixed direction (float64 construction)."""
    v = torch.tensor([1.0, 2.0, -2.0][:d] + [0.5] * max(0, d - 3), dtype=torch.float64)
    return (r / S * v / v.norm()).to(dtype)


GOOD = _pt(0.5)
BAD = _pt(3.0)  # far outside
TAN = torch.tensor([0.3, -0.2, 0.1])
M = torch.randn(4, 3)

# (name, call(x_bad_or_good_by_role), role of the bad argument): each op once with a point
# outside the ball in the named position; the other arguments valid.
FUNCTIONAL: dict[str, tuple[Callable[..., torch.Tensor], list[str]]] = {
    "mobius_add": (lambda a, b: P.mobius_add(a, b, c=C), ["x", "y"]),
    "mobius_scalar_mul": (lambda a: P.mobius_scalar_mul(0.5, a, c=C), ["x"]),
    "mobius_matvec": (lambda a: P.mobius_matvec(M, a, c=C), ["x"]),
    "logmap0": (lambda a: P.logmap0(a, c=C), ["y"]),
    "expmap": (lambda a: P.expmap(a, TAN, c=C), ["x"]),
    "logmap": (lambda a, b: P.logmap(a, b, c=C), ["x", "y"]),
    "dist": (lambda a, b: P.dist(a, b, c=C), ["x", "y"]),
    "lambda_x": (lambda a: P.lambda_x(a, c=C), ["x"]),
    "inner": (lambda a: P.inner(a, TAN, TAN, c=C), ["x"]),
    "norm": (lambda a: P.norm(a, TAN, c=C), ["x"]),
    "gyration": (lambda a, b: P.gyration(a, b, TAN, c=C), ["u", "v"]),
    "transp": (lambda a, b: P.transp(a, b, TAN, c=C), ["x", "y"]),
    "transp0": (lambda a: P.transp0(a, TAN, c=C), ["y"]),
    "egrad2rgrad": (lambda a: P.egrad2rgrad(a, TAN, c=C), ["x"]),
    "poincare_to_klein": (lambda a: P.poincare_to_klein(a, c=C), ["x"]),
    "klein_to_poincare": (lambda a: P.klein_to_poincare(a, c=C), ["k"]),
    "einstein_midpoint": (lambda a: P.einstein_midpoint(a.expand(2, 3), c=C), ["x"]),
    "cdist": (lambda a, b: P.cdist(a.expand(2, 3), b.expand(4, 3), c=C), ["x", "y"]),
}


def _method_calls(ball: hypergeo.PoincareBall) -> dict[str, tuple[Callable, list[str]]]:
    return {
        "mobius_add": (lambda a, b: ball.mobius_add(a, b), ["x", "y"]),
        "mobius_scalar_mul": (lambda a: ball.mobius_scalar_mul(0.5, a), ["x"]),
        "mobius_matvec": (lambda a: ball.mobius_matvec(M, a), ["x"]),
        "logmap0": (lambda a: ball.logmap0(a), ["y"]),
        "expmap": (lambda a: ball.expmap(a, TAN), ["x"]),
        "logmap": (lambda a, b: ball.logmap(a, b), ["x", "y"]),
        "dist": (lambda a, b: ball.dist(a, b), ["x", "y"]),
        "lambda_x": (lambda a: ball.lambda_x(a), ["x"]),
        "inner": (lambda a: ball.inner(a, TAN, TAN), ["x"]),
        "norm": (lambda a: ball.norm(a, TAN), ["x"]),
        "gyration": (lambda a, b: ball.gyration(a, b, TAN), ["u", "v"]),
        "transp": (lambda a, b: ball.transp(a, b, TAN), ["x", "y"]),
        "transp0": (lambda a: ball.transp0(a, TAN), ["y"]),
        "egrad2rgrad": (lambda a: ball.egrad2rgrad(a, TAN), ["x"]),
        "poincare_to_klein": (lambda a: ball.poincare_to_klein(a), ["x"]),
        "klein_to_poincare": (lambda a: ball.klein_to_poincare(a), ["k"]),
        "einstein_midpoint": (lambda a: ball.einstein_midpoint(a.expand(2, 3)), ["x"]),
        "cdist": (lambda a, b: ball.cdist(a.expand(2, 3), b.expand(4, 3)), ["x", "y"]),
    }


def _each_position(call: Callable, names: list[str], bad: torch.Tensor):
    for pos, name in enumerate(names):
        args = [GOOD] * len(names)
        args[pos] = bad
        yield name, (lambda args=args: call(*args))


@pytest.mark.parametrize("op", list(FUNCTIONAL))
def test_functional_ops_refuse_points_outside_the_ball(op: str) -> None:
    call, names = FUNCTIONAL[op]
    call(*[GOOD] * len(names))  # valid input passes
    for name, bad_call in _each_position(call, names, BAD):
        with pytest.raises(ValueError, match=rf"^{name} must lie on the Poincaré ball.*up to 3\b"):
            bad_call()


@pytest.mark.parametrize("learnable", [False, True])
@pytest.mark.parametrize("op", list(FUNCTIONAL))
def test_ball_methods_refuse_points_outside_the_ball(op: str, learnable: bool) -> None:
    ball = hypergeo.PoincareBall(c=C, learnable=learnable)
    call, names = _method_calls(ball)[op]
    call(*[GOOD] * len(names))
    for name, bad_call in _each_position(call, names, BAD):
        with pytest.raises(ValueError, match=rf"^{name} must lie on the Poincaré ball"):
            bad_call()


@pytest.mark.parametrize("op", list(FUNCTIONAL))
@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_points_are_named(op: str, value: float) -> None:
    call, names = FUNCTIONAL[op]
    bad = GOOD.clone()
    bad[1] = value
    for name, bad_call in _each_position(call, names, bad):
        with pytest.raises(ValueError, match=rf"^{name} must contain only finite values"):
            bad_call()


def test_the_issue_examples() -> None:
    ball = hypergeo.PoincareBall()
    e1, e2 = torch.eye(2)
    with pytest.raises(ValueError, match=r"x must lie .* up to 3 .*expmap0"):
        ball.dist(3 * e1, 3 * e2)
    with pytest.raises(ValueError, match=r"x must lie .* up to 2 "):
        P.dist(torch.tensor([2.0, 0.0]), torch.tensor([0.1, 0.0]), c=1)
    with pytest.raises(ValueError, match=r"^x must lie .*shape \(2, 50, 3\)"):
        hypergeo.nn.DHGC(3, 8, 4, ball)(3 * torch.randn(2, 50, 3))
    with pytest.raises(ValueError, match=r"^y must lie"):
        ball.logmap0(3 * torch.randn(5, 3))
    with pytest.raises(ValueError, match=r"^x must lie"):
        hypergeo.knn(3 * torch.randn(2, 50, 3), 4, manifold=ball)
    with pytest.raises(ValueError, match=r"^y must lie"):
        hypergeo.knn(ball.expmap0(torch.randn(50, 3)), 4, 3 * torch.randn(50, 3), manifold=ball)
    with pytest.raises(ValueError, match=r"^x must lie"):
        hypergeo.knn_indices(3 * torch.randn(50, 3), 4, manifold=ball)
    with pytest.raises(ValueError, match=r"^x must lie"):
        hypergeo.knn_graph(3 * torch.randn(50, 3), 4, manifold=ball)


def test_tangent_vectors_and_matrices_must_be_finite() -> None:
    ball = hypergeo.PoincareBall(c=C)
    nan = torch.tensor([0.1, float("nan"), 0.0])
    for call, name in [
        (lambda: P.expmap0(nan, c=C), "u"),
        (lambda: ball.expmap0(nan), "u"),
        (lambda: P.expmap(GOOD, nan, c=C), "u"),
        (lambda: ball.transp(GOOD, GOOD, nan), "v"),
        (lambda: ball.egrad2rgrad(GOOD, nan), "g"),
        (lambda: P.project(nan, c=C), "x"),
        (lambda: P.mobius_matvec(torch.full((2, 3), float("inf")), GOOD, c=C), "M"),
        (lambda: P.mobius_scalar_mul(float("nan"), GOOD, c=C), "r"),
        (lambda: P.einstein_midpoint(GOOD.expand(2, 3), torch.tensor([1.0, -1.0]), c=C), "weights"),
    ]:
        with pytest.raises(ValueError, match=rf"^{name} must"):
            call()
    # any finite vector is a valid input of expmap0 and project: that is their job
    huge = torch.tensor([1e30, -1e30, 0.0])
    assert bool(torch.isfinite(P.expmap0(huge, c=C)).all())
    assert bool(torch.isfinite(ball.project(huge)).all())


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64, torch.bfloat16])
@pytest.mark.parametrize("d", [2, 64])
def test_boundary_points_stay_valid_and_the_limit_is_rounding(dtype: torch.dtype, d: int) -> None:
    ball = hypergeo.PoincareBall(c=C)
    tol = V.radius_tolerance(dtype, d)
    x = _pt(3.0, d).to(dtype)
    on = ball.project(x)  # 1 - eps: inside
    ball.logmap0(on)
    exact = _pt(1.0, d, torch.float64)
    ball.dist(exact.to(dtype), on)  # the boundary itself, rounded to dtype
    if dtype != torch.bfloat16:  # bfloat16 cannot represent 1 + tol/2 apart from 1
        ball.dist(_pt(1.0 + tol / 2, d, torch.float64).to(dtype), on)
    just_out = _pt(1.0 + 4 * tol, d, torch.float64).to(dtype)
    with pytest.raises(ValueError, match=r"^x must lie"):
        ball.dist(just_out, on)


@settings(max_examples=60, deadline=None)
@given(
    r=st.floats(0.0, 50.0),
    c=st.floats(1e-3, 1e3),
    d=st.integers(1, 16),
    dtype=st.sampled_from([torch.float32, torch.float64]),
)
def test_fuzz_inside_accepted_outside_refused(r: float, c: float, d: int, dtype) -> None:
    ball = hypergeo.PoincareBall(c=c)
    v = torch.ones(d, dtype=torch.float64)
    x = (r / math.sqrt(c) * v / v.norm()).to(dtype)
    tol = V.radius_tolerance(dtype, d)
    if r <= 1.0:
        assert bool(torch.isfinite(ball.logmap0(x)).all())
    elif r > 1.0 + 4 * tol:
        with pytest.raises(ValueError, match="must lie on the Poincaré ball"):
            ball.logmap0(x)


def test_switch_turns_value_checks_off_and_check_point_still_works() -> None:
    ball = hypergeo.PoincareBall()
    e1, e2 = torch.eye(2)
    assert hypergeo.get_default_validate_args() is True
    hypergeo.set_default_validate_args(False)
    try:
        assert hypergeo.get_default_validate_args() is False
        # documented: without the checks a point off the ball gives a meaningless number
        assert math.isfinite(float(ball.dist(3 * e1, 3 * e2)))
        with pytest.raises(ValueError, match="points must lie"):
            ball.check_point(3 * e1, "points")  # explicit checks always run
        with pytest.raises(ValueError, match="k must be a positive"):  # structure: always
            hypergeo.knn(torch.zeros(4, 2), 0, manifold=ball)
    finally:
        hypergeo.set_default_validate_args(True)
    with pytest.raises(ValueError, match="x must lie"):
        ball.dist(3 * e1, 3 * e2)
    with pytest.raises(ValueError, match="True or False"):
        hypergeo.set_default_validate_args(0)  # type: ignore[arg-type]


def test_trusted_skips_nested_checks_and_restores_on_error() -> None:
    ball = hypergeo.PoincareBall()
    bad = 3 * torch.eye(2)[0]
    with V.trusted():
        assert not V.active()
        ball.logmap0(bad)  # no check inside
        with pytest.raises(RuntimeError), V.trusted():
            raise RuntimeError
        assert not V.active()
    assert V.active()
    with pytest.raises(ValueError):
        ball.logmap0(bad)


def test_euclidean_accepts_any_finite_point_and_refuses_nan() -> None:
    flat = hypergeo.Euclidean()
    big = torch.tensor([[3.0, 4.0], [1e15, -1e15]])
    assert torch.isfinite(flat.dist(big[0], big[1]))
    flat.check_point(big)
    with pytest.raises(ValueError, match=r"^y must contain only finite"):
        flat.dist(big[0], torch.tensor([0.0, float("nan")]))
    with pytest.raises(ValueError, match=r"^x must contain only finite"):
        hypergeo.knn(torch.full((5, 2), float("inf")), 2, manifold=flat)


def test_layers_check_their_input_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """Internal calls skip re-validation: one DHGC / MobiusLinear call checks x once."""
    ball = hypergeo.PoincareBall()
    calls: list[str] = []
    original = hypergeo.PoincareBall.check_point

    def counting(self, x, name="x"):
        calls.append(name)
        return original(self, x, name)

    x = ball.expmap0(0.3 * torch.randn(2, 20, 3))
    dhgc, linear = hypergeo.nn.DHGC(3, 8, 4, ball), hypergeo.nn.MobiusLinear(3, 5, ball)
    monkeypatch.setattr(hypergeo.PoincareBall, "check_point", counting)
    dhgc(x)
    assert calls == ["x"]
    calls.clear()
    linear(x)
    assert calls == ["x"]
