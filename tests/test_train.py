"""Hydra config composition and the Lightning training entry point (subprocesses of ``python train.py``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("pytorch_lightning")
hydra = pytest.importorskip("hydra")
from hydra import compose, initialize_config_dir  # noqa: E402
from hydra.utils import instantiate  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CONF = str(REPO / "conf")
QUICK = ["data.train_length=4", "data.val_pairs=2", "data.batch_size=2", "data.crop=[96,128]",
         "callbacks.last_checkpoint.every_n_train_steps=1",
         "trainer.enable_progress_bar=false"]


def _compose(overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name="train", overrides=overrides, return_hydra_config=False)


def _train(tmp_path: Path, *overrides: str, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, str(REPO / "train.py"), f"paths.output_dir={tmp_path}", *QUICK, *overrides]
    res = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return res


@pytest.mark.parametrize("stage", ["detector", "descriptor"])
@pytest.mark.parametrize("trainer", ["cpu", "gpu", "ddp"])
@pytest.mark.parametrize("logger", ["csv", "tensorboard", "none"])
def test_compose_every_group(stage, trainer, logger):
    cfg = _compose([f"stage={stage}", f"trainer={trainer}", f"logger={logger}"])
    assert cfg.stage.name == stage
    assert cfg.trainer.accelerator == ("gpu" if trainer == "gpu" else "cpu")
    if stage == "descriptor":
        assert cfg.data.transform.rotation == 0.0
        assert cfg.model._target_.endswith("DescriptorModule")
    else:
        assert cfg.data.transform.rotation == 90.0
    expected = {"csv": {"csv"}, "tensorboard": {"csv", "tensorboard"}, "none": set()}[logger]
    assert set(cfg.logger) == expected


@pytest.mark.parametrize("stage", ["detector", "descriptor"])
def test_instantiate(stage, tmp_path):
    cfg = _compose([f"stage={stage}", f"paths.output_dir={tmp_path}", "data.crop=[64,64]", "data.val_pairs=2"])
    dm = instantiate(cfg.data)
    dm.setup("fit")
    batch = next(iter(dm.val_dataloader()))
    assert batch["image0"].shape == (2, 1, 64, 64) and batch["H"].shape == (2, 3, 3)
    model = instantiate(cfg.model)
    opt = model.configure_optimizers()
    assert isinstance(opt, torch.optim.Adam)
    callbacks = [instantiate(c) for c in cfg.callbacks.values()]
    assert [type(c).__name__ for c in callbacks] == ["ModelCheckpoint", "ModelCheckpoint", "ExportWeights"]
    loss = model.training_step(batch, 0)
    assert torch.isfinite(loss) and loss.requires_grad


def test_instantiate_fast_distillation(tmp_path):
    """arch=fast with a teacher: the fast SobelNet learns from the packaged paper one (docs/training.md)."""
    from kornia_sobelnet import SobelNet, SobelNetDesNet

    if not SobelNetDesNet.has_packaged_weights("paper"):
        pytest.skip("no packaged paper SobelNet to distil from")
    cfg = _compose(["stage=detector", "arch=fast", "teacher_weights=sobelnet", "model.gaussian_weight=0",
                    f"paths.output_dir={tmp_path}", "data.crop=[64,64]", "data.val_pairs=2"])
    dm = instantiate(cfg.data)
    dm.setup("fit")
    batch = next(iter(dm.val_dataloader()))
    model = instantiate(cfg.model)
    assert model.net.conf == SobelNet(config="fast").conf and model.teacher.conf == SobelNet().conf
    assert not any(p.requires_grad for p in model.teacher.parameters())
    opt = model.configure_optimizers()
    assert sum(p.numel() for g in opt.param_groups for p in g["params"]) == sum(p.numel() for p in model.net.parameters())
    loss = model.training_step(batch, 0)
    assert torch.isfinite(loss) and loss.requires_grad
    model.train()
    assert not model.teacher.training
    with pytest.raises(ValueError, match="nothing to train"):
        type(model)(model.net, cfg.model.optimizer, gaussian_weight=0.0)


def test_data_folder_overrides(tmp_path):
    cfg = _compose(["data=coco", "data.root=/data/coco", "data.min_size=500", "data.transform.rotation=45"])
    assert cfg.data.min_size == 500 and cfg.data.root == "/data/coco" and cfg.data.transform.rotation == 45


def test_fast_dev_run_detector(tmp_path):
    res = _train(tmp_path, "stage=detector", "trainer.fast_dev_run=true")
    assert "exported weights" in res.stdout
    from kornia_sobelnet import SobelNet

    net = SobelNet.from_pretrained(tmp_path / "sobelnet.pth")
    assert net(torch.rand(1, 1, 32, 32)).shape == (1, 1, 32, 32)


def test_resume_continues_global_step(tmp_path):
    _train(tmp_path, "stage=detector", "trainer.max_steps=2", "trainer.limit_val_batches=1")
    last = tmp_path / "checkpoints" / "last.ckpt"
    assert last.is_file()
    step = torch.load(last, map_location="cpu", weights_only=False)["global_step"]
    assert step == 2
    res = _train(tmp_path, "stage=detector", "trainer.max_steps=4", "trainer.limit_val_batches=1", "ckpt_path=last")
    assert "resuming from" in res.stdout
    assert torch.load(last, map_location="cpu", weights_only=False)["global_step"] == 4
    # the resumed run logs into a new version: the first run's metrics are kept
    assert len(list((tmp_path / "logs").glob("version_*/metrics.csv"))) == 2
    # the default (auto) also resumes instead of overwriting the run
    res = _train(tmp_path, "stage=detector", "trainer.max_steps=5", "trainer.limit_val_batches=1")
    assert "resuming from" in res.stdout
    assert torch.load(last, map_location="cpu", weights_only=False)["global_step"] == 5


def test_ckpt_last_missing_is_a_clear_error(tmp_path):
    env = {**os.environ}
    res = subprocess.run([sys.executable, str(REPO / "train.py"), f"paths.output_dir={tmp_path}", "ckpt_path=last",
                          *QUICK], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode != 0 and "last.ckpt does not exist" in (res.stdout + res.stderr)


@pytest.mark.slow
def test_ddp_two_cpu_processes(tmp_path):
    res = _train(tmp_path, "stage=detector", "trainer=ddp", "trainer.max_steps=2", "trainer.limit_val_batches=1",
                 timeout=400)
    assert (tmp_path / "sobelnet.pth").is_file()
    assert "world_size=2" in (res.stdout + res.stderr) or "GLOBAL_RANK: 1" in (res.stdout + res.stderr) \
        or "distributed_backend=gloo" in (res.stdout + res.stderr)


def test_fast_dev_run_descriptor(tmp_path):
    from kornia_sobelnet import SobelNet
    from kornia_sobelnet.weights import save_weights

    det = SobelNet()
    save_weights(tmp_path / "det.pth", det.state_dict(), det.conf)
    res = _train(tmp_path, "stage=descriptor", f"detector_weights={tmp_path / 'det.pth'}", "trainer.fast_dev_run=true")
    assert "exported weights" in res.stdout
    from kornia_sobelnet import DesNet

    assert DesNet.from_pretrained(tmp_path / "desnet.pth")(torch.rand(1, 1, 32, 32)).shape == (1, 128, 4, 4)


def test_resume_descriptor(tmp_path):
    _train(tmp_path, "stage=descriptor", "trainer.max_steps=1", "trainer.limit_val_batches=1")
    res = _train(tmp_path, "stage=descriptor", "trainer.max_steps=2", "trainer.limit_val_batches=1")
    assert "resuming from" in res.stdout
    assert torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu",
                      weights_only=False)["global_step"] == 2


def test_plot_log_joins_versions(tmp_path):
    pytest.importorskip("matplotlib")
    from kornia_sobelnet.cli import main

    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("epoch,step,train/loss,val/rep\n0,4,5.0,\n0,9,,0.4\n")
    b.write_text("epoch,step,train/loss,val/rep\n0,14,4.0,\n0,19,,0.5\n")
    out = tmp_path / "curve.png"
    assert main(["plot-log", str(a), str(b), "--keys", "train/loss,val/rep", "--out", str(out)]) == 0
    assert out.stat().st_size > 5000
