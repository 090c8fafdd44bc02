"""The hypothesis strategies draw what they promise; the kit imports without hypothesis."""

from __future__ import annotations

import importlib
import math
import sys

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_lorentz import ToyLorentz, minkowski

import hypergeo
from hypergeo.testing import HyperboloidModel, register_model
from hypergeo.testing import strategies as hst

register_model(ToyLorentz, HyperboloidModel())
FAST = settings(max_examples=10, deadline=None)
BALL = hypergeo.PoincareBall(2.0)


@FAST
@given(x=hst.points(BALL, n=4, dim=3, regimes=("origin",)))
def test_origin_regime(x: torch.Tensor) -> None:
    r = math.sqrt(2.0) * torch.linalg.vector_norm(x, dim=-1)
    assert x.shape == (4, 3) and bool((r <= 1e-2 * (1 + 1e-12)).all()) and bool((r > 0).all())


@FAST
@given(x=hst.points(BALL, n=4, dim=3, dtype=torch.float32, regimes=("boundary",)))
def test_boundary_regime(x: torch.Tensor) -> None:
    r = math.sqrt(2.0) * torch.linalg.vector_norm(x.double(), dim=-1)
    assert x.dtype == torch.float32
    assert bool((r >= 0.9 - 1e-6).all()) and bool((r <= 1 - 10**-2.5 + 1e-6).all())


@FAST
@given(xu=hst.points_and_tangents(BALL, n=3, dim=2, max_len=2.0))
def test_tangent_lengths(xu: tuple[torch.Tensor, torch.Tensor]) -> None:
    x, u = xu
    length = BALL.norm(x, u) * math.sqrt(2.0)  # in units of R = 1/sqrt(c)
    assert bool((length <= 2.0 * (1 + 1e-9)).all())


@FAST
@given(xu=hst.points_and_tangents(ToyLorentz(0.5), n=3, dim=2))
def test_hyperboloid_points_and_tangents(xu: tuple[torch.Tensor, torch.Tensor]) -> None:
    x, u = xu
    assert x.shape == (3, 3)  # (n, D + 1), time first
    torch.testing.assert_close(minkowski(x, x), torch.full((3,), -2.0, dtype=torch.float64))
    assert bool((x[:, 0] > 0).all())
    u = u / u.abs().amax(dim=-1, keepdim=True).clamp_min(1e-300)  # norms of 1e-200 underflow
    scale = torch.linalg.vector_norm(x, dim=-1) * torch.linalg.vector_norm(u, dim=-1)
    assert bool((minkowski(x, u).abs() <= 1e-12 * scale).all())


@FAST
@given(shape=hst.batch_shapes(), data=st.data())
def test_point_sets_and_shapes(shape: tuple[int, ...], data: st.DataObject) -> None:
    x = data.draw(hst.point_sets(hypergeo.Euclidean(), shape=shape, dim=2))
    assert x.shape == (*shape, 2) and 1 <= shape[-1] <= 8


@FAST
@given(batch_sizes=hst.ragged_batches(min_nodes=0, max_graphs=5))
def test_ragged_batches(batch_sizes: tuple[torch.Tensor, list[int]]) -> None:
    batch, sizes = batch_sizes
    assert batch.dtype == torch.int64 and batch.numel() == sum(sizes)
    assert torch.bincount(batch, minlength=len(sizes)).tolist() == sizes


@FAST
@given(c=hst.curvatures(1e-3, 10.0), dtype=hst.dtypes())
def test_curvatures_and_dtypes(c: float, dtype: torch.dtype) -> None:
    assert 1e-3 * (1 - 1e-12) <= c <= 10.0 * (1 + 1e-12)
    assert dtype in (torch.float64, torch.float32)


def test_kit_imports_without_hypothesis(monkeypatch: pytest.MonkeyPatch) -> None:
    """hypothesis is optional: the checkers import and run; strategies raise a clear error."""
    saved = {k: v for k, v in sys.modules.items() if k.startswith("hypergeo.testing")}
    try:
        for name in saved:
            monkeypatch.delitem(sys.modules, name)
        monkeypatch.setitem(sys.modules, "hypothesis", None)
        kit = importlib.import_module("hypergeo.testing")
        assert kit.check_manifold(hypergeo.Euclidean(), dims=(2,), examples=4).passed
        with pytest.raises(ImportError, match=r"needs hypothesis.*pip install hypothesis"):
            importlib.import_module("hypergeo.testing.strategies")
        with pytest.raises(ImportError, match="needs hypothesis"):
            kit.check_manifold(hypergeo.Euclidean(), engine="hypothesis", examples=4)
    finally:
        for name in [k for k in sys.modules if k.startswith("hypergeo.testing")]:
            del sys.modules[name]
        sys.modules.update(saved)
