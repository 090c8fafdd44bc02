"""obman_train's released model (Hasson et al. 2019) into this example's baseline, by name.

The paper initialises its baseline from Hasson et al.'s released ObMan model
(``release_models/obman/checkpoint.pth.tar`` of github.com/hassony2/obman_train, a dict with
``state_dict`` saved from ``torch.nn.DataParallel(HandNet(...))``). Its module tree
(``mano_train/networks/handnet.py`` and the branches it builds) maps onto :class:`DHANet`:

=================================================  ==========================================
obman_train (``module.`` prefix stripped)          here
=================================================  ==========================================
``base_net.*`` (torchvision ResNet-18 names)       ``hand_encoder.backbone.*``
``atlas_base_net.*`` (``atlas_separate_encoder``)  ``obj_encoder.backbone.*`` (without it:
                                                   a copy of ``base_net``, the shared encoder)
``mano_branch.base_layer.{i}`` (Linear layers)     ``hand_head.mlp.{0, 2}`` in order
``mano_branch.pose_reg``                           ``hand_head.pose`` (3 + 30 PCA)
``mano_branch.shape_reg.0``                        ``hand_head.betas`` (absent: zeros, the
                                                   mean shape, as ``mano_use_shape=False``)
``atlas_branch.decoder.{conv1..4, bn1..3}``        ``atlas.*`` (needs ``atlas_tanh=False``:
                                                   obman_train's decoder has no tanh)
``atlas_branch.decode_trans.{0, 2}``               ``trans_head.fc{1, 2}``, the last layer
                                                   divided by 200 (here the head's output is
                                                   scaled by AtlasNet's 200 mm, there not)
``atlas_branch.decode_scale.{0, 2}``               ``scale_head.fc{1, 2}``
``mano_branch.mano_layer_{right,left}.th_*``       not loaded: the MANO model itself (give
                                                   the official pickle with ``--mano``);
                                                   compared with the model's hand layer
=================================================  ==========================================

With these, the baseline computes obman_train's hand parameters and object mesh
``scale * decoder + translation`` for the same input (tested on a state dict built with
obman_train's names and shapes). Its refiners and image projections keep their
initialisation (the refiners start as the identity). obman_train trains on left hands
(``--sides left``: right hands mirrored), this example on right ones (left mirrored), so the
loaded weights see mirrored hands until fine-tuned: an initialisation, as in the paper.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ..files import DataFileError
from .checkpoint import read_weights_only
from .dhanet import DHANet

__all__ = [
    "OBMAN_TRAIN_OUT_FACTOR",
    "is_obman_train_checkpoint",
    "load_obman_train",
    "map_obman_train_state_dict",
    "read_obman_train",
]

#: AtlasNet's output factor in obman_train (``atlas_out_factor=200``), which this example
#: also applies to the translation head's output
OBMAN_TRAIN_OUT_FACTOR = 200.0
_IGNORED = (r"^mano_branch\.mano_layer_(right|left)\.", r"^absolute_branch\.")


def _scalar_globals() -> list[Any]:
    """numpy scalars (``best_score`` may be one) for ``torch.load``'s allow-list."""
    try:
        from numpy._core import multiarray
    except ImportError:  # numpy < 2
        from numpy.core import multiarray  # type: ignore[no-redef]
    allowed: list[Any] = [np.dtype]
    for name in ("numpy.core.multiarray.scalar", "numpy._core.multiarray.scalar"):
        allowed.append((multiarray.scalar, name))
    allowed += [type(np.dtype(t)) for t in (np.float64, np.float32, np.int64)]
    return allowed


def _state_dict_of(obj: Any) -> dict[str, Tensor] | None:
    if isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
        obj = obj["state_dict"]
    if isinstance(obj, dict) and obj and all(isinstance(v, Tensor) for v in obj.values()):
        keys = [k.removeprefix("module.") for k in obj]
        if any(k.startswith(("base_net.", "mano_branch.", "atlas_branch.")) for k in keys):
            return {k.removeprefix("module."): v for k, v in obj.items()}
    return None


