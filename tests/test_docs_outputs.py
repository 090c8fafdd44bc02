"""Numbers in the docs come from the current code: every marked output block is re-run.

A block in ``README.md`` or ``docs/*.md`` written as

    <!-- output: python examples/quickstart.py -->
    ```text
    ...the exact lines the command prints...
    ```

is checked by running the command from the repository root and comparing its standard
output line for line. Commands too slow for CI are marked ``<!-- output (not run in CI:
reason): command -->`` and are listed, never silently skipped.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MARK = re.compile(
    r"<!-- output(?: \(not run in CI: (?P<why>[^)]*)\))?: (?P<cmd>.+?) -->\n"
    r"```\w*\n(?P<body>.*?)```",
    re.S,
)


def _blocks() -> list[tuple[str, str, str | None, str]]:
    found = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for m in MARK.finditer(path.read_text(encoding="utf-8")):
            found.append((path.name, m["cmd"].strip(), m["why"], m["body"]))
    return found


BLOCKS = _blocks()


def test_blocks_are_found() -> None:
    assert any(name == "layers.md" for name, *_ in BLOCKS), "the quickstart block is missing"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("doc", "cmd", "body"),
    [(d, c, b) for d, c, why, b in BLOCKS if why is None],
    ids=[f"{d}:{c}" for d, c, why, _ in BLOCKS if why is None],
)
def test_documented_output_is_what_the_command_prints(doc: str, cmd: str, body: str) -> None:
    argv = shlex.split(cmd)
    assert argv[0] == "python", f"{doc}: only python commands are checked, got {cmd!r}"
    out = subprocess.run(
        [sys.executable, *argv[1:]], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.splitlines() == body.rstrip("\n").splitlines(), (
        f"{doc} documents a different output of `{cmd}`: update the block to\n{out.stdout}"
    )
