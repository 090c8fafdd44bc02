"""DHANet's networks: ResNet-18 encoders, MANO/AtlasNet decoders, heads, the refiners."""

from .atlasnet import AtlasNetDecoder
from .dhanet import (
    MANIFOLDS,
    VARIANT_LABELS,
    VARIANTS,
    DHANet,
    DHANetConfig,
    DHANetOutput,
    on_manifold,
)
from .encoder import EncoderFeatures, ImageEncoder
from .heads import HandHead, HandParams, VectorHead
from .refine import OffsetDecoder
from .resnet import ResNet18, ResNetFeatures, load_pretrained

__all__ = [
    "MANIFOLDS",
    "VARIANTS",
    "VARIANT_LABELS",
    "AtlasNetDecoder",
    "DHANet",
    "DHANetConfig",
    "DHANetOutput",
    "EncoderFeatures",
    "HandHead",
    "HandParams",
    "ImageEncoder",
    "OffsetDecoder",
    "ResNet18",
    "ResNetFeatures",
    "VectorHead",
    "load_pretrained",
    "on_manifold",
]
