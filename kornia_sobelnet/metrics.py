r"""Evaluation metrics of the paper (Sec. V), pure functions shared by validation during training and the benchmarks.

Conventions: points are (N, 2) pixel coordinates (x, y) with the origin at the centre of the top-left pixel,
``h_01`` maps image 0 to image 1 (``x1 ~ H x0``).
"""

from __future__ import annotations

import torch
from kornia.geometry.linalg import transform_points

__all__ = [
    "warp_points",
    "inside",
    "shared_view",
    "mutual_nn_pairs",
    "repeatability",
    "orientation_agreement",
    "match_errors",
    "corner_error",
    "homography_local_scale",
    "homography_zoom",
]


def warp_points(h: torch.Tensor, pts: torch.Tensor) -> torch.Tensor:
    """Apply a 3x3 homography to (N, 2) pixel points."""
    if pts.shape[0] == 0:
        return pts.clone()
    return transform_points(h[None].to(pts.dtype), pts[None])[0]


def inside(pts: torch.Tensor, w: int, h: int) -> torch.Tensor:
    """(N,) bool: points within a ``w x h`` image ([-0.5, size - 0.5) in pixel-centre coordinates)."""
    return (pts[:, 0] >= -0.5) & (pts[:, 0] < w - 0.5) & (pts[:, 1] >= -0.5) & (pts[:, 1] < h - 0.5)


