r"""Pictures of matches, drawn with torch only (no plotting dependency)."""

from __future__ import annotations

import torch

__all__ = ["draw_matches"]


def _line(canvas: torch.Tensor, p0: torch.Tensor, p1: torch.Tensor, color: torch.Tensor) -> None:
    n = int(torch.ceil((p1 - p0).abs().max()).item()) + 1
    t = torch.linspace(0, 1, n)
    pts = (p0[None] + t[:, None] * (p1 - p0)[None]).round().long()
    h, w = canvas.shape[-2:]
    ok = (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)
    pts = pts[ok]
    canvas[:, pts[:, 1], pts[:, 0]] = color[:, None]


def draw_matches(img0: torch.Tensor, img1: torch.Tensor, kp0: torch.Tensor, kp1: torch.Tensor,
                 inliers: torch.Tensor | None = None, max_lines: int = 300) -> torch.Tensor:
    """Side-by-side RGB picture (3, H, W0 + W1) of two images with lines for matches: green inliers, red others.

    ``img0``/``img1`` are (3, H, W) or (1, H, W) floats in [0, 1]; ``kp0``/``kp1`` matched (K, 2) pixel points.
    At most ``max_lines`` evenly spaced matches are drawn so the picture stays readable.
    """
    imgs = [i.expand(3, -1, -1) if i.shape[0] == 1 else i for i in (img0, img1)]
    h = max(i.shape[1] for i in imgs)
    w0 = imgs[0].shape[2]
    canvas = torch.zeros(3, h, w0 + imgs[1].shape[2])
    canvas[:, : imgs[0].shape[1], :w0] = imgs[0].float().cpu()
    canvas[:, : imgs[1].shape[1], w0:] = imgs[1].float().cpu()
    canvas = canvas * 0.8
    k = kp0.shape[0]
    if inliers is None:
        inliers = torch.ones(k, dtype=torch.bool)
    order = torch.linspace(0, k - 1, min(k, max_lines)).round().long() if k else torch.empty(0, dtype=torch.long)
    green, red = torch.tensor([0.1, 1.0, 0.2]), torch.tensor([1.0, 0.15, 0.1])
    off = torch.tensor([float(w0), 0.0])
    for i in order.tolist():
        _line(canvas, kp0[i].float().cpu(), kp1[i].float().cpu() + off, green if bool(inliers[i]) else red)
    return canvas
