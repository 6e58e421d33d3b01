r"""DesNet: the dense local descriptor network (Sec. III.B, Fig. 2 of the paper)."""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from .ops import can_fuse, check_dtype, check_image, fused_conv, graph_capture, sample_descriptors, strips
from .sobelnet import _conv_macs
from .weights import PretrainedMixin, config_weights_name, resolve_config

__all__ = ["DesNet", "desnet_default_conf", "desnet_configs", "is_factored"]

#: (out_channels, kernel, stride) per layer. Fig. 2's legend names 3x3/s2, 3x3/s1 and 5x5/s1 convolutions; this
#: VGG-like stack of three [3x3/s2, 3x3/s1] stages plus a final 5x5 conv costs exactly Table IV's 4.819 GMACs at
#: 640x480 and sees a 75x75 px receptive field.
desnet_default_conf: dict[str, Any] = {
    "layers": ((32, 3, 2), (32, 3, 1), (64, 3, 2), (64, 3, 1), (128, 3, 2), (128, 3, 1), (128, 5, 1)),
    "tile_pixels": 1 << 22,  # describe(): larger images run in row strips of about this many pixels (same output)
}

#: Named architectures: ``paper`` (Fig. 2, Table IV, 4.82 GMACs), ``fast`` (half the channels in every stage and a
#: 3x3 last layer, still 128-D and stride 8: 1.07 GMACs, receptive field 59 px), chosen in docs/benchmarks.md, and
#: ``lite`` (0.6.0): ``fast`` with its first and last 3x3 layers factored into a depthwise 3x3 and a 1x1 convolution
#: (the two with the most multiply-accumulates per unit of time on a CPU): 0.61 GMACs, the same receptive field
#: (docs/training.md, "The lite configuration"); since 0.6.15 its fourth and sixth layers too (32 -> 32 at 1/4,
#: 64 -> 64 at 1/8): 0.31 GMACs, the network that held the speed budget (docs/training.md, "The lite DesNet with
#: more factored layers").
desnet_configs: dict[str, dict[str, Any]] = {
    "paper": {},
    "fast": {"layers": ((16, 3, 2), (16, 3, 1), (32, 3, 2), (32, 3, 1), (64, 3, 2), (64, 3, 1), (128, 3, 1))},
    "lite": {"layers": ((16, 3, 2), (16, 3, 1, 1), (32, 3, 2), (32, 3, 1, 1), (64, 3, 2), (64, 3, 1, 1),
                        (128, 3, 1, 1))},
}


def _check_layer(layer: Any) -> tuple[int, ...]:
    """One ``layers`` entry as ints: ``(channels, kernel, stride)``, or ``(channels, kernel, stride, factored)`` where
    ``factored=1`` makes the layer a ``kernel x kernel`` depthwise convolution followed by a 1x1 one."""
    out = tuple(int(v) for v in layer)
    if len(out) not in (3, 4) or min(out[:3]) < 1 or (len(out) == 4 and out[3] not in (0, 1)):
        raise ValueError(f"a DesNet layer is (channels, kernel, stride[, factored 0 | 1]), got {tuple(layer)!r}")
    return out


def is_factored(layer: tuple[int, ...]) -> bool:
    """Whether a (checked) ``layers`` entry is a factored layer: a depthwise k x k, then a 1x1 convolution."""
    return len(layer) == 4 and bool(layer[3])


