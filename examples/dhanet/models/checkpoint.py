"""DHANet checkpoints: atomic writes, validated reads, rebuilding the model they describe."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from .dhanet import DHANet, DHANetConfig

FORMAT = "dhanet-checkpoint"
VERSION = 1
REQUIRED = ("format", "version", "model_config", "model")


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Write ``state`` (plus format tags) to ``path`` atomically: a temporary file in the same
    folder, flushed and fsynced, then ``os.replace``; a crash leaves the old file intact."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": FORMAT, "version": VERSION, **state}
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read and validate a checkpoint written by :func:`save_checkpoint`.

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: the file is truncated/corrupt, not a DHANet checkpoint, or lacks one of
            the required entries; the message names the file and what is wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint: no file at {path}")
    try:
        state = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:
        raise ValueError(
            f"checkpoint: {path} is corrupt or truncated and cannot be read "
            f"({type(exc).__name__}: {exc}); delete it or resume from another checkpoint"
        ) from exc
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ValueError(f"checkpoint: {path} is not a DHANet checkpoint (format tag missing)")
    missing = [k for k in REQUIRED if k not in state]
    if missing:
        raise ValueError(f"checkpoint: {path} lacks the entries {missing}")
    if state["version"] > VERSION:
        raise ValueError(
            f"checkpoint: {path} has version {state['version']}, this code reads <= {VERSION}"
        )
    return state


def model_from_checkpoint(
    path: str | Path, device: str | torch.device = "cpu"
) -> tuple[DHANet, dict[str, Any]]:
    """Rebuild the :class:`DHANet` a checkpoint describes, load its weights, eval mode."""
    state = load_checkpoint(path, map_location="cpu")
    model = DHANet(DHANetConfig(**state["model_config"]))
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as exc:
        raise ValueError(f"checkpoint: weights in {path} do not fit the model: {exc}") from exc
    return model.to(device).eval(), state
