r"""Low-level operations shared by the models, the losses and the benchmarks.

Everything here is a pure function of tensors built on kornia's filters and geometry. Imports flow one way:
``ops`` -> ``sobelnet`` / ``desnet`` -> ``detector`` -> ``feature`` -> ``losses`` -> ``training`` -> ``cli``.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence, Union

import numpy as np
import torch
import torch.nn.functional as F
from kornia.geometry.conversions import normalize_pixel_coordinates

__all__ = [
    "sobel_magnitude",
    "image_pyramid",
    "check_image",
    "check_dtype",
    "gray_size",
    "to_gray_tensor",
    "sample_descriptors",
    "sample_descriptor_rows",
    "centroid_orientation",
    "frame_points",
    "strict_local_maxima",
    "min_image_size",
    "scaled_size",
    "rescale_image",
    "level_to_image_xy",
    "image_to_level_xy",
    "row_strips",
    "Strip",
    "halo_rows",
    "strips",
    "bilinear_source_rows",
    "resize_rows",
    "pyramid_level_rows",
    "pyramid_level_size",
    "graph_capture",
    "can_fuse",
    "fused_conv",
]

#: Smallest side SobelNet / DesNet accept: the 1/2 pyramid level and the stride-8 descriptor map need >= 2 cells.
min_image_size: int = 16


def sobel_magnitude(image: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    r"""Sobel edge magnitude, eq. (1) of the paper.

    :math:`\sqrt{filter\_x^2(img) + filter\_y^2(img)}` with the unnormalised 3x3 Sobel kernels of eq. (1) and
    replicate padding: the same numbers as ``kornia.filters.spatial_gradient(image, "sobel", normalized=False)``
    (tested to 1e-6), computed as the separable [1, 2, 1] x [-1, 0, 1] filter on shifted views instead of a
    convolution, which is 1.7-2.8x faster on CPU for a one-channel image (docs/benchmarks.md). ``eps`` keeps the
    square root differentiable on flat regions.

    Args:
        image: grayscale images.
        eps: added under the square root.

    Shape:
        - Input: :math:`(B, 1, H, W)`
        - Output: :math:`(B, 1, H, W)`

    Example:
        >>> img = torch.zeros(1, 1, 8, 8); img[..., 4:] = 1.0
        >>> sobel_magnitude(img)[0, 0, 4, 3:5]
        tensor([4., 4.])
    """
    p = F.pad(image, (1, 1, 1, 1), mode="replicate")
    dx = p[..., :, 2:] - p[..., :, :-2]  # [-1, 0, 1] along x, then [1, 2, 1] along y
    gx = dx[..., :-2, :] + 2.0 * dx[..., 1:-1, :] + dx[..., 2:, :]
    sx = p[..., :, :-2] + 2.0 * p[..., :, 1:-1] + p[..., :, 2:]  # [1, 2, 1] along x, then [-1, 0, 1] along y
    gy = sx[..., 2:, :] - sx[..., :-2, :]
    return torch.sqrt(gx * gx + gy * gy + eps)


def _binomial_blur5(image: torch.Tensor) -> torch.Tensor:
    """The 5x5 binomial blur ([1, 4, 6, 4, 1] / 16, outer product, reflect border) that
    :func:`kornia.geometry.transform.pyrdown` applies, as two 1-D passes on shifted views. A convolution of a
    one-channel image is slow on CPU: oneDNN pads the channel to a block of 16, which at 1280x960 is a 78 MB
    buffer page-faulted in on every call (27 ms, against 2.9 ms here; 0.58 against 1.73 ms at 640x480)."""
    p = F.pad(image, (2, 2, 2, 2), mode="reflect")
    x = p[..., :, :-4] + p[..., :, 4:] + 4.0 * (p[..., :, 1:-3] + p[..., :, 3:-1]) + 6.0 * p[..., :, 2:-2]
    y = x[..., :-4, :] + x[..., 4:, :] + 4.0 * (x[..., 1:-3, :] + x[..., 3:-1, :]) + 6.0 * x[..., 2:-2, :]
    return y.mul_(1.0 / 256.0)


def _half_level(image: torch.Tensor) -> torch.Tensor:
    """:func:`_binomial_blur5` then the bilinear resize to exactly half of an image with even sides, computed only
    at the output pixels: at half size each output pixel is the mean of the blurred pixels ``2i`` and ``2i + 1`` on
    each axis (``align_corners=False``), so the two steps are one separable 6-tap filter ``[1, 5, 10, 10, 5, 1] / 32``
    at stride 2 (the same numbers to float rounding, tested), rows first (whole contiguous rows) and then columns, on
    half and a quarter of the pixels instead of the whole image twice: the ``lite`` SobelNet's 1/2 level."""
    h, w = image.shape[-2:]
    p = F.pad(image, (2, 2, 2, 2), mode="reflect")

    def row(k: int) -> torch.Tensor:
        return p[..., k : k + h - 1 : 2, :]

    y = (row(0) + row(5)).add_(row(1) + row(4), alpha=5.0).add_(row(2) + row(3), alpha=10.0)

    def col(k: int) -> torch.Tensor:
        return y[..., :, k : k + w - 1 : 2]

    x = (col(0) + col(5)).add_(col(1) + col(4), alpha=5.0).add_(col(2) + col(3), alpha=10.0)
    return x.mul_(1.0 / 1024.0)