def read_obman_train(path: str | Path) -> dict[str, Tensor]:
    """The ``state_dict`` of an obman_train checkpoint (``module.`` stripped), read with
    ``torch.load(weights_only=True)`` (numpy scalars allowed, for its ``best_score``)."""
    path = Path(path)
    with torch.serialization.safe_globals(_scalar_globals()):
        obj = read_weights_only(path, kind="obman_train checkpoint")
    sd = _state_dict_of(obj)
    if sd is None:
        raise DataFileError(
            path,
            "not an obman_train checkpoint (expected a 'state_dict' with base_net.*, "
            "mano_branch.*, atlas_branch.* keys)",
            kind="obman_train checkpoint",
        )
    return sd


def is_obman_train_checkpoint(path: str | Path) -> bool:
    """Whether ``path`` reads as an obman_train checkpoint (False for a DHANet one)."""
    try:
        read_obman_train(path)
    except DataFileError:
        return False
    return True


def _linear_indices(seq: nn.Sequential) -> list[int]:
    return [i for i, m in enumerate(seq) if isinstance(m, nn.Linear)]


def map_obman_train_state_dict(
    sd: dict[str, Tensor], model: DHANet
) -> tuple[dict[str, Tensor], list[str]]:
    """obman_train's names -> this model's (see the module docstring); returns the mapped
    state dict and notes (what was derived, skipped or differs).

    Raises:
        ValueError: a key this mapping does not know (listed), a missing required key, or a
            tensor whose shape differs from the model's (listed with both shapes).
    """
    sd = {k.removeprefix("module."): v for k, v in sd.items()}
    out: dict[str, Tensor] = {}
    notes: list[str] = []
    unknown: list[str] = []
    base_layers = sorted(
        {int(m.group(1)) for k in sd if (m := re.match(r"^mano_branch\.base_layer\.(\d+)\.", k))}
    )
    ours = _linear_indices(model.hand_head.mlp)
    if len(base_layers) != len(ours):
        sizes = [int(sd[f"mano_branch.base_layer.{i}.weight"].shape[0]) for i in base_layers]
        raise ValueError(
            f"state_dict: mano_branch.base_layer has {len(base_layers)} linear layers "
            f"(hidden sizes {sizes}), the hand head {len(ours)}; build the model with "
            f"hand_hidden={tuple(sizes)} (--hand-hidden {','.join(map(str, sizes))})"
        )
    layer_map = dict(zip(base_layers, ours, strict=True))
    shared_encoder = not any(k.startswith("atlas_base_net.") for k in sd)
    for key, value in sd.items():
        if any(re.match(p, key) for p in _IGNORED):
            continue
        if key.startswith("base_net."):
            rest = key.removeprefix("base_net.")
            out[f"hand_encoder.backbone.{rest}"] = value
            if shared_encoder:
                out[f"obj_encoder.backbone.{rest}"] = value.clone()
        elif key.startswith("atlas_base_net."):
            out["obj_encoder.backbone." + key.removeprefix("atlas_base_net.")] = value
        elif m := re.match(r"^mano_branch\.base_layer\.(\d+)\.(weight|bias)$", key):
            out[f"hand_head.mlp.{layer_map[int(m.group(1))]}.{m.group(2)}"] = value
        elif m := re.match(r"^mano_branch\.pose_reg\.(weight|bias)$", key):
            out[f"hand_head.pose.{m.group(1)}"] = value
        elif m := re.match(r"^mano_branch\.shape_reg\.0\.(weight|bias)$", key):
            out[f"hand_head.betas.{m.group(1)}"] = value
        elif m := re.match(r"^atlas_branch\.decoder\.((conv[1-4]|bn[1-3])\..+)$", key):
            out[f"atlas.{m.group(1)}"] = value
        elif m := re.match(r"^atlas_branch\.decode_(trans|scale)\.([02])\.(weight|bias)$", key):
            head = "trans_head" if m.group(1) == "trans" else "scale_head"
            fc = "fc1" if m.group(2) == "0" else "fc2"
            if head == "trans_head" and fc == "fc2":
                value = value / OBMAN_TRAIN_OUT_FACTOR
            out[f"{head}.{fc}.{m.group(3)}"] = value
        else:
            unknown.append(key)
    if unknown:
        raise ValueError(
            f"state_dict: keys this mapping does not know (e.g. adapt_skeleton, residual "
            f"AtlasNet): {unknown[:8]}{' ...' if len(unknown) > 8 else ''}"
        )
    if shared_encoder:
        notes.append("no atlas_base_net: the object encoder is a copy of the shared base_net")
    if "hand_head.betas.weight" not in out:
        out["hand_head.betas.weight"] = torch.zeros_like(model.hand_head.betas.weight)
        out["hand_head.betas.bias"] = torch.zeros_like(model.hand_head.betas.bias)
        notes.append("no mano_branch.shape_reg (mano_use_shape off): betas are 0, mean shape")
    own = model.state_dict()
    required = [
        k
        for k in own
        if k.startswith(
            (
                "hand_encoder.backbone.",
                "obj_encoder.backbone.",
                "hand_head.",
                "atlas.",
                "trans_head.",
                "scale_head.",
            )
        )
        and not k.endswith("num_batches_tracked")
    ]
    missing = [k for k in required if k not in out]
    if missing:
        raise ValueError(f"state_dict: lacks the weights of {missing[:8]} ({len(missing)} keys)")
    bad = [
        f"{k}: file {tuple(v.shape)} vs model {tuple(own[k].shape)}"
        for k, v in out.items()
        if k in own and own[k].shape != v.shape
    ]
    if bad:
        raise ValueError(f"state_dict: shapes differ from the model's: {bad[:6]}")
    notes += _compare_mano(sd, model)
    return out, notes


