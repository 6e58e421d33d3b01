r"""Choosing the training positions of DesNet (Sec. IV.C): keypoint candidates at least ``min_distance`` apart."""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["greedy_min_distance", "sample_positions"]


def greedy_min_distance(xy: torch.Tensor, n: int, min_distance: float) -> torch.Tensor:
    """Indices of up to ``n`` points of ``xy`` (K, 2), taken in the given order, pairwise >= ``min_distance`` apart.

    Greedy: the next point not within ``min_distance`` of one already taken. Only the distances of the taken points
    to all others are computed (O(n K), float64): 0.2.x built the whole K x K distance matrix (K = 4096: 134 MB and
    most of a descriptor training step's sampling time) for the same indices (tested)."""
    if xy.shape[0] == 0 or n <= 0:
        return torch.empty(0, dtype=torch.long)
    pts = xy.detach().double().cpu().numpy()
    blocked = np.zeros(pts.shape[0], dtype=bool)
    keep: list[int] = []
    i, limit = 0, float(min_distance) ** 2
    while len(keep) < n:
        free = np.flatnonzero(~blocked[i:])
        if free.size == 0:
            break
        i += int(free[0])
        keep.append(i)
        blocked |= ((pts - pts[i]) ** 2).sum(axis=1) < limit
        i += 1
    return torch.tensor(keep, dtype=torch.long)


def sample_positions(norm_score: torch.Tensor, valid: torch.Tensor, n: int = 40, min_distance: float = 7.0,
                     alpha: float = 0.1, mode: str = "candidates", generator: torch.Generator | None = None,
                     max_pool: int = 4096) -> torch.Tensor:
    r"""Up to ``n`` pixel positions (M, 2) ``(x, y)`` at least ``min_distance`` px apart, inside ``valid``.

    ``mode="candidates"`` (the paper): positions whose normalised SobelNet score exceeds ``alpha``. If fewer than
    ``n`` such positions can be spaced out, the rest is filled with random valid positions (still spaced), so the
    circle loss always sees as many pairs as the image allows; ``M < n`` only when the valid area itself is too
    small. ``mode="random"`` (the paper's SobelNet* ablation) draws every position at random in ``valid``.

    Args:
        norm_score: (H, W) SobelNet scores divided by their maximum.
        valid: (H, W) bool/float, pixels whose partner lies inside the other view.
    """
    if mode not in ("candidates", "random"):
        raise ValueError(f"sampling mode must be 'candidates' or 'random', got {mode!r}")
    valid = valid > 0.5
    ys, xs = torch.nonzero(valid, as_tuple=True)
    all_xy = torch.stack([xs, ys], dim=1).float()
    chosen = torch.empty(0, 2)
    if mode == "candidates":
        cand = valid & (norm_score > alpha)
        cy, cx = torch.nonzero(cand, as_tuple=True)
        cxy = torch.stack([cx, cy], dim=1).float()
        cxy = cxy[torch.randperm(cxy.shape[0], generator=generator)[:max_pool]]
        chosen = cxy[greedy_min_distance(cxy, n, min_distance)]
    if chosen.shape[0] < n and all_xy.shape[0] > 0:
        pool = all_xy[torch.randperm(all_xy.shape[0], generator=generator)[:max_pool]]
        both = torch.cat([chosen, pool], dim=0)  # the chosen candidates come first and are kept
        chosen = both[greedy_min_distance(both, n, min_distance)]
    return chosen
