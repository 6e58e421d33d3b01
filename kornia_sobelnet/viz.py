r"""Pictures of matches, drawn with torch only (no plotting dependency)."""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["draw_matches", "draw_sparse_model"]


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


def draw_sparse_model(points: np.ndarray, poses: dict, size: int = 800) -> torch.Tensor:
    """Top view (3, size, size) of a sparse model: points grey, camera centres red with their viewing direction.

    "Top" is along the cameras' mean up axis (their image y axes point down), so a scene taken by upright
    cameras looks as a map of it would. ``points`` (P, 3); ``poses`` name -> (R world->camera, centre).
    """
    canvas = torch.ones(3, size, size)
    if not poses:
        return canvas
    rs = np.stack([r for r, _ in poses.values()])
    cs = np.stack([c for _, c in poses.values()])
    up = -rs[:, 1].mean(0)
    up /= np.linalg.norm(up) + 1e-12
    fwd = rs[:, 2].mean(0)
    fwd -= up * (fwd @ up)
    fwd /= np.linalg.norm(fwd) + 1e-12
    side = np.cross(fwd, up)
    basis = np.stack([side, fwd])  # x right, y away from the cameras (up in the picture)
    p2 = (points - cs.mean(0)) @ basis.T if len(points) else np.zeros((0, 2))
    c2 = (cs - cs.mean(0)) @ basis.T
    every = np.concatenate([p2, c2])
    lo, hi = (np.percentile(every, 2, axis=0), np.percentile(every, 98, axis=0)) if len(p2) > 50 else \
        (every.min(0), every.max(0))
    lo, hi = np.minimum(lo, c2.min(0)), np.maximum(hi, c2.max(0))
    scale = 0.9 * size / max(float((hi - lo).max()), 1e-9)
    mid = (lo + hi) / 2

    def px(q: np.ndarray) -> torch.Tensor:
        xy = (q - mid) * scale
        return torch.from_numpy(np.stack([size / 2 + xy[:, 0], size / 2 - xy[:, 1]], 1)).float()

    if len(p2):
        pp = px(p2).round().long()
        ok = (pp >= 0).all(1) & (pp < size).all(1)
        pp = pp[ok]
        canvas[:, pp[:, 1], pp[:, 0]] = torch.tensor([0.35, 0.35, 0.35])[:, None]
    red = torch.tensor([0.85, 0.1, 0.1])
    look = (rs[:, 2] @ basis.T)
    look /= np.linalg.norm(look, axis=1, keepdims=True) + 1e-12
    for c, d in zip(px(c2), look):
        tip = c + torch.tensor([d[0], -d[1]], dtype=torch.float32) * size * 0.04
        _line(canvas, c, tip, red)
        for dx in range(-3, 4):
            for dy in range(-3, 4):
                x, y = int(c[0]) + dx, int(c[1]) + dy
                if 0 <= x < size and 0 <= y < size:
                    canvas[:, y, x] = red
    return canvas