def pyramid_level_size(side: int, scale: float) -> int:
    """Side of the :func:`image_pyramid` level ``scale`` for an image side ``side`` (kornia's pyrdown rule)."""
    return _pyrdown_size(side, 1.0 / scale)


def _pyrdown_size(side, factor: float):
    """Output side of :func:`kornia.geometry.transform.pyrdown` for ``factor`` (its eager and ONNX-export rules)."""
    if isinstance(side, torch.SymInt) and torch.onnx.is_in_onnx_export():
        return torch.sym_int(side * (1.0 / factor))
    return int(float(side) / factor)


def image_pyramid(image: torch.Tensor, scales: Sequence[float]) -> list[torch.Tensor]:
    r"""Gaussian-blurred, downscaled copies of ``image`` (Sec. III.A: "before downscaling ... a Gaussian filter").

    Each level equals :func:`kornia.geometry.transform.pyrdown` of the full-resolution image with
    ``factor = 1 / scale`` (a 5x5 binomial blur, then a bilinear resize; tested to float rounding). pyrdown blurs
    with the same kernel whatever the factor, so the blur is computed once (separably) and resized to every level;
    a 1/2 level of an even-sided image when no other level needs the blur (the ``lite`` SobelNet's levels
    ``(1, 1/2)``) is computed at its own pixels only (:func:`_half_level`). A scale of 1 returns the image itself.

    Args:
        image: images to downscale.
        scales: scale of each level, e.g. ``(1, 1/sqrt(2), 1/2)``.

    Shape:
        - Input: :math:`(B, C, H, W)`
        - Output: list of :math:`(B, C, \lfloor H s \rfloor, \lfloor W s \rfloor)`
    """
    levels, blurred = [], None
    h, w = image.shape[-2:]
    # the blur's own pixels are needed only for a level other than 1 and an exact 1/2 of even sides
    half_alone = (h % 2 == 0 and w % 2 == 0 and not graph_capture()
                  and all(math.isclose(s, 1.0) or s == 0.5 for s in scales))
    for s in scales:
        if math.isclose(s, 1.0):
            levels.append(image)
            continue
        if half_alone:
            levels.append(_half_level(image))
            continue
        if blurred is None:
            blurred = _binomial_blur5(image)
        size = [_pyrdown_size(h, 1.0 / s), _pyrdown_size(w, 1.0 / s)]
        levels.append(F.interpolate(blurred, size=size, mode="bilinear", align_corners=False))
    return levels


def scaled_size(height: int, width: int, scale: float) -> tuple[int, int]:
    """The (H, W) of an image resized by ``scale`` for multi-scale extraction: each side rounded, at least 1."""
    return max(1, round(height * scale)), max(1, round(width * scale))


