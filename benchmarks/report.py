"""Printing a benchmark module's summary table at its end (outside pytest's capture)."""

from __future__ import annotations

from collections.abc import Iterable

import pytest


def write_lines(config: pytest.Config, lines: Iterable[str]) -> None:
    """Write ``lines`` to the terminal, also from a fixture's teardown (captured otherwise)."""
    tr = config.pluginmanager.get_plugin("terminalreporter")
    capman = config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled():
        for line in lines:
            tr.write_line(line)
