r"""LightningDataModule over a folder of photos: the collection's held-out split gives fixed validation pairs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytorch_lightning as pl
from torch.utils.data import DataLoader

from ..errors import DataError
from .dataset import HomographicPairs, list_images, sample_images_root
from .homographic import PairConfig
from .split import HELD_OUT_FILE, check_disjoint, read_file_list, split_files, write_file_list
from .stream import EpochSampler, stream_seed

__all__ = ["PairDataModule"]


class PairDataModule(pl.LightningDataModule):
    r"""Training / validation pairs for both stages.

    Args:
        root: folder of photos, searched recursively (None: the sample photos shipped with the package).
        crop: (H, W) training crop.
        min_size: skip photos whose shorter side is smaller (paper: 480 on COCO-2017).
        val_fraction: share of the collection held out (:func:`~kornia_sobelnet.data.split.split_files`: by a hash
            of each photo's path or video sequence, never by ``seed``; at least one group).
        val_pairs: number of fixed validation pairs (the held-out files are cycled).
        train_length: training items per epoch (None: one per training file).
        batch_size, num_workers: DataLoader settings.
        seed: the validation pairs' and the training stream's seed (:class:`~kornia_sobelnet.data.stream.EpochSampler`:
            a resumed run continues the stream); the split does not depend on it.
        held_out: a ``held_out.txt`` (``bench make-val`` writes one beside its sequences): training refuses to start
            if one of its files is listed there. A ``held_out.txt`` in ``root`` is always applied the same way.
        output_dir: where ``train_files.txt`` (the training files, relative to ``root``) is written; None: nowhere.
        require_root: refuse ``root=None`` (``data=folder`` / ``data=coco`` set it: without it they would quietly
            train on the shipped sample photos).
        transform: overrides of :class:`~kornia_sobelnet.data.homographic.PairConfig` (perspective, rotation,
            scale, brightness, contrast, hue).
    """

    def __init__(self, root: str | None = None, crop: tuple[int, int] = (240, 320), min_size: int = 0,
                 val_fraction: float = 0.1, val_pairs: int = 32, train_length: int | None = None,
                 batch_size: int = 4, num_workers: int = 0, seed: int = 0,
                 transform: dict[str, Any] | None = None, require_root: bool = False, held_out: str | None = None,
                 output_dir: str | None = None) -> None:
        super().__init__()
        if require_root and not root:
            raise DataError("this data config needs a photo folder: add data.root=/path/to/photos "
                            "(data=samples trains on the photos shipped with the package)")
        self.root = root
        self.crop = tuple(crop)
        self.min_size = min_size
        self.val_fraction = val_fraction
        self.val_pairs = val_pairs
        self.train_length = train_length
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.seed = seed
        self.held_out = held_out
        self.output_dir = output_dir
        self.train_sampler: EpochSampler | None = None
        self._sampler_state: dict | None = None
        t = dict(transform or {})
        for k in ("scale", "contrast"):
            if k in t:
                t[k] = tuple(t[k])
        self.pair_cfg = PairConfig(**t)

    def setup(self, stage: str | None = None) -> None:
        root = Path(self.root).expanduser() if self.root else sample_images_root()
        files = list_images(root)
        train_files, val_files = split_files(files, root, self.val_fraction)
        lists = [Path(self.held_out).expanduser()] if self.held_out else []
        if (root / HELD_OUT_FILE).is_file():
            lists.append(root / HELD_OUT_FILE)
        for lst in lists:
            check_disjoint(train_files, read_file_list(lst, root), lst)
        self.train_files, self.val_files = train_files, val_files
        self.train_set = HomographicPairs(train_files, self.crop, self.min_size, self.pair_cfg,
                                          seed=stream_seed(self.seed, "train"), length=self.train_length)
        self.val_set = HomographicPairs(val_files, self.crop, self.min_size, self.pair_cfg, seed=self.seed,
                                        length=self.val_pairs)
        for name, split in (("validation", self.val_set), ("training", self.train_set)):
            if not split.has_usable_image():
                raise DataError(f"no usable {name} image among the {len(split.files)} {name} files of "
                                f"{root} (all unreadable or with a side below "
                                f"data.min_size={self.min_size}): lower data.min_size or add photos")
        self.train_sampler = EpochSampler(len(self.train_set), stream_seed(self.seed, "order"))
        if self._sampler_state is not None:
            self.train_sampler.load_state_dict(self._sampler_state)
        zero = self.trainer is None or self.trainer.is_global_zero
        if self.output_dir and stage in (None, "fit") and zero:
            write_file_list(Path(self.output_dir) / "train_files.txt", train_files, root,
                            header=f"training files of {root} (data.val_fraction={self.val_fraction}); "
                                   f"held out: {len(val_files)}")

    def train_dataloader(self) -> DataLoader:
        return DataLoader(self.train_set, batch_size=self.batch_size, sampler=self.train_sampler,
                          num_workers=self.num_workers, drop_last=len(self.train_set) > self.batch_size,
                          persistent_workers=self.num_workers > 0)

    def on_after_batch_transfer(self, batch: Any, dataloader_idx: int) -> Any:
        trainer = self.trainer
        if trainer is not None and trainer.training and not trainer.sanity_checking and self.train_sampler:
            self.train_sampler.advance(len(next(iter(batch.values()))))
        return batch

    def state_dict(self) -> dict[str, Any]:
        return {"train_sampler": self.train_sampler.state_dict()} if self.train_sampler else {}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._sampler_state = state_dict.get("train_sampler")
        if self.train_sampler is not None and self._sampler_state is not None:
            self.train_sampler.load_state_dict(self._sampler_state)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.val_set, batch_size=self.batch_size, shuffle=False, num_workers=self.num_workers,
                          persistent_workers=self.num_workers > 0)
