r"""The paper's Table I protocol on any folder in HPatches layout (``1.png`` + ``k.png`` + ``H_1_k``).

Per pair, with both keypoint sets restricted to the shared view (each set's points that land inside the other
image): %Rep (3 px, mutual nearest keypoints, / min count), %Loc@1 (of those repeated keypoints, the share within
1 px: :func:`~kornia_sobelnet.metrics.localisation`), %Ori@15 (methods with orientations: of the repeated keypoints,
the share whose orientation follows the homography within 15 degrees, :func:`~kornia_sobelnet.metrics.
orientation_agreement`), %M.S (mutual-NN descriptor matches correct at 5 px,
/ min count), %MMA at 1..10 px (correct / all mutual-NN matches), the keypoint count in the shared view, and the
homography accuracy: mean corner error of a RANSAC (3 px) fit on the matches, <= 1 / 3 / 5 px.
Each pair also records its scale change (``zoom``: :func:`~kornia_sobelnet.metrics.homography_zoom`, a factor
>= 1 at the centre of image 0), and the summary has the geometric pairs (every split but illumination) once more by
zoom (:data:`ZOOM_BINS`).
Sequences are split by name (an ``hpatches_`` prefix is ignored): ``v_*`` viewpoint, ``i_*`` illumination,
``r_*`` in-plane rotation (``bench make-val --families rotation``), anything else ``other``; ``all`` is every pair.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..io import read_image_u8
from ..metrics import (
    corner_error,
    homography_zoom,
    localisation,
    match_errors,
    orientation_agreement,
    repeatability,
    shared_view,
)
from .extractors import Extractor
from .matching import MATCHERS, find_homography

__all__ = ["SPLITS", "ZOOM_BINS", "ZOOM_BIN_NAMES", "zoom_bin", "HomographyPair", "read_sequences", "evaluate_pair",
           "evaluate_homography", "summarize", "THRESHOLDS"]

THRESHOLDS = list(range(1, 11))

#: sequence-name prefix -> split (``other``: any other name; ``all``: every pair)
SPLITS: dict[str, str] = {"v": "viewpoint", "i": "illumination", "r": "rotation"}

#: Edges of the scale-change bins of the geometric pairs (every split but illumination) in the summary (quarter
#: octaves: 2^0.25, 2^0.5, 2^0.75): entries ``zoom_1-1.19``, ``zoom_1.19-1.41``, ``zoom_1.41-1.68`` and ``zoom_1.68+``,
#: beside the splits.
ZOOM_BINS: tuple[float, ...] = (2 ** 0.25, 2 ** 0.5, 2 ** 0.75)


def zoom_bin(zoom: float) -> str:
    """The summary name of the geometric pairs whose ``zoom`` (>= 1) falls in one of the :data:`ZOOM_BINS`."""
    i = sum(zoom >= edge for edge in ZOOM_BINS)  # the number of edges at or below the zoom
    lo = (1.0, *ZOOM_BINS)[i]
    return f"zoom_{lo:.3g}+" if i == len(ZOOM_BINS) else f"zoom_{lo:.3g}-{ZOOM_BINS[i]:.3g}"


#: The summary names of the zoom bins, in ascending order (``zoom_1-1.19`` ... ``zoom_1.68+``).
ZOOM_BIN_NAMES: tuple[str, ...] = tuple(zoom_bin(z) for z in (1.0, *ZOOM_BINS))


@dataclass
class HomographyPair:
    sequence: str
    image0: Path
    image1: Path
    H: np.ndarray

    @property
    def split(self) -> str:
        name = self.sequence.removeprefix("hpatches_")
        return next((k for k in SPLITS if name.startswith(f"{k}_")), "other")


def read_sequences(root: str | Path) -> list[HomographyPair]:
    """All (1, k) pairs of every sequence folder under ``root`` (sorted); a folder without pairs is ignored."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"not a folder: {root}")
    pairs = []
    for seq in sorted(p for p in root.iterdir() if p.is_dir()):
        ref = next((seq / f"1{ext}" for ext in (".png", ".ppm", ".jpg") if (seq / f"1{ext}").is_file()), None)
        if ref is None:
            continue
        for hfile in sorted(seq.glob("H_1_*"), key=lambda p: int(p.name.split("_")[-1])):
            k = hfile.name.split("_")[-1]
            img = next((seq / f"{k}{ext}" for ext in (".png", ".ppm", ".jpg") if (seq / f"{k}{ext}").is_file()), None)
            if img is not None:
                pairs.append(HomographyPair(seq.name, ref, img, np.loadtxt(hfile).reshape(3, 3)))
    if not pairs:
        raise FileNotFoundError(f"no HPatches-layout pairs (1.png, k.png, H_1_k) under {root}")
    return pairs


