r"""From features to a sparse 3D model: pairs, matches, COLMAP verification and incremental mapping (pycolmap).

One code path for ``kornia-sobelnet match-pairs``, ``kornia-sobelnet reconstruct`` and ``bench sfm``:

* **Pairs** in hloc's ``pairs.txt`` format (one ``name0 name1`` per line, ``#`` comments):
  :func:`exhaustive_pairs`, :func:`sequential_pairs`, or a retrieval list of the user's (:func:`read_pairs`).
* **Matching**: :func:`mutual_ratio_matches` -- mutual nearest neighbours that also pass Lowe's ratio test (0.9,
  the matcher of ``bench multiview`` / ``bench sfm``) -- of each pair, streamed into hloc's ``matches.h5``
  (:func:`match_pairs`: one group per pair, flushed; a run started again skips the pairs already there).
* **COLMAP**: a fresh database of the images, keypoints and raw matches
  (:func:`~kornia_sobelnet.interop.write_colmap_database`), ``pycolmap.verify_matches`` (fixed RANSAC seed) and
  ``pycolmap.incremental_mapping`` (fixed seed); :func:`map_database` keeps the largest model and
  :func:`model_summary` gives the numbers of the paper's Table III.

Needs the ``sfm`` extra (h5py, pycolmap).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .errors import require_extra
from .metrics import mutual_nn_pairs

__all__ = ["mutual_ratio_matches", "exhaustive_pairs", "sequential_pairs", "read_pairs", "write_pairs",
           "match_pairs", "descriptor_distances",
           "verify_database", "map_database", "model_summary", "ModelSummary", "model_poses",
           "reconstruct_images", "summary_table", "DEFAULT_RATIO"]

#: Lowe's ratio of the matcher (the benchmarks' FM-Bench pipeline)
DEFAULT_RATIO = 0.9


def mutual_ratio_matches(dist: torch.Tensor, ratio: float = DEFAULT_RATIO) -> torch.Tensor:
    """Index pairs (K, 2) of a (N0, N1) descriptor distance matrix that are mutual nearest neighbours and pass
    Lowe's ratio test (nearest <= ``ratio`` x second nearest, from image 0's side)."""
    pairs = mutual_nn_pairs(dist)
    if pairs.shape[0] == 0 or dist.shape[1] < 2:
        return pairs
    two = dist.topk(2, dim=1, largest=False).values
    return pairs[two[pairs[:, 0], 0] <= ratio * two[pairs[:, 0], 1]]


def exhaustive_pairs(names: list[str]) -> list[tuple[str, str]]:
    """Every pair of ``names`` once, in order (hloc's ``pairs_from_exhaustive``)."""
    return list(itertools.combinations(names, 2))


def sequential_pairs(names: list[str], window: int) -> list[tuple[str, str]]:
    """Each image with the next ``window`` images in name order (video, a walk with a camera)."""
    if window < 1:
        raise ValueError(f"the sequential window must be at least 1, got {window}")
    names = sorted(names)
    return [(a, b) for i, a in enumerate(names) for b in names[i + 1:i + 1 + window]]


def read_pairs(path: str | Path, names: Iterable[str] | None = None) -> list[tuple[str, str]]:
    """The pairs of an hloc ``pairs.txt`` (``name0 name1`` per line; blank lines and ``#`` comments skipped;
    a pair listed twice, in either order, once). With ``names``, a name that is not among them raises a
    ValueError naming the line."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"pairs file not found: {path}")
    known = None if names is None else set(names)
    out, seen = [], set()
    for i, line in enumerate(path.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2:
            raise ValueError(f"{path}:{i}: expected two image names, got {line!r}")
        a, b = parts[0], parts[1]
        if known is not None:
            for n in (a, b):
                if n not in known:
                    raise ValueError(f"{path}:{i}: {n!r} has no features (names are relative to the image folder)")
        if a == b or (a, b) in seen or (b, a) in seen:
            continue
        seen.add((a, b))
        out.append((a, b))
    if not out:
        raise ValueError(f"{path} lists no pairs")
    return out


def write_pairs(path: str | Path, pairs: Iterable[tuple[str, str]]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{a} {b}\n" for a, b in pairs))
    return path


class _FeatureCache:
    """Descriptors of an open features file, the most recently used ``size`` images kept (as tensors)."""

    def __init__(self, f, size: int = 64) -> None:
        self.f, self.size, self.items = f, size, {}

    def __call__(self, name: str) -> torch.Tensor:
        if name in self.items:
            self.items[name] = self.items.pop(name)
            return self.items[name]
        if name not in self.f or "descriptors" not in self.f[name]:
            raise KeyError(f"the features file holds no features for {name!r}")
        d = torch.from_numpy(np.ascontiguousarray(self.f[name]["descriptors"][()].T))
        if len(self.items) >= self.size:
            self.items.pop(next(iter(self.items)))
        self.items[name] = d
        return d


def match_pairs(features: str | Path, pairs: list[tuple[str, str]], out: str | Path, ratio: float = DEFAULT_RATIO,
                overwrite: bool = False, progress: bool = True) -> dict:
    """Match every pair of ``pairs`` from an hloc features file into an hloc matches file, one pair at a time.

    ``out`` gets one group per pair (:func:`~kornia_sobelnet.interop.names_to_pair`) with ``matches0`` and
    ``matching_scores0`` (1 - the descriptor distance); each group is flushed when written, a pair already in
    ``out`` is skipped (``overwrite=True`` starts afresh). Float descriptors by L2 distance, binary (uint8)
    ones by Hamming distance. Returns ``{"matched", "skipped", "matches"}`` counts.
    """
    from tqdm import tqdm

    require_extra("h5py", "sfm", "match-pairs")
    import h5py

    from .interop import names_to_pair

    features, out = Path(features), Path(out)
    if not features.is_file():
        raise FileNotFoundError(f"features file not found: {features}")
    if out.resolve() == features.resolve():
        raise ValueError(f"--out {out} is the features file itself")
    if overwrite:
        out.unlink(missing_ok=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    stats = {"matched": 0, "skipped": 0, "matches": 0}
    with h5py.File(features, "r") as ff, h5py.File(out, "a") as fm:
        for a, b in pairs:
            for n in (a, b):
                if n not in ff:
                    raise ValueError(f"{features} holds no features for {n!r} (listed in the pairs)")
        desc = _FeatureCache(ff)
        for a, b in tqdm(pairs, desc="match", unit="pair", disable=not progress or len(pairs) < 2):
            key = names_to_pair(a, b)
            if key in fm and "matching_scores0" in fm[key]:
                stats["skipped"] += 1
                continue
            d0, d1 = desc(a), desc(b)
            dist = descriptor_distances(d0, d1)
            m = mutual_ratio_matches(dist, ratio)
            m0 = np.full(d0.shape[0], -1, dtype=np.int32)
            s0 = np.zeros(d0.shape[0], dtype=np.float32)
            m0[m[:, 0].numpy()] = m[:, 1].numpy()
            s0[m[:, 0].numpy()] = (1 - dist[m[:, 0], m[:, 1]] / max(float(dist.max()), 1e-12)).numpy()
            if key in fm:
                del fm[key]
            g = fm.require_group(key)
            g.create_dataset("matches0", data=m0)
            g.create_dataset("matching_scores0", data=s0)  # written last: marks the pair complete
            fm.flush()
            stats["matched"] += 1
            stats["matches"] += int(m.shape[0])
    return stats


def descriptor_distances(d0: torch.Tensor, d1: torch.Tensor) -> torch.Tensor:
    """(N0, N1) L2 distances of float descriptors, Hamming distances of binary (uint8, packed bits) ones."""
    if d0.dtype == torch.uint8:  # binary: Hamming distance over the unpacked bits
        a = torch.from_numpy(np.unpackbits(d0.numpy(), axis=1).astype(np.float32))
        b = torch.from_numpy(np.unpackbits(d1.numpy(), axis=1).astype(np.float32))
        return a @ (1 - b).T + (1 - a) @ b.T
    return torch.cdist(d0.float(), d1.float())


def verify_database(db_path: str | Path, pairs_path: str | Path, seed: int = 0) -> tuple[int, int]:
    """COLMAP's geometric verification of the pairs of ``pairs_path`` in the database (fixed RANSAC seed);
    returns (pairs with inliers, inlier matches)."""
    import pycolmap

    opts = pycolmap.TwoViewGeometryOptions()
    opts.ransac.random_seed = seed
    pycolmap.verify_matches(str(db_path), str(pairs_path), opts)
    db = pycolmap.Database.open(str(db_path))
    try:
        _, inliers = db.read_two_view_geometry_num_inliers()
    finally:
        db.close()
    return int(sum(1 for n in inliers if n > 0)), int(sum(inliers))


def map_database(db_path: str | Path, image_dir: str | Path, out_dir: str | Path, threads: int = 2,
                 seed: int = 0):
    """COLMAP's incremental mapping (fixed seed): ``(folder, model)`` of the largest model (most images, then
    points), or ``(None, None)``. Each model COLMAP finds is written under ``out_dir`` (``0/``, ``1/``...)."""
    import pycolmap

    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = threads
    opts.random_seed = seed
    opts.extract_colors = False
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    models = pycolmap.incremental_mapping(str(db_path), str(image_dir), str(out_dir), opts)
    if not models:
        return None, None
    key = max(models, key=lambda k: (models[k].num_reg_images(), models[k].num_points3D()))
    return Path(out_dir) / str(key), models[key]


@dataclass
class ModelSummary:
    """The paper's Table III columns of a sparse model."""

    registered: int = 0
    points: int = 0
    observations: int = 0
    track_length: float = 0.0
    obs_per_image: float = 0.0
    reproj_error: float = 0.0


