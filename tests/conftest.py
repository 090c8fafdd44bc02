"""Suite-wide marks: the test modules whose numbers CPU kernels can move.

``machine_sensitive`` (registered in ``pyproject.toml``) marks the tests that compare
numbers two computations produce through kernels another CPU replaces: shipped files against
fresh builds, documented outputs, the exactness and ties of the kNN searches (matrix-product
bounds through BLAS), float32 error bounds near the boundary and far out (SIMD ``exp`` /
``log``), fused kernels against their reference forms, the two hyperbolic models against
each other. ``.ci/run`` reruns them under other torch / MKL / oneDNN kernels
(``pytest -m machine_sensitive``; see ``docs/portability.md``). Whole modules are listed
here, so that the choice lives in one place; a single test elsewhere carries the mark
itself. A listed module that no longer exists stops the run (a rename must not drop it
silently).
"""

from __future__ import annotations

from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent

#: modules (relative to tests/) whose every test is machine-sensitive
MACHINE_SENSITIVE = (
    "examples/test_hand_layer.py",
    "examples/test_model.py",
    "examples/test_pyg_pointcloud.py",
    "graph/test_batch.py",
    "graph/test_cdist.py",
    "graph/test_knn.py",
    "graph/test_knn_gather.py",
    "graph/test_knn_graph.py",
    "graph/test_knn_lorentz.py",
    "graph/test_select.py",
    "manifolds/test_fused_centroid.py",
    "manifolds/test_fused_chains.py",
    "manifolds/test_fused_midpoint.py",
    "manifolds/test_fused_row_blocks.py",
    "manifolds/test_lorentz_edge.py",
    "manifolds/test_lorentz_far.py",
    "manifolds/test_lorentz_float32.py",
    "manifolds/test_lorentz_properties.py",
    "manifolds/test_midpoint_tiers.py",
    "manifolds/test_poincare_edge.py",
    "manifolds/test_poincare_float32.py",
    "manifolds/test_poincare_properties.py",
    "manifolds/test_sphere_accuracy.py",
    "nn/test_autocast.py",
    "nn/test_fused.py",
    "optim/test_ball_kernel.py",
    "optim/test_lorentz_rows.py",
    "test_api_docs.py",
    "testing/test_docs_testing.py",
)


def pytest_configure(config: pytest.Config) -> None:
    missing = [m for m in MACHINE_SENSITIVE if not (TESTS / m).is_file()]
    if missing:
        raise pytest.UsageError(
            f"tests/conftest.py lists machine-sensitive modules that do not exist: {missing}; "
            "update MACHINE_SENSITIVE"
        )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    listed = {TESTS / m for m in MACHINE_SENSITIVE}
    for item in items:
        if item.path in listed:
            item.add_marker(pytest.mark.machine_sensitive)
