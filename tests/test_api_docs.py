"""Every ```python block of docs/api.md runs as written (examples a user will copy)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

API = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def examples() -> list[str]:
    """The ```python blocks of api.md, in order."""
    return re.findall(r"```python\n(.*?)```", API.read_text(encoding="utf-8"), flags=re.S)


def test_api_md_has_examples_for_every_module() -> None:
    text = API.read_text(encoding="utf-8")
    for module in ("hypergeo.manifolds", "hypergeo.nn", "hypergeo.optim", "hypergeo.graph"):
        assert f"## `{module}`" in text, module


@pytest.mark.parametrize("code", examples(), ids=lambda c: c.strip().splitlines()[-1][:40])
def test_api_example_runs(code: str) -> None:
    torch.manual_seed(0)
    exec(compile(code, str(API), "exec"), {})
