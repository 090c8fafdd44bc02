"""``benchmarks/device_check.py`` (the accelerator check) runs on the CPU at tiny size."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location(
        "device_check", ROOT / "benchmarks" / "device_check.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_device_check_passes_on_the_cpu_at_tiny_size(capsys: pytest.CaptureFixture[str]) -> None:
    assert _module().main(["--size", "tiny", "--device", "cpu"]) == 0
    out = capsys.readouterr().out
    assert "| kNN exact, boundary points | ok |" in out
    assert "FAIL" not in out
    for row in ("knn_indices", "DHGC(8, 8) fwd+bwd", "IHGC(8, 8) fwd+bwd", "DHANet step"):
        assert f"| {row}" in out


def test_device_check_fails_loudly(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    mod = _module()
    monkeypatch.setattr(mod, "check_knn", lambda device, s: [("kNN exact, forced", False, "x")])
    assert mod.main(["--size", "tiny", "--device", "cpu", "--no-bench"]) == 1
    assert "| kNN exact, forced | FAIL |" in capsys.readouterr().out
