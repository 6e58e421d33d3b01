r"""Self-supervised training pairs (Sec. IV.B): photometric changes, then homography, rotation and rescale.

All with kornia ops: :func:`kornia.enhance.adjust_brightness` / ``adjust_contrast`` / ``adjust_hue`` (HSV hue, as
Key.Net), :func:`kornia.geometry.transform.get_perspective_transform` and ``warp_perspective``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from kornia.color import rgb_to_grayscale
from kornia.enhance import adjust_brightness, adjust_contrast, adjust_hue
from kornia.geometry.transform import get_perspective_transform, warp_perspective

__all__ = ["PairConfig", "sample_homography", "photometric", "make_pair"]


@dataclass
class PairConfig:
    """Ranges of the random transformations (paper values as defaults)."""

    perspective: float = 0.15  # corners move up to +-15% of width / height
    rotation: float = 90.0  # degrees, uniform in [-rotation, rotation]; 0 disables (DesNet stage)
    scale: tuple[float, float] = (0.85, 1.15)
    brightness: float = 0.2  # additive, uniform in [-b, b]
    contrast: tuple[float, float] = (0.7, 1.3)
    hue: float = 0.1  # radians * (1/pi): factor in [-hue*pi, hue*pi]


def _u(g: torch.Generator, lo: float, hi: float) -> float:
    return float(lo + (hi - lo) * torch.rand((), generator=g))


def sample_homography(h: int, w: int, cfg: PairConfig, g: torch.Generator) -> torch.Tensor:
    r"""Random (3, 3) homography in pixel coordinates: corner perturbation, then rotation, then rescale.

    Rotation and rescale are about the image centre, so the warped image stays mostly in view.
    """
    src = torch.tensor([[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]])
    jitter = torch.stack([
        torch.tensor([_u(g, -cfg.perspective, cfg.perspective) * w for _ in range(4)]),
        torch.tensor([_u(g, -cfg.perspective, cfg.perspective) * h for _ in range(4)]),
    ], dim=1)
    hp = get_perspective_transform(src[None], (src + jitter)[None])[0]
    theta = math.radians(_u(g, -cfg.rotation, cfg.rotation)) if cfg.rotation > 0 else 0.0
    s = _u(g, *cfg.scale)
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    c, si = math.cos(theta) * s, math.sin(theta) * s
    rs = torch.tensor([[c, -si, cx - c * cx + si * cy], [si, c, cy - si * cx - c * cy], [0.0, 0.0, 1.0]])
    hm = rs @ hp
    return hm / hm[2, 2]


def photometric(rgb: torch.Tensor, cfg: PairConfig, g: torch.Generator) -> torch.Tensor:
    """Random contrast, brightness and hue change of an RGB (3, H, W) image in [0, 1]."""
    x = adjust_contrast(rgb[None], _u(g, *cfg.contrast))
    x = adjust_brightness(x, _u(g, -cfg.brightness, cfg.brightness))
    if cfg.hue > 0:
        x = adjust_hue(x, _u(g, -cfg.hue, cfg.hue) * math.pi)
    return x[0].clamp(0, 1)


def make_pair(rgb: torch.Tensor, cfg: PairConfig, g: torch.Generator) -> dict[str, torch.Tensor]:
    r"""One training sample from an RGB crop (3, H, W).

    Returns ``image0``, ``image1`` (1, H, W) gray; ``H`` (3, 3) with ``x1 ~ H x0``; ``valid0`` / ``valid1``
    (1, H, W): pixels of each view that the other view also sees.
    """
    _, h, w = rgb.shape
    img0 = rgb_to_grayscale(photometric(rgb, cfg, g))
    img1_src = rgb_to_grayscale(photometric(rgb, cfg, g))
    hm = sample_homography(h, w, cfg, g)
    img1 = warp_perspective(img1_src[None], hm[None], (h, w), align_corners=True)[0]
    ones = torch.ones(1, 1, h, w)
    valid1 = (warp_perspective(ones, hm[None], (h, w), align_corners=True)[0] > 0.999).float()
    valid0 = (warp_perspective(ones, torch.linalg.inv(hm)[None], (h, w), align_corners=True)[0] > 0.999).float()
    return {"image0": img0, "image1": img1, "H": hm, "valid0": valid0, "valid1": valid1}
