"""What the loaders share: the index check, and for the hand-cropped sets (HO-3D, FHB-) the
split check, the sample settings and ``__getitem__``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torch.utils.data import Dataset

from examples.dhanet.data.transforms import AugmentConfig, EpochAugmentMixin, RawSample, make_sample

__all__ = ["HandCropDataset", "check_index"]


def check_index(index: int, length: int) -> None:
    """Raise ``IndexError`` unless ``0 <= index < length``."""
    if not 0 <= index < length:
        raise IndexError(f"index: expected 0 <= index < {length}, got {index}")


class HandCropDataset(EpochAugmentMixin, Dataset):
    """Base of the loaders whose samples are cropped around the hand (``scale_factor`` x its
    2-D extent, see :func:`make_sample`): subclasses fill ``self.frames`` and give
    :meth:`load_raw`; ``__getitem__`` turns the raw sample into the shared sample dict.

    Args:
        root: data set root.
        split: ``'train'``, ``'val'`` or ``'test'``; ``'val'`` needs ``val_every``.
        val_every: every n-th training sequence held out as ``'val'`` (``None``: none).
        no_val: why the set has no ``'val'`` split of its own (in the error without
            ``val_every``).
        ncomps, augment, flip_left, seed, out_size, scale_factor: see :func:`make_sample`.
    """

    name: str
    frames: list[Any]

    def __init__(
        self,
        root: str | Path,
        split: str,
        *,
        val_every: int | None,
        no_val: str,
        ncomps: int,
        augment: AugmentConfig | None,
        flip_left: bool,
        seed: int,
        out_size: int,
        scale_factor: float,
    ) -> None:
        if split not in ("train", "val", "test"):
            raise ValueError(f"split: expected 'train', 'val' or 'test', got {split!r}")
        if split == "val" and not val_every:
            raise ValueError(f"split: 'val' needs val_every ({no_val})")
        self.root = Path(root)
        self.split = split
        self.ncomps = ncomps
        self.augment = augment
        self.flip_left = flip_left
        self.seed = seed
        self.out_size = out_size
        self.scale_factor = scale_factor

    def __len__(self) -> int:
        return len(self.frames)

    def load_raw(self, index: int) -> RawSample:
        """The sample ``index`` in camera coordinates (mm, OpenCV axes), before cropping."""
        raise NotImplementedError

    def __getitem__(self, index: int) -> dict[str, Any]:
        raw = self.load_raw(index)
        rng = self._augment_rng(index) if self.augment else None
        return make_sample(
            raw,
            out_size=self.out_size,
            crop="hand",
            scale_factor=self.scale_factor,
            flip_left=self.flip_left,
            augment=self.augment,
            rng=rng,
            ncomps=self.ncomps,
        )