def model_summary(model) -> ModelSummary:
    """:class:`ModelSummary` of a pycolmap reconstruction (zeros for None or an empty model)."""
    if model is None or model.num_reg_images() == 0:
        return ModelSummary()
    return ModelSummary(int(model.num_reg_images()), int(model.num_points3D()),
                        int(model.compute_num_observations()), float(model.compute_mean_track_length()),
                        float(model.compute_mean_observations_per_reg_image()),
                        float(model.compute_mean_reprojection_error()))


def model_poses(model) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Image name -> (R world->camera, camera centre) of the registered images of a pycolmap model."""
    out = {}
    for im in model.images.values():
        if im.has_pose:
            out[im.name] = (np.array(im.cam_from_world().rotation.matrix()), np.array(im.projection_center()))
    return out


def read_h5_for_database(features: str | Path, matches: str | Path, pairs: list[tuple[str, str]]
                         ) -> tuple[dict[str, np.ndarray], dict[str, tuple[int, int]],
                                    dict[tuple[str, str], np.ndarray]]:
    """(keypoints, image sizes (W, H), raw matches) of the images in ``pairs`` from hloc feature / match files."""
    import h5py

    from .interop import names_to_pair

    names = list(dict.fromkeys(n for p in pairs for n in p))
    kps, sizes, raw = {}, {}, {}
    with h5py.File(features, "r") as ff:
        for n in names:
            kps[n] = ff[n]["keypoints"][()]
            size = ff[n]["image_size"][()] if "image_size" in ff[n] else np.zeros(0)
            sizes[n] = (int(size[0]), int(size[1])) if size.size == 2 else None
    with h5py.File(matches, "r") as fm:
        for a, b in pairs:
            key = names_to_pair(a, b)
            if key not in fm:
                raise ValueError(f"{matches} holds no matches for {a} / {b}")
            m0 = fm[key]["matches0"][()]
            i = np.nonzero(m0 >= 0)[0]
            raw[(a, b)] = np.stack([i, m0[i]], axis=1).astype(np.int64)
    return kps, sizes, raw


def cameras_for(names: list[str], sizes: Mapping[str, tuple[int, int] | None], image_dir: Path,
                K: Mapping[str, np.ndarray] | None = None) -> dict:
    """A :class:`~kornia_sobelnet.interop.CameraPrior` per image: its size (from the features, else read from
    the file) and, where given, K."""
    from .interop import CameraPrior
    from .io import read_image_u8

    out = {}
    for n in names:
        size = sizes.get(n)
        if size is None:
            h, w = read_image_u8(image_dir / n).shape[:2]
            size = (w, h)
        out[n] = CameraPrior(size[0], size[1], None if K is None else K.get(n))
    return out


def reconstruct_images(feat, images: str | Path, out: str | Path, pairs: str | Path | None = None,
                       max_exhaustive: int = 200, sequential: int | None = None, camera: str = "auto",
                       ratio: float = DEFAULT_RATIO, threads: int = 2, workers: int = 1, overwrite: bool = False,
                       progress: bool = True, say=print) -> dict:
    """Photos to a sparse model in ``out``: features (``features.h5``), pairs (``pairs.txt``), matches
    (``matches.h5``), a COLMAP database (``database.db``), verification, incremental mapping (``sparse/0``...,
    the largest first in ``summary.json``), ``summary.md`` and a picture ``model.png``.

    Args:
        feat: a :class:`~kornia_sobelnet.feature.SobelNetDesNet`.
        images: the folder of photos (names relative to it, as hloc's ``image_dir``).
        pairs: an hloc ``pairs.txt`` (retrieval, sequential...) to match instead of every pair.
        max_exhaustive: without ``pairs`` / ``sequential``, every pair is matched up to this many images
            (beyond it a ValueError asks for a pairs list).
        sequential: match each image with the next ``sequential`` ones in name order.
        camera: ``single`` (one camera shared by all images), ``per-image``, or ``auto`` (single when every
            image has the same size, as photos of one camera do).
        overwrite: redo features and matches (default: a run started again reuses what is complete in ``out``).
    """
    import json

    require_extra("pycolmap", "sfm", "reconstruct (COLMAP verification and mapping)")
    require_extra("h5py", "sfm", "reconstruct")
    from .collection import extract_collection, extraction_settings, find_images, open_feature_writer
    from .interop import write_colmap_database

    images, out = Path(images), Path(out)
    if not images.is_dir():
        raise NotADirectoryError(f"{images} is not a folder of photos")
    if camera not in ("auto", "single", "per-image"):
        raise ValueError(f"camera must be auto, single or per-image, got {camera!r}")
    jobs, _ = find_images([images])
    if len(jobs) < 2:
        raise ValueError(f"{images}: a reconstruction needs at least 2 photos, found {len(jobs)}")
    names = [j.name for j in jobs]
    if pairs is not None:
        pair_list = read_pairs(pairs, names)
        how = f"{len(pair_list)} pairs from {pairs}"
    elif sequential is not None:
        pair_list = sequential_pairs(names, sequential)
        how = f"{len(pair_list)} sequential pairs (window {sequential})"
    elif len(names) <= max_exhaustive:
        pair_list = exhaustive_pairs(names)
        how = f"all {len(pair_list)} pairs"
    else:
        raise ValueError(f"{len(names)} photos are more than --max-exhaustive {max_exhaustive} for matching every "
                         f"pair: give --pairs pairs.txt (e.g. from retrieval) or --sequential N")
    out.mkdir(parents=True, exist_ok=True)
    settings = extraction_settings(feat)
    with open_feature_writer(out / "features.h5", settings, overwrite=overwrite) as w:
        if w.done:
            say(f"skipping {sum(n in w.done for n in names)} of {len(names)} photos already in {w.path}")
        rep = extract_collection(feat, jobs, w, workers=workers, progress=progress)
    if rep.failures:
        raise ValueError(f"{len(rep.failures)} photo(s) could not be read, e.g. {rep.failures[0][0]}: "
                         f"{rep.failures[0][1]}")
    write_pairs(out / "pairs.txt", pair_list)
    say(f"matching {how}")
    match_pairs(out / "features.h5", pair_list, out / "matches.h5", ratio=ratio, overwrite=overwrite,
                progress=progress)
    kps, sizes, raw = read_h5_for_database(out / "features.h5", out / "matches.h5", pair_list)
    used = [n for n in names if n in kps]
    cams = cameras_for(used, sizes, images)
    single = camera == "single" or (camera == "auto" and len({(c.width, c.height) for c in cams.values()}) == 1)
    write_colmap_database(out / "database.db", cams, kps, raw, single_camera=single, overwrite=True)
    inlier_pairs, inlier_matches = verify_database(out / "database.db", out / "pairs.txt")
    say(f"verified: {inlier_pairs} of {len(pair_list)} pairs with inliers, {inlier_matches} inlier matches; mapping")
    sparse = out / "sparse"
    if sparse.exists():  # the models of an earlier run: replaced by this one's
        import shutil

        shutil.rmtree(sparse)
    folder, model = map_database(out / "database.db", images, sparse, threads=threads)
    s = model_summary(model)
    summary = {"images": len(names), **s.__dict__, "pairs": len(pair_list), "inlier_pairs": inlier_pairs,
               "inlier_matches": inlier_matches, "raw_matches": int(sum(len(m) for m in raw.values())),
               "keypoints_per_image": round(float(np.mean([len(k) for k in kps.values()])), 1),
               "camera": "single" if single else "per-image", "model": None, "settings": settings}
    if model is not None and s.registered:
        summary["model"] = str(folder.relative_to(out))
        from .io import write_rgb
        from .viz import draw_sparse_model

        pts = np.array([p.xyz for p in model.points3D.values()]) if s.points else np.zeros((0, 3))
        write_rgb(out / "model.png", draw_sparse_model(pts, model_poses(model)))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "summary.md").write_text(summary_table(summary) + "\n")
    return summary


def summary_table(summary: Mapping) -> str:
    """The summary of :func:`reconstruct_images` as a markdown table."""
    rows = [("photos", summary["images"]), ("registered images", summary["registered"]),
            ("sparse points", summary["points"]), ("observations", summary["observations"]),
            ("mean track length", f"{summary['track_length']:.2f}"),
            ("observations / image", f"{summary['obs_per_image']:.1f}"),
            ("mean reprojection error px", f"{summary['reproj_error']:.3f}"),
            ("pairs matched / with inliers", f"{summary['pairs']} / {summary['inlier_pairs']}"),
            ("inlier matches", summary["inlier_matches"]), ("keypoints / image", summary["keypoints_per_image"]),
            ("camera", summary["camera"]), ("model", summary["model"] or "none")]
    return "| | |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)
