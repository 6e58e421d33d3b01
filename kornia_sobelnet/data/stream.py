r"""A training data stream that a resumed run continues instead of replaying.

Every random draw of a training step is a function of ``(seed, epoch, position)`` or ``(seed, step)``, never of a
global generator's history: :class:`EpochSampler` shuffles each epoch with a generator seeded by (seed, epoch) and
yields *keys* ``epoch * n + index``, from which :class:`~kornia_sobelnet.data.dataset.HomographicPairs` seeds each
item, and ``kornia_sobelnet.training.callbacks.StepSeed`` seeds the global generators before every training step
from (seed, step) (the positions DesNet samples, dropout). The sampler's state (epoch, items consumed in it) goes
into the checkpoint through the data module, so a run stopped anywhere and resumed sees the very batches the
uninterrupted run would have seen.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Iterator

import torch
from torch.utils.data import Sampler

__all__ = ["stream_seed", "EpochSampler"]


def stream_seed(*parts: object) -> int:
    """A 62-bit seed fixed by ``parts`` (SHA-256 of their text): independent streams for different parts."""
    text = "/".join(str(p) for p in parts).encode("utf-8")
    return int.from_bytes(hashlib.sha256(text).digest()[:8], "big") >> 2


def _dist() -> tuple[int, int]:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


class EpochSampler(Sampler[int]):
    r"""Shuffled keys ``epoch * n + i`` (``i`` a permutation of ``range(n)`` seeded by (seed, epoch)), resumable.

    Under DDP each rank takes every ``world_size``-th key of the same permutation (padded by wrapping around so
    every rank has as many), so set ``use_distributed_sampler=False`` on the Trainer (``conf/trainer/ddp.yaml``).
    ``consumed`` counts the items of the current epoch that training has taken (:meth:`advance`); the next
    iteration of the same epoch starts after them, which is what a resumed run needs.
    """

    def __init__(self, n: int, seed: int, shuffle: bool = True) -> None:
        if n < 1:
            raise ValueError("EpochSampler needs at least one item")
        self.n, self.seed, self.shuffle = int(n), int(seed), bool(shuffle)
        self.epoch = 0
        self.consumed = 0

    def set_epoch(self, epoch: int) -> None:
        """Called by Lightning before each epoch; a new epoch starts at its first item."""
        if int(epoch) != self.epoch:
            self.epoch, self.consumed = int(epoch), 0

    def _rank_keys(self) -> list[int]:
        if self.shuffle:
            g = torch.Generator().manual_seed(stream_seed(self.seed, "epoch", self.epoch))
            order = torch.randperm(self.n, generator=g).tolist()
        else:
            order = list(range(self.n))
        rank, world = _dist()
        per_rank = -(-self.n // world)
        order = (order * (1 + per_rank * world // self.n))[: per_rank * world]
        return [self.epoch * self.n + i for i in order[rank::world]]

    def __len__(self) -> int:
        return -(-self.n // _dist()[1])

    def __iter__(self) -> Iterator[int]:
        return iter(self._rank_keys()[self.consumed :])

    def advance(self, items: int) -> None:
        """Training took ``items`` more items of the current epoch."""
        self.consumed += int(items)

    def state_dict(self) -> dict:
        return {"epoch": self.epoch, "consumed": self.consumed, "n": self.n, "seed": self.seed}

    def load_state_dict(self, state: dict) -> None:
        if state.get("n") == self.n and state.get("seed") == self.seed:
            self.epoch, self.consumed = int(state["epoch"]), int(state["consumed"])
        else:
            warnings.warn(f"the checkpoint's data stream had {state.get('n')} items per epoch and seed "
                          f"{state.get('seed')}, this run {self.n} and {self.seed} (data.train_length, data files or "
                          "seed changed): the resumed epoch starts from its first item", stacklevel=2)
