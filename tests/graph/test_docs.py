"""The examples of docs/api.md (graph and pairwise-distance sections) and the doctests of
:mod:`hypergeo.graph` run as written."""

from __future__ import annotations

import doctest
import importlib
import re
from pathlib import Path

import pytest
import torch

API = Path(__file__).resolve().parents[2] / "docs" / "api.md"
SECTIONS = ("## `hypergeo.graph`", "## `hypergeo.poincare`: pairwise distances")


def examples() -> list[str]:
    """The ```python blocks of the sections of api.md that document this package."""
    text = API.read_text(encoding="utf-8")
    parts = re.split(r"(?m)^(?=## )", text)
    mine = [p for p in parts if p.startswith(SECTIONS)]
    assert len(mine) == len(SECTIONS), "an api.md section went missing"
    return [b for p in mine for b in re.findall(r"```python\n(.*?)```", p, flags=re.S)]


@pytest.mark.parametrize("code", examples(), ids=lambda c: c.splitlines()[-1][:40])
def test_api_example_runs(code: str) -> None:
    torch.manual_seed(0)
    exec(compile(code, str(API), "exec"), {})


@pytest.mark.parametrize("name", ["knn", "gather", "edge_index"])
def test_doctests(name: str) -> None:
    torch.manual_seed(0)
    module = importlib.import_module(f"hypergeo.graph.{name}")
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
