"""Shared tensors and the ratio table of the benchmarks (hypergeo time / geoopt time).

Timings on a shared machine are noisy: the summary reports ratios of the minimum and of the
median round of each pair, both taken from the same run. ``HYPERGEO_BENCH_THREADS`` (default
1) sets ``torch.set_num_threads`` so that the pair sees the same, uncontended setting.
"""

from __future__ import annotations

import os
from collections import defaultdict

import pytest
import torch

# torch's own default, before the override (bench_contention measures at it)
os.environ.setdefault("HYPERGEO_TORCH_DEFAULT_THREADS", str(torch.get_num_threads()))
torch.set_num_threads(int(os.environ.get("HYPERGEO_BENCH_THREADS", "1")))


def pytest_terminal_summary(
    terminalreporter: pytest.TerminalReporter, config: pytest.Config
) -> None:
    """Print a markdown table: per group, hypergeo's and geoopt's times and their ratio."""
    session = getattr(config, "_benchmarksession", None)
    benches = [b for b in getattr(session, "benchmarks", []) if b.extra_info.get("impl")]
    if not benches:
        return
    groups: dict[str, dict[str, object]] = defaultdict(dict)
    for b in benches:
        groups[b.group][b.extra_info["impl"]] = b.stats
    tr = terminalreporter
    tr.write_sep("=", "hypergeo / geoopt (same run, same tensors; < 1 means hypergeo is faster)")
    tr.write_line("| op | hypergeo min (ms) | geoopt min (ms) | ratio of min | ratio of median |")
    tr.write_line("|---|---:|---:|---:|---:|")
    for group in sorted(groups):
        h, g = groups[group].get("hypergeo"), groups[group].get("geoopt")
        if h is None:
            continue
        if g is None:
            tr.write_line(f"| {group} | {h.min * 1e3:.3f} | (no geoopt op) | | |")
            continue
        tr.write_line(
            f"| {group} | {h.min * 1e3:.3f} | {g.min * 1e3:.3f} | {h.min / g.min:.2f} "
            f"| {h.median / g.median:.2f} |"
        )
