r"""LightningModules of the two training stages: the loss / metric steps and nothing else."""

from __future__ import annotations

import warnings
from typing import Any, Callable

import pytorch_lightning as pl
import torch
import torch.nn.functional as F

from ..data.sampling import sample_positions
from ..desnet import DesNet
from ..detector import detect_keypoints, normalize_scores
from ..losses import (circle_loss, cross_level_pairs, localisation_loss, masked_circle_loss, multiscale_gaussian_loss,
                      score_distillation_loss, similarity_distillation_loss)
from ..metrics import homography_local_scale, match_errors, mutual_nn_pairs, repeatability
from ..ops import image_to_level_xy, level_to_image_xy, rescale_image, sample_descriptors, scaled_size
from ..sobelnet import SobelNet

__all__ = ["DetectorModule", "DescriptorModule"]


def _eroded(valid: torch.Tensor, border: int) -> torch.Tensor:
    """Shrink a (B,1,H,W) valid mask by ``border`` px so warp borders do not produce detections."""
    if border <= 0:
        return valid
    return 1.0 - F.max_pool2d(1.0 - valid, 2 * border + 1, stride=1, padding=border)


def _detect(score: torch.Tensor, valid: torch.Tensor, val: dict[str, Any]):
    return detect_keypoints(score * _eroded(valid, val.get("border", 8)), val["num_features"], val["nms_size"],
                            val.get("score_ratio", 0.0), val.get("border", 8), subpixel=True)


def _size(t: torch.Tensor) -> tuple[int, int]:
    return int(t.shape[-1]), int(t.shape[-2])


class _Stage(pl.LightningModule):
    def __init__(self, optimizer: Callable, scheduler: Callable | None = None) -> None:
        super().__init__()
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler

    def configure_optimizers(self):
        opt = self.optimizer_factory(params=[p for p in self.net.parameters() if p.requires_grad])
        if self.scheduler_factory is None:
            return opt
        return {"optimizer": opt, "lr_scheduler": {"scheduler": self.scheduler_factory(optimizer=opt),
                                                    "interval": "step"}}


