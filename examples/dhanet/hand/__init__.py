"""MANO-compatible hand model: assets (official pickle or bundled procedural hand) and layer."""

from .assets import HandAssets, from_mano_pickle, load_bundled_hand, mirror_assets
from .layer import MANO_TO_MANOPTH, HandLayer, HandOutput

__all__ = [
    "MANO_TO_MANOPTH",
    "HandAssets",
    "HandLayer",
    "HandOutput",
    "from_mano_pickle",
    "load_bundled_hand",
    "mirror_assets",
]
