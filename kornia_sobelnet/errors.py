r"""The project's own exceptions, and the check that names the pip extra a command needs.

The command line turns them (and every ``ValueError`` / ``TypeError`` / bad-path ``OSError``) into one line and
exit code 2; see :func:`kornia_sobelnet.cli.main`.
"""

from __future__ import annotations

import importlib.util

__all__ = ["DataError", "InvalidCheckpointError", "InvalidWeightsError", "MissingExtraError", "require_extra"]


class InvalidWeightsError(ValueError):
    """A file that should hold network weights is not a readable kornia-sobelnet weights file."""


class InvalidCheckpointError(ValueError):
    """A training checkpoint (``last.ckpt``) is truncated or corrupt."""


class DataError(ValueError):
    """The training data cannot be used as configured (no folder given, no usable image in a split)."""


class MissingExtraError(ImportError):
    """An optional dependency is not installed; the message says which pip extra brings it."""


def require_extra(module: str, extra: str, what: str) -> None:
    """Raise :class:`MissingExtraError` naming ``pip install 'kornia-sobelnet[extra]'`` when ``module`` cannot be
    imported (checked without importing it)."""
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise MissingExtraError(f"{what} needs the '{module}' package: pip install 'kornia-sobelnet[{extra}]' "
                                f"(or pip install -e '.[{extra}]' in a checkout)")
