r"""SobelNet: the light-weight CNN keypoint score network (Sec. III.A, Fig. 1 of the paper)."""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from .ops import (
    bilinear_source_rows,
    can_fuse,
    check_dtype,
    check_image,
    fused_conv,
    graph_capture,
    halo_rows,
    image_pyramid,
    pyramid_level_rows,
    pyramid_level_size,
    resize_rows,
    sobel_magnitude,
    Strip,
    strips,
)
from .weights import PretrainedMixin, config_weights_name, resolve_config

__all__ = ["SobelNet", "sobelnet_default_conf", "sobelnet_configs"]

#: Architecture of the paper: 3 levels (1, 1/sqrt(2), 1/2), three 8-channel 5x5 convs per level, final 5x5 conv.
sobelnet_default_conf: dict[str, Any] = {
    "scales": (1.0, 1.0 / math.sqrt(2.0), 0.5),
    "channels": 8,
    "num_layers": 3,
    "kernel_size": 5,
    "space_to_depth": 1,  # 2: the full-resolution level runs on the 2x2 space-to-depth of its Sobel magnitude
    # (4 channels at half resolution), the levels are summed at half resolution and the head predicts the 4 scores of
    # each 2x2 cell (pixel shuffle): no multi-channel full-resolution map (see SobelNet)
    "tile_pixels": 1 << 19,  # larger images: full-resolution level + head in row strips of at most this many pixels
    # (same result to float rounding, linear time in the pixel count: see logits_unchecked); 0 = never
    "stream_pixels": 1 << 24,  # larger images (16.7 MP) run every level, the pyramid included, in row strips of
    # tile_pixels: memory bounded by the strip, not the image (see _streamed_logits); 0 = never
}

#: Named architectures (overrides of :data:`sobelnet_default_conf`): ``paper`` is Fig. 1 / Table IV; ``fast`` is the
#: light configuration of 0.1-0.5 (3x3 kernels, 4 channels, two convolutions per level: 0.11 instead of 1.89 GMACs at
#: 640x480); ``lite`` (0.6.0) runs two levels (1 and 1/2) of 8 channels on a half-resolution grid, the full-resolution
#: level as 2x2 space-to-depth cells, and pixel-shuffles the head's 4 outputs per cell back to a full-resolution map:
#: no multi-channel full-resolution tensor, 0.14 GMACs (docs/training.md, "The lite configuration"). Every SobelNet
#: has one conv stack per level (the colours of Fig. 1), reflect padding and a softplus score.
sobelnet_configs: dict[str, dict[str, Any]] = {
    "paper": {},
    "fast": {"kernel_size": 3, "channels": 4, "num_layers": 2},
    "lite": {"kernel_size": 3, "channels": 8, "num_layers": 2, "space_to_depth": 2, "scales": (1.0, 0.5)},
}


#: Options of earlier versions' ablations, removed from the network (their measurements: docs/training.md): a weights
#: file that records one at this value loads as before; any other value was an ablation network and is refused.
#: Zero padding learnt huge responses along the image border (the per-image max normalisation then removed every
#: inner keypoint), a sigmoid score saturated and tied the peaks, one stack shared by the levels was not kept.
RETIRED_OPTIONS: dict[str, Any] = {"share_weights": False, "activation": "softplus", "padding": "reflect"}

#: Pixels from the image border within which the level stacks may pad once instead of per convolution
#: (:meth:`SobelNet.pads_once`): the detector's default ``border``, where no keypoint is taken.
PAD_ONCE_MAX_REACH: int = 8

#: :func:`~kornia_sobelnet.ops.sobel_magnitude` of a flat image: the square root of its ``eps``
_SOBEL_FLOOR: float = float(sobel_magnitude(torch.zeros(1, 1, 3, 3))[0, 0, 1, 1])


class _LevelBlock(nn.Sequential):
    """Three ``kernel_size`` convolutions with ReLU, keeping the resolution (one pyramid level of Fig. 1), on
    ``in_channels`` input maps (1, or 4 for the space-to-depth of a level).

    Reflect padding: a flat image gives a flat score map (no border artefacts that NMS would turn into keypoints).
    """

    def __init__(self, channels: int, num_layers: int, kernel_size: int, in_channels: int = 1,
                 bias: bool = True) -> None:
        layers: list[nn.Module] = []
        c_in = in_channels
        for _ in range(num_layers):
            layers += [nn.Conv2d(c_in, channels, kernel_size, padding=kernel_size // 2, padding_mode="reflect",
                                 bias=bias), nn.ReLU(inplace=True)]
            c_in = channels
        super().__init__(*layers)


