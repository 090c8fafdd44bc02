"""Every manifold hypergeo ships passes ``hypergeo.testing.check_manifold``.

The list picks up ``hypergeo.Lorentz`` (the hyperboloid, registered with the kit's
``HyperboloidModel``) as soon as it exists. Curvatures over eight decades, float64 and
float32, fixed and learnable curvature; a few seconds in all.
"""

from __future__ import annotations

import pytest
import torch

import hypergeo
from hypergeo.testing import check_layer, check_manifold, model_for


def shipped() -> list[tuple[str, object]]:
    out: list[tuple[str, object]] = [
        ("ball-c1", hypergeo.PoincareBall(1.0)),
        ("ball-c1e-5", hypergeo.PoincareBall(1e-5)),
        ("ball-c100", hypergeo.PoincareBall(100.0)),
        ("ball-learnable", hypergeo.PoincareBall(0.7, learnable=True)),
        ("euclidean", hypergeo.Euclidean()),
    ]
    lorentz = getattr(hypergeo, "Lorentz", None)
    if lorentz is not None:
        out += [("lorentz-c1", lorentz(1.0)), ("lorentz-c0.01", lorentz(0.01))]
    return out


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32], ids=["f64", "f32"])
@pytest.mark.parametrize("manifold", [m for _, m in shipped()], ids=[n for n, _ in shipped()])
def test_shipped_manifold_passes_the_kit(manifold: object, dtype: torch.dtype) -> None:
    model_for(manifold)  # every shipped manifold has a model registered
    report = check_manifold(manifold.to(dtype), dtype=dtype, dims=(1, 3), examples=32, seed=1)
    assert report.passed, str(report)


def test_learnable_curvature_layer_passes() -> None:
    ball = hypergeo.PoincareBall(0.7, learnable=True)
    layer = hypergeo.nn.DHGC(3, 4, k=4, manifold=ball)
    report = check_layer(layer, ball, examples=1)
    assert report.passed and "raw_c" not in report.unused_parameters