@dataclass
class PairResult:
    method: str
    sequence: str
    split: str
    pair: str
    rep: float
    ms: float
    mma: list[float] = field(default_factory=list)
    kpts: int = 0
    matches: int = 0
    h_error: float = float("inf")
    time_s: float = 0.0
    loc1: float = 0.0
    ori15: float | None = None  # methods that give orientations (RootSIFT, ORB, ours with upright=False)
    zoom: float = 1.0  # the pair's scale change at the centre of image 0 (metrics.homography_zoom), >= 1


def evaluate_pair(f0, f1, h_01: torch.Tensor, size0, size1, matcher: str = "mnn") -> dict:
    """Metrics of one pair from two Features (see the module docstring); ``matcher``: a name of
    :data:`~kornia_sobelnet.bench.matching.MATCHERS` (``mnn``, the protocol of every table unless it says otherwise;
    ``scale-mnn``: scale-consistent for methods that give keypoint scales)."""
    match = MATCHERS[matcher]
    m0, m1 = shared_view(f0.keypoints, f1.keypoints, h_01, size0, size1)
    rep, n = repeatability(f0.keypoints[m0], f1.keypoints[m1], h_01, size0, size1, 3.0)
    loc1 = localisation(f0.keypoints[m0], f1.keypoints[m1], h_01, size0, size1)
    s0, s1 = f0.rows(m0), f1.rows(m1)
    pairs = match(s0, s1)
    err = match_errors(s0.keypoints, s1.keypoints, pairs, h_01, size1)
    mma = [float((err <= t).float().mean()) if err.numel() else 0.0 for t in THRESHOLDS]
    ms = float((err <= 5.0).sum()) / n if n else 0.0
    all_pairs = match(f0, f1)
    h_est = find_homography(f0.keypoints[all_pairs[:, 0]], f1.keypoints[all_pairs[:, 1]])
    h_err = float(corner_error(torch.from_numpy(h_est), h_01.double(), *size0)) if h_est is not None else float("inf")
    ori15 = None
    if f0.orientations is not None and f1.orientations is not None:
        ori15 = orientation_agreement(f0.keypoints[m0], f1.keypoints[m1], f0.orientations[m0], f1.orientations[m1],
                                      h_01, size0, size1)
    return {"rep": rep, "ms": ms, "mma": mma, "kpts": n, "matches": int(pairs.shape[0]), "h_error": h_err,
            "loc1": loc1, "ori15": ori15, "zoom": homography_zoom(h_01, *size0)}


def equal_count_name(method: str, reference: str) -> str:
    """The name of ``method``'s rows at ``reference``'s keypoint counts (``--equal-count``)."""
    return f"{method}@{reference}-count"


