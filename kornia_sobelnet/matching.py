r"""Matching two sets of descriptors (kornia's DescriptorMatcher) and fitting geometry with RANSAC (OpenCV's where it
is installed, kornia's otherwise)."""

from __future__ import annotations

import importlib.util
from typing import NamedTuple

import torch
from kornia.feature import DescriptorMatcher
from kornia.geometry.ransac import RANSAC

from .metrics import mutual_nn_pairs

__all__ = ["match_descriptors", "scale_consistent_pairs", "SCALE_TOLERANCE", "GeometryFit", "fit_geometry",
           "geometry_backend", "GEOMETRY_BACKENDS"]


def match_descriptors(desc0: torch.Tensor, desc1: torch.Tensor, mode: str = "mnn", th: float = 0.95
                      ) -> torch.Tensor:
    """Index pairs (K, 2) of matches; empty (0, 2) when either side has fewer descriptors than the mode needs."""
    need = 2 if mode in ("snn", "smnn") else 1
    if desc0.shape[0] < need or desc1.shape[0] < need:
        return torch.empty(0, 2, dtype=torch.long, device=desc0.device)
    _, idxs = DescriptorMatcher(mode, th)(desc0, desc1)
    return idxs


#: Octaves (log2 of the ratio of two keypoints' scales) a match may be off the pair's dominant ratio in
#: :func:`scale_consistent_pairs`: about half the default's level step (log2(0.75 / 0.5) = 0.58 when it was set in
#: 0.6.4, log2(0.84 / 0.5) = 0.75 since 0.6.8), so for both sets exactly one level offset is kept.
SCALE_TOLERANCE: float = 0.3


def scale_consistent_pairs(dist: torch.Tensor, scale0: torch.Tensor, scale1: torch.Tensor,
                           tol: float = SCALE_TOLERANCE) -> torch.Tensor:
    r"""Mutual nearest neighbours (K, 2) of a (N0, N1) descriptor distance matrix among the pairs whose scale ratio
    agrees with the pair of images' dominant one.

    A homography changes the scale of every part of a plane by about the same factor, so the true matches share one
    :math:`r = \log_2(s_1 / s_0)` of their keypoint scales (``scale0`` (N0,), ``scale1`` (N1,): LAF scales, or any
    size proportional to them, e.g. ``extract()["scales"]`` or OpenCV's ``KeyPoint.size``). The plain mutual nearest
    neighbours vote for it (the :math:`r` with the most others within ``tol`` octaves, then the median of those);
    the mutual nearest neighbours are then taken again among the pairs within ``tol`` of it. A keypoint described
    at the wrong scale (on a level that does not match the other image's zoom) can no longer win.

    Example:
        >>> d = torch.tensor([[0.3, 0.9, 0.2, 0.9],   # keypoint 0's partner is 0 (at twice its scale), but 2,
        ...                   [0.8, 0.2, 0.9, 0.9],   # a keypoint at its own scale, is nearer
        ...                   [0.9, 0.9, 0.9, 0.1]])
        >>> s0, s1 = torch.ones(3), torch.tensor([2.0, 2.0, 1.0, 2.0])
        >>> mutual_nn_pairs(d).tolist()
        [[0, 2], [1, 1], [2, 3]]
        >>> scale_consistent_pairs(d, s0, s1).tolist()  # two of three plain matches vote for r = 1
        [[0, 0], [1, 1], [2, 3]]
    """
    if dist.dim() != 2 or scale0.shape != dist.shape[:1] or scale1.shape != dist.shape[1:]:
        raise ValueError(f"scales {tuple(scale0.shape)} / {tuple(scale1.shape)} must match the distances' "
                         f"{tuple(dist.shape)}")
    if not (bool((scale0 > 0).all()) and bool((scale1 > 0).all())):
        raise ValueError("keypoint scales must be positive")
    first = mutual_nn_pairs(dist)
    if first.shape[0] == 0:
        return first
    ratio = torch.log2(scale1.to(torch.float64))[None, :] - torch.log2(scale0.to(torch.float64))[:, None]
    r = ratio[first[:, 0], first[:, 1]]
    votes = ((r[:, None] - r[None, :]).abs() <= tol).sum(dim=1)
    best = r[votes.argmax()]
    dominant = r[(r - best).abs() <= tol].median()
    allowed = (ratio - dominant).abs() <= tol
    pairs = mutual_nn_pairs(dist.masked_fill(~allowed, float("inf")))
    return pairs[allowed[pairs[:, 0], pairs[:, 1]]]  # a row or column with no allowed pair gives none