class SobelNet(PretrainedMixin, nn.Module):
    r"""Keypoint score map from the Sobel edges of an image pyramid.

    The image is blurred and downscaled to the pyramid's scales (1, 1/sqrt(2), 1/2); each level's Sobel
    magnitude (eq. 1) goes through three 8-channel convolutions; the feature maps are upsampled bilinearly to the
    input size, summed, and a final convolution + softplus gives a non-negative score map. With the default 5x5
    kernels this costs 1.889 GMACs at 640x480, the figure of Table IV (:meth:`macs`). Images of more than
    ``tile_pixels`` pixels run the full-resolution level and the final convolution in row strips (same output).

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
    retired_options = RETIRED_OPTIONS

    def __init__(self, pretrained: bool = False, config: str = "paper", **conf: Any) -> None:
        super().__init__()
        self.conf = resolve_config(sobelnet_configs, config, sobelnet_default_conf, conf, "SobelNet")
        self.conf["scales"] = tuple(float(s) for s in self.conf["scales"])
        c, n, k = self.conf["channels"], self.conf["num_layers"], self.conf["kernel_size"]
        g = self.conf["space_to_depth"]
        if not isinstance(g, int) or isinstance(g, bool) or g not in (1, 2):
            raise ValueError(f"SobelNet space_to_depth must be 1 or 2, got {g!r}")
        if g > 1 and any(s < 1.0 / g - 1e-9 for s in self.conf["scales"]):
            raise ValueError(f"SobelNet space_to_depth={g} sums the levels on a 1/{g} grid: every scale must be >= "
                             f"1/{g}, got {self.conf['scales']}")
        # under space-to-depth each pixel of a cell has its own head output: with biases a flat image would give one
        # 2x2 cell repeated, a grid of strict maxima for a 3x3 NMS; so the stacks and the head run without biases on
        # the Sobel magnitude above its flat floor (exactly 0 on a flat image) and one bias is added to the map: a
        # flat image gives a flat map, as the paper's network does (tested; validation: docs/training.md)
        biased = g == 1
        self.levels = nn.ModuleList([_LevelBlock(c, n, k, self._level_step(s) ** 2, bias=biased)
                                     for s in self.conf["scales"]])
        self.head = nn.Conv2d(c, g * g, k, padding=k // 2, padding_mode="reflect", bias=biased)
        self.map_bias = None if biased else nn.Parameter(torch.zeros(1))
        # channels_last runs oneDNN's 8-channel convolutions ~1.4x faster on CPU, same result (docs/benchmarks.md);
        # set_channels_last(False) restores the default layout (e.g. for export)
        self.set_channels_last(True)
        if pretrained:
            self.load_from(config_weights_name("sobelnet", config))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        check_image(image)
        check_dtype(image, self)
        return self.forward_unchecked(image)

    def forward_unchecked(self, image: torch.Tensor) -> torch.Tensor:
        """The computation of :meth:`forward` without the input checks (for export and tracing)."""
        return self.activate(self.logits_unchecked(image))

    def logits(self, image: torch.Tensor) -> torch.Tensor:
        """The score map before the final activation (``forward = activate(logits)``); used by distillation."""
        check_image(image)
        check_dtype(image, self)
        return self.logits_unchecked(image)

    @staticmethod
    def activate(logits: torch.Tensor) -> torch.Tensor:
        """The final activation: softplus, a non-negative score."""
        return F.softplus(logits)

    def logits_unchecked(self, image: torch.Tensor) -> torch.Tensor:
        """The score map before the activation. The coarse levels are computed whole, resized to the grid the levels
        are summed on (the image's, or its 1/2 under ``space_to_depth=2``) and summed; the full-resolution level and
        the head follow, in row strips of about ``tile_pixels`` pixels when the image is larger
        (:meth:`_strip_logits`). Under ``space_to_depth=2`` an image with an odd side is padded by one replicated
        row / column for the 2x2 cells, and the map is cropped back to the image."""
        g = self.conf["space_to_depth"]
        h, w = image.shape[-2:]
        if g > 1 and (h % g or w % g):
            image = F.pad(image, [0, -w % g, 0, -h % g], mode="replicate")
            return self._grid_logits(image)[..., :h, :w]
        return self._grid_logits(image)

    def _grid_logits(self, image: torch.Tensor) -> torch.Tensor:
        """:meth:`logits_unchecked` of an image whose sides are multiples of ``space_to_depth``."""
        h, w = image.shape[-2:]
        g = self.conf["space_to_depth"]
        gh, gw = h // g, w // g  # the grid the levels' features are summed on
        tile, stream = int(self.conf["tile_pixels"]), int(self.conf["stream_pixels"])
        if 0 < stream < h * w and not graph_capture():
            return self._streamed_logits(image, tile if tile > 0 else 1 << 19)
        coarse, full = None, []
        for i, level in enumerate(image_pyramid(image, self.conf["scales"])):
            if level.shape[-2:] == (h, w):
                full.append((i, level))
                continue
            f = self._features(i, level)
            if f.shape[-2:] != (gh, gw):  # bilinear resizing of a few channels is faster in the default layout
                f = F.interpolate(f.contiguous(), size=(gh, gw), mode="bilinear", align_corners=False)
            coarse = _accumulate(coarse, f)
        if coarse is not None:  # the layout of the full-resolution features and of the head's convolution
            coarse = coarse.contiguous(memory_format=self._memory_format)
        if 0 < tile < h * w and not graph_capture():
            return self._strip_logits(full, coarse, gh, gw, tile // (g * g))
        feats = None
        for i, level in full:
            feats = _accumulate(feats, self._features(i, level))
        return self._head(_accumulate(feats, coarse) if coarse is not None else feats)

    def _head(self, feats: torch.Tensor, strip: Strip | None = None) -> torch.Tensor:
        """The final convolution on the summed features (the rows ``strip`` owns of it); under ``space_to_depth`` its
        ``g * g`` outputs per grid cell are the logits of the cell's pixels (pixel shuffle, the inverse of the full
        level's space-to-depth)."""
        g = self.conf["space_to_depth"]
        if self.map_bias is None:
            out = self.head(feats)
        else:  # the map's one bias on each of the cell's outputs: the same numbers as adding it to the shuffled map
            r = self.head.padding[0]
            out = F.conv2d(F.pad(feats, [r] * 4, mode="reflect"), self.head.weight, self.map_bias.expand(g * g))
        out = out if strip is None else strip.own(out)
        return out if g == 1 else _depth_to_space(out, g)

    def _level_step(self, scale: float) -> int:
        """Image pixels per cell of the map a level's convolutions run on: ``space_to_depth`` for the
        full-resolution level, else 1 (a coarse level runs on its own pixels)."""
        return int(self.conf["space_to_depth"]) if math.isclose(scale, 1.0) else 1

    def _features(self, i: int, level: torch.Tensor) -> torch.Tensor:
        """The conv stack of level ``i`` on the Sobel magnitude of ``level`` (for the full-resolution level under
        ``space_to_depth=2``: on its 2x2 space-to-depth, 4 channels at half resolution), in ``self._memory_format``
        (channels_last: faster oneDNN kernels).

        Where the stack's reach is small (:meth:`pads_once`: the ``fast`` SobelNet) the Sobel magnitude is padded
        once (reflect, by the stack's whole reach ``num_layers * k // 2`` cells) and every convolution is then
        "valid": the same numbers as padding before each convolution everywhere but within that reach of the
        border (tested), which the detector's default 8 px ``border`` removes, and one pad of one channel instead
        of one of ``channels`` per layer; at CPU float32 inference each ReLU runs inside its convolution
        (:func:`~kornia_sobelnet.ops.fused_conv`): the 0.4.0 fast SobelNet 22.6 -> 20.1 ms at 538x403 on 2 threads.
        Otherwise (the ``paper`` SobelNet, whose reach would touch keypoints) each convolution pads itself, as
        trained."""
        block = self.levels[i]
        step = self._level_step(self.conf["scales"][i])
        x = sobel_magnitude(level)
        if self.map_bias is not None:  # space-to-depth: 0 on flat ground (see __init__)
            x = x - _SOBEL_FLOOR
        if not self.pads_once():
            return block(_space_to_depth(x, step, self._memory_format))
        convs = [m for m in block if isinstance(m, nn.Conv2d)]
        reach = sum(c.padding[0] for c in convs)
        x = F.pad(x, [reach * step] * 4, mode="reflect")
        x = _space_to_depth(x, step, self._memory_format)
        fuse = can_fuse(x, block)
        for conv in convs:
            x = fused_conv(x, conv, relu=True, padding=0) if fuse else F.relu(
                F.conv2d(x, conv.weight, conv.bias, conv.stride, 0, conv.dilation, conv.groups))
        return x

    #: the band along the image's sides whose scores may differ from per-convolution padding (:meth:`pads_once`);
    #: :class:`~kornia_sobelnet.detector.SobelNetDetector` sets it to its own ``border`` before each call
    exact_border: int = PAD_ONCE_MAX_REACH

    def pads_once(self) -> bool:
        """Whether the level stacks pad once (:meth:`_features`): when the padding's reach, in full-resolution
        pixels at the coarsest level (or the full level's space-to-depth cells) plus the head's, stays inside
        :attr:`exact_border` (the detector's border, where no keypoint is taken; :data:`PAD_ONCE_MAX_REACH` for a
        SobelNet on its own)."""
        r, g = self.conf["kernel_size"] // 2, self.conf["space_to_depth"]
        cell = max(g, 1.0 / min(self.conf["scales"]))  # image pixels per cell of the coarsest stack
        reach = self.conf["num_layers"] * r * cell + r * g + 1  # + 1: the bilinear resizing
        return reach <= min(self.exact_border, PAD_ONCE_MAX_REACH)

    def _margins(self) -> tuple[int, int]:
        """(``r``, ``halo``): the extra feature rows the head reads on each side of a strip, and the extra rows a
        level's features read on each side (Sobel 3x3 + the level's convolutions), in cells of the level's stack."""
        r = self.conf["kernel_size"] // 2
        return r, 1 + self.conf["num_layers"] * r

    def _feature_rows(self, i: int, level: torch.Tensor, fa: int, fe: int) -> torch.Tensor:
        """Rows ``fa..fe-1`` of level ``i``'s features, from the level rows they read (``halo`` around them):
        padding at the slice's inner edges only reaches the halo rows, which are cropped. Under space-to-depth the
        rows are cells of ``step`` image rows, and the slice starts on a cell boundary."""
        step = self._level_step(self.conf["scales"][i])
        rows = halo_rows(fa * step, fe * step, self._margins()[1] * step, level.shape[-2])
        f = self._features(i, level[..., rows.ra : rows.re, :])
        return Strip(fa, fe, rows.ra // step, rows.re // step).own(f)

    def _strip_logits(self, full: list, coarse: torch.Tensor | None, gh: int, gw: int, tile: int) -> torch.Tensor:
        """The full-resolution level and the head for row strips of ~``tile`` cells of the ``gh x gw`` grid the
        levels are summed on, concatenated: the same numbers as the whole image (to float rounding, tested), but
        the multi-channel full-resolution maps are strip-sized, so they stay in cache and below glibc's mmap
        threshold: the 0.4.0 fast SobelNet at 1280x960 cost 3.8x its 640x480 time in strips, 4.5x whole and 7.6x
        before this and the separable blur (page faults and cache misses, docs/benchmarks.md). A strip reads
        ``halo`` extra image rows (the receptive field of the Sobel filter and the level's convolutions) around the
        head's ``r`` extra feature rows; padding at a strip's inner edges only reaches those extra rows, which are
        cropped."""
        r, _ = self._margins()
        g = self.conf["space_to_depth"]
        out = _StripOutput()
        for s in strips(gh, gw, tile, r):  # the head reads r feature rows around its own
            feats = None
            for i, level in full:
                feats = _accumulate(feats, self._feature_rows(i, level, s.ra, s.re))
            if coarse is not None:
                feats = _accumulate(feats, coarse[..., s.ra : s.re, :])
            out.add(self._head(feats, s), s.a * g, gh * g)
        return out.result()

    def _streamed_logits(self, image: torch.Tensor, tile: int) -> torch.Tensor:
        """:meth:`logits_unchecked` with every level in row strips, for images above ``stream_pixels``: the same
        numbers as the whole image (to float rounding, tested), and nothing image-sized but the input and the
        output (a 100 MP image: docs/benchmarks.md). For each strip of output rows the head reads ``r`` extra
        feature rows; a coarse level computes only the level rows its bilinear resizing reads (plus the
        ``halo`` of its convolutions), from the blurred image rows those read (:func:`pyramid_level_rows`), and
        resizes them to the strip (:func:`resize_rows`). Slower than the whole-image path (halo rows are
        computed twice), so it is kept for images whose whole-image maps would not fit in memory."""
        h, w = image.shape[-2:]
        g = self.conf["space_to_depth"]
        gh, gw = h // g, w // g
        r, halo = self._margins()
        out = _StripOutput()
        for strip in strips(gh, gw, tile // (g * g), r):  # the head reads r feature rows around its own
            fa, fe = strip.ra, strip.re
            feats = None
            for i, s in enumerate(self.conf["scales"]):
                if math.isclose(s, 1.0):
                    f = self._feature_rows(i, image, fa, fe)
                else:
                    hl = pyramid_level_size(h, s)
                    y0, y1, _ = bilinear_source_rows(hl, gh, fa, fe)
                    rows = halo_rows(int(y0[0]), int(y1[-1]) + 1, halo, hl)  # level rows the resizing reads
                    f = rows.own(self._features(i, pyramid_level_rows(image, s, rows.ra, rows.re)))
                    f = resize_rows(f.contiguous(), rows.a, gh, gw, fa, fe, hl).contiguous(
                        memory_format=self._memory_format)
                feats = _accumulate(feats, f)
            out.add(self._head(feats, strip), strip.a * g, h)
        return out.result()

    def macs(self, height: int = 480, width: int = 640) -> int:
        """Multiply-accumulates of the convolutions for one ``height x width`` image (Table IV counts these)."""
        total, g = 0, self.conf["space_to_depth"]
        for i, s in enumerate(self.conf["scales"]):
            block = self.levels[i]
            step = self._level_step(s)
            hl, wl = (height // step, width // step) if math.isclose(s, 1.0) else (int(height * s), int(width * s))
            total += sum(_conv_macs(m, hl * wl) for m in block if isinstance(m, nn.Conv2d))
        return total + _conv_macs(self.head, (height // g) * (width // g))


class _StripOutput:
    """The row strips of a map, assembled: written into one preallocated map at inference (no list of strips
    beside their concatenation: half the peak for a 100 MP score map), concatenated under autograd."""

    def __init__(self) -> None:
        self.map: torch.Tensor | None = None
        self.parts: list[torch.Tensor] = []

    def add(self, strip: torch.Tensor, first_row: int, height: int) -> None:
        if strip.requires_grad or self.parts:
            self.parts.append(strip)
            return
        if self.map is None:
            self.map = strip.new_empty((*strip.shape[:-2], height, strip.shape[-1]))
        self.map[..., first_row : first_row + strip.shape[-2], :] = strip

    def result(self) -> torch.Tensor:
        return torch.cat(self.parts, dim=-2) if self.parts else self.map


def _space_to_depth(x: torch.Tensor, g: int, memory_format: torch.memory_format) -> torch.Tensor:
    """``F.pixel_unshuffle(x, g)`` in ``memory_format``, the same numbers: for channels_last each of the ``g * g``
    pixels of a cell is copied from its strided view into its channel (0.32 ms instead of 1.2 for an unshuffle and
    a layout change at 1084x420, 2 threads)."""
    if g == 1:
        return x.contiguous(memory_format=memory_format)
    b, c, h, w = x.shape
    if memory_format != torch.channels_last or c != 1 or graph_capture():
        return F.pixel_unshuffle(x, g).contiguous(memory_format=memory_format)
    cells = x.new_empty(b, h // g, w // g, g * g)
    for i in range(g):
        for j in range(g):
            cells[..., i * g + j].copy_(x[:, 0, i::g, j::g])
    return cells.permute(0, 3, 1, 2)


def _depth_to_space(x: torch.Tensor, g: int) -> torch.Tensor:
    """``F.pixel_shuffle(x, g)`` (contiguous), the same numbers: from a channels_last ``x`` (or row strip of one) one
    copy, not a layout change and a shuffle (0.43 instead of 1.1 ms for 4 x 538 x 202, 2 threads)."""
    if x.stride(1) != 1 or x.shape[1] != g * g or graph_capture():
        return F.pixel_shuffle(x.contiguous(), g)
    b, _, h, w = x.shape
    return x.permute(0, 2, 3, 1).reshape(b, h, w, g, g).permute(0, 1, 3, 2, 4).reshape(b, 1, h * g, w * g)


def _accumulate(total: torch.Tensor | None, f: torch.Tensor) -> torch.Tensor:
    """``total + f``; in place at inference (no new full-size map), a new tensor under autograd (ReLU's backward
    needs its output untouched)."""
    if total is None:
        return f
    if total.requires_grad or f.requires_grad:
        return total + f
    return total.add_(f)


def _conv_macs(conv: nn.Conv2d, out_pixels: int) -> int:
    kh, kw = conv.kernel_size
    return out_pixels * conv.out_channels * (conv.in_channels // conv.groups) * kh * kw
