r"""Callbacks: export the trained network in the package's weights format (no pickled code)."""

from __future__ import annotations

import math
from pathlib import Path

import pytorch_lightning as pl

from ..weights import save_weights

__all__ = ["ExportWeights"]


class ExportWeights(pl.Callback):
    r"""Write ``<dirpath>/<filename>`` (best ``monitor`` so far) and ``<stem>_last.pth`` (end of training).

    The files hold ``{"state_dict", "config", "step", "metric"}`` of ``pl_module.net`` and load with
    ``SobelNet.from_pretrained(path)`` / ``DesNet.from_pretrained(path)``.
    """

    def __init__(self, dirpath: str, filename: str, monitor: str, mode: str = "max") -> None:
        self.dirpath = Path(dirpath)
        self.filename = filename
        self.monitor = monitor
        self.mode = mode
        self.best = -math.inf if mode == "max" else math.inf

    def _save(self, pl_module: pl.LightningModule, name: str, step: int, metric: float | None) -> None:
        net = pl_module.net
        save_weights(self.dirpath / name, net.state_dict(), net.conf, step=step, metric=metric,
                     monitor=self.monitor)

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.sanity_checking or not trainer.is_global_zero:
            return
        value = trainer.callback_metrics.get(self.monitor)
        if value is None:
            return
        v = float(value)
        if (v > self.best) if self.mode == "max" else (v < self.best):
            self.best = v
            self._save(pl_module, self.filename, trainer.global_step, v)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not trainer.is_global_zero:
            return
        stem = Path(self.filename).stem
        self._save(pl_module, f"{stem}_last.pth", trainer.global_step, None)
        if not (self.dirpath / self.filename).is_file():  # no validation ran (fast_dev_run): last is the best
            self._save(pl_module, self.filename, trainer.global_step, None)

    def state_dict(self) -> dict:
        return {"best": self.best}

    def load_state_dict(self, state_dict: dict) -> None:
        self.best = state_dict.get("best", self.best)
