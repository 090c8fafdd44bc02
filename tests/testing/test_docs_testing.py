"""docs/testing.md: every ```python block runs, in order, and prints what the page shows.

A ```text block right after a ```python block is that block's output: each of its lines
must be a line of what the block printed (the page may leave lines out, never change one).
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest
import torch

PAGE = Path(__file__).resolve().parents[2] / "docs" / "testing.md"


def blocks() -> list[tuple[str, str]]:
    """``(language, code)`` of every fenced block, in order."""
    return re.findall(r"```(\w+)\n(.*?)```", PAGE.read_text(encoding="utf-8"), flags=re.S)


def test_testing_md_examples_run_and_print_what_the_page_shows() -> None:
    found = blocks()
    python = [i for i, (lang, _) in enumerate(found) if lang == "python"]
    assert len(python) >= 5, "docs/testing.md lost its examples"
    checked = 0
    for i in python:
        torch.manual_seed(0)
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(found[i][1], f"{PAGE}:block{i}", "exec"), {"__name__": f"block{i}"})
        if i + 1 < len(found) and found[i + 1][0] == "text":
            printed = out.getvalue().splitlines()
            for line in found[i + 1][1].splitlines():
                if line.strip():
                    assert line in printed, f"block {i}: {line!r} not in\n{out.getvalue()}"
            checked += 1
    assert checked >= 3


def test_testing_md_is_in_the_docs_toctree() -> None:
    contents = (PAGE.parent / "contents.md").read_text(encoding="utf-8")
    assert "\ntesting\n" in contents


@pytest.mark.parametrize("name", ["check_manifold", "check_layer", "register_model"])
def test_testing_md_covers(name: str) -> None:
    assert name in PAGE.read_text(encoding="utf-8")
