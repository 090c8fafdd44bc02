"""Every public layer's errors name the user's argument and the shape it got.

For each layer and functional aggregation: a wrong feature size, NaN, and points off the
ball, each reported with the caller's argument name (never an internal tensor's) and the
shape the caller passed.
"""

from __future__ import annotations

import re
from collections.abc import Callable

import pytest
import torch
from layer_helpers import random_points

import hypergeo
from hypergeo.nn import (
    DHGC,
    IHGC,
    ExpMap0,
    HypAct,
    LogMap0,
    MobiusLinear,
    PoincareMLR,
    beta_concat,
    edge_midpoint,
    einstein_midpoint,
    neighbour_midpoint,
)

BALL = hypergeo.PoincareBall(c=0.7)
PTS = random_points(BALL, 2, 10, 3)
EDGES = torch.tensor([[0, 1, 2], [1, 2, 0]])
IDX = torch.zeros(2, 10, 2, dtype=torch.int64)
MAPS = {
    "shallow": torch.randn(2, 4, 4, 4),
    "deep_hand": torch.randn(2, 5, 3, 3),
    "deep_obj": torch.randn(2, 6, 3, 3),
}
IHGC_LAYER = IHGC(3, 4, 5, 6, 7, k=2, manifold=BALL)


def _ihgc(name: str) -> Callable[[torch.Tensor], torch.Tensor]:
    def call(t: torch.Tensor) -> torch.Tensor:
        args = {"mesh": PTS, **MAPS, name: t}
        return IHGC_LAYER(args["mesh"], args["shallow"], args["deep_hand"], args["deep_obj"])

    return call


# name -> (call with the tested argument, argument name, a valid value, is it a point)
CASES: dict[str, tuple[Callable[[torch.Tensor], object], str, torch.Tensor, bool]] = {
    "MobiusLinear": (MobiusLinear(3, 4, BALL), "x", PTS, True),
    "HypAct": (HypAct(torch.nn.ReLU(), BALL), "x", PTS, True),
    "LogMap0": (LogMap0(BALL), "x", PTS, True),
    "ExpMap0": (ExpMap0(BALL), "v", torch.randn(2, 10, 3), False),
    "DHGC": (DHGC(3, 4, 2, BALL), "x", PTS, True),
    "DHGC-edges": (lambda x: DHGC(3, 4, None, BALL)(x, EDGES), "x", PTS, True),
    "IHGC-mesh": (_ihgc("mesh"), "mesh", PTS, True),
    "IHGC-shallow": (_ihgc("shallow"), "shallow", MAPS["shallow"], False),
    "IHGC-deep_hand": (_ihgc("deep_hand"), "deep_hand", MAPS["deep_hand"], False),
    "IHGC-deep_obj": (_ihgc("deep_obj"), "deep_obj", MAPS["deep_obj"], False),
    "einstein_midpoint": (lambda x: einstein_midpoint(x, manifold=BALL), "x", PTS, True),
    "neighbour_midpoint": (lambda x: neighbour_midpoint(x, IDX, manifold=BALL), "x", PTS, True),
    "edge_midpoint": (lambda x: edge_midpoint(x, EDGES, manifold=BALL), "x", PTS, True),
    "beta_concat": (lambda x: beta_concat([PTS, x], manifold=BALL), r"xs\[1\]", PTS, True),
}


def _shape(t: torch.Tensor) -> str:
    return re.escape(str(tuple(t.shape)))


@pytest.mark.parametrize("case", list(CASES))
def test_nan_is_reported_with_the_argument_and_its_shape(case: str) -> None:
    call, name, good, _ = CASES[case]
    call(good)
    bad = good.clone()
    bad.view(-1)[3] = float("nan")
    with pytest.raises(ValueError, match=rf"^{name} must contain only finite.*{_shape(bad)}"):
        call(bad)


