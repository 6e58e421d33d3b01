r"""Features and matches for other tools: hloc's HDF5 files and COLMAP databases.

* **hloc HDF5** (``h5py``, the ``sfm`` extra): a features file holds one group per image name (a name with ``/``
  makes nested groups, as in hloc) with ``keypoints`` (N, 2) float32 px, ``scores`` (N,), ``descriptors``
  (D, N) -- hloc's transposed layout --, ``image_size`` (W, H) and, from ``--upright false``, ``orientations``
  (N,) degrees; a matches file holds one group per pair,
  named as hloc's ``names_to_pair`` (``name0/name1`` with ``/`` inside a name replaced by ``-``), with
  ``matches0`` (N0,) int32, the index into image 1 or -1, and ``matching_scores0`` (N0,) float32.
* **COLMAP database** (``pycolmap``, the ``sfm`` extra): cameras, images, keypoints and raw matches, ready for
  COLMAP's geometric verification and mapping (``pycolmap.verify_matches`` / ``incremental_mapping``, or the
  ``colmap`` command line).

Coordinates: ours (and hloc's files) put the centre of the top-left pixel at (0, 0), COLMAP puts that pixel's
corner there, so :func:`write_colmap_database` adds 0.5 and :func:`read_colmap_keypoints` subtracts it.
Nothing is overwritten unless ``overwrite=True``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import require_extra

__all__ = ["names_to_pair", "write_features_h5", "read_features_h5", "write_matches_h5", "read_matches_h5",
           "CameraPrior", "write_colmap_database", "read_colmap_keypoints", "read_colmap_matches"]

#: COLMAP's pixel convention minus ours (see the module docstring).
COLMAP_OFFSET = 0.5


def _extra(module: str, what: str):
    """Import an optional dependency of the ``sfm`` extra, with a clear message when it is missing."""
    import importlib

    require_extra(module, "sfm", what)
    return importlib.import_module(module)


def names_to_pair(name0: str, name1: str) -> str:
    """The matches-file group of a pair, as hloc names it."""
    return f"{name0.replace('/', '-')}/{name1.replace('/', '-')}"


def _np(x) -> np.ndarray:
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


def _check_new(path: Path, overwrite: bool) -> None:
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists: pass overwrite=True (or --overwrite) to replace it")
    if path.exists() and path.is_dir():
        raise IsADirectoryError(f"{path} is a folder, not a file")


def write_features_h5(path: str | Path, features: Mapping[str, Mapping], overwrite: bool = False) -> Path:
    """Write ``{image name: extract() output}`` into an hloc features file (layout in the module docstring).

    Each value needs ``keypoints`` (N, 2), ``descriptors`` (N, D) and may have ``scores`` (N,) and ``image_size``
    (W, H); tensors or arrays. Written to a temporary file and renamed: a failure leaves no half-written file.
    """
    h5py = _extra("h5py", "HDF5 feature files")
    path = Path(path)
    _check_new(path, overwrite)
    tmp = path.with_name(path.name + ".part")
    with h5py.File(tmp, "w") as f:
        for name, feat in features.items():
            kp = _np(feat["keypoints"]).astype(np.float32)
            desc = _np(feat["descriptors"])
            if kp.ndim != 2 or kp.shape[1] != 2 or desc.ndim != 2 or desc.shape[0] != kp.shape[0]:
                raise ValueError(f"{name}: keypoints must be (N, 2) and descriptors (N, D), got {kp.shape} and "
                                 f"{desc.shape}")
            g = f.create_group(name)
            g.create_dataset("keypoints", data=kp)
            g.create_dataset("descriptors", data=(desc.astype(np.float32) if desc.dtype != np.uint8 else desc).T)
            scores = feat.get("scores")
            g.create_dataset("scores", data=(np.ones(len(kp)) if scores is None else _np(scores)).astype(np.float32))
            if feat.get("image_size") is not None:
                g.create_dataset("image_size", data=_np(feat["image_size"]).astype(np.int64))
            if feat.get("orientations") is not None:  # degrees, kornia's LAF convention (upright=False)
                g.create_dataset("orientations", data=_np(feat["orientations"]).astype(np.float32))
    tmp.replace(path)
    return path


def read_features_h5(path: str | Path, name: str) -> dict[str, np.ndarray]:
    """One image's features from an hloc features file, descriptors back to (N, D)."""
    h5py = _extra("h5py", "HDF5 feature files")
    with h5py.File(path, "r") as f:
        if name not in f:
            raise KeyError(f"{path} holds no features for {name!r}")
        g = f[name]
        out = {k: g[k][()] for k in g.keys()}
    out["descriptors"] = out["descriptors"].T
    return out


def write_matches_h5(path: str | Path, matches: Mapping[tuple[str, str], tuple], overwrite: bool = False) -> Path:
    """Write ``{(name0, name1): (pairs (K, 2), num_keypoints0, scores (K,) or None)}`` into an hloc matches file."""
    h5py = _extra("h5py", "HDF5 match files")
    path = Path(path)
    _check_new(path, overwrite)
    tmp = path.with_name(path.name + ".part")
    with h5py.File(tmp, "w") as f:
        for (n0, n1), (pairs, num0, scores) in matches.items():
            pairs = _np(pairs).astype(np.int64).reshape(-1, 2)
            if len(pairs) and (pairs[:, 0].max() >= num0 or pairs.min() < 0):
                raise ValueError(f"{n0}/{n1}: match indices outside 0..{num0 - 1}")
            m0 = np.full(num0, -1, dtype=np.int32)
            s0 = np.zeros(num0, dtype=np.float32)
            m0[pairs[:, 0]] = pairs[:, 1]
            s0[pairs[:, 0]] = 1.0 if scores is None else _np(scores)
            g = f.require_group(names_to_pair(n0, n1))
            g.create_dataset("matches0", data=m0)
            g.create_dataset("matching_scores0", data=s0)
    tmp.replace(path)
    return path


