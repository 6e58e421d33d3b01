r"""Reading and writing the networks' weights: package data or a user file, never a download.

The format is a plain ``torch.save({"state_dict": ..., "config": {...}})`` file read back with
``torch.load(..., weights_only=True)``: no code is ever unpickled.
"""

from __future__ import annotations

import importlib.resources
import pickle
import re
from pathlib import Path
from typing import Any

import torch

from .errors import InvalidWeightsError

__all__ = ["packaged_weights", "load_weights", "save_weights", "WeightsNotFoundError", "PretrainedMixin",
           "config_weights_name", "resolve_config"]


class WeightsNotFoundError(FileNotFoundError):
    """No trained weights are available for the requested network."""


def packaged_weights(name: str) -> Path | None:
    r"""Path of ``kornia_sobelnet/weights/<name>.pth`` shipped in the package, or None if absent."""
    res = importlib.resources.files("kornia_sobelnet").joinpath("weights", f"{name}.pth")
    return Path(str(res)) if res.is_file() else None


def load_weights(path_or_name: str | Path) -> dict[str, Any]:
    r"""Load a weights file (a path, or the name of a packaged file such as ``"sobelnet"``).

    Returns the saved dict with at least ``state_dict``. Raises :class:`WeightsNotFoundError` with instructions
    when nothing is found.
    """
    path = Path(path_or_name)
    if not path.is_file():
        packaged = packaged_weights(str(path_or_name))
        if packaged is None:
            raise WeightsNotFoundError(
                f"no weights at '{path_or_name}' and no packaged weights named '{path_or_name}'. Train them with "
                "`python train.py stage=detector` / `stage=descriptor` (see docs/training.md) and pass the exported "
                "file with from_pretrained(PATH) or --weights, or use pretrained=False for random weights."
            )
        path = packaged
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # random bytes: UnpicklingError; truncated: RuntimeError / OSError from the zip reader
        raise InvalidWeightsError(f"{path} is not a valid weights file ({_load_failure(e)}); expected what "
                                  "train.py exports (sobelnet.pth / desnet.pth)") from None
    if isinstance(data, dict) and "state_dict" not in data and all(isinstance(v, torch.Tensor) for v in data.values()):
        data = {"state_dict": data}
    if not isinstance(data, dict) or "state_dict" not in data:
        raise InvalidWeightsError(f"{path} is not a kornia-sobelnet weights file (expected a dict with 'state_dict')")
    return data


def _load_failure(e: Exception) -> str:
    """One short reason for a failed ``torch.load(weights_only=True)``."""
    msg = re.sub(r"\x1b\[[0-9;]*m", "", str(e))
    if "Unsupported global" in msg or "GLOBAL" in msg:
        return "it holds pickled Python objects, which are never loaded: weights_only=True"
    if "Weights only load failed" in msg or isinstance(e, pickle.UnpicklingError):
        return "not a file written by torch.save"
    first = msg.strip().splitlines()[0] if msg.strip() else type(e).__name__
    if isinstance(e, (OSError, RuntimeError, EOFError)):
        return f"truncated or corrupt archive: {first[:120]}"
    return f"torch.load failed: {first[:160]}"


def save_weights(path: str | Path, state_dict: dict[str, torch.Tensor], config: dict[str, Any] | None = None,
                 **meta: Any) -> Path:
    r"""Write weights (tensors moved to CPU) plus an optional architecture ``config`` and metadata."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sd = {k: v.detach().cpu().clone() for k, v in state_dict.items()}
    torch.save({"state_dict": sd, "config": dict(config or {}), **meta}, path)
    return path


def config_weights_name(net: str, config: str, upright: bool = True) -> str:
    """Packaged weights name of a named configuration: ``sobelnet`` / ``desnet`` for ``paper``, else
    ``<net>_<config>``; ``upright=False``: the rotation-trained file, ``_rot`` appended (``desnet_fast_rot``)."""
    return (net if config == "paper" else f"{net}_{config}") + ("" if upright else "_rot")


def resolve_config(configs: dict[str, dict[str, Any]], config: str, defaults: dict[str, Any],
                   overrides: dict[str, Any], net: str) -> dict[str, Any]:
    """``defaults`` updated by the named ``config`` and then by ``overrides``, with clear errors for unknown names."""
    if config not in configs:
        raise ValueError(f"unknown {net} config {config!r}; known: {sorted(configs)}")
    unknown = set(overrides) - set(defaults)
    if unknown:
        raise ValueError(f"unknown {net} options {sorted(unknown)}; known: {sorted(defaults)}")
    return {**defaults, **configs[config], **overrides}


class PretrainedMixin:
    r"""``from_pretrained`` / ``load_from`` for a module with a ``conf`` dict whose keys are ``default_conf``'s.

    Subclasses set ``default_conf`` and ``weights_name`` (the packaged file, e.g. ``"sobelnet"``).
    """

    default_conf: dict[str, Any] = {}
    weights_name: str = ""
    #: options a weights file of an earlier version may record: (name, the one value still built)
    retired_options: dict[str, Any] = {}

    @classmethod
    def from_pretrained(cls, path: str | Path | None = None):
        """Build the network from a weights file (default: the packaged one), architecture included."""
        src = path if path is not None else cls.weights_name
        data = load_weights(src)
        config = dict(data.get("config", {}))
        for key, kept in cls.retired_options.items():
            if key in config and config.pop(key) != kept:
                raise InvalidWeightsError(f"{src} holds a {cls.__name__} trained with {key}={data['config'][key]!r}, "
                                          f"an ablation option that version 0.5.0 removed (only {kept!r} remains)")
        try:
            net = cls(**{k: v for k, v in config.items() if k in cls.default_conf})
            net.load_state_dict(data["state_dict"], strict=True)
        except (RuntimeError, ValueError, TypeError) as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise InvalidWeightsError(f"{src} does not hold {cls.__name__} weights ({first[:160]})") from None
        return net.eval()

    def set_channels_last(self, enabled: bool = True):
        """Run the convolutions in channels_last (faster on CPU) or the default contiguous layout; same result."""
        self._memory_format = torch.channels_last if enabled else torch.contiguous_format
        self.to(memory_format=self._memory_format)
        return self

    def load_from(self, path: str | Path) -> None:
        """Load weights (a path or a packaged name) into this network, which must have the same architecture."""
        self.load_state_dict(load_weights(path)["state_dict"], strict=True)
        self.eval()
