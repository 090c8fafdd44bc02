"""ResNet-18 with torchvision's parameter names, returning the feature maps DHANet needs.

The module tree (``conv1, bn1, layer1..layer4, fc``; blocks ``conv1, bn1, conv2, bn2,
downsample.0/1``) mirrors ``torchvision.models.resnet18`` exactly, so an ImageNet checkpoint
saved by torchvision (``torch.save(resnet18(weights=...).state_dict(), path)``) loads by name
with :func:`load_pretrained`; torchvision itself is never imported.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import torch
from torch import Tensor, nn


class ResNetFeatures(NamedTuple):
    """Outputs of :class:`ResNet18`.

    ``shallow (B, w, H/4, W/4)`` (layer1), ``deep (B, 8w, H/32, W/32)`` (layer4) and the
    mean-pooled ``global_feat (B, 8w)``; ``w`` = ``width`` (64 for the paper's ResNet-18).
    """

    shallow: Tensor
    deep: Tensor
    global_feat: Tensor


class BasicBlock(nn.Module):
    """ResNet basic block ``relu(bn(conv(relu(bn(conv(x))))) + shortcut(x))``."""

    expansion = 1

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_ch != out_ch:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False), nn.BatchNorm2d(out_ch)
            )

    def forward(self, x: Tensor) -> Tensor:
        """``x: (B, C_in, H, W) -> (B, C_out, H/stride, W/stride)``."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet18(nn.Module):
    """ResNet-18 (He et al. 2016) returning shallow, deep and pooled features.

    Args:
        width: channels of the stem and layer1 (64 = torchvision's ResNet-18; the layers have
            ``w, 2w, 4w, 8w`` channels). Smaller widths make CPU runs practical but cannot load
            ImageNet weights.
        num_classes: size of the ImageNet classifier ``fc``. It is kept only so that the
            ``state_dict`` keys equal torchvision's; DHANet never calls it and its parameters are
            frozen (``requires_grad=False``) so optimisers and DDP ignore them.

    Shapes:
        ``x: (B, 3, H, W)`` -> :class:`ResNetFeatures` (``shallow (B, w, H/4, W/4)``,
        ``deep (B, 8w, H/32, W/32)``, ``global_feat (B, 8w)``); for 256x256 input and w=64:
        64x64x64, 8x8x512 and 512.
    """

    def __init__(self, width: int = 64, num_classes: int = 1000) -> None:
        super().__init__()
        if width < 1:
            raise ValueError(f"width: expected a positive channel count, got {width}")
        self.width = width
        self.conv1 = nn.Conv2d(3, width, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        chans = [width, 2 * width, 4 * width, 8 * width]
        self.layer1 = self._make_layer(width, chans[0], stride=1)
        self.layer2 = self._make_layer(chans[0], chans[1], stride=2)
        self.layer3 = self._make_layer(chans[1], chans[2], stride=2)
        self.layer4 = self._make_layer(chans[2], chans[3], stride=2)
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.fc = nn.Linear(chans[3], num_classes)
        self.fc.requires_grad_(False)
        self.reset_parameters()

    @property
    def out_channels(self) -> int:
        """Channels of the deep map and the pooled feature (``8 * width``)."""
        return 8 * self.width

    @staticmethod
    def _make_layer(in_ch: int, out_ch: int, stride: int) -> nn.Sequential:
        return nn.Sequential(BasicBlock(in_ch, out_ch, stride), BasicBlock(out_ch, out_ch, 1))

    def reset_parameters(self) -> None:
        """Kaiming-normal convolutions, unit/zero batch norm (torchvision's initialisation)."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: Tensor) -> ResNetFeatures:
        """``x: (B, 3, H, W)`` (H, W >= 32) -> shallow, deep and pooled features."""
        if x.dim() != 4 or x.shape[1] != 3:
            raise ValueError(f"x: expected an image batch (B, 3, H, W), got {tuple(x.shape)}")
        if x.shape[-1] < 32 or x.shape[-2] < 32:
            raise ValueError(f"x: expected H, W >= 32 (stride 32), got {tuple(x.shape[-2:])}")
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        shallow = self.layer1(x)
        deep = self.layer4(self.layer3(self.layer2(shallow)))
        return ResNetFeatures(shallow, deep, torch.flatten(self.avgpool(deep), 1))


def load_pretrained(model: ResNet18, path: str | Path, strict: bool = True) -> None:
    """Load a torchvision-format ResNet-18 ``state_dict`` file into ``model`` by name.

    Args:
        model: the :class:`ResNet18` to fill (``width=64`` for ImageNet weights).
        path: a file written by ``torch.save(state_dict)``; a ``{"state_dict": ...}`` or
            ``{"model": ...}`` wrapper and a ``module.`` prefix (DDP) are accepted.
        strict: raise on missing or unexpected keys (default); with ``False`` only the keys
            present in both are loaded (shapes must still agree).

    Raises:
        MissingFileError: ``path`` does not exist (a ``FileNotFoundError``).
        DataFileError: the file is unreadable, references code (refused, not run), is not a
            state dict, keys are missing/unexpected (listed), or a tensor's shape differs
            (e.g. a ``width`` other than 64).
    """
    from ..files import DataFileError, read_weights_only

    path = Path(path)
    kind = "pretrained weights"
    state = read_weights_only(path, kind)
    if isinstance(state, dict):
        for key in ("state_dict", "model"):
            if key in state and isinstance(state[key], dict):
                state = state[key]
    if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
        raise DataFileError(path, "expected a dict of tensors (a state_dict)", kind=kind)
    state = {k.removeprefix("module."): v for k, v in state.items()}
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if strict and (missing or unexpected):
        raise DataFileError(
            path,
            "not a torchvision-format ResNet-18 state_dict: "
            f"missing keys {missing[:8]}{' ...' if len(missing) > 8 else ''} ({len(missing)}), "
            f"unexpected keys {unexpected[:8]}{' ...' if len(unexpected) > 8 else ''} "
            f"({len(unexpected)})",
            kind=kind,
        )
    bad = [
        f"{k}: file {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
        for k in own
        if k in state and state[k].shape != own[k].shape
    ]
    if bad:
        raise DataFileError(path, f"shape mismatch (width must be 64): {bad[:4]}", kind=kind)
    model.load_state_dict({k: v for k, v in state.items() if k in own}, strict=False)
