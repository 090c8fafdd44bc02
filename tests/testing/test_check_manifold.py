"""``check_manifold``: wrong manifolds are caught with a small example; the options work."""

from __future__ import annotations

import pytest
import torch
from reference_lorentz import ToyLorentz, minkowski
from wrong_manifolds import (
    EXPECTED_FLOAT64,
    ExpNotInverseToLog,
    HalfDistance,
    SlightlyWrongDistance,
)

import hypergeo
from hypergeo import poincare
from hypergeo.testing import (
    TOLERANCE_FACTOR,
    CheckError,
    HyperboloidModel,
    Isometry,
    PoincareBallModel,
    check_manifold,
    error_ratios,
    identity_names,
    model_for,
    register_model,
)

register_model(ToyLorentz, HyperboloidModel())


@pytest.mark.parametrize("cls", list(EXPECTED_FLOAT64), ids=lambda c: c.__name__)
def test_each_wrong_manifold_fails_exactly_its_identities(cls: type) -> None:
    report = check_manifold(
        cls(0.7), dims=(3,), examples=24, shrink_budget=20, raise_on_failure=False
    )
    assert set(report.failed_identities()) == EXPECTED_FLOAT64[cls], str(report)
    for failure in report.failures:
        assert failure.reasons and failure.example["dim"] in (1, 2, 3)
        assert 0 < failure.failed <= failure.tried == 24


def test_float32_misses_what_it_cannot_resolve() -> None:
    """A 1e-9 relative error is below float32's rounding: the kit must not cry wolf there."""
    assert check_manifold(SlightlyWrongDistance(0.7), dtype=torch.float32, examples=32).passed


def test_failure_is_shrunk_to_a_small_simple_example() -> None:
    report = check_manifold(
        HalfDistance(0.7),
        dims=(5,),
        examples=16,
        identities=["dist_maps"],
        raise_on_failure=False,
    )
    (failure,) = report.failures
    ex = failure.example
    assert ex["dim"] == 1  # shrunk from 5
    assert ex["regimes of x, y, z"].startswith("interior")
    assert ex["x"] == [0.0]  # the origin: the simplest point that still fails
    assert "d(x, exp_x(u)) = |u|_x" in failure.reasons[0] or "|log_x(y)|_x" in failure.reasons[0]
    text = str(report)
    assert "dist_maps" in text and "smallest example" in text and "x = [0]" in text


def test_raises_check_error_with_the_report() -> None:
    with pytest.raises(CheckError, match=r"(?s)exp_log.*smallest example") as info:
        check_manifold(ExpNotInverseToLog(1.0), identities=["exp_log"], examples=8)
    assert isinstance(info.value, AssertionError)
    assert info.value.report.failed_identities() == ["exp_log"]


def test_hypothesis_engine_finds_and_shrinks() -> None:
    pytest.importorskip("hypothesis")
    report = check_manifold(
        HalfDistance(0.7),
        engine="hypothesis",
        max_examples=10,
        dims=(3,),
        identities=["dist_maps", "triangle"],
        raise_on_failure=False,
    )
    (failure,) = report.failures
    assert failure.identity == "dist_maps" and failure.engine == "hypothesis"
    assert failure.example["x"] == [0.0, 0.0, 0.0]  # hypothesis shrinks towards zeros
    good = check_manifold(
        hypergeo.PoincareBall(0.7),
        engine="hypothesis",
        max_examples=5,
        dims=(3,),
        identities=["exp_log", "isometry"],
        dtype=torch.float32,
    )
    assert good.passed


def test_duck_typed_manifold_with_a_registered_model() -> None:
    """Any object with the documented methods works, here plain functions of hypergeo.poincare."""

    class FunctionalBall:
        c = 0.5

        def __getattr__(self, name: str):
            fn = getattr(poincare, name)
            return lambda *args, **kw: fn(*args, c=self.c, **kw)

    with pytest.raises(ValueError, match="register_model"):
        check_manifold(FunctionalBall())
    assert check_manifold(FunctionalBall(), model=PoincareBallModel(), examples=16).passed
    register_model(FunctionalBall, PoincareBallModel())
    assert isinstance(model_for(FunctionalBall()), PoincareBallModel)


