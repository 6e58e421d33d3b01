r"""Matching two sets of descriptors and fitting geometry with kornia (DescriptorMatcher + RANSAC)."""

from __future__ import annotations

from typing import NamedTuple

import torch
from kornia.feature import DescriptorMatcher
from kornia.geometry.ransac import RANSAC

__all__ = ["match_descriptors", "GeometryFit", "fit_geometry"]


def match_descriptors(desc0: torch.Tensor, desc1: torch.Tensor, mode: str = "mnn", th: float = 0.95
                      ) -> torch.Tensor:
    """Index pairs (K, 2) of matches; empty (0, 2) when either side has fewer descriptors than the mode needs."""
    need = 2 if mode in ("snn", "smnn") else 1
    if desc0.shape[0] < need or desc1.shape[0] < need:
        return torch.empty(0, 2, dtype=torch.long, device=desc0.device)
    _, idxs = DescriptorMatcher(mode, th)(desc0, desc1)
    return idxs


class GeometryFit(NamedTuple):
    model: torch.Tensor | None  # (3, 3) or None when too few matches
    inliers: torch.Tensor  # (K,) bool


def fit_geometry(kp0: torch.Tensor, kp1: torch.Tensor, model: str = "homography", inl_th: float = 3.0,
                 max_iter: int = 20, seed: int | None = 0) -> GeometryFit:
    """RANSAC (kornia) of a homography (>= 4 matches) or fundamental matrix (>= 8 matches) on matched points."""
    need = 4 if model == "homography" else 8
    k = kp0.shape[0]
    if k < need:
        return GeometryFit(None, torch.zeros(k, dtype=torch.bool, device=kp0.device))
    ransac = RANSAC(model_type=model, inl_th=inl_th, max_iter=max_iter, seed=seed)
    m, inl = ransac(kp0.double(), kp1.double())
    return GeometryFit(m.float(), inl.reshape(-1).bool())
