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

__all__ = ["names_to_pair", "write_feature_group", "write_features_h5", "read_features_h5", "H5FeatureWriter",
           "merge_features_h5", "read_settings_h5", "settings_mismatch", "feature_names_h5", "write_matches_h5",
           "read_matches_h5", "CameraPrior", "write_colmap_database", "read_colmap_keypoints", "read_colmap_matches"]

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


def write_feature_group(f, name: str, feat: Mapping) -> None:
    """One image's features as the group ``name`` of the open h5py file ``f`` (layout in the module docstring).

    ``image_size`` is written last (a zero-size one when the features have none): a group that has it is
    complete, one without it was cut short (:class:`H5FeatureWriter` redoes it)."""
    kp = _np(feat["keypoints"]).astype(np.float32)
    desc = _np(feat["descriptors"])
    if kp.ndim != 2 or kp.shape[1] != 2 or desc.ndim != 2 or desc.shape[0] != kp.shape[0]:
        raise ValueError(f"{name}: keypoints must be (N, 2) and descriptors (N, D), got {kp.shape} and "
                         f"{desc.shape}")
    if name in f:
        del f[name]
    g = f.create_group(name)
    g.create_dataset("keypoints", data=kp)
    desc = desc if desc.dtype == np.uint8 else desc.astype(np.float32, copy=False)
    g.create_dataset("descriptors", data=np.ascontiguousarray(desc.T))  # hloc's (D, N)
    scores = feat.get("scores")
    g.create_dataset("scores", data=(np.ones(len(kp)) if scores is None else _np(scores)).astype(np.float32))
    if feat.get("orientations") is not None:  # degrees, kornia's LAF convention (upright=False)
        g.create_dataset("orientations", data=_np(feat["orientations"]).astype(np.float32))
    size = feat.get("image_size")
    g.create_dataset("image_size", data=(np.zeros(0) if size is None else _np(size)).astype(np.int64))


def write_features_h5(path: str | Path, features: Mapping[str, Mapping], overwrite: bool = False) -> Path:
    """Write ``{image name: extract() output}`` into an hloc features file (layout in the module docstring).

    Each value needs ``keypoints`` (N, 2), ``descriptors`` (N, D) and may have ``scores`` (N,) and ``image_size``
    (W, H); tensors or arrays. Written to a temporary file and renamed: a failure leaves no half-written file.
    For many images, one at a time as they are computed: :class:`H5FeatureWriter`.

    Example:
        >>> import tempfile, numpy as np
        >>> path = write_features_h5(tempfile.mkdtemp() + "/features.h5", {"a.jpg": {
        ...     "keypoints": np.zeros((3, 2)), "descriptors": np.ones((3, 4)), "image_size": np.array([64, 48])}})
        >>> sorted(read_features_h5(path, "a.jpg")), read_features_h5(path, "a.jpg")["descriptors"].shape
        (['descriptors', 'image_size', 'keypoints', 'scores'], (3, 4))
    """
    h5py = _extra("h5py", "HDF5 feature files")
    path = Path(path)
    _check_new(path, overwrite)
    tmp = path.with_name(path.name + ".part")
    with h5py.File(tmp, "w") as f:
        for name, feat in features.items():
            write_feature_group(f, name, feat)
    tmp.replace(path)
    return path


#: the root attribute of a features file that records how its features were computed (JSON)
SETTINGS_ATTR = "kornia_sobelnet_settings"


def feature_names_h5(f) -> tuple[list[str], list[str]]:
    """(complete, cut short) image names of an open features file: every group that holds ``keypoints``, complete
    where it also holds ``image_size`` (written last by :func:`write_feature_group`)."""
    done, partial = [], []

    def visit(name, obj):
        if hasattr(obj, "keys") and "keypoints" in obj:
            (done if "image_size" in obj else partial).append(name)

    f.visititems(visit)
    return done, partial


def read_settings_h5(path: str | Path) -> dict | None:
    """The settings recorded in a features file by :class:`H5FeatureWriter` (None: none recorded)."""
    import json

    h5py = _extra("h5py", "HDF5 feature files")
    with h5py.File(path, "r") as f:
        raw = f.attrs.get(SETTINGS_ATTR)
    return None if raw is None else json.loads(raw)


def settings_mismatch(have: dict | None, want: dict) -> str | None:
    """None when two settings records agree, else a sentence naming the first keys that differ."""
    if have is None:
        return "it records no kornia-sobelnet settings"
    diff = [k for k in sorted(set(have) | set(want)) if have.get(k) != want.get(k)]
    if not diff:
        return None
    return "it was written with " + ", ".join(f"{k}={have.get(k)!r} (now {want.get(k)!r})" for k in diff[:4])


