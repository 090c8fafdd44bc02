"""Smoke test of the built wheel, run by .ci/run inside a fresh virtual environment.

Usage: ``VENV/bin/python -I .ci/wheel_smoke.py README.md SOURCE_ROOT`` from a folder outside
the source tree (``-I``: no current folder, PYTHONPATH or user site on ``sys.path``). Checks
that ``hypergeo`` comes from the environment, not the source tree; that the version, the
LICENSE and ``py.typed`` shipped; runs the README's library snippet (its first ```python
block); and that ``hypergeo.testing`` works without hypothesis, whose strategies then fail
with the documented ImportError.
"""

from __future__ import annotations

import importlib.metadata as md
import re
import sys
from pathlib import Path


def main(readme: Path, source_root: Path) -> None:
    import hypergeo

    where = Path(hypergeo.__file__).resolve()
    root = source_root.resolve()
    assert root not in where.parents, f"hypergeo imported from the source tree: {where}"
    assert Path(sys.prefix).resolve() in where.parents, f"not from this environment: {where}"
    assert not any(p and Path(p).resolve() == root for p in sys.path), "source root on sys.path"
    assert md.version("hypergeo") == hypergeo.__version__, (md.version("hypergeo"),)
    assert (where.parent / "py.typed").is_file(), "py.typed missing from the wheel"
    files = [str(f) for f in md.files("hypergeo") or []]
    assert any(f.endswith("LICENSE") for f in files), "LICENSE missing from the wheel"

    text = readme.read_text(encoding="utf-8")
    snippet = re.search(r"```python\n(.*?)```", text, flags=re.S)
    assert snippet, "README.md has no ```python library snippet"
    namespace: dict[str, object] = {"__name__": "readme_snippet"}
    exec(compile(snippet.group(1), "README.md", "exec"), namespace)

    from hypergeo.testing import check_manifold

    assert check_manifold(hypergeo.PoincareBall(0.5), dims=(2,), examples=8).passed
    try:
        import hypothesis  # noqa: F401
    except ImportError:
        try:
            import hypergeo.testing.strategies
        except ImportError as exc:
            assert "needs hypothesis" in str(exc), exc
        else:
            raise AssertionError("hypergeo.testing.strategies imported without hypothesis")
    names = sorted(k for k in namespace if not k.startswith("__"))
    print(
        f"wheel smoke test: hypergeo {hypergeo.__version__} from {where.parent}; README "
        f"snippet ran (defined {', '.join(names)}); hypergeo.testing ran without hypothesis"
    )


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
