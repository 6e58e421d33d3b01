r"""Low-level operations shared by the models, the losses and the benchmarks.

Everything here is a pure function of tensors built on kornia's filters and geometry. Imports flow one way:
``ops`` -> ``sobelnet`` / ``desnet`` -> ``detector`` -> ``feature`` -> ``losses`` -> ``training`` -> ``cli``.
"""

from __future__ import annotations

import math
from typing import Sequence, Union

import numpy as np
import torch
import torch.nn.functional as F
from kornia.filters import spatial_gradient
from kornia.geometry.conversions import normalize_pixel_coordinates
from kornia.geometry.transform import pyrdown

__all__ = [
    "sobel_magnitude",
    "image_pyramid",
    "check_image",
    "to_gray_tensor",
    "sample_descriptors",
    "min_image_size",
]

#: Smallest side SobelNet / DesNet accept: the 1/2 pyramid level and the stride-8 descriptor map need >= 2 cells.
min_image_size: int = 16


def sobel_magnitude(image: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    r"""Sobel edge magnitude, eq. (1) of the paper.

    :math:`\sqrt{filter\_x^2(img) + filter\_y^2(img)}` with the unnormalised 3x3 Sobel kernels of eq. (1), computed
    with :func:`kornia.filters.spatial_gradient` (replicate padding). ``eps`` keeps the square root differentiable
    on flat regions.

    Args:
        image: grayscale images.
        eps: added under the square root.

    Shape:
        - Input: :math:`(B, 1, H, W)`
        - Output: :math:`(B, 1, H, W)`

    Example:
        >>> img = torch.zeros(1, 1, 8, 8); img[..., 4:] = 1.0
        >>> sobel_magnitude(img)[0, 0, 4, 3:5]
        tensor([4.0000, 4.0000])
    """
    grad = spatial_gradient(image, mode="sobel", order=1, normalized=False)  # (B,C,2,H,W)
    return torch.sqrt(grad.pow(2).sum(dim=2) + eps)


def image_pyramid(image: torch.Tensor, scales: Sequence[float]) -> list[torch.Tensor]:
    r"""Gaussian-blurred, downscaled copies of ``image`` (Sec. III.A: "before downscaling ... a Gaussian filter").

    Each level is made from the full-resolution image with :func:`kornia.geometry.transform.pyrdown`, which blurs
    with a 5x5 Gaussian and then resizes by ``factor = 1 / scale``. A scale of 1 returns the image itself.

    Args:
        image: images to downscale.
        scales: scale of each level, e.g. ``(1, 1/sqrt(2), 1/2)``.

    Shape:
        - Input: :math:`(B, C, H, W)`
        - Output: list of :math:`(B, C, \lfloor H s \rfloor, \lfloor W s \rfloor)`
    """
    levels = []
    for s in scales:
        if math.isclose(s, 1.0):
            levels.append(image)
        else:
            levels.append(pyrdown(image, border_type="reflect", align_corners=False, factor=1.0 / s))
    return levels


def check_image(image: torch.Tensor, name: str = "image", channels: int | None = 1) -> None:
    r"""Raise a clear error for anything a model cannot take: wrong type, rank, channels, dtype, size, NaN/Inf."""
    if not isinstance(image, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor of shape (B, 1, H, W), got {type(image).__name__}")
    if image.dim() != 4:
        raise ValueError(f"{name} must have shape (B, C, H, W) (4 dims), got {tuple(image.shape)}")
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
    if not bool(torch.isfinite(image).all()):
        raise ValueError(f"{name} contains NaN or Inf values")


ArrayLike = Union[np.ndarray, torch.Tensor]


def to_gray_tensor(image: ArrayLike) -> torch.Tensor:
    r"""Turn one image of any common layout into a float (1, 1, H, W) grayscale tensor in [0, 1].

    Accepts numpy arrays or tensors, ``uint8`` (0..255) or float (0..1), shaped ``HxW``, ``HxWx1``, ``HxWx3``
    (RGB, numpy layout), ``1xHxW``, ``3xHxW`` (torch layout) or already ``1x1xHxW`` / ``1x3xHxW``.
    """
    if isinstance(image, np.ndarray):
        if image.dtype == object or not (np.issubdtype(image.dtype, np.number) or image.dtype == bool):
            raise TypeError(f"image array has unsupported dtype {image.dtype}")
        t = torch.from_numpy(np.ascontiguousarray(image))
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
        t = t.float() / 255.0
    elif t.dtype == torch.bool:
        t = t.float()
    elif t.is_floating_point():
        t = t.float()
        if bool(torch.isfinite(t).all()) and t.numel() and float(t.max()) > 1.0 + 1e-3:
            raise ValueError(f"float image values must be in [0, 1], got max {float(t.max()):.3g}; "
                             "pass uint8 for 0..255 images")
    else:
        raise TypeError(f"image dtype {t.dtype} is not supported: use uint8 (0..255) or float (0..1)")
    if t.shape[0] == 3:
        w = torch.tensor([0.299, 0.587, 0.114], dtype=t.dtype, device=t.device)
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
