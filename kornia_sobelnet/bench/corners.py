r"""A synthetic detector check with known answers: rendered polygons and their corners.

Flat grey polygons (3 to 5 sides, random grey levels, overlapping) on a grey background, anti-aliased by 4x4
supersampling; the ground truth is every polygon vertex (a vertex hidden under a later polygon is still counted, so
recall has a ceiling below 1). A detector is asked for as many keypoints as there are vertices (NMS 5, border 4);
**corner precision** is the share of its keypoints within ``radius`` px of a vertex, **recall** the share of vertices
with a keypoint that close, **error** the mean distance of those hits. It tells whether training taught SobelNet
*corners* rather than edges -- the Gaussian loss's stated aim (Sec. III.C) -- independently of any photo set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..detector import detect_keypoints

__all__ = ["render_polygons", "CornerScore", "corner_scores"]


def render_polygons(seed: int, height: int = 240, width: int = 320, polygons: int = 6, supersample: int = 4
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """A (1, 1, H, W) image in [0, 1] of random convex polygons and their vertices (K, 2) in pixel coordinates
    (the centre of the top-left pixel at (0, 0))."""
    g = torch.Generator().manual_seed(seed)

    def u(lo: float, hi: float) -> float:
        return lo + (hi - lo) * float(torch.rand(1, generator=g))

    ss = supersample
    y, x = torch.meshgrid((torch.arange(height * ss) + 0.5) / ss - 0.5, (torch.arange(width * ss) + 0.5) / ss - 0.5,
                          indexing="ij")
    img = torch.full((height * ss, width * ss), 0.5)
    vertices = []
    for _ in range(polygons):
        cx, cy, r = u(40, width - 40), u(40, height - 40), u(18, 38)
        k = int(torch.randint(3, 6, (1,), generator=g))
        a0 = u(0, 2 * math.pi)
        angles = sorted(a0 + 2 * math.pi * (i + u(0, 0.3)) / k for i in range(k))
        pts = [(cx + r * math.cos(a), cy + r * math.sin(a)) for a in angles]
        inside = torch.ones_like(img, dtype=torch.bool)
        for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1]):
            inside &= ((x1 - x0) * (y - y0) - (y1 - y0) * (x - x0)) >= 0
        img[inside] = u(0.1, 0.9)
        vertices += pts
    img = img.view(height, ss, width, ss).mean(dim=(1, 3))
    return img[None, None], torch.tensor(vertices)


@dataclass
class CornerScore:
    precision: float
    recall: float
    error: float  # px, mean over hits


@torch.no_grad()
def corner_scores(score_fn, images: int = 10, radius: float = 2.0) -> CornerScore:
    """:class:`CornerScore` of ``score_fn`` (a (B, 1, H, W) image -> score map callable, e.g. a SobelNet) over
    ``images`` rendered scenes (seeds 0..images-1)."""
    prec, rec, err = [], [], []
    for seed in range(images):
        img, corners = render_polygons(seed)
        kp = detect_keypoints(score_fn(img), num_features=len(corners), nms_size=5, border=4)
        xy = kp.xy[0][kp.mask[0]]
        if len(xy) == 0:
            prec.append(0.0)
            rec.append(0.0)
            continue
        d = torch.cdist(xy, corners)
        near = d.min(dim=1).values
        prec.append(float((near <= radius).float().mean()))
        rec.append(float((d.min(dim=0).values <= radius).float().mean()))
        err += near[near <= radius].tolist()
    return CornerScore(sum(prec) / len(prec), sum(rec) / len(rec), sum(err) / len(err) if err else float("nan"))