def read_matches_h5(path: str | Path, name0: str, name1: str) -> tuple[np.ndarray, np.ndarray]:
    """``(pairs (K, 2), scores (K,))`` of one pair from an hloc matches file (either order of the names)."""
    h5py = _extra("h5py", "HDF5 match files")
    with h5py.File(path, "r") as f:
        for a, b, flip in ((name0, name1, False), (name1, name0, True)):
            key = names_to_pair(a, b)
            if key in f:
                m0, s0 = f[key]["matches0"][()], f[key]["matching_scores0"][()]
                i = np.nonzero(m0 >= 0)[0]
                pairs = np.stack([i, m0[i]], axis=1)
                return (pairs[:, ::-1].copy() if flip else pairs), s0[i]
    raise KeyError(f"{path} holds no matches for {name0!r} / {name1!r}")


@dataclass
class CameraPrior:
    """What is known of an image's camera: its size and, where known, the pinhole intrinsics ``K`` (3x3)."""

    width: int
    height: int
    K: np.ndarray | None = None


def _colmap_camera(pycolmap, cam: CameraPrior):
    if cam.K is not None:
        f = float(np.mean([cam.K[0, 0], cam.K[1, 1]]))
        cx, cy = float(cam.K[0, 2]), float(cam.K[1, 2])
        c = pycolmap.Camera(model="SIMPLE_RADIAL", width=cam.width, height=cam.height, params=[f, cx, cy, 0.0])
        c.has_prior_focal_length = True
        return c
    f = 1.2 * max(cam.width, cam.height)  # COLMAP's default focal length without EXIF
    return pycolmap.Camera(model="SIMPLE_RADIAL", width=cam.width, height=cam.height,
                           params=[f, cam.width / 2, cam.height / 2, 0.0])


def write_colmap_database(path: str | Path, cameras: Mapping[str, CameraPrior], keypoints: Mapping[str, object],
                          matches: Mapping[tuple[str, str], object], single_camera: bool = False,
                          overwrite: bool = False) -> dict[str, int]:
    """A new COLMAP database with one image per ``cameras`` entry, its keypoints and the raw matches of each pair.

    Args:
        path: the ``.db`` file to create.
        cameras: image name -> :class:`CameraPrior` (a ``SIMPLE_RADIAL`` camera; with ``K`` its focal length is
            a prior COLMAP refines, without it COLMAP's default of 1.2 x the longest side).
        keypoints: image name -> (N, 2) px in our convention (shifted by +0.5 for COLMAP).
        matches: (name0, name1) -> (K, 2) keypoint indices.
        single_camera: one camera shared by all images (the first image's prior).
        overwrite: replace an existing file.

    Returns:
        image name -> COLMAP image id.
    """
    pycolmap = _extra("pycolmap", "COLMAP databases")
    path = Path(path)
    _check_new(path, overwrite)
    if path.exists():
        path.unlink()
    missing = [n for n in cameras if n not in keypoints]
    if missing:
        raise ValueError(f"no keypoints for {missing[:3]}")
    db = pycolmap.Database.open(str(path))
    try:
        ids, shared = {}, None
        for name, cam in cameras.items():
            if single_camera:
                shared = shared if shared is not None else db.write_camera(_colmap_camera(pycolmap, cam))
                cam_id = shared
            else:
                cam_id = db.write_camera(_colmap_camera(pycolmap, cam))
            ids[name] = db.write_image(pycolmap.Image(name=name, camera_id=cam_id))
            kp = _np(keypoints[name]).astype(np.float32).reshape(-1, 2) + COLMAP_OFFSET
            db.write_keypoints(ids[name], np.ascontiguousarray(kp))
        for (n0, n1), pairs in matches.items():
            if n0 not in ids or n1 not in ids:
                raise ValueError(f"matches for {n0!r} / {n1!r}, an image not in cameras")
            pairs = np.ascontiguousarray(_np(pairs).astype(np.uint32).reshape(-1, 2))
            db.write_matches(ids[n0], ids[n1], pairs)
    finally:
        db.close()
    return ids


def read_colmap_keypoints(path: str | Path) -> dict[str, np.ndarray]:
    """Image name -> (N, 2) keypoints of a COLMAP database, back in our pixel convention."""
    pycolmap = _extra("pycolmap", "COLMAP databases")
    db = pycolmap.Database.open(str(path))
    try:
        return {im.name: db.read_keypoints(im.image_id)[:, :2] - COLMAP_OFFSET for im in db.read_all_images()}
    finally:
        db.close()


def read_colmap_matches(path: str | Path) -> dict[tuple[str, str], np.ndarray]:
    """(name0, name1) -> (K, 2) raw matches of a COLMAP database (``name0`` the image with the smaller id)."""
    pycolmap = _extra("pycolmap", "COLMAP databases")
    db = pycolmap.Database.open(str(path))
    try:
        names = {im.image_id: im.name for im in db.read_all_images()}
        out = {}
        for a in names:
            for b in names:
                if a < b and db.exists_matches(a, b):
                    out[(names[a], names[b])] = db.read_matches(a, b).astype(np.int64)
        return out
    finally:
        db.close()
