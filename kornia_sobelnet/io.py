r"""Image files in and out, through kornia's own reader/writer (kornia-rs): no extra imaging dependency."""

from __future__ import annotations

from pathlib import Path

import torch
from kornia.io import ImageLoadType, load_image, write_image

__all__ = ["read_image", "read_gray", "write_rgb", "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".webp", ".bmp", ".ppm", ".pgm")


def read_image(path: str | Path) -> torch.Tensor:
    """RGB float (3, H, W) in [0, 1]; a missing or unreadable file raises an error that names it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"image file not found: {path}")
    try:
        return load_image(path, ImageLoadType.RGB32)
    except Exception as e:  # kornia-rs raises bare Exceptions for undecodable files
        raise ValueError(f"cannot read image {path}: {e}") from None


def read_gray(path: str | Path) -> torch.Tensor:
    """Grayscale float (1, 1, H, W) in [0, 1]."""
    from kornia.color import rgb_to_grayscale

    return rgb_to_grayscale(read_image(path))[None]


def write_rgb(path: str | Path, image: torch.Tensor) -> Path:
    """Write an RGB float (3, H, W) in [0, 1] or uint8 image to PNG/JPEG, creating the folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if image.is_floating_point():
        image = (image.clamp(0, 1) * 255).round().to(torch.uint8)
    write_image(path, image.contiguous().cpu())
    return path
