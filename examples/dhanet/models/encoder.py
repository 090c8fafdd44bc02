"""Image encoder of one DHANet branch: ResNet-18 plus 1x1 projections of two feature maps."""

from __future__ import annotations

from typing import NamedTuple

from torch import Tensor, nn

from .resnet import ResNet18


class EncoderFeatures(NamedTuple):
    """``shallow (B, Cs, H/4, W/4)``, ``deep (B, Cd, H/32, W/32)``, ``global_feat (B, 8w)``."""

    shallow: Tensor
    deep: Tensor
    global_feat: Tensor


class ImageEncoder(nn.Module):
    """ResNet-18 whose layer1 and layer4 maps are projected by 1x1 convolutions.

    The paper gives the shallow map as 64x64x32 and the deep map as 8x8x64 for a 256x256
    image, while ResNet-18's layer1 has 64 channels at 64x64 and layer4 512 at 8x8. The
    resolutions fix which stages they come from; the channel counts (32, 64) come from a
    learned 1x1 convolution (a per-pixel linear map, no normalisation) on each map, which the
    paper's "fully connected layers applied to the image features" also describes.

    Args:
        width: ResNet width (64 = ResNet-18, the paper); smaller for CPU runs.
        shallow_dim: channels of the projected shallow map (32).
        deep_dim: channels of the projected deep map (64).
        project: build the two projections (only DHANet's IHGC uses them; the baseline and
            the DHGC-only variants skip them so that no parameter goes unused).

    Shapes:
        ``image: (B, 3, H, W)`` -> :class:`EncoderFeatures`; with ``project=False`` the maps
        are returned unprojected.
    """

    def __init__(
        self, width: int = 64, shallow_dim: int = 32, deep_dim: int = 64, project: bool = True
    ) -> None:
        super().__init__()
        self.backbone = ResNet18(width=width)
        self.shallow_proj: nn.Module = (
            nn.Conv2d(width, shallow_dim, 1) if project else nn.Identity()
        )
        self.deep_proj: nn.Module = (
            nn.Conv2d(self.backbone.out_channels, deep_dim, 1) if project else nn.Identity()
        )

    @property
    def out_channels(self) -> int:
        """Size of the pooled global feature (512 for ResNet-18)."""
        return self.backbone.out_channels

    def forward(self, image: Tensor) -> EncoderFeatures:
        """``image (B, 3, H, W)`` -> projected shallow/deep maps and the pooled feature."""
        f = self.backbone(image)
        return EncoderFeatures(self.shallow_proj(f.shallow), self.deep_proj(f.deep), f.global_feat)