class H5FeatureWriter:
    """An hloc features file written one image at a time, for collections of any size.

    Each :meth:`write` adds one group and flushes the file, so memory stays flat in the number of images and a
    run that is stopped (Ctrl-C, SIGTERM: the file is closed cleanly) leaves every completed image readable.
    Opening an existing file resumes it: :attr:`done` holds its complete images, a group that was cut short is
    redone, and its recorded ``settings`` must equal these (else a ValueError naming what differs: features of
    two different extractors never mix in one file). ``overwrite=True`` starts the file afresh.

    Example:
        >>> import tempfile, numpy as np
        >>> path = tempfile.mkdtemp() + "/features.h5"
        >>> with H5FeatureWriter(path, {"max_keypoints": 2}) as w:
        ...     w.write("a.jpg", {"keypoints": np.zeros((2, 2)), "descriptors": np.ones((2, 4)),
        ...                       "image_size": np.array([64, 48])})
        >>> with H5FeatureWriter(path, {"max_keypoints": 2}) as w:
        ...     sorted(w.done)
        ['a.jpg']
    """

    def __init__(self, path: str | Path, settings: Mapping, overwrite: bool = False) -> None:
        import json

        h5py = _extra("h5py", "HDF5 feature files")
        self.path = Path(path)
        self.settings = dict(settings)
        if self.path.is_dir():
            raise IsADirectoryError(f"{self.path} is a folder, not a file")
        if overwrite:
            self.path.unlink(missing_ok=True)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._f = h5py.File(self.path, "a")
        except OSError as e:
            raise ValueError(f"{self.path} is not a readable HDF5 file ({e}): pass --overwrite to replace it") from None
        _small_metadata_cache(self._f)
        done, partial = feature_names_h5(self._f)
        if done or partial:
            raw = self._f.attrs.get(SETTINGS_ATTR)
            why = settings_mismatch(None if raw is None else json.loads(raw), self.settings)
            if why:
                self._f.close()
                raise ValueError(f"{self.path} holds features of other settings: {why}; pass --overwrite to "
                                 f"replace it or choose another --out")
        self._f.attrs[SETTINGS_ATTR] = json.dumps(self.settings, sort_keys=True)
        self.done: set[str] = set(done)
        self.partial: list[str] = partial

    def write(self, name: str, features: Mapping) -> None:
        """Add (or replace) one image's features and flush them to disk."""
        write_feature_group(self._f, name, features)
        self._f.flush()
        self.done.add(name)

    def copy_from(self, src, name: str) -> None:
        """Copy the group ``name`` of another open features file (:func:`merge_features_h5`)."""
        if name in self._f:
            del self._f[name]
        parent = name.rpartition("/")[0]
        src.copy(src[name], self._f.require_group(parent) if parent else self._f, name=name.rpartition("/")[2])
        self.done.add(name)

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        if self._f.id.valid:
            self._f.close()

    def __enter__(self) -> H5FeatureWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _small_metadata_cache(f, size: int = 1 << 20) -> None:
    """Cap HDF5's metadata cache of ``f`` at ``size`` bytes (its default grows to tens of MB over the first
    thousand groups): its allocations, interleaved with each image's short-lived buffers, held that much and more
    of the C heap resident (``docs/collections.md``)."""
    c = f.id.get_mdc_config()
    c.set_initial_size, c.initial_size, c.min_size, c.max_size = True, size, size // 2, size
    c.incr_mode = c.decr_mode = c.flash_incr_mode = 0  # fixed size: no adaptive resizing
    f.id.set_mdc_config(c)


def merge_features_h5(shards: list[str | Path], out: str | Path, overwrite: bool = False, say=print) -> dict:
    """Merge features files (``extract --shard K/N``, Ray blocks) into ``out``, which may already hold images.

    All files must record the same settings (the first shard's, or ``out``'s); an image in two shards must have
    equal features (else a ValueError naming it); images cut short in a shard are left out and counted.
    Returns ``{"added", "already", "cut_short"}`` counts.
    """
    import json

    h5py = _extra("h5py", "HDF5 feature files")
    shards = [Path(s) for s in shards]
    if not shards:
        raise ValueError("merge-features needs at least one shard file")
    for s in shards:
        if not s.is_file():
            raise FileNotFoundError(f"shard file not found: {s}")
        if s.resolve() == Path(out).resolve():
            raise ValueError(f"{s} is the output file itself")
    settings = read_settings_h5(shards[0])
    if settings is None:
        raise ValueError(f"{shards[0]} records no kornia-sobelnet settings: not written by extract")
    counts = {"added": 0, "already": 0, "cut_short": 0}
    with H5FeatureWriter(out, settings, overwrite=overwrite) as w:
        origin = {n: out for n in w.done}
        for s in shards:
            with h5py.File(s, "r") as f:
                raw = f.attrs.get(SETTINGS_ATTR)
                why = settings_mismatch(None if raw is None else json.loads(raw), settings)
                if why:
                    raise ValueError(f"{s} cannot be merged with {shards[0]}: {why}")
                done, partial = feature_names_h5(f)
                counts["cut_short"] += len(partial)
                for name in done:
                    if name in w.done:
                        if not _same_group(f[name], w._f[name]):
                            raise ValueError(f"{name} is in {origin[name]} and in {s} with different features")
                        counts["already"] += 1
                        continue
                    w.copy_from(f, name)
                    origin[name] = s
                    counts["added"] += 1
            w.flush()
    say(f"merged {len(shards)} file(s) into {out}: {counts['added']} images added, {counts['already']} already "
        f"there" + (f", {counts['cut_short']} cut short left out" if counts["cut_short"] else ""))
    return counts


def _same_group(a, b) -> bool:
    return sorted(a.keys()) == sorted(b.keys()) and all(np.array_equal(a[k][()], b[k][()]) for k in a.keys())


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
    """Write ``{(name0, name1): (pairs (K, 2), num_keypoints0, scores (K,) or None)}`` into an hloc matches file.

    Example:
        >>> import tempfile, numpy as np
        >>> pairs = {("a.jpg", "b.jpg"): (np.array([[0, 2]]), 3, None)}  # keypoint 0 of a.jpg <-> 2 of b.jpg
        >>> path = write_matches_h5(tempfile.mkdtemp() + "/matches.h5", pairs)
        >>> read_matches_h5(path, "a.jpg", "b.jpg")[0].tolist()
        [[0, 2]]
    """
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
