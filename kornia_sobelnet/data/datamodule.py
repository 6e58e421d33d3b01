r"""LightningDataModule over a folder of photos: a held-out split of the files gives fixed validation pairs."""

from __future__ import annotations

import warnings
from typing import Any

import pytorch_lightning as pl
from torch.utils.data import DataLoader

from ..errors import DataError
from .dataset import HomographicPairs, list_images, sample_images_root, split_files
from .homographic import PairConfig

__all__ = ["PairDataModule"]


class PairDataModule(pl.LightningDataModule):
    r"""Training / validation pairs for both stages.

    Args:
        root: folder of photos, searched recursively (None: the sample photos shipped with the package).
        crop: (H, W) training crop.
        min_size: skip photos whose shorter side is smaller (paper: 480 on COCO-2017).
        val_fraction: share of the files held out for validation (at least one file).
        val_pairs: number of fixed validation pairs (the held-out files are cycled).
        train_length: training items per epoch (None: one per training file).
        batch_size, num_workers: DataLoader settings.
        seed: split and validation-pair seed.
        require_root: refuse ``root=None`` (``data=folder`` / ``data=coco`` set it: without it they would quietly
            train on the shipped sample photos).
        transform: overrides of :class:`~kornia_sobelnet.data.homographic.PairConfig` (perspective, rotation,
            scale, brightness, contrast, hue).
    """

    def __init__(self, root: str | None = None, crop: tuple[int, int] = (240, 320), min_size: int = 0,
                 val_fraction: float = 0.1, val_pairs: int = 32, train_length: int | None = None,
                 batch_size: int = 4, num_workers: int = 0, seed: int = 0,
                 transform: dict[str, Any] | None = None, require_root: bool = False) -> None:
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
        t = dict(transform or {})
        for k in ("scale", "contrast"):
            if k in t:
                t[k] = tuple(t[k])
        self.pair_cfg = PairConfig(**t)

    def setup(self, stage: str | None = None) -> None:
        files = list_images(self.root or sample_images_root())
        train_files, val_files = split_files(files, self.val_fraction, self.seed)
        if train_files is val_files:
            warnings.warn(f"only {len(files)} image(s): validation uses the training images", stacklevel=2)
        self.train_files, self.val_files = train_files, val_files
        self.train_set = HomographicPairs(train_files, self.crop, self.min_size, self.pair_cfg, seed=None,
                                          length=self.train_length)
        self.val_set = HomographicPairs(val_files, self.crop, self.min_size, self.pair_cfg, seed=self.seed,
                                        length=self.val_pairs)
        for name, split in (("validation", self.val_set), ("training", self.train_set)):
            if not split.has_usable_image():
                raise DataError(f"no usable {name} image among the {len(split.files)} {name} files of "
                                f"{self.root or sample_images_root()} (all unreadable or with a side below "
                                f"data.min_size={self.min_size}): lower data.min_size or add photos")

    def train_dataloader(self) -> DataLoader:
        return DataLoader(self.train_set, batch_size=self.batch_size, shuffle=True, num_workers=self.num_workers,
                          drop_last=len(self.train_set) > self.batch_size, persistent_workers=self.num_workers > 0)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.val_set, batch_size=self.batch_size, shuffle=False, num_workers=self.num_workers,
                          persistent_workers=self.num_workers > 0)
