"""README's Quick start stays true: the commands CI and newcomers run exist and match."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines()


def test_readme_has_install_and_test_commands() -> None:
    lines = _lines(ROOT / "README.md")
    quick = lines.index("## Quick start")
    install = [ln for ln in lines[quick:] if ln.startswith("python -m pip install")]
    tests = [ln for ln in lines[quick:] if ln.startswith("python -m pytest")]
    assert install and tests, "README Quick start must show the install and the test command"
    assert lines.index(install[0]) < lines.index(tests[0])
    # The main-job command names a script or a module that exists.
    tokens = install[0].split()
    for i, token in enumerate(tokens):
        if token.endswith(".py"):
            assert (ROOT / token).is_file(), token
        if token == "-m" and tokens[i - 1] == "python" and tokens[i + 1].startswith("examples"):
            module = ROOT.joinpath(*tokens[i + 1].split("."))
            assert (module / "__main__.py").is_file(), tokens[i + 1]


def test_ci_runs_the_readme_test_command() -> None:
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert 'grep -m1 "^python -m pytest" README.md' in ci
    assert "torch==2.13.0" in ci
    assert "ruff check ." in ci