class GeometryFit(NamedTuple):
    model: torch.Tensor | None  # (3, 3) or None when too few matches
    inliers: torch.Tensor  # (K,) bool


#: Values of ``fit_geometry(backend=...)``.
GEOMETRY_BACKENDS: tuple[str, ...] = ("auto", "opencv", "kornia")


def geometry_backend(backend: str = "auto") -> str:
    """The RANSAC ``backend`` means here: ``auto`` is ``opencv`` where OpenCV is installed (the ``bench`` extra),
    ``kornia`` otherwise. OpenCV's is the faster at the same accuracy: on the demo pair's 477 matches (2 threads)
    ``USAC_ACCURATE`` H + F took 3.0 ms (homography corner error 1.53 px) against kornia 0.9's 28 ms (1.54 px;
    batches of 256 hypotheses, 77 ms with kornia's default 2048), whose RANSAC runs its Levenberg-Marquardt local
    optimisation and refinement as many small tensor operations: a fixed cost per operation dominates at a few
    hundred matches (CHANGELOG, 0.5.0)."""
    if backend not in GEOMETRY_BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(GEOMETRY_BACKENDS)}, got {backend!r}")
    if backend == "auto":
        return "opencv" if importlib.util.find_spec("cv2") is not None else "kornia"
    return backend


def fit_geometry(kp0: torch.Tensor, kp1: torch.Tensor, model: str = "homography", inl_th: float = 3.0,
                 max_iter: int = 20, seed: int | None = 0, backend: str = "auto") -> GeometryFit:
    """RANSAC of a homography (>= 4 matches) or fundamental matrix (>= 8 matches) on matched points (K, 2) px.

    ``backend`` (:func:`geometry_backend`): ``opencv`` (``cv2.findHomography`` / ``cv2.findFundamentalMat`` with
    ``USAC_ACCURATE``, OpenCV's locally optimised RANSAC: reprojection / point-to-epipolar-line distance at most
    ``inl_th`` px; deterministic) or ``kornia``
    (:class:`kornia.geometry.ransac.RANSAC`: one-way transfer error / Sampson distance against ``inl_th``, batches
    of 256 hypotheses, at most ``max_iter`` of them, ``seed``); ``auto``: OpenCV where it is installed.

    Example:
        >>> kp0 = torch.rand(50, 2) * 100
        >>> fit = fit_geometry(kp0, kp0 + torch.tensor([5.0, -3.0]), "homography", backend="kornia")
        >>> fit.model.shape, bool(fit.inliers.all())
        (torch.Size([3, 3]), True)
    """
    if model not in ("homography", "fundamental"):
        raise ValueError(f"model must be 'homography' or 'fundamental', got {model!r}")
    backend = geometry_backend(backend)
    need = 4 if model == "homography" else 8
    k = kp0.shape[0]
    if k < need:
        return GeometryFit(None, torch.zeros(k, dtype=torch.bool, device=kp0.device))
    if backend == "opencv":
        return _fit_opencv(kp0, kp1, model, inl_th)
    ransac = RANSAC(model_type=model, inl_th=inl_th, max_iter=max_iter, batch_size=256, seed=seed)
    m, inl = ransac(kp0.double(), kp1.double())
    return GeometryFit(m.float(), inl.reshape(-1).bool())


def _fit_opencv(kp0: torch.Tensor, kp1: torch.Tensor, model: str, inl_th: float) -> GeometryFit:
    import cv2

    a, b = kp0.detach().cpu().double().numpy(), kp1.detach().cpu().double().numpy()
    if model == "homography":
        m, inl = cv2.findHomography(a, b, cv2.USAC_ACCURATE, inl_th, maxIters=2000, confidence=0.995)
    else:
        m, inl = cv2.findFundamentalMat(a, b, cv2.USAC_ACCURATE, inl_th, 0.999)
    if m is None or m.shape != (3, 3):
        return GeometryFit(None, torch.zeros(kp0.shape[0], dtype=torch.bool, device=kp0.device))
    return GeometryFit(torch.from_numpy(m).float().to(kp0.device),
                       torch.from_numpy(inl.reshape(-1).astype(bool)).to(kp0.device))
