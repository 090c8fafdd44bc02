"""Batching of sample dicts whose object meshes differ in size."""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["collate"]

_PADDED = {"obj_verts3d": "obj_verts_mask", "obj_faces": "obj_faces_mask"}


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack a list of sample dicts into a batch.

    Fixed-size tensors are stacked to ``(B, ...)``; ``obj_verts3d (V_i, 3)`` and
    ``obj_faces (F_i, 3)`` are zero-padded to ``(B, V_max, 3)`` / ``(B, F_max, 3)`` with boolean
    masks ``obj_verts_mask (B, V_max)`` and ``obj_faces_mask (B, F_max)`` (padded faces are
    ``(0, 0, 0)``, degenerate, so they add nothing to area- or volume-based metrics); strings
    become lists and booleans ``(B,)`` bool tensors.
    """
    if not samples:
        raise ValueError("samples: expected a non-empty list of sample dicts, got []")
    keys = samples[0].keys()
    for i, s in enumerate(samples):
        if s.keys() != keys:
            raise ValueError(f"samples[{i}]: expected keys {sorted(keys)}, got {sorted(s.keys())}")
    batch: dict[str, Any] = {}
    for key in keys:
        values = [s[key] for s in samples]
        if key in _PADDED:
            n_max = max(v.shape[0] for v in values)
            out = values[0].new_zeros((len(values), n_max, *values[0].shape[1:]))
            mask = torch.zeros(len(values), n_max, dtype=torch.bool)
            for i, v in enumerate(values):
                out[i, : v.shape[0]] = v
                mask[i, : v.shape[0]] = True
            batch[key] = out
            batch[_PADDED[key]] = mask
        elif isinstance(values[0], torch.Tensor):
            batch[key] = torch.stack(values)
        elif isinstance(values[0], bool):
            batch[key] = torch.tensor(values, dtype=torch.bool)
        else:
            batch[key] = list(values)
    return batch