class DesNet(PretrainedMixin, nn.Module):
    r"""Dense, L2-normalised descriptor map of a grayscale image.

    Layers (default): ``3x3/s2 1->32, 3x3 32->32, 3x3/s2 32->64, 3x3 64->64, 3x3/s2 64->128, 3x3 128->128,
    5x5 128->128``, ReLU between layers and none after the last. The map has stride 8, receptive field 75 px
    (:meth:`receptive_field`) and costs 4.819 GMACs at 640x480 (:meth:`macs`), the paper's Table IV figure.
    Descriptors at keypoints come from :meth:`describe`, which samples the map bilinearly
    (see :func:`kornia_sobelnet.ops.sample_descriptors` for the pixel-centre convention).

    Args:
        pretrained: load the packaged trained weights of ``config`` (raises if the package has none).
        config: a named architecture of :data:`desnet_configs` (``paper`` or ``fast``).
        **conf: overrides of :data:`desnet_default_conf` (applied after ``config``).

    Shape:
        - Input: :math:`(B, 1, H, W)` float in [0, 1], :math:`H, W \geq 16`
        - Output: :math:`(B, D, \lceil H/8 \rceil, \lceil W/8 \rceil)`, unit L2 norm along D (D = 128)

    Example:
        >>> net = DesNet(pretrained=False).eval()
        >>> net(torch.rand(1, 1, 64, 80)).shape
        torch.Size([1, 128, 8, 10])
    """

    default_conf = desnet_default_conf
    weights_name = "desnet"

    def __init__(self, pretrained: bool = False, config: str = "paper", **conf: Any) -> None:
        super().__init__()
        self.conf = resolve_config(desnet_configs, config, desnet_default_conf, conf, "DesNet")
        self.conf["layers"] = tuple(_check_layer(layer) for layer in self.conf["layers"])
        layers: list[nn.Module] = []
        c_in = 1
        for i, layer in enumerate(self.conf["layers"]):
            c_out, k, s = layer[:3]
            if is_factored(layer):  # a k x k depthwise convolution, then a 1x1 one (no ReLU between)
                layers += [nn.Conv2d(c_in, c_in, k, stride=s, padding=k // 2, groups=c_in, bias=False),
                           nn.Conv2d(c_in, c_out, 1)]
            else:
                layers.append(nn.Conv2d(c_in, c_out, k, stride=s, padding=k // 2))
            if i < len(self.conf["layers"]) - 1:
                layers.append(nn.ReLU(inplace=True))
            c_in = c_out
        self.net = nn.Sequential(*layers)
        self.set_channels_last(True)  # ~1.4x faster on CPU, same result
        if pretrained:
            self.load_from(config_weights_name("desnet", config))

    @property
    def stride(self) -> int:
        s = 1
        for _, _, st, *_ in self.conf["layers"]:
            s *= st
        return s

    @property
    def dim(self) -> int:
        return self.conf["layers"][-1][0]

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        check_image(image)
        check_dtype(image, self)
        return self.forward_unchecked(image)

    def forward_unchecked(self, image: torch.Tensor) -> torch.Tensor:
        """The computation of :meth:`forward` without the input checks (for export and tracing)."""
        x = image.contiguous(memory_format=self._memory_format)
        x = self._fused_conv_relu(x) if can_fuse(x, self.net, zero_padding=True) else self.net(x)
        return F.normalize(x, p=2, dim=1)

    def _fused_conv_relu(self, x: torch.Tensor) -> torch.Tensor:
        """``self.net(x)`` with each ReLU done inside its convolution (oneDNN post-op, the kernel torch.compile
        emits on CPU): the same numbers (tested) without a separate pass over every feature map; the fast DesNet
        8.2 -> 8.0 ms at 640x480 and 36.8 -> 34.5 ms at 1280x960 on 2 threads (docs/benchmarks.md). Inference on
        CPU in float32 only."""
        layers = list(self.net)
        for i, conv in enumerate(layers):
            if isinstance(conv, nn.Conv2d):
                x = fused_conv(x, conv, relu=i + 1 < len(layers) and isinstance(layers[i + 1], nn.ReLU))
        return x

    def describe(self, image: torch.Tensor, keypoints: torch.Tensor, sampler=sample_descriptors) -> torch.Tensor:
        """Descriptors (B, N, D) at pixel ``keypoints`` (B, N, 2) of ``image`` (B, 1, H, W), sampled from the map
        by ``sampler`` (:func:`~kornia_sobelnet.ops.sample_descriptors`, or ``sample_descriptor_rows`` for many
        points).

        Images above ``tile_pixels`` pixels run in row strips (:meth:`_describe_in_strips`): the same descriptors
        without the whole dense map in memory (a 100 MP image needs a 1.6 GB first feature map otherwise)."""
        check_image(image)
        check_dtype(image, self)
        return self.describe_unchecked(image, keypoints, sampler)

    def describe_unchecked(self, image: torch.Tensor, keypoints: torch.Tensor, sampler=sample_descriptors
                           ) -> torch.Tensor:
        """:meth:`describe` without the input checks (for an image checked where it entered)."""
        h, w = image.shape[-2:]
        if h * w <= int(self.conf["tile_pixels"]) or graph_capture():
            return sampler(self.forward_unchecked(image), keypoints, self.stride)
        return self._describe_in_strips(image, keypoints, sampler)

    def strip_halo(self) -> int:
        """Map rows computed beyond a strip's own rows on each side: half the receptive field, plus one row for
        the bilinear sampling of a keypoint at the strip's edge."""
        return -(-(self.receptive_field() // 2) // self.stride) + 1

    def _describe_in_strips(self, image: torch.Tensor, keypoints: torch.Tensor, sampler=sample_descriptors
                            ) -> torch.Tensor:
        r"""Strips of map rows (:func:`~kornia_sobelnet.ops.strips`: each owns about ``tile_pixels`` image pixels,
        four map rows at least) with :meth:`strip_halo` extra map rows on each side; a strip's first input row is a
        multiple of the stride, so its map is a slice of the whole map, and each keypoint is sampled in the strip
        whose own rows hold its map row. Equal to the whole-image path (tested)."""
        s = self.stride
        h, w = image.shape[-2:]
        hf = -(-h // s)
        cell = (keypoints[..., 1] / s).clamp(0, hf - 1).floor()
        out = keypoints.new_zeros(*keypoints.shape[:-1], self.dim)
        for rows in strips(hf, w * s, max(int(self.conf["tile_pixels"]), 4 * w * s), self.strip_halo()):
            own = (cell >= rows.a) & (cell < rows.e)
            if not bool(own.any()):
                continue
            m0 = rows.ra
            strip = self.forward_unchecked(image[..., m0 * s : min(h, rows.re * s), :])
            shifted = torch.stack([keypoints[..., 0], keypoints[..., 1] - m0 * s], dim=-1)
            d = sampler(strip, shifted, s)
            out = torch.where(own[..., None], d.to(out.dtype), out)
        return out

    def receptive_field(self) -> int:
        rf, jump = 1, 1
        for _, k, s, *_ in self.conf["layers"]:
            rf += (k - 1) * jump
            jump *= s
        return rf

    def macs(self, height: int = 480, width: int = 640) -> int:
        total, h, w = 0, height, width
        for m in self.net:
            if isinstance(m, nn.Conv2d):
                s = m.stride[0]
                h, w = -(-h // s), -(-w // s)
                total += _conv_macs(m, h * w)
        return total
