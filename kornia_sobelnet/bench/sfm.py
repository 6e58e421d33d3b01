r"""The paper's Table III (ETH, SfM with COLMAP) with pycolmap: sparse reconstruction from each method's features.

Per scene and method: features of every image (the method's own extractor, from the 8-bit image), matches of
every pair (exhaustive; mutual nearest neighbours + Lowe's ratio 0.9, the matcher of ``bench multiview``),
written into a fresh COLMAP database (:func:`kornia_sobelnet.interop.write_colmap_database`, one
``SIMPLE_RADIAL`` camera per scene whose focal length starts at the ground-truth K where ``cameras.json`` has
one -- the role EXIF plays in the paper -- else COLMAP's 1.2 x the longest side), COLMAP's geometric
verification (``pycolmap.verify_matches``) and incremental mapping (``pycolmap.incremental_mapping``, fixed
seed). The largest model is reported with the paper's columns; dense reconstruction is out of scope.

Beyond the paper, where the scene has ground-truth cameras: the model is aligned to the true cameras by a
similarity (rotation from the camera orientations, scale and translation from the centres) and the median camera-centre error (the scene's units; metres for
Strecha) and rotation error (degrees) are reported (:func:`align_to_truth`). A scene without ``cameras.json`` still reconstructs (the
ground-truth columns are empty); a method whose mapping fails reports 0 registered images, and the run goes on.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..interop import CameraPrior, write_colmap_database
from ..io import IMAGE_SUFFIXES, read_image_u8
from ..sfm import ModelSummary, map_database, model_poses, model_summary, verify_database, write_pairs
from .extractors import Extractor
from .matching import ratio_mnn

__all__ = ["SfmResult", "SceneImage", "read_sfm_scene", "reconstruct", "umeyama", "align_to_truth", "camera_errors",
           "summarize_sfm", "SFM_COLUMNS"]


@dataclass
class SceneImage:
    name: str
    path: Path
    size: tuple[int, int]  # (W, H)
    K: np.ndarray | None = None
    R: np.ndarray | None = None  # world -> camera, x = R X + t
    t: np.ndarray | None = None

    @property
    def centre(self) -> np.ndarray | None:
        return None if self.R is None else -self.R.T @ self.t


@dataclass(kw_only=True)
class SfmResult(ModelSummary):
    """A scene's reconstruction by one method: the model's :class:`~kornia_sobelnet.sfm.ModelSummary` and more."""

    method: str
    scene: str
    keypoints: int  # mean per image
    num_images: int
    inlier_pairs: int = 0
    inlier_matches: int = 0
    raw_matches: int = 0
    centre_error: float | None = None  # median, scene units, after the similarity alignment
    rotation_error: float | None = None  # median, degrees
    seconds: float = 0.0
    budget: int | None = None  # the keypoint budget asked for (--max-keypoints)
    note: str = ""
    model: dict = field(default_factory=dict, repr=False)  # points (P, 3) + centres for the plots


#: (key, header) of the table, the paper's columns first.
SFM_COLUMNS = [("registered", "#reg. images"), ("points", "#sparse points"), ("observations", "#observations"),
               ("track_length", "track length"), ("obs_per_image", "obs. / image"),
               ("reproj_error", "reproj. error px"), ("inlier_pairs", "#inlier pairs"),
               ("inlier_matches", "#inlier matches"), ("centre_error", "median centre err."),
               ("rotation_error", "median rot. err. deg")]


def read_sfm_scene(root: str | Path) -> list[SceneImage]:
    """The images of a scene folder (``images/`` or the folder itself) and, with ``cameras.json``
    (the ``bench multiview`` format), their true cameras."""
    root = Path(root)
    folder = root / "images" if (root / "images").is_dir() else root
    cams = json.loads((root / "cameras.json").read_text()) if (root / "cameras.json").is_file() else {}
    out = []
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        c = cams.get(p.name)
        if c is not None:
            out.append(SceneImage(p.name, p, (int(c["width"]), int(c["height"])), np.array(c["K"], float),
                                  np.array(c["R"], float), np.array(c["t"], float).reshape(3)))
        else:
            h, w = read_image_u8(p).shape[:2]
            out.append(SceneImage(p.name, p, (w, h)))
    if len(out) < 2:
        raise ValueError(f"{root}: an SfM scene needs at least 2 images, found {len(out)}")
    return out


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity ``dst ~ s R src + t`` in the least-squares sense (Umeyama 1991) of (N, 3) point sets."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    cov = b.T @ a / len(src)
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1
    r = u @ sign @ vt
    var = (a**2).sum() / len(src)
    s = float(np.trace(np.diag(d) @ sign) / var) if var > 0 else 1.0
    return s, r, mu_d - s * r @ mu_s


def align_to_truth(est: dict[str, tuple[np.ndarray, np.ndarray]], truth: dict[str, tuple[np.ndarray, np.ndarray]]
                   ) -> tuple[float, np.ndarray, np.ndarray] | None:
    """Similarity ``X_true ~ s r X_est + t`` of a model to the ground truth, from the cameras both have.

    ``est`` / ``truth``: name -> (R world->camera, camera centre). The rotation is the chordal mean of the
    per-camera ``R_true^T R_est`` (well defined even when the centres lie on a line, as on a straight camera
    path, where a centre-only fit leaves the roll about that line free); scale and translation then fit the
    centres in the least-squares sense. None with fewer than 3 common cameras.
    """
    names = [n for n in est if n in truth]
    if len(names) < 3:
        return None
    u, _, vt = np.linalg.svd(sum(truth[n][0].T @ est[n][0] for n in names))
    r = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    src = np.stack([est[n][1] for n in names])
    dst = np.stack([truth[n][1] for n in names])
    a, b = src - src.mean(0), dst - dst.mean(0)
    den = float((a**2).sum())
    s = float(((a @ r.T) * b).sum() / den) if den > 0 else 1.0
    return s, r, dst.mean(0) - s * r @ src.mean(0)


def camera_errors(est: dict[str, tuple[np.ndarray, np.ndarray]], truth: dict[str, tuple[np.ndarray, np.ndarray]]
                  ) -> tuple[float | None, float | None]:
    """Median camera-centre and rotation errors after :func:`align_to_truth` (None, None below 3 cameras)."""
    sim = align_to_truth(est, truth)
    if sim is None:
        return None, None
    s, r, t = sim
    centre, rot = [], []
    for n in (n for n in est if n in truth):
        centre.append(float(np.linalg.norm(s * r @ est[n][1] + t - truth[n][1])))
        d = truth[n][0] @ (est[n][0] @ r.T).T  # the aligned camera's rotation is R_est r^T
        rot.append(math.degrees(math.acos(float(np.clip((np.trace(d) - 1) / 2, -1.0, 1.0)))))
    return float(np.median(centre)), float(np.median(rot))


def _match_all(feats: dict, pairs: list[tuple[str, str]], progress) -> dict[tuple[str, str], np.ndarray]:
    out = {}
    for a, b in pairs:
        m = ratio_mnn(feats[a], feats[b], 0.9)
        out[(a, b)] = m.cpu().numpy().astype(np.int64)
        progress()
    return out


def reconstruct(extractor: Extractor, images: list[SceneImage], work: Path, scene: str, threads: int = 2,
                progress=lambda: None, images_u8: dict | None = None, budget: int | None = None) -> SfmResult:
    """Features, matches, COLMAP database, verification and mapping of one scene for one method (in ``work``),
    through the pieces of ``kornia-sobelnet reconstruct`` (:mod:`kornia_sobelnet.sfm`)."""
    t0 = time.perf_counter()
    work.mkdir(parents=True, exist_ok=True)
    cache = images_u8 if images_u8 is not None else {}
    feats = {}
    for im in images:
        if im.path not in cache:
            cache[im.path] = read_image_u8(im.path)
        feats[im.name] = extractor(cache[im.path])
    names = [im.name for im in images]
    pairs = list(itertools.combinations(names, 2))
    matches = _match_all(feats, pairs, progress)
    res = SfmResult(method=extractor.name, scene=scene,
                    keypoints=round(float(np.mean([feats[n].keypoints.shape[0] for n in names]))),
                    num_images=len(images), raw_matches=int(sum(len(m) for m in matches.values())), budget=budget)
    db_path = work / "database.db"
    cameras = {im.name: CameraPrior(im.size[0], im.size[1], im.K) for im in images}
    write_colmap_database(db_path, cameras, {n: feats[n].keypoints for n in names}, matches, single_camera=True,
                          overwrite=True)
    write_pairs(work / "pairs.txt", pairs)
    res.inlier_pairs, res.inlier_matches = verify_database(db_path, work / "pairs.txt")
    try:
        _, model = map_database(db_path, images[0].path.parent, work / "sparse", threads=threads)
    except Exception as e:  # noqa: BLE001 - a failed mapping is a result (0 registered images), not a crash
        model, res.note = None, f"mapping failed: {e}"
    if model is None or model.num_reg_images() == 0:
        res.note = res.note or "no model (mapping found no initial pair)"
    else:
        for key, value in asdict(model_summary(model)).items():
            setattr(res, key, value)
        est = model_poses(model)
        truth = {im.name: (im.R, im.centre) for im in images if im.R is not None}
        if truth:
            res.centre_error, res.rotation_error = camera_errors(est, truth)
        else:
            res.note = "no cameras.json: ground-truth columns skipped"
        pts = np.array([p.xyz for p in model.points3D.values()]) if res.points else np.zeros((0, 3))
        res.model = {"points": pts, "centres": {n: c for n, (_, c) in est.items()},
                     "true_centres": {n: c for n, (_, c) in truth.items()}, "poses": est, "true_poses": truth}
    res.seconds = round(time.perf_counter() - t0, 1)
    return res


def summarize_sfm(results: list[SfmResult]) -> tuple[list[str], list[list]]:
    """(header, rows) of the Table III counterpart: one row per (scene, method)."""
    header = ["scene", "method", "budget", "kp / image"] + [h for _, h in SFM_COLUMNS] + ["s"]
    rows = []
    for r in results:
        vals = []
        for key, _ in SFM_COLUMNS:
            v = getattr(r, key)
            vals.append("-" if v is None else f"{v:.4g}" if key.endswith("_error") and key != "reproj_error"
                        else v)
        rows.append([r.scene, r.method, "-" if r.budget is None else r.budget, r.keypoints] + vals + [r.seconds])
    return header, rows


def to_json(results: list[SfmResult]) -> list[dict]:
    out = []
    for r in results:
        d = asdict(r)
        d.pop("model")
        out.append(d)
    return out
