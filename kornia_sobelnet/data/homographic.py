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
from kornia.filters import gaussian_blur2d
from kornia.geometry.transform import get_perspective_transform, warp_perspective

__all__ = ["PairConfig", "blur_and_noise", "make_pair", "photometric", "sample_homography"]


@dataclass
class PairConfig:
    """Ranges of the random transformations (paper values as defaults)."""

    perspective: float = 0.15  # corners move up to +-15% of width / height
    rotation: float = 90.0  # degrees, uniform in [-rotation, rotation]; 0 disables (DesNet stage)
    scale: tuple[float, float] = (0.85, 1.15)
    brightness: float = 0.2  # additive, uniform in [-b, b]
    contrast: tuple[float, float] = (0.7, 1.3)
    hue: float = 0.1  # radians * (1/pi): factor in [-hue*pi, hue*pi]
    gamma: float = 1.0  # gamma in [1/gamma, gamma] (log-uniform); 1 disables
    blur: float = 0.0  # Gaussian blur sigma uniform in [0, blur] px (none below 0.3); 0 disables
    noise: float = 0.0  # Gaussian noise sigma uniform in [0, noise] (image in [0, 1]); 0 disables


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


def blur_and_noise(x: torch.Tensor, blur_sigma: float, noise_sigma: float, g: torch.Generator) -> torch.Tensor:
    """Gaussian blur (skipped below sigma 0.3) then additive Gaussian noise drawn from ``g``, of (C, H, W)."""
    if blur_sigma >= 0.3:
        k = 2 * math.ceil(3 * blur_sigma) + 1
        x = gaussian_blur2d(x[None], (k, k), (blur_sigma, blur_sigma), border_type="reflect")[0]
    if noise_sigma > 0:
        x = x + noise_sigma * torch.randn(x.shape, generator=g)
    return x


def photometric(rgb: torch.Tensor, cfg: PairConfig, g: torch.Generator) -> torch.Tensor:
    """Random contrast, brightness and hue change of an RGB (3, H, W) image in [0, 1], then (where enabled in
    ``cfg``) gamma, blur and noise."""
    x = adjust_contrast(rgb[None], _u(g, *cfg.contrast))
    x = adjust_brightness(x, _u(g, -cfg.brightness, cfg.brightness))
    if cfg.hue > 0:
        x = adjust_hue(x, _u(g, -cfg.hue, cfg.hue) * math.pi)
    x = x[0].clamp(0, 1)
    if cfg.gamma > 1:
        x = x ** math.exp(_u(g, -1, 1) * math.log(cfg.gamma))
    if cfg.blur > 0 or cfg.noise > 0:
        x = blur_and_noise(x, _u(g, 0, cfg.blur), _u(g, 0, cfg.noise), g).clamp(0, 1)
    return x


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
