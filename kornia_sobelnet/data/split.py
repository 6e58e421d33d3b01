r"""The held-out split of a photo collection: a property of the photos, never of an experiment.

A photo is held out when a stable hash of its *group* falls below ``val_fraction``. The group is the photo's path
relative to the collection root, except for video frames, whose group is their sequence, so that neighbouring
(near-duplicate) frames always fall on one side together:

* CamVid-style names ``<split>_<sequence>_<frame>.<ext>`` (``train_0016E5_05550.jpg``, ``val_0016E5_08139.jpg``):
  the group is ``<folder>/<sequence>`` (the split prefix does not matter);
* folders named in :data:`VIDEO_FOLDERS` (``tum_fr3``) and any folder that holds a file named
  :data:`SEQUENCE_MARKER` (``.sequence``, a user's mark): the group is the folder, frames in subfolders included.

No seed enters: the split is the same for every run, every seed and ``bench make-val``, and a larger fraction only
adds groups (a photo held out at 3 % is held out at 5 %). ``held_out.txt`` files (one path per line, relative to the
collection root) list held-out photos; :func:`check_disjoint` is the refusal every training run applies.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path, PurePosixPath

from ..errors import DataError
from .stream import stream_seed

__all__ = ["HELD_OUT_FILE", "SEQUENCE_MARKER", "VIDEO_FOLDERS", "group_key", "held_out_score", "split_files",
           "read_file_list", "write_file_list", "check_disjoint"]

HELD_OUT_FILE = "held_out.txt"
SEQUENCE_MARKER = ".sequence"
VIDEO_FOLDERS = ("tum_fr3",)
_CAMVID = re.compile(r"^(?:train|val|test)_([A-Za-z0-9]+)_f?\d+$")


def _marked_folders(root: Path) -> set[PurePosixPath]:
    return {PurePosixPath(p.parent.relative_to(root).as_posix()) for p in root.rglob(SEQUENCE_MARKER) if p.is_file()}


def group_key(rel: PurePosixPath, marked: set[PurePosixPath] = frozenset()) -> str:
    """The split group of a photo at ``rel`` (relative to the collection root); see the module docstring."""
    rel = PurePosixPath(rel)
    for folder in reversed(rel.parents[:-1] if len(rel.parents) > 1 else ()):  # outermost sequence folder wins
        if folder in marked or folder.name in VIDEO_FOLDERS:
            return f"seq:{folder}"
    m = _CAMVID.match(rel.stem)
    if m:
        return f"seq:{rel.parent / m.group(1)}"
    return f"file:{rel}"


def held_out_score(key: str) -> float:
    """A number in [0, 1) fixed by ``key`` alone (SHA-256, :func:`~kornia_sobelnet.data.stream.stream_seed`): the
    group is held out when it is below the fraction."""
    return stream_seed(key) / 2.0**62


def split_files(files: list[Path], root: str | Path, val_fraction: float) -> tuple[list[Path], list[Path]]:
    r"""(training files, held-out files) of ``files`` (all under ``root``), both in the given order.

    Groups whose :func:`held_out_score` is below ``val_fraction`` are held out; when none is, the group with the
    lowest score (so there is always a held-out file). With a single group both lists hold every file (and a
    warning says so): there is nothing to hold out.
    """
    if not 0.0 < val_fraction < 1.0:
        raise DataError(f"data.val_fraction must be in (0, 1), got {val_fraction}")
    root = Path(root).expanduser()
    marked = _marked_folders(root)
    keys = [group_key(PurePosixPath(Path(f).relative_to(root).as_posix()), marked) for f in files]
    score = {k: held_out_score(k) for k in set(keys)}
    held_groups = {k for k, s in score.items() if s < val_fraction} or {min(score, key=score.get)}
    if len(score) == 1:
        warnings.warn(f"{len(files)} image(s) in one split group under {root}: validation uses the training images",
                      stacklevel=2)
        return list(files), list(files)
    train = [f for f, k in zip(files, keys) if k not in held_groups]
    held = [f for f, k in zip(files, keys) if k in held_groups]
    return train, held


def read_file_list(path: str | Path, root: str | Path) -> list[Path]:
    """The files of a ``held_out.txt`` / ``train_files.txt`` (one path per line relative to ``root``; ``#`` comments)."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise DataError(f"held-out list not found: {path}")
    lines = (ln.strip() for ln in path.read_text().splitlines())
    return [Path(root) / ln for ln in lines if ln and not ln.startswith("#")]


def write_file_list(path: str | Path, files: list[Path], root: str | Path, header: str = "") -> Path:
    """Write ``files`` as paths relative to ``root``, one per line, sorted (the format :func:`read_file_list` reads)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rels = sorted(Path(f).relative_to(root).as_posix() for f in files)
    path.write_text("".join(f"# {ln}\n" for ln in header.splitlines()) + "".join(f"{r}\n" for r in rels))
    return path


def check_disjoint(train_files: list[Path], held_out: list[Path], source: str | Path) -> None:
    """Raise :class:`~kornia_sobelnet.errors.DataError` naming the first training file that ``source`` holds out."""
    held = {Path(f).resolve() for f in held_out}
    clash = [f for f in train_files if Path(f).resolve() in held]
    if clash:
        more = f" (and {len(clash) - 1} more)" if len(clash) > 1 else ""
        raise DataError(f"training would see held-out photo {clash[0]}{more}, listed in {source}: "
                        "remove it from the photo folder or raise data.val_fraction to hold it out")
