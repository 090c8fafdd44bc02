"""The doctests of :mod:`hypergeo.graph` run as written (api.md's examples: tests/test_docs.py)."""

from __future__ import annotations

import doctest
import importlib

import pytest
import torch


@pytest.mark.parametrize("name", ["knn", "gather", "edge_index"])
def test_doctests(name: str) -> None:
    torch.manual_seed(0)
    module = importlib.import_module(f"hypergeo.graph.{name}")
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