def test_missing_method_is_reported() -> None:
    class NoTransport:
        c = 1.0

        def __getattr__(self, name: str):
            if name == "transp":
                raise AttributeError(name)
            fn = getattr(poincare, name)
            return lambda *args, **kw: fn(*args, c=self.c, **kw)

    report = check_manifold(
        NoTransport(),
        model=PoincareBallModel(),
        identities=["transport", "triangle"],
        raise_on_failure=False,
        examples=8,
    )
    assert report.failed_identities() == ["transport"]
    assert "no method transp" in str(report)


def test_user_isometries_replace_the_models() -> None:
    ball = hypergeo.PoincareBall(1.0)
    flip = Isometry("reflection", lambda x: -x, "x -> -x")
    ok = check_manifold(ball, isometries=[flip], identities=["isometry", "midpoint"], examples=16)
    assert ok.passed

    def doubling(x: torch.Tensor) -> torch.Tensor:  # not an isometry (nor onto the ball)
        return 1.5 * x

    bad = check_manifold(
        ball, isometries=[doubling], identities=["isometry"], examples=16, raise_on_failure=False
    )
    assert bad.failed_identities() == ["isometry"]
    assert "doubling" in str(bad)
    with pytest.raises(ValueError, match="wrap it in a list"):
        check_manifold(ball, isometries=doubling)  # type: ignore[arg-type]


def test_hyperboloid_model_on_a_reference_lorentz_manifold() -> None:
    """Points (..., D+1), time first: the registry, points, metric, boosts and rotations."""
    assert check_manifold(ToyLorentz(0.5), dtype=torch.float32, examples=32).passed
    # float64 far out asks more than this small reference's exp/log give (see docs/testing.md)
    assert check_manifold(ToyLorentz(2.0), regimes=("interior", "origin"), examples=32).passed


def test_hyperboloid_catches_the_arcosh_distance() -> None:
    """``arcosh(-c <x, y>_L)`` cancels for close points: d(x, x) is 3e-4, not 0, in float32."""

    class ArcoshLorentz(ToyLorentz):
        def dist(self, x, y, keepdim=False):
            z = (-self.c * minkowski(x, y, keepdim)).clamp_min(1.0)
            return torch.acosh(z) / self.c**0.5

    report = check_manifold(
        ArcoshLorentz(1.0),
        dtype=torch.float32,
        identities=["dist_axioms"],
        examples=32,
        raise_on_failure=False,
    )
    assert report.failed_identities() == ["dist_axioms"]
    assert "d(x, x) = 0" in str(report)


def test_error_ratios_measure_the_margin() -> None:
    ratios = error_ratios(hypergeo.PoincareBall(0.7), dtype=torch.float32, examples=64)
    assert set(k.split(":")[0] for k in ratios) == set(identity_names())
    worst = max(ratios.values())
    assert 0.5 < worst < TOLERANCE_FACTOR[torch.float32]  # alive, and inside the tolerance
    wrong = error_ratios(HalfDistance(0.7), examples=64, identities=["dist_maps"])
    assert max(wrong.values()) > 1e10


def test_argument_validation() -> None:
    ball = hypergeo.PoincareBall()
    with pytest.raises(ValueError, match="unknown identities"):
        check_manifold(ball, identities=["exp_log", "nonsense"])
    with pytest.raises(ValueError, match="engine"):
        check_manifold(ball, engine="fast")
    with pytest.raises(ValueError, match="regimes must be among"):
        check_manifold(ball, regimes=("far",))
    with pytest.raises(ValueError, match="dims"):
        check_manifold(ball, dims=(0,))
    with pytest.raises(ValueError, match="dtype"):
        check_manifold(ball, dtype=torch.int64)