def _compare_mano(sd: dict[str, Tensor], model: DHANet) -> list[str]:
    """A note when the checkpoint's right MANO layer differs from the model's hand layer
    (its pose coefficients then mean other poses)."""
    pairs = {
        "mano_branch.mano_layer_right.th_v_template": model.hand_layer.v_template,
        "mano_branch.mano_layer_right.th_selected_comps": model.hand_layer.hands_components,
    }
    for key, ours in pairs.items():
        if key not in sd:
            continue
        theirs = sd[key].reshape(-1, *ours.shape[1:]) if ours.dim() > 1 else sd[key]
        if theirs.shape != ours.shape or not torch.allclose(
            theirs.to(ours), ours, rtol=0, atol=1e-5
        ):
            return [
                f"{key} differs from the model's hand layer: the file's MANO pose space is "
                "not this hand's (pass the official MANO_RIGHT.pkl with --mano)"
            ]
    return []


def load_obman_train(model: DHANet, path: str | Path) -> list[str]:
    """Load obman_train's checkpoint at ``path`` into ``model`` (the baseline or any variant:
    the refiners keep their identity initialisation); print and return the notes.

    Raises:
        ValueError: ``model`` has ``atlas_tanh=True`` (obman_train's decoder is linear:
            build it with ``atlas_tanh=False`` / ``--atlas-linear``), or the state dict does
            not map (see :func:`map_obman_train_state_dict`).
        DataFileError: the file is missing, unreadable or not an obman_train checkpoint.
    """
    if model.cfg.atlas_tanh:
        raise ValueError(
            "init_from: obman_train's AtlasNet decoder has no tanh; build the model with "
            "atlas_tanh=False (--atlas-linear) to load its weights"
        )
    sd = read_obman_train(path)
    try:
        mapped, notes = map_obman_train_state_dict(sd, model)
    except ValueError as exc:
        raise ValueError(f"init_from: {path}: {exc}") from exc
    model.load_state_dict(mapped, strict=False)
    notes = [f"loaded {len(mapped)} tensors from obman_train's {path}", *notes]
    for note in notes:
        print(f"[init] {note}", flush=True)
    return notes