@pytest.mark.parametrize("case", [c for c, v in CASES.items() if v[3]])
def test_points_off_the_ball_are_reported_with_the_argument_and_its_shape(case: str) -> None:
    call, name, good, _ = CASES[case]
    bad = 4 * good / good.norm(dim=-1, keepdim=True)
    with pytest.raises(ValueError, match=rf"^{name} must lie on the Poincaré ball.*{_shape(bad)}"):
        call(bad)


@pytest.mark.parametrize("case", ["MobiusLinear", "DHGC", "DHGC-edges", "IHGC-mesh"])
def test_wrong_feature_size_is_reported_with_the_argument_and_its_shape(case: str) -> None:
    call, name, good, _ = CASES[case]
    bad = torch.cat([good, good[..., :1]], dim=-1)  # 4 features, 3 expected
    with pytest.raises(ValueError, match=rf"^{name} must have shape .*{_shape(bad)}"):
        call(bad)
    with pytest.raises(ValueError, match=r"^shallow must be a feature map .*\(2, 3, 4, 4\)"):
        _ihgc("shallow")(torch.randn(2, 3, 4, 4))  # 3 channels, 4 expected


# --- the same layers on the hyperboloid: points (..., D + 1) ---------------------------------

HYP = hypergeo.Lorentz(c=0.7)
HPTS = random_points(HYP, 2, 10, 3)
IHGC_HYP = IHGC(3, 4, 5, 6, 7, k=2, manifold=HYP)


def _ihgc_hyp(t: torch.Tensor) -> torch.Tensor:
    return IHGC_HYP(t, MAPS["shallow"], MAPS["deep_hand"], MAPS["deep_obj"])


H_CASES: dict[str, tuple[Callable[[torch.Tensor], object], str, torch.Tensor, bool]] = {
    "MobiusLinear": (MobiusLinear(3, 4, HYP), "x", HPTS, True),
    "HypAct": (HypAct(torch.nn.ReLU(), HYP), "x", HPTS, True),
    "LogMap0": (LogMap0(HYP), "x", HPTS, True),
    "ExpMap0": (ExpMap0(HYP), "v", torch.randn(2, 10, 3), False),
    "DHGC": (DHGC(3, 4, 2, HYP), "x", HPTS, True),
    "DHGC-edges": (lambda x: DHGC(3, 4, None, HYP)(x, EDGES), "x", HPTS, True),
    "IHGC-mesh": (_ihgc_hyp, "mesh", HPTS, True),
    "neighbour_midpoint": (lambda x: neighbour_midpoint(x, IDX, manifold=HYP), "x", HPTS, True),
    "edge_midpoint": (lambda x: edge_midpoint(x, EDGES, manifold=HYP), "x", HPTS, True),
    "beta_concat": (lambda x: beta_concat([HPTS, x], manifold=HYP), r"xs\[1\]", HPTS, True),
    "PoincareMLR": (PoincareMLR(3, 5, HYP), "x", HPTS, True),
}


@pytest.mark.parametrize("case", list(H_CASES))
def test_hyperboloid_nan_and_points_off_it_are_reported_by_name(case: str) -> None:
    call, name, good, is_point = H_CASES[case]
    call(good)
    bad = good.clone()
    bad.view(-1)[4] = float("nan")
    with pytest.raises(ValueError, match=rf"^{name} must contain only finite.*{_shape(bad)}"):
        call(bad)
    if is_point:
        off = good.clone()
        off[..., 0] *= 2  # x0 no longer sqrt(1/c + |x_1:|^2)
        with pytest.raises(
            ValueError, match=rf"^{name} must lie on the hyperboloid.*{_shape(off)}"
        ):
            call(off)


@pytest.mark.parametrize("case", ["MobiusLinear", "DHGC", "DHGC-edges", "IHGC-mesh", "PoincareMLR"])
def test_hyperboloid_sizes_count_the_time_coordinate(case: str) -> None:
    """A ball-sized input (D coordinates) for a layer of dimension D on the hyperboloid is
    refused, naming the D + 1 coordinates it expects."""
    call, name, good, _ = H_CASES[case]
    bad = good[..., 1:]
    with pytest.raises(ValueError, match=rf"^{name} must have shape .*4\).*{_shape(bad)}"):
        call(bad)
