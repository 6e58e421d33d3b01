r"""The one matcher and the robust estimators every method goes through in the benchmarks."""

from __future__ import annotations

import numpy as np
import torch

from ..matching import SCALE_TOLERANCE, scale_consistent_pairs
from ..metrics import mutual_nn_pairs
from ..sfm import descriptor_distances as sfm_distances
from ..sfm import mutual_ratio_matches
from .extractors import Features

__all__ = ["descriptor_distances", "mutual_nn", "scale_mnn", "MATCHERS", "ratio_mnn", "ransac_homography",
           "find_homography", "to_np"]


def to_np(x: torch.Tensor) -> np.ndarray:
    return x.detach().cpu().double().numpy()


def descriptor_distances(f0: Features, f1: Features) -> torch.Tensor:
    """(N0, N1) L2 distances of float descriptors, Hamming distances of binary (uint8) ones
    (:func:`kornia_sobelnet.sfm.descriptor_distances`, the matcher's of ``match-pairs``)."""
    return sfm_distances(f0.descriptors, f1.descriptors)


def mutual_nn(f0: Features, f1: Features) -> torch.Tensor:
    """Mutual nearest-neighbour matches (K, 2)."""
    return mutual_nn_pairs(descriptor_distances(f0, f1))


def scale_mnn(f0: Features, f1: Features, tol: float = SCALE_TOLERANCE) -> torch.Tensor:
    """Scale-consistent mutual nearest neighbours (K, 2) (:func:`kornia_sobelnet.matching.scale_consistent_pairs`)
    for methods whose features carry keypoint scales; plain :func:`mutual_nn` for the others."""
    if f0.scales is None or f1.scales is None:
        return mutual_nn(f0, f1)
    return scale_consistent_pairs(descriptor_distances(f0, f1), f0.scales, f1.scales, tol)


#: ``bench homography --matcher``: the matcher every method's features go through.
MATCHERS = {"mnn": mutual_nn, "scale-mnn": scale_mnn}


def ratio_mnn(f0: Features, f1: Features, ratio: float = 0.9) -> torch.Tensor:
    """Mutual nearest neighbours that also pass Lowe's ratio test (FM-Bench pipeline;
    :func:`kornia_sobelnet.sfm.mutual_ratio_matches`, the matcher of ``match-pairs`` and ``reconstruct``)."""
    return mutual_ratio_matches(descriptor_distances(f0, f1), ratio)


def ransac_homography(p0: torch.Tensor, p1: torch.Tensor, threshold: float = 3.0
                      ) -> tuple[np.ndarray | None, np.ndarray]:
    """OpenCV RANSAC homography (3 px, 10k iterations) and the inlier mask (K,); None (and no inliers) with fewer
    than 4 matches / on failure."""
    import cv2

    none = np.zeros(p0.shape[0], dtype=bool)
    if p0.shape[0] < 4:
        return None, none
    h, mask = cv2.findHomography(to_np(p0), to_np(p1), cv2.RANSAC, threshold, maxIters=10000, confidence=0.999)
    return h, (mask.ravel().astype(bool) if mask is not None else none)


def find_homography(p0: torch.Tensor, p1: torch.Tensor, threshold: float = 3.0) -> np.ndarray | None:
    """:func:`ransac_homography` without the mask."""
    return ransac_homography(p0, p1, threshold)[0]
