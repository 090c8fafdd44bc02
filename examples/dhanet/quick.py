"""``python -m examples.dhanet quick``: the one-command run on a small synthetic set.

Generates the synthetic set if absent (``generate-data``; 400 frames whose wrist rotations
are bounded by :data:`MAX_WRIST_ANGLE` degrees, an easier distribution than the uniform
rotations ``generate-data`` writes by default), trains the baseline and DHANet
(``dhgc-ihgc-h``) briefly with the same data, seed, steps and a CPU-sized encoder, evaluates
both on the test split and prints the paper-layout table, the hand error of the mean-hand
predictor (the level a model that learns nothing about the hand reaches) and where the
pictures are. With the defaults it takes about 5 minutes on an idle 2-core CPU (under 10 on
a busy one); the numbers are a smoke test of the pipeline, not a reproduction of the paper
(see ``docs/dhanet.md``).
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
from torch.utils.data import Dataset

from .evaluate import evaluate_model, format_table, write_report
from .icosphere import icosphere
from .metrics import chamfer_distance, mean_joint_error
from .models import VARIANT_LABELS, DHANetConfig
from .models.checkpoint import model_from_checkpoint
from .train import TrainConfig, build_dataset, fit, schedule

#: wrist-rotation bound (degrees) of the quick set: an easier distribution than the default
#: uniform rotations of ``generate-data``, so that a few minutes of CPU training can learn
MAX_WRIST_ANGLE = 45.0


def count_frames(root: Path) -> int:
    """Number of generated frames (meta files) over the three splits under ``root``."""
    return sum(len(list((root / s / "meta").glob("*.pkl"))) for s in ("train", "val", "test"))


def stored_wrist_angle(root: Path) -> float | None:
    """The wrist-rotation bound (degrees) the set under ``root`` was generated with (180 for
    sets written before the bound existed), or None when ``root`` holds no frame yet."""
    from .data.io import load_pickle

    for split in ("train", "val", "test"):
        metas = sorted((root / split / "meta").glob("*.pkl"))
        if metas:
            return float(load_pickle(metas[0], 0).get("max_wrist_angle_deg", 180.0))
    return None


def ensure_synthetic(
    root: Path, num: int, seed: int, image_size: int = 256, max_wrist_angle: float = 180.0
) -> None:
    """Run ``generate-data`` (``image_size`` px, wrist rotations of at most
    ``max_wrist_angle`` degrees, one worker per core) unless ``root`` already holds ``num``
    frames; the generator itself skips frames already written. A set generated with another
    wrist bound is an error (mixing distributions would go unnoticed)."""
    stored = stored_wrist_angle(root)
    if stored is not None and stored != float(max_wrist_angle):
        raise ValueError(
            f"max_wrist_angle: {root} holds frames generated with a {stored:g} degree wrist "
            f"bound, not {max_wrist_angle:g}; choose another --data folder"
        )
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
        "--max-wrist-angle",
        str(max_wrist_angle),
    ]
    print("generating:", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def mean_hand_error(train_set: Dataset, test_set: Dataset) -> float:
    """Hand error (mm) of the constant predictor: the mean root-relative training hand
    ``mean_i J_i (21, 3)`` predicted for every test frame, scored by
    :func:`~examples.dhanet.metrics.mean_joint_error`. A model that learns nothing about the
    hand from the image scores about this."""
    if len(train_set) == 0 or len(test_set) == 0:
        raise ValueError(
            f"train_set, test_set: expected non-empty splits, got {len(train_set)} and "
            f"{len(test_set)} frames"
        )
    mean = torch.stack([train_set[i]["hand_joints3d"] for i in range(len(train_set))]).mean(0)
    gt = torch.stack([test_set[i]["hand_joints3d"] for i in range(len(test_set))])
    return float(mean_joint_error(mean.expand_as(gt), gt).mean())


def mean_object_error(train_set: Dataset, test_set: Dataset) -> float:
    """Object error (mm^2) of a constant predictor: the 642-vertex icosphere of radius
    ``mean_i rms_j |p_ij - c_i|`` centred at ``mean_i c_i`` (``c_i`` the centroid of the
    600 surface points ``p_i`` of training frame i, root-relative mm) predicted for every
    test frame, scored by :func:`~examples.dhanet.metrics.chamfer_distance`."""
    if len(train_set) == 0 or len(test_set) == 0:
        raise ValueError(
            f"train_set, test_set: expected non-empty splits, got {len(train_set)} and "
            f"{len(test_set)} frames"
        )
    pts = torch.stack([train_set[i]["obj_points3d"] for i in range(len(train_set))])
    cent = pts.mean(1, keepdim=True)
    radius = (pts - cent).square().sum(-1).mean(1).sqrt().mean()
    verts = torch.as_tensor(icosphere(3)[0], dtype=pts.dtype) * radius + cent.mean(0)
    gt = torch.stack([test_set[i]["obj_points3d"] for i in range(len(test_set))])
    return float(chamfer_distance(verts.expand(len(gt), -1, -1), gt).mean())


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
    parser.add_argument(
        "--data",
        default=None,
        help="synthetic set folder (default data/synthetic_quick_wrist<max-wrist-angle>)",
    )
    parser.add_argument("--out", default="runs/quick", help="runs, tables and pictures")
    parser.add_argument("--num", type=int, default=400, help="frames to generate (all splits)")
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--width", type=int, default=16, help="ResNet width (64 = paper)")
    parser.add_argument("--image-size", type=int, default=128, help="network input (256 = paper)")
    parser.add_argument("--k", type=int, default=8)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument(
        "--lr", type=float, default=1e-3, help="higher than the paper's 1e-4 for the short run"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--max-wrist-angle",
        type=float,
        default=MAX_WRIST_ANGLE,
        help="wrist rotations of the generated set, degrees from rest (180 = uniform on SO(3) "
        "as generate-data's default; the quick set is an easier distribution)",
    )
    parser.add_argument("--variants", default="baseline,dhgc-ihgc-h")
    parser.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> str:
    """Entry point of ``python -m examples.dhanet quick``."""
    t0 = time.perf_counter()
    torch.set_num_threads(max(1, torch.get_num_threads()))
    data = Path(args.data or f"data/synthetic_quick_wrist{args.max_wrist_angle:g}")
    out = Path(args.out)
    ensure_synthetic(data, args.num, args.seed, args.image_size, args.max_wrist_angle)
    gen_s = time.perf_counter() - t0
    ref_train = build_dataset("synthetic", data, "train")
    ref_test = build_dataset("synthetic", data, "test")
    mean_mm, mean_mm2 = mean_hand_error(ref_train, ref_test), mean_object_error(ref_train, ref_test)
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
        f"{table}\n\nreference (constant predictors that ignore the image): the mean training "
        f"hand gives a hand error of {mean_mm:.1f} mm, a sphere of the mean object size at "
        f"the mean object position an object error of {mean_mm2:.1f} mm^2; a model that "
        f"learns from the image must score below them.\n"
        f"synthetic test split of {data} (wrist rotations up to {args.max_wrist_angle:g} deg); "
        f"width {args.width}, {args.image_size}x{args.image_size} input, {args.epochs} epochs, "
        f"batch {args.batch_size}, lr {args.lr:g}, seed {args.seed}.\n"
        f"generation {gen_s:.0f} s, training "
        + ", ".join(f"{v} {s:.0f} s" for v, s in times.items())
        + f", total {total:.0f} s\n"
    )
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.txt").write_text(text)
    (out / "summary.json").write_text(
        json.dumps(
            {
                "rows": rows,
                "mean_hand_error_mm": mean_mm,
                "mean_object_error_mm2": mean_mm2,
                "seconds": total,
            },
            indent=1,
        )
    )
    print("\n" + text)
    for variant in args.variants.split(","):
        print(
            f"pictures: {out / variant / 'eval' / 'renders'}  "
            f"meshes: {out / variant / 'eval' / 'meshes'}"
        )
    return text