class DetectorModule(_Stage):
    r"""SobelNet trained with the multi-scale cross-view Gaussian loss (eq. 10); validated by repeatability.

    Optionally (not in the paper) a frozen ``teacher`` SobelNet adds :func:`~kornia_sobelnet.losses.
    score_distillation_loss`: the ``fast`` configuration is trained that way from the paper's network
    (docs/training.md). The total is ``gaussian_weight * GL + distill_weight * distillation``.

    Args:
        net: the SobelNet to train.
        optimizer: partial optimizer (Hydra ``_partial_: true``).
        scheduler: optional partial LR scheduler (stepped every step).
        loss: options of :func:`~kornia_sobelnet.losses.multiscale_gaussian_loss` (radii, alpha, sigma_ratio,
            padding, detach_weights, nms_size).
        val: detection settings for ``val/rep`` (num_features, nms_size, threshold, border).
        teacher: frozen SobelNet to distil from (None: no distillation term).
        gaussian_weight: weight of the Gaussian loss (0 skips computing it).
        distill_weight: weight of the distillation loss (used only with a teacher).
        localisation_weight: weight of :func:`~kornia_sobelnet.losses.localisation_loss` (not in the paper; 0:
            off), with the options ``localisation`` (num_features, nms_size, radius, border).
    """

    def __init__(self, net: SobelNet, optimizer: Callable, scheduler: Callable | None = None,
                 loss: dict[str, Any] | None = None, val: dict[str, Any] | None = None,
                 teacher: SobelNet | None = None, gaussian_weight: float = 1.0, distill_weight: float = 1.0,
                 localisation_weight: float = 0.0, localisation: dict[str, Any] | None = None) -> None:
        super().__init__(optimizer, scheduler)
        self.save_hyperparameters(ignore=["net", "optimizer", "scheduler", "teacher"], logger=False)
        self.net = net.train()  # a warm-started (pretrained) net arrives in eval mode
        self.loss_conf = dict(loss or {})
        if "radii" in self.loss_conf:
            self.loss_conf["radii"] = tuple(self.loss_conf["radii"])
        self.val_conf = {"num_features": 512, "nms_size": 5, "threshold": 3.0, "border": 8, **(val or {})}
        self.teacher = teacher.eval().requires_grad_(False) if teacher is not None else None
        self.gaussian_weight = float(gaussian_weight)
        self.distill_weight = float(distill_weight) if teacher is not None else 0.0
        self.localisation_weight = float(localisation_weight)
        self.localisation_conf = dict(localisation or {})
        if self.gaussian_weight <= 0 and self.distill_weight <= 0 and self.localisation_weight <= 0:
            raise ValueError("nothing to train: gaussian_weight is 0 and there is no teacher (teacher_weights=...) "
                             "with a positive distill_weight")

    def train(self, mode: bool = True):  # the frozen teacher always stays in eval mode
        super().train(mode)
        if self.teacher is not None:
            self.teacher.eval()
        return self

    def _scores_and_loss(self, batch: dict[str, torch.Tensor], stage: str):
        x0, x1 = self.net.logits(batch["image0"]), self.net.logits(batch["image1"])
        s0, s1 = self.net.activate(x0), self.net.activate(x1)
        bs = s0.shape[0]
        loss = s0.new_zeros(())
        if self.gaussian_weight > 0:
            gl = multiscale_gaussian_loss(s0, s1, batch["H"], batch["image0"], batch["image1"],
                                          valid0=batch["valid0"], valid1=batch["valid1"], **self.loss_conf)
            self.log(f"{stage}/gaussian", gl, batch_size=bs, sync_dist=stage == "val")
            loss = loss + self.gaussian_weight * gl
        if self.distill_weight > 0:
            with torch.no_grad():
                t0, t1 = self.teacher.logits(batch["image0"]), self.teacher.logits(batch["image1"])
            act = self.net.activate
            dl = 0.5 * (score_distillation_loss(x0, t0, act, batch["valid0"])
                        + score_distillation_loss(x1, t1, act, batch["valid1"]))
            self.log(f"{stage}/distill", dl, batch_size=bs, sync_dist=stage == "val")
            loss = loss + self.distill_weight * dl
        if self.localisation_weight > 0:
            ll = localisation_loss(s0, s1, batch["H"], batch["valid1"], **self.localisation_conf)
            self.log(f"{stage}/localisation", ll, batch_size=bs, sync_dist=stage == "val")
            loss = loss + self.localisation_weight * ll
        return s0, s1, loss

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        s0, _, loss = self._scores_and_loss(batch, "train")
        self.log("train/loss", loss, prog_bar=True, batch_size=s0.shape[0])
        return loss

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        s0, s1, loss = self._scores_and_loss(batch, "val")
        k0, k1 = _detect(s0, batch["valid0"], self.val_conf), _detect(s1, batch["valid1"], self.val_conf)
        reps, nums = [], []
        for b in range(s0.shape[0]):
            rep, n = repeatability(k0.xy[b][k0.mask[b]], k1.xy[b][k1.mask[b]], batch["H"][b], _size(s0), _size(s1),
                                   self.val_conf["threshold"])
            reps.append(rep)
            nums.append(n)
        bs = s0.shape[0]
        self.log("val/loss", loss, batch_size=bs, sync_dist=True)
        self.log("val/rep", sum(reps) / bs, prog_bar=True, batch_size=bs, sync_dist=True)
        self.log("val/kpts", sum(nums) / bs, batch_size=bs, sync_dist=True)


