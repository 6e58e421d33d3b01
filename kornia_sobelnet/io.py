r"""Image files in and out, through kornia's own reader/writer (kornia-rs): no extra imaging dependency."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from kornia.io import ImageLoadType, load_image, write_image

__all__ = ["IMAGE_SUFFIXES", "check_image_file", "read_gray", "read_image", "read_image_u8", "write_rgb"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".webp", ".bmp", ".ppm", ".pgm")


def read_image(path: str | Path) -> torch.Tensor:
    """RGB float (3, H, W) in [0, 1]; 8- and 16-bit files (16-bit PNG / TIFF, common in robotics and microscopy,
    are scaled by 1/65535), grey or RGB(A). A missing, unreadable or non-image path raises an error that names it."""
    path = check_image_file(path)
    try:
        return load_image(path, ImageLoadType.RGB32)
    except Exception as e:  # kornia-rs raises bare Exceptions for undecodable files
        if "uint16" in str(e):
            return _read_16bit(path)
        raise ValueError(f"cannot read image {path}: {e}") from None


def check_image_file(path: str | Path) -> Path:
    """``Path(path)`` if it names an existing file; a folder or a missing file raises an error that names it."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a folder, not an image file")
    if not path.is_file():
        raise FileNotFoundError(f"image file not found: {path}")
    return path


def _read_16bit(path: Path) -> torch.Tensor:
    import kornia_rs

    try:
        a = kornia_rs.read_image(str(path))
    except Exception as e:
        raise ValueError(f"cannot read 16-bit image {path}: {e}") from None
    t = torch.from_numpy(np.asarray(a, dtype=np.float32) / 65535.0).permute(2, 0, 1)
    if t.shape[0] == 1:
        t = t.expand(3, -1, -1)
    return t[:3].contiguous()


def read_image_u8(path: str | Path) -> np.ndarray:
    """8-bit RGB ``HxWx3`` numpy array, as a user holds an image read from disk (16-bit files are rounded)."""
    path = check_image_file(path)
    try:
        t = load_image(path, ImageLoadType.RGB8)  # decoded straight to 8 bits: no float round trip
    except Exception:  # 16-bit or undecodable: read_image scales 16 bits or raises the error that names the file
        t = (read_image(path) * 255).round().to(torch.uint8)
    return np.ascontiguousarray(t.permute(1, 2, 0).numpy())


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
