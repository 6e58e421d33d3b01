r"""Small helpers that the Hydra configs point at (``_target_``) and that ``train.py`` calls."""

from __future__ import annotations

import zipfile
from pathlib import Path

from ..errors import InvalidCheckpointError
from ..sobelnet import SobelNet
from ..weights import config_weights_name, packaged_weights

__all__ = ["check_checkpoint", "load_sobelnet", "load_teacher", "resolve_ckpt_path"]


def load_sobelnet(path: str | None = None, config: str = "paper") -> SobelNet | None:
    """The frozen detector of the descriptor stage: ``path``, else the packaged weights of ``config``, else None
    (random)."""
    if path:
        return SobelNet.from_pretrained(path)
    name = config_weights_name("sobelnet", config)
    if packaged_weights(name) is not None:
        return SobelNet.from_pretrained(name)
    return None


def load_teacher(path: str | None = None):
    """The score map to distil from: a SobelNet weights file or packaged name (``sobelnet``: the paper network), a
    peer's keypoint score map (:data:`~kornia_sobelnet.training.teachers.KEYPOINT_TEACHERS`, e.g. ``aliked-n16``),
    or None. Either has ``logits(grey)``."""
    if not path:
        return None
    from .teachers import KEYPOINT_TEACHERS, build_keypoint_teacher

    return build_keypoint_teacher(path) if path in KEYPOINT_TEACHERS else SobelNet.from_pretrained(path)


def resolve_ckpt_path(ckpt_path: str | None, output_dir: str | Path) -> str | None:
    r"""What ``trainer.fit(ckpt_path=...)`` gets.

    ``auto`` resumes from ``<output_dir>/checkpoints/last.ckpt`` when it exists (a killed run continues) and
    starts fresh otherwise; ``last`` requires that file; ``null`` starts fresh; anything else is a path.
    """
    last = Path(output_dir) / "checkpoints" / "last.ckpt"
    if ckpt_path in (None, "", "null", "none"):
        return None
    if ckpt_path == "auto":
        return check_checkpoint(last) if last.is_file() else None
    if ckpt_path == "last":
        if not last.is_file():
            raise FileNotFoundError(f"ckpt_path=last but {last} does not exist (use ckpt_path=auto or a path)")
        return check_checkpoint(last)
    if not Path(ckpt_path).is_file():
        raise FileNotFoundError(f"checkpoint not found: {ckpt_path}")
    return check_checkpoint(ckpt_path)


def check_checkpoint(path: str | Path) -> str:
    """``path`` if it is a complete ``torch.save`` archive (every member's CRC checked, nothing unpickled), else
    :class:`~kornia_sobelnet.errors.InvalidCheckpointError` naming it."""
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        bad = str(e) or type(e).__name__
    if bad is not None:
        raise InvalidCheckpointError(f"{path} is truncated or corrupt ({bad}); delete it to restart, or resume from "
                                     "another checkpoint with ckpt_path=PATH")
    return str(path)
