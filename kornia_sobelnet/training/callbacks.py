r"""Callbacks: export the trained network in the package's weights format (no pickled code)."""

from __future__ import annotations

import math
import os
import signal
import threading
from pathlib import Path

import pytorch_lightning as pl
import torch
from pytorch_lightning.callbacks import ModelCheckpoint

from ..data.stream import stream_seed
from ..weights import save_weights

__all__ = ["ExportWeights", "LastCheckpoint", "StepSeed"]


class StepSeed(pl.Callback):
    r"""Seed torch's global generators before every training step from (``seed``, step, rank).

    What a training step draws itself (DesNet's sampled positions, dropout) then depends on the step alone, so a run
    resumed at step ``k`` draws what the uninterrupted run drew at step ``k`` (the data side is
    :class:`~kornia_sobelnet.data.stream.EpochSampler`). The generators are the training process's own: the
    Trainer seeds them anyway (``seed_everything``).
    """

    def __init__(self, seed: int) -> None:
        self.seed = int(seed)

    def on_train_batch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule, batch, batch_idx: int) -> None:
        torch.manual_seed(stream_seed(self.seed, "step", trainer.global_step, trainer.global_rank))


class ExportWeights(pl.Callback):
    r"""Write ``<dirpath>/<filename>`` (best ``monitor`` so far) and ``<stem>_last.pth`` (end of training).

    The files hold ``{"state_dict", "config", "step", "metric"}`` of ``pl_module.net`` and load with
    ``SobelNet.from_pretrained(path)`` / ``DesNet.from_pretrained(path)``. ``every_n_train_steps > 0`` also
    writes ``<stem>_step<N>.pth`` snapshots, to choose among on the validation benchmark
    (``kornia-sobelnet bench homography VAL --weights ...``) rather than on the run's own validation pairs.
    """

    def __init__(self, dirpath: str, filename: str, monitor: str, mode: str = "max",
                 every_n_train_steps: int = 0) -> None:
        self.dirpath = Path(dirpath)
        self.filename = filename
        self.monitor = monitor
        self.mode = mode
        self.every_n_train_steps = int(every_n_train_steps)
        self.best = -math.inf if mode == "max" else math.inf

    def on_train_batch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule, outputs, batch,
                           batch_idx: int) -> None:
        n, step = self.every_n_train_steps, trainer.global_step
        if n > 0 and step > 0 and step % n == 0 and trainer.is_global_zero:
            self._save(pl_module, f"{Path(self.filename).stem}_step{step}.pth", step, None)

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


class LastCheckpoint(ModelCheckpoint):
    r"""``<dirpath>/last.ckpt``, what a stopped run resumes from: every ``every_n_train_steps`` steps, at the end of
    every complete epoch (where Lightning's ``ModelCheckpoint(save_last=True)`` saves it), when ``trainer.max_steps``
    stops the run (at that batch's end: mid-epoch, the resumed run finishes that epoch first; on an epoch's last
    batch, it starts the next one), and on SIGTERM / SIGINT after the current batch (a second signal stops at once).

    Written atomically (a temporary file, then a rename), so a kill during a save never leaves a corrupt
    ``last.ckpt``. (Plain ``ModelCheckpoint(save_last=True)`` saves a run cut short by ``max_steps`` only in the
    epoch-end hooks, which mark the epoch complete: the resumed run skipped the rest of it, or did nothing.)
    """

    def __init__(self, dirpath: str, every_n_train_steps: int = 50, handle_signals: bool = True) -> None:
        # enable_version_counter=False: a last.ckpt this callback did not write itself (an older version's, or one
        # copied in) is the state the run resumed from, so it is replaced -- not kept beside a new last-v1.ckpt,
        # which the next resume would never find
        super().__init__(dirpath=dirpath, save_top_k=0, save_last=True, every_n_train_steps=every_n_train_steps,
                         enable_version_counter=False)
        self.handle_signals = handle_signals
        self._signal: int | None = None
        self._previous: dict[int, object] = {}

    def _save_checkpoint(self, trainer: pl.Trainer, filepath: str) -> None:
        tmp = str(Path(filepath).with_name(f".{Path(filepath).name}.tmp"))
        super()._save_checkpoint(trainer, tmp)  # every rank takes part; rank 0 writes
        if trainer.is_global_zero:
            os.replace(tmp, filepath)
        self._last_checkpoint_saved = filepath

    def _save_last_now(self, trainer: pl.Trainer) -> None:
        self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))

    def _cut_short(self, trainer: pl.Trainer) -> bool:
        """The epoch ended before its last batch (max_steps or a signal): its batch-end save is the state."""
        return self._signal is not None or not trainer.fit_loop.epoch_loop.batch_progress.is_last_batch

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        super().on_train_start(trainer, pl_module)
        if not self.handle_signals or threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGTERM, signal.SIGINT):
            self._previous[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, frame) -> None:
        if self._signal is not None:  # second signal: give up waiting for the batch
            self._restore()
            raise KeyboardInterrupt
        self._signal = signum

    def _restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def on_train_batch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule, outputs, batch,
                           batch_idx: int) -> None:
        step = trainer.global_step
        if self._signal is not None:
            self._save_last_now(trainer)
            if trainer.is_global_zero:
                print(f"signal {signal.Signals(self._signal).name}: saved {self.last_model_path} at step {step}; "
                      "run the same command again to resume", flush=True)
            trainer.should_stop = True
            return
        super().on_train_batch_end(trainer, pl_module, outputs, batch, batch_idx)  # every n steps
        at_max = trainer.max_steps is not None and 0 < trainer.max_steps <= step
        if at_max and self._last_global_step_saved != step:
            # mid-epoch, and also on an epoch's last batch: saved in the epoch-end hooks, such a state resumes by
            # running the finished epoch's end once more and skipping the next epoch (pytorch-lightning 2.6)
            self._save_last_now(trainer)

    def _epoch_end_save(self, trainer: pl.Trainer) -> None:
        if not self._cut_short(trainer) and not self._should_skip_saving_checkpoint(trainer):
            self._save_last_now(trainer)

    def on_train_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        # (ModelCheckpoint itself saves no epoch end once every_n_train_steps is set)
        if self._should_save_on_train_epoch_end(trainer):
            self._epoch_end_save(trainer)

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        super().on_validation_end(trainer, pl_module)
        if not self._should_save_on_train_epoch_end(trainer) and not trainer.sanity_checking:
            self._epoch_end_save(trainer)  # validation at the epoch's end: save after it, as ModelCheckpoint does

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._restore()

    def on_exception(self, trainer: pl.Trainer, pl_module: pl.LightningModule, exception: BaseException) -> None:
        self._restore()
