"""``python -m examples.dhanet quick``: the one-command run on a small synthetic set.

Generates the synthetic set if absent (``generate-data``), trains the baseline and DHANet
(``dhgc-ihgc-h``) briefly with the same data, seed, steps and a CPU-sized encoder, evaluates
both on the test split and prints the paper-layout table and where the pictures are. With the
defaults it takes under 10 minutes on a 2-core CPU; the numbers are a smoke test of the
pipeline, not a reproduction of the paper (see ``docs/dhanet.md``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from .evaluate import evaluate_model, format_table, write_report
from .models import VARIANT_LABELS, DHANetConfig
from .models.checkpoint import model_from_checkpoint
from .train import TrainConfig, build_dataset, fit, schedule


def count_frames(root: Path) -> int:
    """Number of generated frames (meta files) over the three splits under ``root``."""
    return sum(len(list((root / s / "meta").glob("*.pkl"))) for s in ("train", "val", "test"))


def ensure_synthetic(root: Path, num: int, seed: int, image_size: int = 256) -> None:
    """Run ``generate-data`` (``image_size`` px, one worker per core) unless ``root`` already
    holds ``num`` frames; the generator itself skips frames already written."""
    if count_frames(root) >= num:
        print(f"synthetic set: {count_frames(root)} frames already in {root}", flush=True)
        return
    workers = max(1, min(4, os.cpu_count() or 1))
    cmd = [
        sys.executable,
        "-m",
        "examples.dhanet",
        "generate-data",
        "--out",
        str(root),
        "--num",
        str(num),
        "--seed",
        str(seed),
        "--image-size",
        str(image_size),
        "--workers",
        str(workers),
    ]
    print("generating:", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def train_and_evaluate(
    variant: str,
    data: Path,
    out: Path,
    *,
    seed: int,
    epochs: int,
    width: int,
    image_size: int,
    k: int,
    batch_size: int,
    lr: float,
    max_train: int | None = None,
    progress: bool = True,
    num_render: int = 3,
) -> dict[str, Any]:
    """Train ``variant`` jointly for ``epochs`` on ``data``'s train split (validating on val),
    evaluate ``best.pt`` on test and write the report to ``out/eval``; return the report
    plus the training time."""
    cfg = TrainConfig(
        out=str(out),
        model=DHANetConfig(variant=variant, width=width, k=k).as_dict(),
        stages=[asdict(s) for s in schedule("joint", [epochs], lr)],
        batch_size=batch_size,
        image_size=image_size,
        seed=seed,
        progress=progress,
    )
    train_set = build_dataset("synthetic", data, "train", False, max_train, seed)
    val_set = build_dataset("synthetic", data, "val", False, None, seed)
    test_set = build_dataset("synthetic", data, "test", False, None, seed)
    torch.manual_seed(seed)
    t0 = time.perf_counter()
    fit(cfg, train_set, val_set)
    train_s = time.perf_counter() - t0
    model, _ = model_from_checkpoint(out / "best.pt")
    ev = evaluate_model(model, test_set, image_size, batch_size=16, progress=progress)
    report = write_report(
        ev,
        model,
        test_set,
        out / "eval",
        VARIANT_LABELS[variant],
        image_size,
        num_render=num_render,
    )
    report["train_seconds"] = train_s
    return report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of the ``quick`` command (defaults sized for a 2-core CPU, < 10 minutes)."""
    parser.add_argument("--data", default="data/synthetic_quick", help="synthetic set folder")
    parser.add_argument("--out", default="runs/quick", help="runs, tables and pictures")
    parser.add_argument("--num", type=int, default=200, help="frames to generate (all splits)")
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--width", type=int, default=16, help="ResNet width (64 = paper)")
    parser.add_argument("--image-size", type=int, default=128, help="network input (256 = paper)")
    parser.add_argument("--k", type=int, default=8)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument(
        "--lr", type=float, default=1e-3, help="higher than the paper's 1e-4 for the short run"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variants", default="baseline,dhgc-ihgc-h")
    parser.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> str:
    """Entry point of ``python -m examples.dhanet quick``."""
    t0 = time.perf_counter()
    torch.set_num_threads(max(1, torch.get_num_threads()))
    data, out = Path(args.data), Path(args.out)
    ensure_synthetic(data, args.num, args.seed, args.image_size)
    gen_s = time.perf_counter() - t0
    rows, times = [], {}
    for variant in args.variants.split(","):
        print(f"== {variant} ({VARIANT_LABELS[variant]})", flush=True)
        rep = train_and_evaluate(
            variant,
            data,
            out / variant,
            seed=args.seed,
            epochs=args.epochs,
            width=args.width,
            image_size=args.image_size,
            k=args.k,
            batch_size=args.batch_size,
            lr=args.lr,
            progress=not args.no_progress,
        )
        rows.append((VARIANT_LABELS[variant], rep["summary"]))
        times[variant] = rep["train_seconds"]
    table = format_table(rows)
    total = time.perf_counter() - t0
    text = (
        f"{table}\n\nsynthetic test split of {data}; width {args.width}, "
        f"{args.image_size}x{args.image_size} input, {args.epochs} epochs, seed {args.seed}.\n"
        f"generation {gen_s:.0f} s, training "
        + ", ".join(f"{v} {s:.0f} s" for v, s in times.items())
        + f", total {total:.0f} s\n"
    )
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.txt").write_text(text)
    (out / "summary.json").write_text(json.dumps({"rows": rows, "seconds": total}, indent=1))
    print("\n" + text)
    for variant in args.variants.split(","):
        print(
            f"pictures: {out / variant / 'eval' / 'renders'}  "
            f"meshes: {out / variant / 'eval' / 'meshes'}"
        )
    return text
