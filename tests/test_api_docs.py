"""Every ```python block of docs/api.md and docs/pyg.md runs as written (what users copy)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

DOCS = Path(__file__).resolve().parents[1] / "docs"
API = DOCS / "api.md"
PAGES = (API, DOCS / "pyg.md")


def examples() -> list[str]:
    """The ```python blocks of the pages, in order."""
    return [
        code
        for page in PAGES
        for code in re.findall(r"```python\n(.*?)```", page.read_text(encoding="utf-8"), re.S)
    ]


def test_api_md_has_examples_for_every_module() -> None:
    text = API.read_text(encoding="utf-8")
    for module in ("hypergeo.manifolds", "hypergeo.nn", "hypergeo.optim", "hypergeo.graph"):
        assert f"## `{module}`" in text, module


@pytest.mark.parametrize("code", examples(), ids=lambda c: c.strip().splitlines()[-1][:40])
def test_api_example_runs(code: str) -> None:
    torch.manual_seed(0)
    exec(compile(code, str(API), "exec"), {})