def rescale_image(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    r"""``image`` (B, C, H, W) resized to ``size`` for multi-scale extraction; the image itself at its own size.

    Bilinear with antialiasing (a triangle filter as wide as the scale factor) in one native pass: 0.7 ms for a
    640x480 image on 2 threads, against kornia's ``resize(antialias=True)`` whose separate Gaussian blur costs more;
    the pixel centres follow ``align_corners=False`` (:func:`level_to_image_xy`)."""
    if tuple(image.shape[-2:]) == tuple(size):
        return image
    return F.interpolate(image, size=size, mode="bilinear", antialias=True, align_corners=False)


def level_to_image_xy(xy: torch.Tensor, level_size: tuple[int, int], image_size: tuple[int, int]) -> torch.Tensor:
    r"""Pixel coordinates ``xy`` (..., 2) of a resized image of (H, W) ``level_size`` in the original image of
    ``image_size``: :math:`x = (x_l + 0.5)\,W / W_l - 0.5` (pixel centres, as :func:`rescale_image` resizes).

    Example:
        >>> level_to_image_xy(torch.tensor([[0.0, 0.0]]), (240, 320), (480, 640))
        tensor([[0.5000, 0.5000]])
    """
    sy, sx = image_size[0] / level_size[0], image_size[1] / level_size[1]
    return torch.stack([(xy[..., 0] + 0.5) * sx - 0.5, (xy[..., 1] + 0.5) * sy - 0.5], dim=-1)


def image_to_level_xy(xy: torch.Tensor, level_size: tuple[int, int], image_size: tuple[int, int]) -> torch.Tensor:
    """The inverse of :func:`level_to_image_xy`: original-image pixel coordinates in the resized image."""
    return level_to_image_xy(xy, image_size, level_size)


def bilinear_source_rows(in_rows: int, out_rows: int, a: int, e: int
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    r"""Source rows of output rows ``a..e-1`` when ``in_rows`` rows are resized to ``out_rows`` the way
    ``F.interpolate(mode="bilinear", align_corners=False)`` does it (half-pixel centres, clamped at 0).

    Returns:
        ``(y0, y1, w1)``: the two source rows of each output row and the weight of ``y1`` (``y0`` gets ``1 - w1``).
    """
    y = torch.arange(a, e, dtype=torch.float64)
    src = ((y + 0.5) * (in_rows / out_rows) - 0.5).clamp_min(0.0)
    y0 = src.floor().long().clamp_max(in_rows - 1)
    y1 = (y0 + 1).clamp_max(in_rows - 1)
    return y0, y1, (src - y0).to(torch.float32)


def resize_rows(rows: torch.Tensor, first: int, out_rows: int, out_width: int, a: int, e: int,
                in_rows: int) -> torch.Tensor:
    r"""Rows ``a..e-1`` of a bilinear resize (``align_corners=False``) of an ``in_rows``-row map to
    ``(out_rows, out_width)``, from the slice ``rows`` that starts at source row ``first`` and holds every source
    row those output rows read (:func:`bilinear_source_rows`). Equals the rows of the whole-map
    ``F.interpolate`` to float rounding (tested): the vertical blend is explicit, the horizontal one is
    ``F.interpolate`` on rows it keeps (a vertical scale of 1 copies rows exactly).

    Shape:
        - rows: :math:`(B, C, R, W_{in})`
        - Output: :math:`(B, C, e - a, W_{out})`
    """
    y0, y1, w1 = bilinear_source_rows(in_rows, out_rows, a, e)
    y0, y1 = (y0 - first).to(rows.device), (y1 - first).to(rows.device)
    w1 = w1.to(device=rows.device, dtype=rows.dtype).view(1, 1, -1, 1)
    blend = rows.index_select(2, y0) * (1.0 - w1) + rows.index_select(2, y1) * w1
    return F.interpolate(blend, size=(e - a, out_width), mode="bilinear", align_corners=False)


def pyramid_level_rows(image: torch.Tensor, scale: float, a: int, e: int) -> torch.Tensor:
    r"""Rows ``a..e-1`` of the :func:`image_pyramid` level ``scale`` of ``image``, computed from the image rows they
    need only (the blur's 2-row reach around the resize's source rows): for images too large to blur whole.

    Shape:
        - Input: :math:`(B, C, H, W)`
        - Output: :math:`(B, C, e - a, \lfloor W s \rfloor)`
    """
    h, w = image.shape[-2:]
    hl, wl = pyramid_level_size(h, scale), pyramid_level_size(w, scale)
    y0, y1, _ = bilinear_source_rows(h, hl, a, e)
    rows = halo_rows(int(y0[0]), int(y1[-1]) + 1, 2, h)  # blurred rows the resize reads, and the blur's 2-row reach
    blurred = rows.own(_binomial_blur5(image[..., rows.ra : rows.re, :]))  # reflect only at the true border
    return resize_rows(blurred, rows.a, hl, wl, a, e, h)


def row_strips(height: int, width: int, max_pixels: int) -> list[tuple[int, int]]:
    """Balanced row ranges ``[a, b)`` that cover ``0..height``, each of at most ``max_pixels`` pixels (one row at
    least).

    Example:
        >>> row_strips(10, 4, 16)
        [(0, 3), (3, 6), (6, 10)]
    """
    n = math.ceil(height / max(1, max_pixels // max(1, width)))
    return [(i * height // n, (i + 1) * height // n) for i in range(n)]


class Strip(NamedTuple):
    r"""One strip of a map computed in row strips: the rows ``[a, e)`` it owns and the rows ``[ra, re)`` it reads,
    its owned rows plus a halo on each side, within the map. Every strip path of the package (SobelNet's strips and
    streamed levels, the pyramid's rows, the detector's NMS, DesNet's map rows) is this one rule with its own halo:
    compute on rows ``ra..re-1``, keep :meth:`own`; padding at a strip's inner edges only reaches the halo.

    Example:
        >>> s = halo_rows(4, 8, 2, 10)
        >>> s, s.own(torch.arange(10.0)[2:10, None]).flatten().tolist()
        (Strip(a=4, e=8, ra=2, re=10), [4.0, 5.0, 6.0, 7.0])
    """

    a: int
    e: int
    ra: int
    re: int

    def own(self, x: torch.Tensor, dim: int = -2) -> torch.Tensor:
        """The owned rows of ``x``, a tensor that holds the rows ``ra..re-1`` along ``dim``."""
        return x.narrow(dim, self.a - self.ra, self.e - self.a)


def halo_rows(a: int, e: int, halo: int, height: int) -> Strip:
    """The :class:`Strip` that owns rows ``a..e-1`` of a ``height``-row map and reads ``halo`` more on each side."""
    return Strip(a, e, max(0, a - halo), min(height, e + halo))


def strips(height: int, width: int, max_pixels: int, halo: int = 0) -> list[Strip]:
    """The :func:`row_strips` of a ``height x width`` map (each owning at most ``max_pixels`` pixels), each reading
    ``halo`` rows more on each side (:func:`halo_rows`).

    Example:
        >>> [tuple(s) for s in strips(10, 4, 16, halo=1)]
        [(0, 3, 0, 4), (3, 6, 2, 7), (6, 10, 5, 10)]
    """
    return [halo_rows(a, e, halo, height) for a, e in row_strips(height, width, max_pixels)]


def _running_max(x: torch.Tensor, n: int, dim: int) -> torch.Tensor:
    """Max over every ``n`` consecutive entries along ``dim`` (valid positions only: ``size - n + 1`` of them), from
    maxima over spans doubled until the next would exceed ``n``; two overlapping spans then cover each window
    (``ceil(log2 n)`` elementwise maxima instead of ``n - 1``; exact, as max is)."""
    length = x.shape[dim] - n + 1
    m, span = x, 1
    while 2 * span <= n:
        m = torch.maximum(m.narrow(dim, 0, m.shape[dim] - span), m.narrow(dim, span, m.shape[dim] - span))
        span *= 2
    if span == n:  # n a power of two: the last doubling covered each window exactly
        return m.narrow(dim, 0, length)
    return torch.maximum(m.narrow(dim, 0, length), m.narrow(dim, n - span, length))


def strict_local_maxima(x: torch.Tensor, kernel_size: int) -> torch.Tensor:
    r"""Mask of the strict maxima of each odd ``kernel_size`` window: the rule of :func:`kornia.geometry.subpix.nms2d`.

    A position survives when it is greater than all other values of its window; the ``kernel_size // 2`` rows and
    columns at each border are never maxima. The mask is the same as ``nms2d(x, (k, k), mask_only=True)`` (tested);
    it is computed from separable running maxima (exact, as max is): the ``r = k // 2`` values left and right of
    each centre (one running maximum of ``r`` along the rows, read at two offsets), with the centre the maxima of
    the window's rows, then the ``r`` rows above and below (one running maximum of ``r`` of those, read at two
    offsets): 7 elementwise passes for k = 5 (0.6.14's four rectangles took 11; kornia's ``k * k - 1``
    comparisons 24), 3-6x faster than kornia on CPU at 640x480 and 1280x960 (docs/benchmarks.md).

    Args:
        x: response maps.
        kernel_size: odd window side, >= 3.

    Shape:
        - Input: :math:`(B, C, H, W)`
        - Output: :math:`(B, C, H, W)`, bool

    Example:
        >>> x = torch.zeros(1, 1, 7, 7); x[0, 0, 3, 3] = 1.0; x[0, 0, 3, 4] = 0.5
        >>> strict_local_maxima(x, 3).nonzero().tolist()
        [[0, 0, 3, 3]]
    """
    if kernel_size < 3 or kernel_size % 2 == 0:
        raise ValueError(f"kernel_size must be an odd number >= 3, got {kernel_size}")
    r = kernel_size // 2
    h, w = x.shape[-2:]
    mask = torch.zeros(x.shape, dtype=torch.bool, device=x.device)
    if h < kernel_size or w < kernel_size:
        return mask
    run = _running_max(x, r, 3)  # (.., H, W - r + 1): run[.., j] = max of x[.., j : j + r]
    sides = torch.maximum(run[..., : w - 2 * r], run[..., r + 1 :])  # left and right of the centre column j + r
    rows = torch.maximum(sides, x[..., r : w - r])  # the whole k-wide row around each centre column
    run = _running_max(rows, r, 2)  # (.., H - r + 1, W - 2r): maxima of r consecutive rows
    neighbours = torch.maximum(torch.maximum(run[..., : h - 2 * r, :], run[..., r + 1 :, :]),  # above, below
                               sides[..., r : h - r, :])
    mask[..., r : h - r, r : w - r] = x[..., r : h - r, r : w - r] > neighbours
    return mask


def graph_capture() -> bool:
    """True while torch.jit / torch.compile / torch.export / ONNX record a graph: the models then take their one
    shape-independent path (no row strips, no fused eager-only kernels)."""
    return (torch.jit.is_tracing() or torch.jit.is_scripting() or torch.compiler.is_compiling()
            or torch.onnx.is_in_onnx_export())


_HAS_POINTWISE_CONV = torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_convolution_pointwise")


def can_fuse(x: torch.Tensor, net: torch.nn.Module, zero_padding: bool = False) -> bool:
    """Whether :func:`fused_conv` applies to ``net``'s convolutions on ``x``: CPU float32 inference outside autocast
    and graph capture, with PyTorch's oneDNN pointwise-convolution op present; ``zero_padding``: the convolutions
    must also pad with zeros themselves (the op pads with zeros)."""
    if x.device.type != "cpu" or x.dtype != torch.float32 or graph_capture() or not _HAS_POINTWISE_CONV:
        return False
    if torch.is_grad_enabled() and (x.requires_grad or any(p.requires_grad for p in net.parameters())):
        return False
    if _autocast_on("cpu"):
        return False
    convs = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
    return all(m.weight.dtype == torch.float32 and (m.padding_mode == "zeros" or not zero_padding) for m in convs)


def fused_conv(x: torch.Tensor, conv: torch.nn.Conv2d, relu: bool, padding: int | None = None) -> torch.Tensor:
    """``conv(x)`` (zero ``padding``; default: the conv's own), followed by a ReLU when ``relu``, as one oneDNN op
    (the post-op kernel torch.compile emits on CPU): the same numbers (tested) without a separate pass over the
    output. Only where :func:`can_fuse` says so."""
    pad = list(conv.padding) if padding is None else [padding, padding]
    return torch.ops.mkldnn._convolution_pointwise(x, conv.weight, conv.bias, pad, conv.stride, conv.dilation,
                                                   conv.groups, "relu" if relu else "none", [], "")


def _all_finite(x: torch.Tensor) -> bool:
    """``isfinite(x).all()`` in one reduction: a sum is finite unless an element is NaN/Inf (or it overflows, which
    the exact check then rules out), ~40x cheaper than the elementwise test on a 640x480 image."""
    acc = torch.float64 if x.dtype == torch.float64 else torch.float32
    return bool(torch.isfinite(x.sum(dtype=acc))) or bool(torch.isfinite(x).all())


def check_image(image: torch.Tensor, name: str = "image", channels: int | None = 1,
                value_range: tuple[float, float] | None = (0.0, 1.0)) -> None:
    r"""Raise a clear error for anything a model cannot take: wrong type, rank, channels, dtype, an empty batch, too
    small, NaN/Inf, or values outside ``value_range`` (1e-3 tolerance; None: no range, e.g. for score maps).

    The range and finiteness come from one ``aminmax`` pass (NaN propagates into both, Inf into one)."""
    if not isinstance(image, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor of shape (B, 1, H, W), got {type(image).__name__}")
    if image.dim() != 4:
        raise ValueError(f"{name} must have shape (B, C, H, W) (4 dims), got {tuple(image.shape)}")
    if image.shape[0] == 0:
        raise ValueError(f"{name} is an empty batch (shape {tuple(image.shape)}): pass at least one image")
    if channels is not None and image.shape[1] != channels:
        raise ValueError(
            f"{name} must have {channels} channel(s), got {image.shape[1]} in shape {tuple(image.shape)}; "
            "convert RGB with kornia.color.rgb_to_grayscale"
        )
    if not image.is_floating_point():
        raise TypeError(f"{name} must be a floating point tensor in [0, 1], got dtype {image.dtype}")
    h, w = image.shape[-2:]
    if min(h, w) < min_image_size:
        raise ValueError(f"{name} is {h}x{w}; the pyramid and the stride-8 descriptor need at least "
                         f"{min_image_size}x{min_image_size} pixels")
    if value_range is None:
        if not _all_finite(image):
            raise ValueError(f"{name} contains NaN or Inf values")
        return
    lo, hi = (float(v) for v in torch.aminmax(image.detach()))
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} contains NaN or Inf values")
    if lo < value_range[0] - 1e-3 or hi > value_range[1] + 1e-3:
        raise ValueError(f"{name} values must be in [{value_range[0]:g}, {value_range[1]:g}], got min {lo:.3g}, "
                         f"max {hi:.3g}; divide 0..255 images by 255 (extract() takes uint8 as it is)")


def _autocast_on(device_type: str) -> bool:
    try:
        return bool(torch.is_autocast_enabled(device_type))
    except TypeError:  # torch < 2.4: no device argument
        return bool(torch.is_autocast_enabled() or torch.is_autocast_cpu_enabled())


def check_dtype(image: torch.Tensor, module: torch.nn.Module, name: str = "image") -> None:
    """Raise a clear TypeError when a floating ``image`` and ``module``'s parameters differ in dtype (outside
    autocast, which converts them itself), instead of torch's "Input type ... and bias type ... should be the same"
    from inside a convolution."""
    p = next(module.parameters(), None)
    if p is None or image.dtype == p.dtype or _autocast_on(image.device.type):
        return
    raise TypeError(f"{name} dtype {image.dtype} does not match the network's {p.dtype}: pass {p.dtype} images "
                    f"(image.to({p.dtype})) or convert the network (.to({image.dtype}))")


ArrayLike = Union[np.ndarray, torch.Tensor]


#: ITU-R BT.601 luma weights (R, G, B), as kornia.color.rgb_to_grayscale and OpenCV
_GRAY_WEIGHTS = torch.tensor([0.299, 0.587, 0.114])


def gray_size(image: object) -> tuple[int, int] | None:
    """The ``(H, W)`` of :func:`to_gray_tensor`'s output for ``image``, read from its shape alone (no pass over the
    pixels), so a caller can size work before converting; None where the shape alone says it is not an image
    (:func:`to_gray_tensor` then names the problem).

    Example:
        >>> import numpy as np
        >>> gray_size(np.zeros((48, 64, 3), np.uint8)), gray_size(torch.zeros(3, 48, 64)), gray_size("x")
        ((48, 64), (48, 64), None)
    """
    shape = getattr(image, "shape", None)
    if not isinstance(image, (np.ndarray, torch.Tensor)) or shape is None:
        return None
    if isinstance(image, np.ndarray) and len(shape) == 3 and shape[-1] in (1, 3, 4):  # HxWxC numpy layout
        return int(shape[0]), int(shape[1])
    if len(shape) in (2, 3) or (len(shape) == 4 and shape[0] == 1):
        return int(shape[-2]), int(shape[-1])
    return None


def to_gray_tensor(image: ArrayLike, channel_order: str = "rgb") -> torch.Tensor:
    r"""Turn one image of any common layout into a float (1, 1, H, W) grayscale tensor in [0, 1].

    Accepts numpy arrays or tensors, ``uint8`` (0..255) or float (0..1), shaped ``HxW``, ``HxWx1``, ``HxWx3``
    (numpy layout), ``1xHxW``, ``3xHxW`` (torch layout) or already ``1x1xHxW`` / ``1x3xHxW``. Three channels are
    RGB (kornia's, PIL's, ``kornia.io``'s order); ``channel_order="bgr"`` for OpenCV's ``cv2.imread`` order (read as
    RGB, a BGR photo's grey differs by up to 18.5 % of the range: the red and blue luma weights swapped).
    """
    if channel_order not in ("rgb", "bgr"):
        raise ValueError(f"channel_order must be 'rgb' or 'bgr', got {channel_order!r}")
    rgb = slice(0, 3) if channel_order == "rgb" else slice(2, None, -1)  # the colour channels in RGB order
    if isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] in (3, 4) \
            and min(image.shape[:2]) > 0:
        # the common case, an 8-bit RGB(A) array as read from disk: the grey from the 8-bit channels in three
        # passes (weights pre-scaled by 1/255), no float copy of the colour channels (a 3-wide matrix-vector product
        # of one was ~1.5x slower: 5.1 vs 3.3 ms at 1280x960, 2 threads), in row chunks of ~1 MP
        h, w = image.shape[:2]
        out = torch.empty(h, w, dtype=torch.float32)
        # a read-only array (np.asarray of a PIL image, a memory map) reaches torch as an 8-bit copy of the rows
        # (torch warns about sharing a non-writable array), a flipped view (``bgr[..., ::-1]``) too (torch takes no
        # negative strides)
        shared = image.flags.writeable and min(image.strides) >= 0
        channels = range(3)[rgb]
        weights = (_GRAY_WEIGHTS / 255.0).tolist()
        for a, e in row_strips(h, w, 1 << 20):
            rows = torch.from_numpy(image[a:e] if shared else np.array(image[a:e]))
            gray = torch.mul(rows[..., channels[0]], weights[0], out=out[a:e])
            gray.add_(rows[..., channels[1]], alpha=weights[1]).add_(rows[..., channels[2]], alpha=weights[2])
        return out.clamp_(0.0, 1.0)[None, None]
    if isinstance(image, np.ndarray):
        if image.dtype == object or not (np.issubdtype(image.dtype, np.number) or image.dtype == bool):
            raise TypeError(f"image array has unsupported dtype {image.dtype}")
        # a read-only array (np.asarray of a PIL image, a memory map) is copied: torch warns about sharing one
        t = torch.from_numpy(np.ascontiguousarray(image) if image.flags.writeable else np.array(image, order="C"))
        if t.dim() == 3 and t.shape[-1] in (1, 3, 4):  # HxWxC numpy layout
            t = t.permute(2, 0, 1)
    elif isinstance(image, torch.Tensor):
        t = image
    else:
        raise TypeError(f"image must be a numpy array or a torch.Tensor, got {type(image).__name__}")
    if t.dim() == 4:
        if t.shape[0] != 1:
            raise ValueError(f"extract() takes one image; got a batch of {t.shape[0]}: call the module on batches")
        t = t[0]
    if t.dim() == 2:
        t = t[None]
    if t.dim() != 3:
        raise ValueError(f"image must be HxW, HxWxC or CxHxW, got shape {tuple(image.shape)}")
    if t.shape[0] == 4:
        t = t[:3]
    if t.shape[0] not in (1, 3):
        raise ValueError(f"image must have 1 (gray) or 3 (RGB) channels, got shape {tuple(image.shape)}")
    if t.dtype == torch.uint8:
        t = t.float().div_(255.0)  # in place: one float copy of the image
    elif t.dtype == torch.bool:
        t = t.float()
    elif t.is_floating_point():
        t = t.float()
        if _all_finite(t) and t.numel() and float(t.max()) > 1.0 + 1e-3:
            raise ValueError(f"float image values must be in [0, 1], got max {float(t.max()):.3g}; "
                             "pass uint8 for 0..255 images")
    else:
        raise TypeError(f"image dtype {t.dtype} is not supported: use uint8 (0..255) or float (0..1)")
    if t.shape[0] == 3:
        if channel_order == "bgr":
            t = t.flip(0)
        w = _GRAY_WEIGHTS.to(dtype=t.dtype, device=t.device)
        t = (t * w[:, None, None]).sum(0, keepdim=True)
    return t[None]


def sample_descriptors(desc_map: torch.Tensor, keypoints: torch.Tensor, stride: int) -> torch.Tensor:
    r"""Bilinearly sample a dense descriptor map at keypoints and L2-normalise.

    Convention: keypoints are pixel coordinates ``(x, y)`` with the origin at the centre of the top-left pixel
    (kornia's LAF convention). A map of stride ``s`` made by stride-2 convolutions with "same" padding has its cell
    ``(i, j)`` centred on image pixel ``(s*j, s*i)``, so image point ``x`` is map point ``x / s``; we sample with
    ``align_corners=True`` in those map coordinates. Points outside the map are clamped to its border.

    Args:
        desc_map: dense descriptors.
        keypoints: pixel coordinates in the full-resolution image.
        stride: image pixels per map cell.

    Shape:
        - desc_map: :math:`(B, D, H_f, W_f)`
        - keypoints: :math:`(B, N, 2)`
        - Output: :math:`(B, N, D)`

    Example:
        >>> m = torch.arange(4.).view(1, 1, 2, 2)
        >>> sample_descriptors(m, torch.tensor([[[4.0, 0.0]]]), stride=8)  # half way between cells 0 and 1
        tensor([[[1.]]])
    """
    b, d, hf, wf = desc_map.shape
    xy = keypoints / float(stride)
    xy = torch.stack([xy[..., 0].clamp(0, wf - 1), xy[..., 1].clamp(0, hf - 1)], dim=-1)
    grid = normalize_pixel_coordinates(xy, hf, wf)  # (B,N,2) in [-1,1], align_corners=True convention
    out = F.grid_sample(desc_map, grid[:, :, None, :], mode="bilinear", align_corners=True)  # (B,D,N,1)
    out = out[..., 0].permute(0, 2, 1)
    return F.normalize(out, p=2, dim=-1)


def centroid_orientation(image: torch.Tensor, keypoints: torch.Tensor, radius: float = 15.0,
                         scale: torch.Tensor | None = None) -> torch.Tensor:
    r"""Orientation of each keypoint by its intensity centroid (Rosin 1999, as ORB), in kornia's LAF convention.

    The moments ``m10 = sum dx I`` and ``m01 = sum dy I`` over a disc of ``radius`` px (times ``scale`` per
    keypoint) about the keypoint's nearest pixel point at the centroid, ``phi = atan2(m01, m10)`` in image
    coordinates (y down). A LAF's patch x axis is the image direction ``(cos ori, -sin ori)``
    (:func:`kornia.feature.laf_from_center_scale_ori`), so the result is ``ori = -phi`` in degrees, within
    ``[-180, 180]``: the patch x axis points at the centroid, and turning the image counter-clockwise on screen by
    ``a`` degrees adds ``a`` (OpenCV's ``KeyPoint.angle`` is ``-ori mod 360``). The disc is summed row by row from
    prefix sums of ``I`` and ``x I`` along the rows (two gathers per row and keypoint, not one per pixel); with
    ``scale``, its rows are ``scale`` px apart and each spans its full scaled width. Pixels outside the image are
    clamped to its border. The prefix sums are float64 on the CPU (float32 on GPUs, where turning the image
    by 90 degrees moves an angle by up to ~0.1 degree).

    Args:
        image: gray images.
        keypoints: pixel coordinates ``(x, y)`` in ``image``.
        radius: disc radius in pixels at scale 1 (ORB: 15).
        scale: per-keypoint factor on the radius (``1 / s`` for keypoints found on the image resized by ``s``).

    Shape:
        - image: :math:`(B, 1, H, W)`
        - keypoints: :math:`(B, N, 2)`
        - scale: :math:`(B, N)`
        - Output: :math:`(B, N)`

    Example:
        >>> img = torch.zeros(1, 1, 64, 64); img[..., :, 40:] = 1.0  # bright on the right of the keypoint
        >>> centroid_orientation(img, torch.tensor([[[32.0, 32.0]]])).abs().round()
        tensor([[0.]])
        >>> centroid_orientation(img.transpose(-1, -2), torch.tensor([[[32.0, 32.0]]])).round()  # bright below
        tensor([[-90.]])
    """
    b, _, h, w = image.shape
    r = max(1, round(radius))
    dt = keypoints.dtype
    rows = torch.arange(-r, r + 1, device=image.device, dtype=dt)  # (R,) row offsets at scale 1
    half = (r * r - rows * rows).clamp_min(0).sqrt().floor()  # half-width of each row: the lattice disc
    acc = torch.float64 if image.device.type == "cpu" else torch.float32  # prefix sums of long rows: float64 on CPU
    img = image[:, 0].to(acc)
    xs = torch.arange(w, device=image.device, dtype=acc)
    zero = img.new_zeros(b, h, 1)
    p_i = torch.cat([zero, img.cumsum(-1)], -1).reshape(b, -1)  # (B, H * (W + 1)): row prefix sums of I
    p_xi = torch.cat([zero, (img * xs).cumsum(-1)], -1).reshape(b, -1)  # ... and of x I
    s = keypoints.new_ones(keypoints.shape[:-1]) if scale is None else scale.to(dt)
    c = keypoints.round()
    dy = (rows * s[..., None]).round()  # (B, N, R)
    a = (half * s[..., None]).floor()
    y = (c[..., 1:2] + dy).clamp(0, h - 1)
    x0 = (c[..., 0:1] - a).clamp(0, w - 1)
    x1 = (c[..., 0:1] + a).clamp(0, w - 1)
    base = (y * (w + 1)).long()
    lo, hi = (base + x0.long()).reshape(b, -1), (base + x1.long() + 1).reshape(b, -1)

    def span(p: torch.Tensor) -> torch.Tensor:
        return (p.gather(1, hi) - p.gather(1, lo)).reshape(dy.shape)

    s_i, s_xi = span(p_i), span(p_xi)
    m10 = (s_xi - c[..., 0:1].to(acc) * s_i).sum(-1)
    m01 = ((y - c[..., 1:2]).to(acc) * s_i).sum(-1)
    return -torch.rad2deg(torch.atan2(m01, m10)).to(dt)


def frame_points(lafs: torch.Tensor) -> torch.Tensor:
    r"""The centre of each LAF and the four points where its circle meets its axes: ``c``, ``c + a1``, ``c + a2``,
    ``c - a1``, ``c - a2`` with ``a1``, ``a2`` the columns of ``A`` (the images of the patch's x and y axes).

    They turn with the LAF's orientation and grow with its scale: sampled in this order from a dense map, they give
    a descriptor laid out in the keypoint's own frame (the rotation variant's, :class:`~kornia_sobelnet.feature.
    DesNetDescriptor`).

    Shape:
        - lafs: :math:`(B, N, 2, 3)`
        - Output: :math:`(B, N, 5, 2)`

    Example:
        >>> from kornia.feature import laf_from_center_scale_ori
        >>> laf = laf_from_center_scale_ori(torch.tensor([[[10.0, 20.0]]]), torch.full((1, 1, 1, 1), 2.0),
        ...                                 torch.tensor([[[90.0]]]))
        >>> frame_points(laf).round()[0, 0]  # x axis turned counter-clockwise: up on screen (y down)
        tensor([[10., 20.],
                [10., 18.],
                [12., 20.],
                [10., 22.],
                [ 8., 20.]])
    """
    c = lafs[..., 2]
    a1, a2 = lafs[..., 0], lafs[..., 1]
    return torch.stack([c, c + a1, c + a2, c - a1, c - a2], dim=-2)


def sample_descriptor_rows(desc_map: torch.Tensor, keypoints: torch.Tensor, stride: int) -> torch.Tensor:
    r""":func:`sample_descriptors` for many points, returned as contiguous rows: the same bilinear samples (same
    convention, same clamping), L2-normalised, computed from four ``index_select`` of the channels-last map's rows
    (a view of DesNet's map) instead of ``grid_sample``'s channel-first output and its transpose; equal to float
    rounding (tested), about 4x faster for the rotation variant's five points per keypoint.

    Shape:
        - desc_map: :math:`(B, D, H_f, W_f)`
        - keypoints: :math:`(B, N, 2)`
        - Output: :math:`(B, N, D)`, contiguous

    Example:
        >>> m = torch.arange(4.).view(1, 1, 2, 2)
        >>> sample_descriptor_rows(m, torch.tensor([[[4.0, 0.0]]]), stride=8)
        tensor([[[1.]]])
    """
    b, d, hf, wf = desc_map.shape
    rows = desc_map.permute(0, 2, 3, 1).reshape(b * hf * wf, d)  # a view for a channels-last map
    xy = keypoints / float(stride)
    px, py = xy[..., 0].clamp(0, wf - 1), xy[..., 1].clamp(0, hf - 1)
    x0, y0 = px.floor().clamp(max=max(wf - 2, 0)), py.floor().clamp(max=max(hf - 2, 0))
    fx, fy = (px - x0).reshape(-1, 1), (py - y0).reshape(-1, 1)
    x0, y0 = x0.long(), y0.long()
    x1, y1 = (x0 + 1).clamp(max=wf - 1), (y0 + 1).clamp(max=hf - 1)
    base = (torch.arange(b, device=keypoints.device) * (hf * wf))[:, None]

    def at(y: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return rows.index_select(0, (base + y * wf + x).reshape(-1))

    top = torch.lerp(at(y0, x0), at(y0, x1), fx)
    out = torch.lerp(top, torch.lerp(at(y1, x0), at(y1, x1), fx), fy)
    return F.normalize(out, p=2, dim=-1).reshape(*keypoints.shape[:-1], d)
