"""``python -m examples.dhanet ablation``: the paper's ablation (Table 4) on the synthetic set.

Five variants (baseline, +DHGC (EU), +DHGC+IHGC (EU), +DHGC (H), +DHGC+IHGC (H)) x several
seeds, each trained and evaluated exactly as ``quick`` does; the mean and the standard
deviation over seeds of each metric go to ``docs/results.md`` (section ``## Ablation``) with
the exact command and the hardware, plus the per-seed values, whatever they say.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .evaluate import COLUMNS, format_table
from .models import VARIANT_LABELS, VARIANTS
from .quick import ensure_synthetic, train_and_evaluate

ORDER = ("baseline", "dhgc-eu", "dhgc-ihgc-eu", "dhgc-h", "dhgc-ihgc-h")


def hardware() -> str:
    """One line describing the machine (CPU count, model name, GPU, torch version)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (
        f"{os.cpu_count()} CPU cores ({cpu}), {gpu}, torch {torch.__version__}, "
        f"Python {platform.python_version()}, {platform.system()}"
    )


def aggregate(per_seed: list[dict[str, dict[str, float]]]) -> dict[str, dict[str, float]]:
    """Mean and sample standard deviation over seeds of each metric's per-seed mean."""
    out = {}
    for key in per_seed[0]:
        v = np.array([s[key]["mean"] for s in per_seed], dtype=float)
        out[key] = {
            "mean": float(v.mean()),
            "std": float(v.std(ddof=1)) if v.size > 1 else math.nan,
            "n": int(v.size),
        }
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of the ``ablation`` command."""
    parser.add_argument("--data", default="data/synthetic_ablation")
    parser.add_argument("--out", default="runs/ablation")
    parser.add_argument("--results", default="docs/results.md", help="Markdown file written")
    parser.add_argument("--num", type=int, default=480)
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--variants", default=",".join(ORDER))
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--width", type=int, default=16)
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--k", type=int, default=8)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Entry point of ``python -m examples.dhanet ablation``."""
    t0 = time.perf_counter()
    data, out = Path(args.data), Path(args.out)
    ensure_synthetic(data, args.num, 0, args.image_size)
    seeds = [int(s) for s in args.seeds.split(",")]
    variants = args.variants.split(",")
    for v in variants:
        if v not in VARIANTS:
            raise ValueError(f"variants: expected names from {sorted(VARIANTS)}, got {v!r}")
    results: dict[str, list[dict[str, Any]]] = {}
    for v in variants:
        for seed in seeds:
            print(f"== {v} seed {seed}", flush=True)
            rep = train_and_evaluate(
                v,
                data,
                out / v / f"seed{seed}",
                seed=seed,
                epochs=args.epochs,
                width=args.width,
                image_size=args.image_size,
                k=args.k,
                batch_size=args.batch_size,
                lr=args.lr,
                progress=not args.no_progress,
                num_render=1,
            )
            results.setdefault(v, []).append(
                {"seed": seed, "summary": rep["summary"], "train_seconds": rep["train_seconds"]}
            )
    rows = [(VARIANT_LABELS[v], aggregate([r["summary"] for r in results[v]])) for v in variants]
    table = format_table(rows, spread=True)
    per_seed_lines = []
    for v in variants:
        for r in results[v]:
            cells = ", ".join(f"{t} {r['summary'][k]['mean']:.1f}" for k, t, _ in COLUMNS)
            per_seed_lines.append(
                f"- {VARIANT_LABELS[v]}, seed {r['seed']}: {cells} "
                f"(trained in {r['train_seconds']:.0f} s)"
            )
    minutes = (time.perf_counter() - t0) / 60
    command = "python -m examples.dhanet ablation " + " ".join(sys.argv[2:])
    text = (
        "# Results\n\n## Ablation (synthetic set)\n\n"
        f"Command: `{command.strip()}`\n\n"
        f"Hardware: {hardware()}. Wall time {minutes:.0f} min.\n\n"
        f"Setting: {args.num} generated frames (train/val/test splits of the generator), "
        f"ResNet width {args.width}, {args.image_size}x{args.image_size} input, k={args.k}, "
        f"{args.epochs} epochs of joint training at lr {args.lr:g}, batch {args.batch_size}, "
        f"seeds {seeds}; cells are mean ± sample std over seeds of the test-split means.\n\n"
        f"{table}\n\nPer seed:\n\n" + "\n".join(per_seed_lines) + "\n"
    )
    path = Path(args.results)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ablation.json").write_text(json.dumps(results, indent=1))
    print(text)
    return results
