r"""Seconds per training step of the two stages (``kornia-sobelnet bench train-step``), the speed that decides which
schedules fit: the stage's config composed from the repository's ``conf/`` (the ``train.py`` of a checkout), its
data module and LightningModule instantiated from it, and ``steps`` optimiser steps run outside a Trainer (no
logging, checkpoints or validation), timing the batch (decode, crop, homography, photometric change: ``data``) and
the forward, backward and optimiser step (``step``) apart. The first ``warmup`` steps are not counted; the median of
the rest is reported.
"""

from __future__ import annotations

import statistics
import time
import warnings
from pathlib import Path

import torch

__all__ = ["time_training_steps"]


def time_training_steps(conf_dir: str | Path, stage: str, arch: str, steps: int = 12, warmup: int = 2,
                        overrides: tuple[str, ...] = ()) -> dict:
    """``{"method": stage, "mode": arch, "data_s", "step_s", "total_s", "steps"}``: median seconds per step."""
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    conf_dir = Path(conf_dir).resolve()
    if not (conf_dir / "train.yaml").is_file():
        raise FileNotFoundError(f"{conf_dir} holds no train.yaml: run from the repository (its conf/ folder) or pass "
                                f"--conf")
    out_dir = Path("bench_out") / "train_step_run"
    with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"stage={stage}", f"arch={arch}",
                                                      f"paths.output_dir={out_dir}",
                                                      f"data.train_length={max(64, 8 * steps)}", *overrides])
    torch.manual_seed(0)
    datamodule = instantiate(cfg.data)
    model = instantiate(cfg.model)
    datamodule.setup("fit")
    opt = model.configure_optimizers()
    opt = opt["optimizer"] if isinstance(opt, dict) else opt
    batches = iter(datamodule.train_dataloader())
    data_s, step_s = [], []
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*self.log.*")  # no Trainer: logging is skipped
        for i in range(warmup + steps):
            t0 = time.perf_counter()
            batch = next(batches)
            t1 = time.perf_counter()
            loss = model.training_step(batch, i)
            opt.zero_grad()
            loss.backward()
            opt.step()
            t2 = time.perf_counter()
            if i >= warmup:
                data_s.append(t1 - t0)
                step_s.append(t2 - t1)
    d, s = statistics.median(data_s), statistics.median(step_s)
    return {"method": stage, "mode": arch, "data_s": d, "step_s": s, "total_s": d + s, "steps": steps,
            "batch_size": int(cfg.data.batch_size), "crop": list(cfg.data.crop)}
