r"""Relative pose and fundamental matrices on multi-view scenes with ground-truth cameras (Strecha / ETH sets).

A scene is a folder with ``images/`` and ``cameras.json`` (``name -> {K, R, t, width, height}``, world -> camera
``x = R X + t``). Every pair whose relative rotation is at most ``max_angle`` degrees is evaluated:

* matches: mutual nearest neighbours + Lowe's ratio test (0.9), the FM-Bench pipeline;
* **pose**: essential matrix with the known K (OpenCV RANSAC, 1 px) + ``recoverPose``; of several candidates the
  one with the most points in front of both cameras (:func:`select_pose`, never the ground truth); error =
  max(rotation error, translation-direction error); AUC at 5 / 10 / 20 degrees (as in SuperGlue);
* **F recall**: fundamental matrix (OpenCV RANSAC, 1 px); normalised symmetric geometric distance (NSGD) to the
  true F, FM-Bench style (virtual correspondences on the true epipolar lines, distances divided by the image
  diagonal); recall = share of pairs with NSGD < 0.05;
* **%inlier / %inlier-m**: share of the RANSAC inliers / of all matches within 1 px (symmetric epipolar distance)
  of the true F; **#corrs / #corrs-m**: RANSAC inliers / matches.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..io import read_image_u8
from .extractors import Extractor
from .matching import ratio_mnn, to_np

__all__ = ["read_scene", "relative_pose", "select_pose", "pose_error", "fundamental_from_poses", "nsgd", "pose_auc", "evaluate_multiview",
           "summarize_multiview"]


@dataclass
class View:
    name: str
    path: Path
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]


def read_scene(root: str | Path) -> list[View]:
    root = Path(root)
    cams = root / "cameras.json"
    if not cams.is_file():
        raise FileNotFoundError(f"{root} has no cameras.json")
    data = json.loads(cams.read_text())
    views = []
    for name in sorted(data):
        c = data[name]
        path = root / "images" / name
        if not path.is_file():
            path = root / name
        views.append(View(name, path, np.array(c["K"], float), np.array(c["R"], float),
                          np.array(c["t"], float).reshape(3), (int(c["width"]), int(c["height"]))))
    return views


def relative_pose(a: View, b: View) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) taking camera ``a`` coordinates to camera ``b``."""
    r = b.R @ a.R.T
    return r, b.t - r @ a.t


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def fundamental_from_poses(a: View, b: View) -> np.ndarray:
    r, t = relative_pose(a, b)
    f = np.linalg.inv(b.K).T @ _skew(t) @ r @ np.linalg.inv(a.K)
    return f / np.linalg.norm(f)


def rotation_angle(r: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)))


def vector_angle(u: np.ndarray, v: np.ndarray) -> float:
    c = float(np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v) + 1e-12))
    return math.degrees(math.acos(np.clip(c, -1.0, 1.0)))