def evaluate_homography(extractors: list[Extractor], pairs: list[HomographyPair], progress: bool = True,
                        equal_count: str | None = None, matcher: str = "mnn") -> list[PairResult]:
    """Every method on every pair. ``equal_count``: the name of one of ``extractors`` (e.g. ``sift``); every other
    method is evaluated a second time with, on each image, only its best-scoring keypoints up to the number that
    method returned there (rows :func:`equal_count_name`): the comparison at equal keypoint counts. ``matcher``: see
    :func:`evaluate_pair`."""
    from tqdm import tqdm

    if equal_count is not None:
        if equal_count not in [ex.name for ex in extractors]:
            raise ValueError(f"--equal-count {equal_count}: not among the methods measured")
        extractors = sorted(extractors, key=lambda ex: ex.name != equal_count)  # the reference first
    counts: dict[tuple[Path, bool], int] = {}

    results: list[PairResult] = []
    cache: dict[Path, np.ndarray] = {}  # 8-bit HxWx3, decoded once for every method

    def load(p: Path) -> np.ndarray:
        if p not in cache:
            cache[p] = read_image_u8(p)
        return cache[p]

    bar = tqdm(total=len(extractors) * len(pairs), desc="homography", unit="pair", disable=not progress)
    for ex in extractors:
        feats: dict[tuple[Path, bool], tuple] = {}
        for pair in pairs:
            for p, first in ((pair.image0, True), (pair.image1, False)):
                if (p, first) not in feats:
                    img = load(p)
                    t0 = time.perf_counter()
                    f = ex(img, first=first)
                    feats[p, first] = (f, time.perf_counter() - t0, (img.shape[1], img.shape[0]))
            (f0, t0_, size0), (f1, t1_, size1) = feats[pair.image0, True], feats[pair.image1, False]
            h = torch.from_numpy(pair.H).float()
            r = evaluate_pair(f0, f1, h, size0, size1, matcher)
            results.append(PairResult(ex.name, pair.sequence, pair.split, f"1-{pair.image1.stem}",
                                      time_s=(t0_ + t1_) / 2, **r))
            if ex.name == equal_count:
                counts[pair.image0, True], counts[pair.image1, False] = len(f0.keypoints), len(f1.keypoints)
            elif equal_count is not None:
                r = evaluate_pair(f0.best(counts[pair.image0, True]), f1.best(counts[pair.image1, False]), h,
                                  size0, size1, matcher)
                results.append(PairResult(equal_count_name(ex.name, equal_count), pair.sequence, pair.split,
                                          f"1-{pair.image1.stem}", time_s=(t0_ + t1_) / 2, **r))
            bar.update(1)
    bar.close()
    return results


def summarize(results: list[PairResult]) -> dict[str, dict[str, dict[str, float]]]:
    """method -> split (v / i / r / other / all), then the geometric pairs (all but ``i``) by scale change
    (:func:`zoom_bin`, in ascending order) -> mean metrics (percent) over pairs."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for method in dict.fromkeys(r.method for r in results):
        rs = [r for r in results if r.method == method]
        out[method] = {}
        for split in [*SPLITS, "other", "all", *ZOOM_BIN_NAMES]:
            if split == "all":
                sub = rs
            elif split in ZOOM_BIN_NAMES:
                sub = [r for r in rs if r.split != "i" and zoom_bin(r.zoom) == split]
            else:
                sub = [r for r in rs if r.split == split]
            if not sub:
                continue
            mma = np.mean([r.mma for r in sub], axis=0)
            herr = np.array([r.h_error for r in sub])
            out[method][split] = {
                "pairs": len(sub), "rep": 100 * np.mean([r.rep for r in sub]), "ms": 100 * np.mean([r.ms for r in sub]),
                "loc1": 100 * float(np.mean([r.loc1 for r in sub])),
                "mma1": 100 * mma[0], "mma3": 100 * mma[2], "mma5": 100 * mma[4],
                "mma_curve": [100 * v for v in mma],
                "kpts": float(np.mean([r.kpts for r in sub])),
                "h1": 100 * float(np.mean(herr <= 1)), "h3": 100 * float(np.mean(herr <= 3)),
                "h5": 100 * float(np.mean(herr <= 5)),
                "time_ms": 1000 * float(np.mean([r.time_s for r in sub])),
            }
            ori = [r.ori15 for r in sub if r.ori15 is not None]
            if ori:
                out[method][split]["ori15"] = 100 * float(np.mean(ori))
    return out


def to_json(results: list[PairResult]) -> list[dict]:
    return [asdict(r) for r in results]