def shared_view(kp0: torch.Tensor, kp1: torch.Tensor, h_01: torch.Tensor, size0: tuple[int, int],
                size1: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Masks of the keypoints of each image that fall inside the other image once warped (sizes are (W, H))."""
    m0 = inside(warp_points(h_01, kp0), *size1)
    m1 = inside(warp_points(torch.linalg.inv(h_01.double()).to(kp1.dtype), kp1), *size0)
    return m0, m1


def mutual_nn_pairs(dist: torch.Tensor) -> torch.Tensor:
    """Index pairs (K, 2) that are each other's nearest neighbour in a (N0, N1) distance matrix."""
    if dist.shape[0] == 0 or dist.shape[1] == 0:
        return torch.empty(0, 2, dtype=torch.long, device=dist.device)
    nn01 = dist.min(dim=1).indices  # first minimum on ties, as argmin; a row reduction is the fast one
    nn10 = dist.t().contiguous().min(dim=1).indices
    i0 = torch.arange(dist.shape[0], device=dist.device)
    keep = nn10[nn01] == i0
    return torch.stack([i0[keep], nn01[keep]], dim=1)


def _repeat_distances(kp0: torch.Tensor, kp1: torch.Tensor, h_01: torch.Tensor, size0: tuple[int, int],
                      size1: tuple[int, int]) -> tuple[torch.Tensor, int]:
    """Distances (px) of the mutual-nearest (warped keypoint 0, keypoint 1) pairs in the shared view, and min(n0, n1)."""
    m0, m1 = shared_view(kp0, kp1, h_01, size0, size1)
    w0, p1 = warp_points(h_01, kp0[m0]), kp1[m1]
    n = min(w0.shape[0], p1.shape[0])
    if n == 0:
        return torch.empty(0), 0
    pairs = mutual_nn_pairs(torch.cdist(w0, p1))
    return (w0[pairs[:, 0]] - p1[pairs[:, 1]]).norm(dim=1), n


def repeatability(kp0: torch.Tensor, kp1: torch.Tensor, h_01: torch.Tensor, size0: tuple[int, int],
                  size1: tuple[int, int], threshold: float = 3.0) -> tuple[float, int]:
    r"""Keypoint repeatability (%Rep of Table I) and the number of keypoints in the shared view.

    Both sets are restricted to the shared view; warped keypoints of image 0 and keypoints of image 1 that are
    mutual nearest neighbours within ``threshold`` px are the possible matches; Rep = matches / min(n0, n1).
    Returns (rep, min(n0, n1)); rep is 0 when a shared view holds no keypoint.
    """
    d, n = _repeat_distances(kp0, kp1, h_01, size0, size1)
    return (float((d <= threshold).sum()) / n, n) if n else (0.0, 0)


def localisation(kp0: torch.Tensor, kp1: torch.Tensor, h_01: torch.Tensor, size0: tuple[int, int],
                 size1: tuple[int, int], fine: float = 1.0, coarse: float = 3.0) -> float:
    r"""Keypoint localisation: of the keypoints that repeat within ``coarse`` px (:func:`repeatability`'s pairs),
    the share that repeat within ``fine`` px (0 when none repeats). Separates where a detector fires from how
    precisely: a low value caps MMA@1 whatever the descriptor."""
    d, _ = _repeat_distances(kp0, kp1, h_01, size0, size1)
    rep = d <= coarse
    return float((d[rep] <= fine).sum()) / int(rep.sum()) if bool(rep.any()) else 0.0


def orientation_agreement(kp0: torch.Tensor, kp1: torch.Tensor, ori0: torch.Tensor, ori1: torch.Tensor,
                          h_01: torch.Tensor, size0: tuple[int, int], size1: tuple[int, int],
                          threshold: float = 15.0, coarse: float = 3.0) -> float:
    r"""Keypoint orientation (%Ori@15): of the keypoints that repeat within ``coarse`` px (:func:`repeatability`'s
    mutual-nearest pairs in the shared view), the share whose orientation in image 1 is within ``threshold``
    degrees of its image-0 orientation carried by the homography (its patch x axis ``(cos o, -sin o)``, kornia's LAF
    convention, mapped by the Jacobian of ``h_01`` at the keypoint); 0 when none repeats."""
    m0, m1 = shared_view(kp0, kp1, h_01, size0, size1)
    i0, i1 = m0.nonzero().squeeze(1), m1.nonzero().squeeze(1)
    if i0.numel() == 0 or i1.numel() == 0:
        return 0.0
    h = h_01.double()
    x0 = kp0[i0].double()
    hom = torch.cat([x0, torch.ones_like(x0[:, :1])], 1) @ h.T
    w0 = hom[:, :2] / hom[:, 2:]
    pairs = mutual_nn_pairs(torch.cdist(w0, kp1[i1].double()))
    d = (w0[pairs[:, 0]] - kp1[i1][pairs[:, 1]].double()).norm(dim=1)
    pairs = pairs[d <= coarse]
    if pairs.shape[0] == 0:
        return 0.0
    a, b = i0[pairs[:, 0]], i1[pairs[:, 1]]
    o0 = torch.deg2rad(ori0[a].double())
    u = torch.stack([torch.cos(o0), -torch.sin(o0)], 1)  # patch x axis in image 0
    z = hom[pairs[:, 0], 2:]
    jac = (h[:2, :2][None] - w0[pairs[:, 0], :, None] * h[2, :2][None, None]) / z[..., None]  # (K, 2, 2)
    v = (jac @ u[..., None])[..., 0]
    want = -torch.rad2deg(torch.atan2(v[:, 1], v[:, 0]))
    err = (ori1[b].double() - want + 180.0) % 360.0 - 180.0
    return float((err.abs() <= threshold).double().mean())


def match_errors(kp0: torch.Tensor, kp1: torch.Tensor, matches: torch.Tensor, h_01: torch.Tensor,
                 size1: tuple[int, int]) -> torch.Tensor:
    """Reprojection error (px) of each match (K, 2) whose image-0 point lands inside image 1; others are dropped."""
    if matches.shape[0] == 0:
        return torch.empty(0, dtype=kp0.dtype)
    w0 = warp_points(h_01, kp0[matches[:, 0]])
    ok = inside(w0, *size1)
    return (w0[ok] - kp1[matches[ok, 1]]).norm(dim=1)


def corner_error(h_est: torch.Tensor, h_gt: torch.Tensor, w: int, h: int) -> torch.Tensor:
    """Mean distance between the image corners mapped by the estimated and the true homography (px)."""
    c = torch.tensor([[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]], dtype=torch.float64)
    return (warp_points(h_est.double(), c) - warp_points(h_gt.double(), c)).norm(dim=1).mean()


def homography_local_scale(h_01: torch.Tensor, pts: torch.Tensor) -> torch.Tensor:
    r"""The local scale change :math:`s = \sqrt{|\det J|}` of ``h_01`` at each point ``pts`` (N, 2) of image 0
    (:math:`J` its Jacobian there, central differences over one pixel): a structure of image 0 at a point is ``s``
    times as large in image 1. float64 (N,).

    Example:
        >>> homography_local_scale(torch.diag(torch.tensor([2.0, 2.0, 1.0])), torch.tensor([[10.0, 20.0]]))
        tensor([2.], dtype=torch.float64)
    """
    c = pts.double().reshape(-1, 1, 2)
    steps = c.new_tensor([[0.5, 0.0], [-0.5, 0.0], [0.0, 0.5], [0.0, -0.5]])
    q = warp_points(h_01.double(), (c + steps).reshape(-1, 2)).reshape(-1, 4, 2)
    jac = torch.stack([q[:, 0] - q[:, 1], q[:, 2] - q[:, 3]], dim=-1)  # columns: d/dx, d/dy
    return jac.det().abs().sqrt()


def homography_zoom(h_01: torch.Tensor, w: int, h: int) -> float:
    r"""The scale change of a pair at the centre of image 0, as a factor :math:`\geq 1` (zooming in and out alike):
    :math:`\max(s, 1/s)` with :math:`s` the :func:`homography_local_scale` at the centre of the ``w x h`` image 0.

    Example:
        >>> homography_zoom(torch.diag(torch.tensor([0.5, 0.5, 1.0])), 640, 480)
        2.0
    """
    s = float(homography_local_scale(h_01, torch.tensor([[(w - 1) / 2, (h - 1) / 2]]))[0])
    return max(s, 1.0 / s) if s > 0 else float("inf")

