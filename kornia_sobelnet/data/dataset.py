r"""A folder of photos (searched recursively) as a dataset of homographic training pairs."""

from __future__ import annotations

import importlib.resources
import warnings
from pathlib import Path

import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from ..io import IMAGE_SUFFIXES, read_image
from .homographic import PairConfig, make_pair
from .stream import stream_seed

__all__ = ["list_images", "sample_images_root", "HomographicPairs"]


def sample_images_root() -> Path:
    """The photos shipped with the package (default training data for a quick run)."""
    return Path(str(importlib.resources.files("kornia_sobelnet").joinpath("assets")))


def list_images(root: str | Path) -> list[Path]:
    """All image files under ``root`` (recursive), sorted; raises if there are none."""
    root = Path(root).expanduser()
    if not root.is_dir():
        raise FileNotFoundError(f"data.root is not a folder: {root}")
    files = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise FileNotFoundError(f"no images ({', '.join(IMAGE_SUFFIXES)}) found under {root}")
    return files


class HomographicPairs(Dataset):
    r"""Each item is a pair made by :func:`~kornia_sobelnet.data.homographic.make_pair` from one photo.

    Args:
        files: image paths.
        crop: (H, W) of the training crop; smaller photos are upscaled to cover it.
        min_size: photos whose shorter side is below this are skipped with a warning (paper: 480 on COCO).
        cfg: transformation ranges.
        seed: an int makes item ``i`` always the same pair, drawn from a generator seeded by (seed, i); None draws
            from the global generator. Indices past ``length`` are allowed (the training keys of
            :class:`~kornia_sobelnet.data.stream.EpochSampler`, ``epoch * length + i``): index ``i`` uses file
            ``(i % length) % len(files)`` and its own seed, so every epoch gets new pairs of the same files.
        length: items per epoch (default: one per file); with few files, repeat them.
    """

    def __init__(self, files: list[Path], crop: tuple[int, int] = (240, 320), min_size: int = 0,
                 cfg: PairConfig | None = None, seed: int | None = None, length: int | None = None) -> None:
        if not files:
            raise ValueError("HomographicPairs needs at least one image file")
        self.files = list(files)
        self.crop = (int(crop[0]), int(crop[1]))
        self.min_size = int(min_size)
        self.cfg = cfg or PairConfig()
        self.seed = seed
        self.length = int(length) if length else len(self.files)
        self._bad: set[int] = set()

    def __len__(self) -> int:
        return self.length

    def _load(self, i: int) -> torch.Tensor | None:
        path = self.files[i]
        try:
            rgb = read_image(path)
        except (ValueError, FileNotFoundError, OSError) as e:
            warnings.warn(f"skipping unreadable image {path}: {e}", stacklevel=2)
            return None
        if min(rgb.shape[-2:]) < self.min_size:
            warnings.warn(f"skipping {path}: {rgb.shape[-2]}x{rgb.shape[-1]} is below min_size={self.min_size}",
                          stacklevel=2)
            return None
        return rgb

    def has_usable_image(self) -> bool:
        """Whether some file loads and is large enough (stops at the first; the others are skipped as in training)."""
        return any(i not in self._bad and self._load(i) is not None for i in range(len(self.files)))

    def _crop(self, rgb: torch.Tensor, g: torch.Generator) -> torch.Tensor:
        ch, cw = self.crop
        h, w = rgb.shape[-2:]
        s = max(ch / h, cw / w)
        if s > 1.0:  # upscale so the crop fits
            rgb = F.interpolate(rgb[None], size=(max(ch, round(h * s)), max(cw, round(w * s))), mode="bilinear",
                                align_corners=False)[0]
            h, w = rgb.shape[-2:]
        y = int(torch.randint(0, h - ch + 1, (), generator=g))
        x = int(torch.randint(0, w - cw + 1, (), generator=g))
        return rgb[:, y : y + ch, x : x + cw]

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        g = torch.Generator()
        if self.seed is not None:
            g.manual_seed(stream_seed(self.seed, index))
        else:
            g.manual_seed(int(torch.randint(0, 2**62, ())))
        n = len(self.files)
        for attempt in range(n):
            i = (index % self.length + attempt) % n
            if i in self._bad:
                continue
            rgb = self._load(i)
            if rgb is None:
                self._bad.add(i)
                continue
            return make_pair(self._crop(rgb, g), self.cfg, g)
        raise RuntimeError(f"none of the {n} images could be used (all unreadable or below min_size={self.min_size})")
