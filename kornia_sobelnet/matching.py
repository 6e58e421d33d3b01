r"""Matching two sets of descriptors (kornia's DescriptorMatcher) and fitting geometry with RANSAC (OpenCV's where it
is installed, kornia's otherwise)."""

from __future__ import annotations

import importlib.util
from typing import NamedTuple

import torch
from kornia.feature import DescriptorMatcher
from kornia.geometry.ransac import RANSAC

__all__ = ["match_descriptors", "GeometryFit", "fit_geometry", "geometry_backend", "GEOMETRY_BACKENDS"]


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
