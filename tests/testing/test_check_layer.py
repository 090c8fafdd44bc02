"""``check_layer``: hypergeo's layers pass, broken layers and false equivariance claims fail."""

from __future__ import annotations

import pytest
import torch
from torch import Tensor, nn

import hypergeo
from hypergeo.testing import CheckError, check_layer

BALL = hypergeo.PoincareBall(0.7)
FLAT = hypergeo.Euclidean()


class KnnMidpoint(nn.Module):
    """Each point's geodesic k-neighbourhood midpoint: commutes with every isometry."""

    equivariance = "all"

    def __init__(self, k: int, manifold: hypergeo.Manifold) -> None:
        super().__init__()
        self.k, self.manifold, self.in_features = k, manifold, 3

    def forward(self, x: Tensor) -> Tensor:
        idx = hypergeo.knn_indices(x, self.k, manifold=self.manifold)
        return hypergeo.nn.neighbour_midpoint(x, idx, manifold=self.manifold)


def identity_dhgc(manifold: hypergeo.Manifold) -> hypergeo.nn.DHGC:
    """DHGC with W = I, no bias and no activation: kNN midpoints, so equivariant."""
    layer = hypergeo.nn.DHGC(3, 3, k=3, manifold=manifold, act=nn.Identity(), bias=False)
    with torch.no_grad():
        layer.linear.weight.copy_(torch.eye(3))
    return layer


@pytest.mark.parametrize("manifold", [BALL, FLAT], ids=["ball", "flat"])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32], ids=["f64", "f32"])
def test_shipped_layers_map_points_to_points(manifold, dtype) -> None:
    torch.manual_seed(0)
    for layer in (
        hypergeo.nn.DHGC(3, 4, k=3, manifold=manifold),
        hypergeo.nn.MobiusLinear(3, 5, manifold),
        hypergeo.nn.HypAct(nn.Tanh(), manifold),
    ):
        report = check_layer(layer, manifold, dtype=dtype, dim=3, examples=1)
        assert report.passed and not report.equivariance, str(report)


@pytest.mark.parametrize("manifold", [BALL, FLAT], ids=["ball", "flat"])
def test_equivariant_layers_pass_the_claim(manifold) -> None:
    report = check_layer(KnnMidpoint(4, manifold), manifold, examples=1)  # claim: attribute
    assert report.passed and set(report.equivariance) == {"translation", "orthogonal"}
    assert len(report.checks) == 5  # points, backward, three isometries
    assert check_layer(identity_dhgc(manifold), manifold, equivariance=True, examples=1).passed


def test_false_equivariance_claim_fails() -> None:
    torch.manual_seed(0)
    layer = hypergeo.nn.DHGC(3, 3, k=3, manifold=BALL)  # a random W is not equivariant
    report = check_layer(layer, BALL, equivariance="orthogonal", raise_on_failure=False)
    (failure,) = report.failures
    assert failure.check.startswith("equivariance under") and "layer(g x) != g(layer(x))" in str(
        failure
    )
    assert failure.input_shape[0] == 1  # shrunk to one batch entry
    with pytest.raises(CheckError, match="equivariance"):
        check_layer(layer, BALL, equivariance="orthogonal")


def test_unknown_equivariance_kind_fails() -> None:
    report = check_layer(
        KnnMidpoint(3, BALL), BALL, equivariance=("boost",), examples=1, raise_on_failure=False
    )
    assert "boost" in str(report) and not report.passed


class LeavesTheBall(nn.Module):
    in_features = 3

    def forward(self, x: Tensor) -> Tensor:
        return 2.0 * x


class NaNGradient(nn.Module):
    in_features = 3

    def __init__(self) -> None:
        super().__init__()
        self.scale = nn.Parameter(torch.tensor(0.5))

    def forward(self, x: Tensor) -> Tensor:
        r = (x * x).sum(-1, keepdim=True).sqrt()  # NaN gradient where all points coincide at 0
        return BALL.expmap0(self.scale * r * x)


def test_broken_layers_fail() -> None:
    report = check_layer(LeavesTheBall(), BALL, examples=1, raise_on_failure=False)
    assert [f.check for f in report.failures] == ["points to points"]
    assert "off the output manifold" in str(report)
    report = check_layer(
        NaNGradient(), BALL, examples=1, regimes=("interior",), raise_on_failure=False
    )
    assert [f.check for f in report.failures] == ["finite backward"], str(report)


def test_call_and_unused_parameters() -> None:
    layer = hypergeo.nn.DHGC(3, 4, k=3, manifold=BALL)
    idx = torch.arange(12).repeat(12, 1)[:, :3]

    report = check_layer(layer, BALL, call=lambda mod, x: mod(x, idx=idx), examples=1)
    assert report.passed and report.unused_parameters == []
    with pytest.raises(ValueError, match="dim must be given"):
        check_layer(nn.Identity(), BALL)
