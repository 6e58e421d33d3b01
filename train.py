"""Train SobelNet (``python train.py stage=detector``) or DesNet (``python train.py stage=descriptor``).

Only composes the Hydra config and instantiates what it names; see conf/ and docs/training.md.
"""

import sys
import warnings

try:
    import hydra
    import pytorch_lightning as pl
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate
    from omegaconf import DictConfig, OmegaConf
except ImportError as e:  # the base install has neither: say which extra brings them
    sys.exit(f"error: python train.py needs the [train] extra ({e.name} is missing): pip install -e '.[train]'")

from kornia_sobelnet.errors import DataError, InvalidCheckpointError, InvalidWeightsError
from kornia_sobelnet.training.utils import resolve_ckpt_path


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> None:
    ours = (DataError, InvalidCheckpointError, InvalidWeightsError, FileNotFoundError)
    try:
        run(cfg)
    except ours as e:  # a bad setting or file: one line, exit 2
        _bad_input(e)
    except InstantiationException as e:  # raised while building an object of the config
        if isinstance(e.__cause__, ours):
            _bad_input(e.__cause__)
        raise


def _bad_input(e: BaseException) -> None:
    print(f"error: {e}", file=sys.stderr)
    sys.exit(2)


def run(cfg: DictConfig) -> None:
    # the data module's EpochSampler carries the position in the epoch (saved with the checkpoint), so Lightning's
    # warning that a mid-epoch resume of a plain DataLoader replays data does not apply to our loaders
    warnings.filterwarnings("ignore", message="You're resuming from a checkpoint that ended before the epoch ended")
    pl.seed_everything(cfg.seed, workers=True)
    datamodule = instantiate(cfg.data)
    model = instantiate(cfg.model)
    callbacks = [instantiate(c) for c in cfg.get("callbacks", {}).values()]
    loggers = [instantiate(lg) for lg in cfg.get("logger", {}).values()]
    trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    ckpt = resolve_ckpt_path(cfg.ckpt_path, cfg.paths.output_dir)
    if trainer.is_global_zero:
        print(OmegaConf.to_yaml(cfg.model, resolve=True) if cfg.get("print_config") else "", end="")
        print(f"[{cfg.stage.name}] outputs: {cfg.paths.output_dir}" + (f" | resuming from {ckpt}" if ckpt else ""))
    trainer.fit(model, datamodule=datamodule, ckpt_path=ckpt)
    if trainer.is_global_zero:
        print(f"[{cfg.stage.name}] exported weights: {cfg.paths.output_dir}/{cfg.stage.export}")


if __name__ == "__main__":
    main()