class DescriptorModule(_Stage):
    r"""DesNet trained with circle loss on keypoint-candidate pairs (Sec. III.D, IV.C) with SobelNet frozen.

    Args:
        net: the DesNet to train.
        detector: a trained SobelNet (frozen); ``None`` falls back to a random one with a warning.
        optimizer, scheduler: partials, as in :class:`DetectorModule`.
        sampling: options of :func:`~kornia_sobelnet.data.sampling.sample_positions` (n, min_distance, alpha,
            mode = candidates | random).
        loss: circle loss ``m`` and ``gamma`` (paper: 0.1 and 1).
        val: detection settings for ``val/mma3`` (num_features, nms_size, threshold, border).
        teacher: optional frozen descriptor teacher (not in the paper): a name of
            :data:`~kornia_sobelnet.training.teachers.TEACHERS` (``aliked-n16``, ``aliked-n16-sddh``, ``disk``,
            ``xfeat``; weights from the peers' installed packages, never downloaded) or a module with
            ``describe(grey, xy)``.
        circle_weight, distill_weight: the total is ``circle_weight * circle + distill_weight * distillation``
            (:func:`~kornia_sobelnet.losses.similarity_distillation_loss`, temperature ``distill_temperature``).
        cross_level: None (the paper) or the ratio of a multi-scale feature's two image scales (``0.5 / 0.75`` for
            ``image_scales=(0.75, 0.5)``, the default of 0.6.4-0.6.7 the shipped DesNet was trained for): both views are also described resized by it, and the circle
            loss runs on the two levels of both views at once (:func:`~kornia_sobelnet.losses.cross_level_pairs`):
            each point is a positive at the level pair mutual NN should match it at, and every other point at either
            level is a negative (not in the paper).
    """

    def __init__(self, net: DesNet, optimizer: Callable, detector: SobelNet | None = None,
                 scheduler: Callable | None = None, sampling: dict[str, Any] | None = None,
                 loss: dict[str, Any] | None = None, val: dict[str, Any] | None = None,
                 teacher: Any = None, circle_weight: float = 1.0, distill_weight: float = 1.0,
                 distill_temperature: float = 0.1, cross_level: float | None = None) -> None:
        super().__init__(optimizer, scheduler)
        self.save_hyperparameters(ignore=["net", "detector", "optimizer", "scheduler", "teacher"], logger=False)
        self.net = net.train()  # a warm-started (pretrained) net arrives in eval mode
        if detector is None:
            warnings.warn("no trained SobelNet given (detector_weights=PATH): keypoint candidates come from a "
                          "RANDOM SobelNet", stacklevel=2)
            detector = SobelNet()
        self.detector = detector.eval().requires_grad_(False)
        self.sampling = {"n": 40, "min_distance": 7.0, "alpha": 0.1, "mode": "candidates", **(sampling or {})}
        self.loss_conf = {"m": 0.1, "gamma": 1.0, **(loss or {})}
        self.val_conf = {"num_features": 512, "nms_size": 5, "threshold": 3.0, "border": 8, **(val or {})}
        if isinstance(teacher, str):
            from .teachers import build_teacher

            teacher = build_teacher(teacher)
        self.teacher = teacher
        self.circle_weight = float(circle_weight)
        self.distill_weight = float(distill_weight) if teacher is not None else 0.0
        self.distill_temperature = float(distill_temperature)
        if self.circle_weight <= 0 and self.distill_weight <= 0:
            raise ValueError("nothing to train: circle_weight is 0 and there is no teacher (model.teacher=...) with a "
                             "positive distill_weight")
        if cross_level is not None and not 0.0 < float(cross_level) < 1.0:
            raise ValueError(f"cross_level must be None or the ratio of two image scales in (0, 1) (0.6667 for "
                             f"image_scales=(0.75, 0.5)), got {cross_level!r}")
        self.cross_level = None if cross_level is None else float(cross_level)

    def train(self, mode: bool = True):  # the frozen detector (and teacher) always stay in eval mode
        super().train(mode)
        self.detector.eval()
        if self.teacher is not None:
            self.teacher.eval()
        return self

    def _pair_loss(self, batch: dict[str, torch.Tensor], stage: str = "train") -> torch.Tensor:
        with torch.no_grad():
            score0 = normalize_scores(self.detector(batch["image0"]))
        d0, d1 = self.net(batch["image0"]), self.net(batch["image1"])
        size = tuple(batch["image0"].shape[-2:])
        if self.cross_level is not None:  # both views at the coarser level too
            coarse = scaled_size(*size, self.cross_level)
            c0, c1 = (self.net(rescale_image(batch[k], coarse)) for k in ("image0", "image1"))
        circles, distills = [], []
        for b in range(d0.shape[0]):
            xy0 = sample_positions(score0[b, 0].cpu(), batch["valid0"][b, 0].cpu(), **self.sampling).to(d0)
            if xy0.shape[0] < 2:
                continue
            hom = batch["H"][b].to(xy0.dtype)
            xy1 = torch.cat([xy0, torch.ones_like(xy0[:, :1])], 1) @ hom.T
            xy1 = xy1[:, :2] / xy1[:, 2:]
            f0 = sample_descriptors(d0[b : b + 1], xy0[None], self.net.stride)[0]
            f1 = sample_descriptors(d1[b : b + 1], xy1[None], self.net.stride)[0]
            sim = f0 @ f1.T
            if self.cross_level is None:
                circles.append(circle_loss(sim, **self.loss_conf))
            else:
                g0 = sample_descriptors(c0[b : b + 1], image_to_level_xy(xy0, coarse, size)[None], self.net.stride)[0]
                g1 = sample_descriptors(c1[b : b + 1], image_to_level_xy(xy1, coarse, size)[None], self.net.stride)[0]
                pos, ign = cross_level_pairs(homography_local_scale(hom, xy0).to(xy0), self.cross_level)
                both = torch.cat([f0, g0]) @ torch.cat([f1, g1]).T
                circles.append(masked_circle_loss(both, pos, ign, **self.loss_conf))
            if self.distill_weight > 0:
                t0 = self.teacher.describe(batch["image0"][b : b + 1], xy0[None])[0]
                t1 = self.teacher.describe(batch["image1"][b : b + 1], xy1[None])[0]
                distills.append(similarity_distillation_loss(sim, t0 @ t1.T, self.distill_temperature))
        if not circles:
            return d0.sum() * 0.0
        bs = d0.shape[0]
        circle = torch.stack(circles).mean()
        loss = self.circle_weight * circle
        if distills:
            distill = torch.stack(distills).mean()
            self.log(f"{stage}/circle", circle, batch_size=bs, sync_dist=stage == "val")
            self.log(f"{stage}/distill", distill, batch_size=bs, sync_dist=stage == "val")
            loss = loss + self.distill_weight * distill
        return loss

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        loss = self._pair_loss(batch)
        self.log("train/loss", loss, prog_bar=True, batch_size=batch["image0"].shape[0])
        return loss

    def _level_features(self, image: torch.Tensor, valid: torch.Tensor, scale: float
                        ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Per image of the batch: the keypoints (N, 2), in the image's own pixels, and descriptors (N, D) detected
        and described on the image resized by ``scale`` (``val`` settings)."""
        size = tuple(image.shape[-2:])
        lsize = scaled_size(*size, scale)
        im, va = rescale_image(image, lsize), F.interpolate(valid, size=lsize, mode="nearest")
        kp = _detect(self.detector(im), va, self.val_conf)
        d = sample_descriptors(self.net(im), kp.xy, self.net.stride)
        xy = level_to_image_xy(kp.xy, lsize, size)
        return [(xy[b][kp.mask[b]], d[b][kp.mask[b]]) for b in range(image.shape[0])]

    def _mma(self, batch: dict[str, torch.Tensor], levels: list[tuple[list, list]]) -> float:
        """Mean over the batch of the MMA at ``val.threshold`` px of mutual nearest neighbours among the keypoints
        of ``levels`` (each a pair of :meth:`_level_features` of image 0 and image 1), matched together."""
        mmas = []
        for b in range(batch["image0"].shape[0]):
            p0, d0, p1, d1 = (torch.cat([lv[i][b][j] for lv in levels]) for i in (0, 1) for j in (0, 1))
            pairs = mutual_nn_pairs(torch.cdist(d0, d1))
            err = match_errors(p0, p1, pairs, batch["H"][b], _size(batch["image1"]))
            mmas.append(float((err <= self.val_conf["threshold"]).float().mean()) if err.numel() else 0.0)
        return sum(mmas) / len(mmas)

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        loss = self._pair_loss(batch, "val")
        bs = batch["image0"].shape[0]

        def level(scale: float) -> tuple[list, list]:
            return tuple(self._level_features(batch[f"image{i}"], batch[f"valid{i}"], scale) for i in (0, 1))

        full = level(1.0)
        self.log("val/loss", loss, batch_size=bs, sync_dist=True)
        self.log("val/mma3", self._mma(batch, [full]), prog_bar=True, batch_size=bs, sync_dist=True)
        if self.cross_level is not None:  # what the option trains for: keypoints of both levels matched together
            self.log("val/mma3_levels", self._mma(batch, [full, level(self.cross_level)]), batch_size=bs,
                     sync_dist=True)
