"""``python -m examples.dhanet convert-checkpoint OLD.pt [--out NEW.pt]``: one-off
conversion of a checkpoint written by the example's first release (format version 1, whose
numpy RNG state ``torch.load(weights_only=True)`` refuses) into the current format. The old
file is read with only numpy's array-reconstruction globals allowed, so nothing in it runs;
without ``--out`` it is replaced in place and kept as ``OLD.pt.v1``."""

from __future__ import annotations

import argparse
from pathlib import Path

from .models.checkpoint import convert_checkpoint


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of the ``convert-checkpoint`` command."""
    parser.add_argument("checkpoint", help="a version-1 last.pt / best.pt")
    parser.add_argument("--out", default=None, help="where to write (default: in place)")


def run(args: argparse.Namespace) -> Path:
    """Entry point of ``python -m examples.dhanet convert-checkpoint``."""
    path = convert_checkpoint(args.checkpoint, args.out)
    print(f"converted checkpoint written to {path}")
    return path
