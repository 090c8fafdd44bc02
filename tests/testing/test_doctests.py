"""The docstring examples of ``hypergeo.testing`` run (they are what the API reference shows)."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "hypergeo.testing",
    "hypergeo.testing.check",
    "hypergeo.testing.layer",
    "hypergeo.testing.models",
    "hypergeo.testing.tolerance",
    "hypergeo.testing.strategies",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    if name != "hypergeo.testing.layer" or result.attempted:
        assert result.attempted > 0, f"{name} lost its examples"