def epipolar_distance(f: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Symmetric point-to-epipolar-line distance (px), mean of both directions, for (N, 2) points."""
    x0 = np.c_[p0, np.ones(len(p0))]
    x1 = np.c_[p1, np.ones(len(p1))]
    l1 = x0 @ f.T
    l0 = x1 @ f
    num = np.abs(np.sum(x1 * l1, axis=1))
    return 0.5 * (num / (np.hypot(l1[:, 0], l1[:, 1]) + 1e-12) + num / (np.hypot(l0[:, 0], l0[:, 1]) + 1e-12))


def _virtual_points(f: np.ndarray, size0, size1, step: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Grid points of image 0 and, for each, the point of its epipolar line (under f) in image 1 nearest the
    image-1 centre, kept when it lies inside image 1."""
    w0, h0 = size0
    w1, h1 = size1
    xs, ys = np.meshgrid(np.arange(0, w0, step, dtype=float), np.arange(0, h0, step, dtype=float))
    p0 = np.c_[xs.ravel(), ys.ravel()]
    lines = np.c_[p0, np.ones(len(p0))] @ f.T
    c = np.array([w1 / 2, h1 / 2])
    n = np.hypot(lines[:, 0], lines[:, 1]) + 1e-12
    d = (lines[:, 0] * c[0] + lines[:, 1] * c[1] + lines[:, 2]) / n
    p1 = c[None] - d[:, None] * lines[:, :2] / n[:, None]
    ok = (p1[:, 0] >= 0) & (p1[:, 0] < w1) & (p1[:, 1] >= 0) & (p1[:, 1] < h1)
    return p0[ok], p1[ok]


def nsgd(f_est: np.ndarray, f_gt: np.ndarray, size0, size1) -> float:
    """Normalised symmetric geometric distance between two fundamental matrices (FM-Bench style)."""
    diag = math.hypot(*size0) / 2 + math.hypot(*size1) / 2
    errs = []
    for fa, fb in ((f_gt, f_est), (f_est, f_gt)):
        p0, p1 = _virtual_points(fa, size0, size1)
        if len(p0) == 0:
            return float("inf")
        errs.append(float(np.mean(epipolar_distance(fb, p0, p1))))
    return float(np.mean(errs)) / diag


_trapezoid = getattr(np, "trapezoid", None) or np.trapz  # NumPy 2 renamed trapz


def pose_auc(errors: list[float], thresholds=(5.0, 10.0, 20.0)) -> list[float]:
    """Area under the recall-vs-error curve up to each threshold (SuperGlue's definition), in [0, 1]."""
    e = np.sort(np.asarray(errors, float))
    recall = (np.arange(len(e)) + 1) / len(e)
    e = np.r_[0.0, e]
    recall = np.r_[0.0, recall]
    aucs = []
    for t in thresholds:
        i = np.searchsorted(e, t)
        x = np.r_[e[:i], t]
        y = np.r_[recall[:i], recall[i - 1]]
        aucs.append(float(_trapezoid(y, x) / t))
    return aucs


def select_pose(e: np.ndarray | None, n0: np.ndarray, n1: np.ndarray, mask: np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray] | None:
    """(R, t) of the essential-matrix candidate with the most points in front of both cameras after
    ``cv2.recoverPose`` (the choice a user can make, as in SuperGlue's evaluation); None without a candidate.

    ``e`` is what ``cv2.findEssentialMat`` returns (3k x 3: k candidates stacked), ``n0`` / ``n1`` normalised
    (K^-1) points, ``mask`` its RANSAC inlier mask. The ground truth is not an input: it must not choose the pose.
    """
    import cv2

    if e is None or e.ndim != 2 or e.shape[0] < 3 or e.shape[1] != 3:
        return None
    best, best_n = None, -1
    for i in range(0, e.shape[0] - e.shape[0] % 3, 3):
        n, r, t, _ = cv2.recoverPose(e[i : i + 3], n0, n1, np.eye(3), mask=None if mask is None else mask.copy())
        if n > best_n:
            best, best_n = (r, t.ravel()), n
    return best


def pose_error(r: np.ndarray, t: np.ndarray, r_gt: np.ndarray, t_gt: np.ndarray) -> float:
    """max(rotation error, translation-direction error) in degrees; the direction's sign is ignored (an essential
    matrix fixes t only up to scale), as in SuperGlue's evaluation."""
    err_t = vector_angle(t, t_gt)
    return max(rotation_angle(r @ r_gt.T), min(err_t, 180.0 - err_t))


@dataclass
class MultiviewResult:
    method: str
    scene: str
    pair: str
    matches: int
    inliers: int
    inlier_ratio: float
    inlier_ratio_m: float
    pose_error: float
    nsgd: float
    kpts: float


def _evaluate_pair(f0, f1, a: View, b: View) -> dict:
    import cv2

    pairs = ratio_mnn(f0, f1, 0.9)
    p0, p1 = to_np(f0.keypoints[pairs[:, 0]]), to_np(f1.keypoints[pairs[:, 1]])
    f_gt = fundamental_from_poses(a, b)
    k = pairs.shape[0]
    res = {"matches": k, "inliers": 0, "inlier_ratio": 0.0, "inlier_ratio_m": 0.0, "pose_error": 180.0,
           "nsgd": float("inf")}
    if k == 0:
        return res
    correct = epipolar_distance(f_gt, p0, p1) <= 1.0
    res["inlier_ratio_m"] = float(correct.mean())
    if k >= 8:
        f_est, mask = cv2.findFundamentalMat(p0, p1, cv2.FM_RANSAC, 1.0, 0.999, 10000)
        if f_est is not None and f_est.shape == (3, 3):
            inl = mask.ravel().astype(bool)
            res["inliers"] = int(inl.sum())
            res["inlier_ratio"] = float(correct[inl].mean()) if inl.any() else 0.0
            res["nsgd"] = nsgd(f_est / np.linalg.norm(f_est), f_gt, a.size, b.size)
    if k >= 5:
        n0 = cv2.undistortPoints(p0[:, None], a.K, None)[:, 0]
        n1 = cv2.undistortPoints(p1[:, None], b.K, None)[:, 0]
        thr = 1.0 / np.mean([a.K[0, 0], a.K[1, 1], b.K[0, 0], b.K[1, 1]])
        e, mask = cv2.findEssentialMat(n0, n1, np.eye(3), method=cv2.RANSAC, prob=0.99999, threshold=thr)
        pose = select_pose(e, n0, n1, mask)
        if pose is not None:
            res["pose_error"] = pose_error(*pose, *relative_pose(a, b))
    return res


def scene_pairs(views: list[View], max_angle: float) -> list[tuple[View, View]]:
    return [(a, b) for a, b in itertools.combinations(views, 2) if rotation_angle(relative_pose(a, b)[0]) <= max_angle]


def evaluate_multiview(extractors: list[Extractor], scenes: list[Path], max_angle: float = 30.0,
                       progress: bool = True) -> list[MultiviewResult]:
    from tqdm import tqdm

    work = [(s, pairs) for s in scenes for pairs in [scene_pairs(read_scene(s), max_angle)]]
    total = len(extractors) * sum(len(p) for _, p in work)
    bar = tqdm(total=total, desc="multiview", unit="pair", disable=not progress)
    results = []
    images: dict[Path, np.ndarray] = {}  # 8-bit HxWx3, decoded once for every method
    for ex in extractors:
        for scene, pairs in work:
            feats = {}
            for a, b in pairs:
                for v in (a, b):
                    if v.name not in feats:
                        if v.path not in images:
                            images[v.path] = read_image_u8(v.path)
                        feats[v.name] = ex(images[v.path])
                r = _evaluate_pair(feats[a.name], feats[b.name], a, b)
                kp = (feats[a.name].keypoints.shape[0] + feats[b.name].keypoints.shape[0]) / 2
                results.append(MultiviewResult(ex.name, Path(scene).name, f"{a.name}-{b.name}", kpts=kp, **r))
                bar.update(1)
    bar.close()
    return results


def summarize_multiview(results: list[MultiviewResult]) -> dict[str, dict[str, dict[str, float]]]:
    """method -> scene (and "all") -> AUC@5/10/20, F recall, %inlier(-m), #corrs(-m), keypoints."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for method in dict.fromkeys(r.method for r in results):
        rs = [r for r in results if r.method == method]
        out[method] = {}
        for scene in [*dict.fromkeys(r.scene for r in rs), "all"]:
            sub = rs if scene == "all" else [r for r in rs if r.scene == scene]
            auc = pose_auc([r.pose_error for r in sub])
            out[method][scene] = {
                "pairs": len(sub), "auc5": 100 * auc[0], "auc10": 100 * auc[1], "auc20": 100 * auc[2],
                "f_recall": 100 * float(np.mean([r.nsgd < 0.05 for r in sub])),
                "inlier": 100 * float(np.mean([r.inlier_ratio for r in sub])),
                "inlier_m": 100 * float(np.mean([r.inlier_ratio_m for r in sub])),
                "corrs": float(np.mean([r.inliers for r in sub])), "corrs_m": float(np.mean([r.matches for r in sub])),
                "kpts": float(np.mean([r.kpts for r in sub])),
            }
    return out


def to_json(results: list[MultiviewResult]) -> list[dict]:
    return [asdict(r) for r in results]
