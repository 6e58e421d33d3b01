r"""SobelNet: the light-weight CNN keypoint score network (Sec. III.A, Fig. 1 of the paper)."""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from .ops import check_image, image_pyramid, sobel_magnitude
from .weights import PretrainedMixin, config_weights_name, resolve_config

__all__ = ["SobelNet", "sobelnet_default_conf", "sobelnet_configs"]

#: Architecture of the paper: 3 levels (1, 1/sqrt(2), 1/2), three 8-channel 5x5 convs per level, final 5x5 conv.
sobelnet_default_conf: dict[str, Any] = {
    "scales": (1.0, 1.0 / math.sqrt(2.0), 0.5),
    "channels": 8,
    "num_layers": 3,
    "kernel_size": 5,
    "share_weights": False,  # one conv stack per level, as the colours of Fig. 1 suggest
    "activation": "softplus",  # non-negative score: softplus | sigmoid
    "padding": "reflect",  # conv padding: reflect (flat image -> flat map) | zeros (border artefacts, see below)
}

#: Named architectures (overrides of :data:`sobelnet_default_conf`): ``paper`` is Fig. 1 / Table IV; ``fast`` is the
#: light configuration chosen by the speed / accuracy benchmark of docs/benchmarks.md (3x3 kernels, 4 channels, two
#: convolutions per level: 0.11 instead of 1.89 GMACs at 640x480). Zero padding was tried for ``fast`` and dropped:
#: training learns huge responses along the image border, and the per-image max normalisation then removes every
#: inner keypoint.
sobelnet_configs: dict[str, dict[str, Any]] = {
    "paper": {},
    "fast": {"kernel_size": 3, "channels": 4, "num_layers": 2},
}


class _LevelBlock(nn.Sequential):
    """Three ``kernel_size`` convolutions with ReLU, keeping the resolution (one pyramid level of Fig. 1).

    Reflect padding: a flat image gives a flat score map (no border artefacts that NMS would turn into keypoints).
    """

    def __init__(self, channels: int, num_layers: int, kernel_size: int, padding: str = "reflect") -> None:
        layers: list[nn.Module] = []
        c_in = 1
        for _ in range(num_layers):
            layers += [nn.Conv2d(c_in, channels, kernel_size, padding=kernel_size // 2, padding_mode=padding),
                       nn.ReLU(inplace=True)]
            c_in = channels
        super().__init__(*layers)


class SobelNet(PretrainedMixin, nn.Module):
    r"""Keypoint score map from the Sobel edges of an image pyramid.

    The image is blurred and downscaled to the pyramid's scales (1, 1/sqrt(2), 1/2); each level's Sobel
    magnitude (eq. 1) goes through three 8-channel convolutions; the feature maps are upsampled bilinearly to the
    input size, summed, and a final convolution + softplus gives a non-negative score map. With the default 5x5
    kernels this costs 1.889 GMACs at 640x480, the figure of Table IV (:meth:`macs`).

    Args:
        pretrained: load the packaged trained weights of ``config`` (raises if the package has none).
        config: a named architecture of :data:`sobelnet_configs` (``paper`` or ``fast``).
        **conf: overrides of :data:`sobelnet_default_conf` (applied after ``config``).

    Shape:
        - Input: :math:`(B, 1, H, W)`, float in [0, 1], :math:`H, W \geq 16`
        - Output: :math:`(B, 1, H, W)`, non-negative scores

    Example:
        >>> net = SobelNet(pretrained=False).eval()
        >>> net(torch.rand(2, 1, 64, 80)).shape
        torch.Size([2, 1, 64, 80])
    """

    default_conf = sobelnet_default_conf
    weights_name = "sobelnet"

    def __init__(self, pretrained: bool = False, config: str = "paper", **conf: Any) -> None:
        super().__init__()
        self.conf = resolve_config(sobelnet_configs, config, sobelnet_default_conf, conf, "SobelNet")
        self.conf["scales"] = tuple(float(s) for s in self.conf["scales"])
        if self.conf["activation"] not in ("softplus", "sigmoid"):
            raise ValueError(f"activation must be 'softplus' or 'sigmoid', got {self.conf['activation']!r}")
        if self.conf["padding"] not in ("reflect", "zeros"):
            raise ValueError(f"padding must be 'reflect' or 'zeros', got {self.conf['padding']!r}")
        c, n, k, pad = self.conf["channels"], self.conf["num_layers"], self.conf["kernel_size"], self.conf["padding"]
        n_blocks = 1 if self.conf["share_weights"] else len(self.conf["scales"])
        self.levels = nn.ModuleList([_LevelBlock(c, n, k, pad) for _ in range(n_blocks)])
        self.head = nn.Conv2d(c, 1, k, padding=k // 2, padding_mode=pad)
        # channels_last runs oneDNN's 8-channel convolutions ~1.4x faster on CPU, same result (docs/benchmarks.md);
        # set_channels_last(False) restores the default layout (e.g. for export)
        self.set_channels_last(True)
        if pretrained:
            self.load_from(config_weights_name("sobelnet", config))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        check_image(image)
        return self.forward_unchecked(image)

    def forward_unchecked(self, image: torch.Tensor) -> torch.Tensor:
        """The computation of :meth:`forward` without the input checks (for export and tracing)."""
        return self.activate(self.logits_unchecked(image))

    def logits(self, image: torch.Tensor) -> torch.Tensor:
        """The score map before the final activation (``forward = activate(logits)``); used by distillation."""
        check_image(image)
        return self.logits_unchecked(image)

    def activate(self, logits: torch.Tensor) -> torch.Tensor:
        """The final activation: softplus (default) or sigmoid."""
        return torch.sigmoid(logits) if self.conf["activation"] == "sigmoid" else F.softplus(logits)

    def logits_unchecked(self, image: torch.Tensor) -> torch.Tensor:
        h, w = image.shape[-2:]
        feats = None
        for i, level in enumerate(image_pyramid(image, self.conf["scales"])):
            block = self.levels[0 if self.conf["share_weights"] else i]
            # convolutions in self._memory_format (channels_last: faster oneDNN kernels); the upsampling and the sum
            # in the default layout, where bilinear upsampling of a few channels is faster (docs/benchmarks.md)
            f = block(sobel_magnitude(level).contiguous(memory_format=self._memory_format)).contiguous()
            if f.shape[-2:] != (h, w):
                f = F.interpolate(f, size=(h, w), mode="bilinear", align_corners=False)
            if feats is None:
                feats = f
            elif feats.requires_grad or f.requires_grad:
                feats = feats + f  # autograd: ReLU's backward needs its output untouched
            else:
                feats += f  # inference: no new full-resolution map
        return self.head(feats)

    def macs(self, height: int = 480, width: int = 640) -> int:
        """Multiply-accumulates of the convolutions for one ``height x width`` image (Table IV counts these)."""
        total = 0
        for i, s in enumerate(self.conf["scales"]):
            block = self.levels[0 if self.conf["share_weights"] else i]
            hl, wl = (height, width) if math.isclose(s, 1.0) else (int(height * s), int(width * s))
            total += sum(_conv_macs(m, hl * wl) for m in block if isinstance(m, nn.Conv2d))
        return total + _conv_macs(self.head, height * width)


def _conv_macs(conv: nn.Conv2d, out_pixels: int) -> int:
    kh, kw = conv.kernel_size
    return out_pixels * conv.out_channels * (conv.in_channels // conv.groups) * kh * kw
