"""Shared fixture of the layer tests: the manifolds every layer is run on."""

from __future__ import annotations

import pytest
from layer_helpers import make_manifold

import hypergeo


@pytest.fixture(params=["ball", "learnable", "flat"])
def manifold(request: pytest.FixtureRequest) -> hypergeo.Manifold:
    return make_manifold(request.param)
