r"""SobelNet + DesNet as a drop-in :class:`kornia.feature.LocalFeature`, plus a one-line ``extract(image)``."""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from kornia.color import rgb_to_grayscale
from kornia.core.check import KORNIA_CHECK_LAF
from kornia.feature import LocalFeature, get_laf_center, get_laf_scale, laf_is_filled
from torch import nn

from .desnet import DesNet, desnet_configs
from .detector import (Keypoints, SobelNetDetector, check_detector_conf, check_image_scales, check_upright,
                       description_levels, detector_default_conf, image_levels)
from .ops import (ArrayLike, check_dtype, check_image, frame_points, gray_size, image_to_level_xy,
                  sample_descriptor_rows, sample_descriptors, to_gray_tensor)
from .perf import ThreadPolicy, warm_malloc
from .sobelnet import SobelNet, sobelnet_configs
from .weights import config_weights_name, packaged_weights

__all__ = ["DesNetDescriptor", "describe_levels", "describe_in_frames", "SobelNetDesNet", "default_conf",
           "CONFIGS", "DEFAULT_CONFIG", "CONFIG_IMAGE_SCALES", "ROTATION_IMAGE_SCALES", "default_image_scales",
           "CONFIG_SCORE_RATIO", "default_score_ratio",
           "WIDE_BASELINE_SCALES", "AUTOCAST_DTYPES",
           "ROTATION_DESNET_CONFIG", "desnet_config",
           "PRECISIONS", "resolve_precision", "native_cpu_bf16", "check_conf"]

#: Everything a user may set, at a glance: the detector options of :data:`detector_default_conf`, plus
#: ``desnet_precision``: ``fp32`` (default) runs DesNet in float32, so the same image gives the same descriptors on
#: every machine (and in ONNX); ``bf16`` runs it under bf16 autocast: faster on a CPU with native bf16 (AMX or
#: AVX512-BF16; the fast DesNet 8.6 -> 4.0 ms at 640x480 on an AMX CPU, CHANGELOG, 0.5.0), emulated and slower
#: elsewhere, with the validation accuracy of fp32 and descriptors that match fp32 ones (docs/results.md,
#: "Descriptor precision"); ``auto``: ``bf16`` on a CPU with native bf16, ``fp32``
#: everywhere else (machine-dependent descriptors; the precision that ran is recorded in every feature file);
#: descriptors are float32 either way; and
#: ``realtime``: ``False`` (default) changes nothing in the process; ``True`` (the command line and ``bench speed``
#: turn it on) sets the two below to ``True`` / ``"auto"`` unless they are given:
#: ``warm_malloc``: raise glibc's dynamic mmap threshold once (:func:`kornia_sobelnet.perf.warm_malloc`, a
#: process-wide setting) so feature maps are not page-faulted in again on every call; and
#: ``threads``: ``"auto"`` picks the CPU thread count of each call by measurement (:class:`~kornia_sobelnet.perf.
#: ThreadPolicy`: all of ``torch.get_num_threads()`` on an idle machine, fewer when other processes load it; the
#: caller's count is restored after each call), ``None`` leaves torch's setting alone.
#: ``image_scales`` and ``score_ratio`` are the default feature's (``lite``, upright: :func:`default_image_scales`,
#: :func:`default_score_ratio`); the detector alone (:data:`~kornia_sobelnet.detector.detector_default_conf`) keeps
#: ``(1.0,)`` and 0.01.
default_conf: dict[str, Any] = {**detector_default_conf, "image_scales": (0.84, 0.5), "score_ratio": 0.005,
                                "desnet_precision": "fp32", "realtime": False, "warm_malloc": False, "threads": None}

#: Named SobelNet + DesNet architectures: the names both ``sobelnet_configs`` and ``desnet_configs`` define.
CONFIGS: tuple[str, ...] = tuple(c for c in sobelnet_configs if c in desnet_configs)
#: The configuration ``SobelNetDesNet()`` builds; picked by the speed / accuracy trade-off in docs/benchmarks.md.
DEFAULT_CONFIG: str = "lite"


#: ``image_scales`` of an upright :class:`SobelNetDesNet` when none is given, per config. ``lite`` (the default)
#: detects and describes on the image resized by 0.84 and by 0.5 (since 0.6.8; 0.75 and 0.5 in 0.6.4-0.6.7): the
#: set chosen on validation within the speed budget (docs/results.md, "The default's image scales"; two scales
#: were better than one at every validation image size, sharp or enlarged). ``fast`` and ``paper`` keep the image
#: at its own size (``paper``: the paper's recipe).
#: ``(1.0, 0.7071)`` adds a coarser scale to the full resolution for wide baselines, at a higher cost.
CONFIG_IMAGE_SCALES: dict[str, tuple[float, ...]] = {"lite": default_conf["image_scales"], "fast": (1.0,),
                                                     "paper": (1.0,)}

#: ``image_scales`` of the rotation variant (``upright=False``) when none is given, for every config: one scale,
#: the setting its DesNet and descriptor layout were chosen at (docs/results.md, "Rotation").
ROTATION_IMAGE_SCALES: tuple[float, ...] = (1.0,)


def default_image_scales(config: str = "lite", upright: bool = True) -> tuple[float, ...]:
    """The ``image_scales`` ``SobelNetDesNet(config=config, upright=upright)`` uses when none is given:
    :data:`CONFIG_IMAGE_SCALES` of ``config`` for upright features, :data:`ROTATION_IMAGE_SCALES` otherwise."""
    return CONFIG_IMAGE_SCALES.get(config, (1.0,)) if upright else ROTATION_IMAGE_SCALES


#: The detector's ``score_ratio`` of :class:`SobelNetDesNet` when none is given, per config. ``lite`` (the default):
#: 0.005 since 0.6.7, the rule of 0.6.3 re-applied to 0.6.7's SobelNet at the default's scales (the highest mean of
#: MMA@1, MMA@3 and H@3 on validation among the ratios that keep at least 75 % of 0.001's keypoints; 0.01 kept 67 %
#: with it; docs/results.md, "The detector's threshold"). ``fast`` and ``paper`` keep 0.6.3's 0.01.
CONFIG_SCORE_RATIO: dict[str, float] = {"lite": default_conf["score_ratio"], "fast": 0.01, "paper": 0.01}


def default_score_ratio(config: str = "lite") -> float:
    """The ``score_ratio`` ``SobelNetDesNet(config=config)`` uses when none is given (:data:`CONFIG_SCORE_RATIO`)."""
    return CONFIG_SCORE_RATIO.get(config, detector_default_conf["score_ratio"])

#: The DesNet configuration of a config's rotation variant (``upright=False``) where it is not the config's own: the
#: ``lite`` configuration pairs its SobelNet with the rotation-trained ``fast`` DesNet (``desnet_fast_rot.pth``); no
#: rotation-trained ``lite`` DesNet is shipped.
ROTATION_DESNET_CONFIG: dict[str, str] = {"lite": "fast"}


def desnet_config(config: str, upright: bool = True) -> str:
    """The DesNet configuration (architecture and packaged weights) ``SobelNetDesNet(config=config, upright=...)``
    builds: ``config`` itself, or :data:`ROTATION_DESNET_CONFIG`'s for a rotation variant."""
    return config if upright else ROTATION_DESNET_CONFIG.get(config, config)


def _desnet_weights(config: str, upright: bool) -> str:
    """The packaged weights name of the DesNet ``SobelNetDesNet(config=config, upright=...)`` loads."""
    return config_weights_name("desnet", desnet_config(config, upright), upright)


#: The wide-baseline multi-scale setting measured in docs/results.md (``SobelNetDesNet(image_scales=WIDE_BASELINE)``).
WIDE_BASELINE_SCALES: tuple[float, ...] = (1.0, 0.7071)


#: Autocast dtype of each precision name (``desnet_precision`` here, ``--precision`` of the benchmarks).
AUTOCAST_DTYPES: dict[str, torch.dtype | None] = {"fp32": None, "bf16": torch.bfloat16}


#: Values of ``desnet_precision``.
PRECISIONS: tuple[str, ...] = ("fp32", "bf16", "auto")


@functools.cache
def native_cpu_bf16() -> bool:
    """True on a CPU that computes bf16 natively (AMX tiles or AVX512-BF16); elsewhere bf16 is emulated and slow."""
    return any(getattr(torch.cpu, f, lambda: False)() for f in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"))


def resolve_precision(precision: str, device: torch.device) -> str:
    """The precision ``desnet_precision`` means on ``device``: ``auto`` is ``bf16`` on a CPU with native bf16,
    ``fp32`` on other CPUs and on GPUs (whose half-precision speed is not measured yet)."""
    if precision != "auto":
        return precision
    return "bf16" if device.type == "cpu" and native_cpu_bf16() else "fp32"


def check_conf(conf: dict[str, Any]) -> dict[str, Any]:
    """:data:`default_conf` updated by ``conf`` after checking every value, in one place: one ValueError that names
    the option, the value and what it may be (the detector's options through
    :func:`~kornia_sobelnet.detector.check_detector_conf`). ``realtime=True`` turns ``warm_malloc`` and
    ``threads="auto"`` on unless they are given."""
    unknown = set(conf) - set(default_conf)
    if unknown:
        raise ValueError(f"unknown SobelNetDesNet options {sorted(unknown)}; known: {sorted(default_conf)}")
    realtime = conf.get("realtime", default_conf["realtime"])
    if realtime not in (True, False):
        raise ValueError(f"realtime must be True or False, got {realtime!r}")
    full = {**default_conf, "warm_malloc": bool(realtime), "threads": "auto" if realtime else None, **conf}
    if full["desnet_precision"] not in PRECISIONS:
        raise ValueError(f"desnet_precision must be one of {', '.join(PRECISIONS)}, got {full['desnet_precision']!r}")
    if full["warm_malloc"] not in (True, False):
        raise ValueError(f"warm_malloc must be True or False, got {full['warm_malloc']!r}")
    if full["threads"] not in ("auto", None):
        raise ValueError(f"threads must be 'auto' or None, got {full['threads']!r}")
    detector = check_detector_conf({k: full[k] for k in detector_default_conf})
    return {**full, **detector, "realtime": bool(realtime), "warm_malloc": bool(full["warm_malloc"])}


def _check_config(config: str) -> None:
    if config not in CONFIGS:
        raise ValueError(f"unknown config {config!r}; known: {', '.join(CONFIGS)}")


def single_image_features(kp: Keypoints, descs: torch.Tensor, img: torch.Tensor,
                          orientations: torch.Tensor | None = None, scales: torch.Tensor | None = None
                          ) -> dict[str, torch.Tensor]:
    """The ``extract`` dict of a batch of one: filled slots only, plus the image size (W, H) and, when given, the
    orientations (N,) in degrees and the keypoints' LAF scales (N,) in pixels."""
    m = kp.mask[0]
    n = int(m.sum())
    if bool(m[:n].all()):  # the filled slots come first (best score first): slices, not a copy of the rows
        m = slice(0, n)
    out = {
        "keypoints": kp.xy[0][m],
        "scores": kp.scores[0][m],
        "descriptors": descs[0][m],
        "image_size": torch.tensor([img.shape[-1], img.shape[-2]]),
    }
    if orientations is not None:
        out["orientations"] = orientations[0][m]
    if scales is not None:
        out["scales"] = scales[0][m]
    return out


def describe_levels(levels: list[tuple[int, torch.Tensor]], xy: torch.Tensor, level: torch.Tensor,
                    image_size: tuple[int, int], describe: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
                    dim: int) -> torch.Tensor:
    """Descriptors (B, N, ``dim``) of image points ``xy`` (B, N, 2), each from ``describe(level_image, level_xy)``
    on its own level (``level`` (B, N): each point's index into the levels of
    :func:`~kornia_sobelnet.detector.image_levels`); a level without keypoints is not described. Shared by
    :class:`DesNetDescriptor` and the onnxruntime path."""
    out = xy.new_zeros(*xy.shape[:-1], dim)
    for i, im in levels:
        own = level == i
        if not bool(own.any()):
            continue
        if xy.shape[0] == 1:  # one image: sample only this level's keypoints
            idx = own[0].nonzero().squeeze(1)
            out[:, idx] = describe(im, image_to_level_xy(xy[:, idx], tuple(im.shape[-2:]), image_size)).to(out.dtype)
        else:
            d = describe(im, image_to_level_xy(xy, tuple(im.shape[-2:]), image_size))
            out = torch.where(own[..., None], d.to(out.dtype), out)
    return out


def describe_in_frames(describe: Callable[[torch.Tensor, torch.Tensor | None], torch.Tensor], lafs: torch.Tensor,
                       level: torch.Tensor | None) -> torch.Tensor:
    """The rotation variant's descriptors (B, N, 5 D): ``describe(points (B, M, 2), level (B, M) or None)`` (a
    dense map's L2-normalised samples, D each) at the five :func:`~kornia_sobelnet.ops.frame_points` of every LAF
    (its centre and where its circle meets its turned axes), concatenated in that order and L2-normalised. With
    orientations that follow the image, the layout turns with it, so a rotation-trained map gives descriptors that
    match across any in-plane rotation and see five times the context. Shared with the onnxruntime path."""
    pts = frame_points(lafs)
    b, n = pts.shape[:2]
    lv = None if level is None else level[..., None].expand(b, n, 5).reshape(b, n * 5)
    d = describe(pts.reshape(b, n * 5, 2), lv)
    return F.normalize(d.reshape(b, n, -1), p=2, dim=-1)  # five unit samples: a division by sqrt(5)


class DesNetDescriptor(nn.Module):
    r"""kornia descriptor interface for DesNet: ``(img, lafs) -> descs`` sampled at the LAF centres.

    Padding slots (all-zero LAFs) get all-zero descriptors. ``in_frames=True`` (the rotation variant): each
    descriptor is DesNet's map sampled at the LAF's centre and at the four points where its circle meets its axes,
    concatenated (:func:`describe_in_frames`, D = 5 x DesNet's 128).

    Args:
        desnet: the network (a random ``paper`` DesNet when None).
        precision: ``desnet_precision`` (:data:`PRECISIONS`).
        image_scales: the multi-scale feature's scales: each LAF is described on the level of its scale.
        laf_scale: LAF scale of a keypoint found at image scale 1.
        describe_scale: each LAF of image scale ``s`` is described on the image resized by ``describe_scale * s``
            (:func:`~kornia_sobelnet.detector.description_levels`; 1.0: on its own level).
        in_frames: the rotation variant's descriptor (five samples in each LAF's frame).

    Shape:
        - img: :math:`(B, 1, H, W)`, lafs: :math:`(B, N, 2, 3)`
        - Output: :math:`(B, N, D)`

    Example:
        >>> from kornia.feature import laf_from_center_scale_ori
        >>> desc = DesNetDescriptor(DesNet(config="fast")).eval()
        >>> centres = torch.tensor([[[20.0, 30.0], [60.0, 40.0]]])
        >>> lafs = laf_from_center_scale_ori(centres, torch.full((1, 2, 1, 1), 16.0))
        >>> d = desc(torch.rand(1, 1, 64, 96), lafs)
        >>> d.shape, d.norm(dim=-1).round().tolist()
        (torch.Size([1, 2, 128]), [[1.0, 1.0]])
    """

    def __init__(self, desnet: DesNet | None = None, precision: str = "fp32", image_scales: tuple[float, ...] = (1.0,),
                 laf_scale: float = detector_default_conf["laf_scale"], in_frames: bool = False,
                 describe_scale: float = 1.0) -> None:
        super().__init__()
        self.in_frames = bool(in_frames)
        if precision not in PRECISIONS:
            raise ValueError(f"desnet_precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
        self.desnet = desnet if desnet is not None else DesNet()
        self.precision = precision
        self.image_scales = check_image_scales(image_scales)
        self.laf_scale = float(laf_scale)
        self.describe_scale = check_detector_conf({**detector_default_conf, "describe_scale": describe_scale}
                                                  )["describe_scale"]

    def describe(self, img: torch.Tensor, xy: torch.Tensor, level: torch.Tensor | None = None) -> torch.Tensor:
        """Float32 descriptors (B, N, D) at pixel positions ``xy`` (B, N, 2) of ``img`` (B, 1, H, W), DesNet run in
        ``precision``, on ``img`` itself; with ``level`` (B, N) (:meth:`~kornia_sobelnet.detector.
        SobelNetDetector.detect`, zeros for one scale), each keypoint is described on the image resized by
        ``describe_scale * image_scales[level]`` (as it was detected, for the default ``describe_scale=1``)."""
        check_image(img)
        check_dtype(img, self.desnet)
        return self._describe_checked(img, xy, level)

    def _describe_checked(self, img: torch.Tensor, xy: torch.Tensor, level: torch.Tensor | None = None
                          ) -> torch.Tensor:
        if level is None or (self.image_scales == (1.0,) and self.describe_scale == 1.0):
            return self._describe(img, xy)
        levels = image_levels(img, self.image_scales)
        return self.describe_levels(description_levels(img, levels, self.image_scales, self.describe_scale), xy,
                                    level, tuple(img.shape[-2:]))

    def describe_levels(self, levels: list[tuple[int, torch.Tensor]], xy: torch.Tensor, level: torch.Tensor,
                        image_size: tuple[int, int]) -> torch.Tensor:
        """:meth:`describe` from the images that describe the levels of a checked image
        (:func:`~kornia_sobelnet.detector.description_levels` of :func:`~kornia_sobelnet.detector.image_levels`):
        DesNet runs once per image that holds a keypoint, and each keypoint takes the descriptor of its own level
        (:func:`describe_levels`)."""
        return describe_levels(levels, xy, level, image_size, self._describe, self.desnet.dim)

    def _describe(self, img: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """DesNet in ``precision`` on one (checked) level image, sampled at ``xy``."""
        amp = AUTOCAST_DTYPES[resolve_precision(self.precision, img.device)]
        # rows of the channels-last map (2-3x faster than grid_sample, equal to float rounding); under bf16 the
        # upright descriptor keeps grid_sample, whose bilinear weights autocast runs in float32
        sampler = sample_descriptor_rows if self.in_frames or amp is None else sample_descriptors
        if amp is None:  # float32 also under a caller's autocast: the precision asked for is the one that runs
            with torch.autocast(device_type=img.device.type, enabled=False):
                return self.desnet.describe_unchecked(img, xy, sampler)
        with torch.autocast(device_type=img.device.type, dtype=amp):
            return self.desnet.describe_unchecked(img, xy, sampler).float()

    def lafs_levels(self, lafs: torch.Tensor) -> torch.Tensor:
        """(B, N) level of each LAF: the index into ``image_scales`` nearest (in log scale) to its
        ``laf_scale / scale``."""
        s = (self.laf_scale / get_laf_scale(lafs)[..., 0, 0].clamp_min(1e-12)).log()
        ref = s.new_tensor(self.image_scales).log()
        return (s[..., None] - ref).abs().argmin(-1)

    @property
    def dim(self) -> int:
        """Descriptor size: DesNet's, five times it with ``in_frames``."""
        return self.desnet.dim * (5 if self.in_frames else 1)

    def _describe_lafs(self, img: torch.Tensor, lafs: torch.Tensor, level: torch.Tensor | None = None,
                       levels: list[tuple[int, torch.Tensor]] | None = None) -> torch.Tensor:
        """Descriptors (B, N, :attr:`dim`) of ``lafs`` on a checked ``img``: at their centres, or in their frames
        with ``in_frames``; ``levels``: the images that describe each level (:func:`~kornia_sobelnet.detector.
        description_levels`) when already made."""
        size = tuple(img.shape[-2:])

        def describe(xy: torch.Tensor, lv: torch.Tensor | None) -> torch.Tensor:
            if levels is not None and lv is not None:
                return self.describe_levels(levels, xy, lv, size)
            return self._describe_checked(img, xy, lv)

        if not self.in_frames:
            return describe(get_laf_center(lafs), level)
        return describe_in_frames(describe, lafs, level)

    def forward(self, img: torch.Tensor, lafs: torch.Tensor) -> torch.Tensor:
        check_image(img)
        check_dtype(img, self.desnet)
        KORNIA_CHECK_LAF(lafs)
        level = self.lafs_levels(lafs) if self.image_scales != (1.0,) or self.describe_scale != 1.0 else None
        descs = self._describe_lafs(img, lafs, level)
        return descs * laf_is_filled(lafs)[..., None].to(descs.dtype)


class SobelNetDesNet(LocalFeature):
    r"""SobelNet keypoints with DesNet descriptors, usable wherever kornia takes a ``LocalFeature``.

    Args:
        pretrained: use the weights shipped in the package for ``config``. Raises
            :class:`~kornia_sobelnet.weights.WeightsNotFoundError` if the package holds none; pass ``False`` for
            randomly initialised networks.
        num_features: keypoint slots per image (top-k).
        nms_size: NMS window (paper: 15 for HPatches, 3 for FM-Bench / ETH).
        score_ratio: scores below ``score_ratio * max`` are dropped; None: the config's (:func:`default_score_ratio`:
            ``lite`` 0.005, ``fast`` / ``paper`` 0.01).
        config: named architecture, ``paper`` (the paper's networks, 6.7 GMACs at 640x480) or ``fast`` (3x3
            SobelNet with two convs per level, half-width DesNet, 1.2 GMACs); see docs/benchmarks.md for their
            speed and accuracy.
        upright: ``True`` (default): descriptors for images that keep their "up" (the DesNet trained with in-plane
            rotation up to 30 degrees), LAF orientation 0. ``False``: for images turned by any angle (phones,
            drones, aerial): the packaged DesNet trained with rotations over the full circle (``fast``) or
            [-90, 90] degrees (``paper``, the paper's Fig. 5 recipe), and each LAF (and ``extract()``'s
            ``orientations``) carries its keypoint's intensity-centroid orientation
            (:func:`~kornia_sobelnet.ops.centroid_orientation`). Same networks, same speed; the cost on upright
            images is in docs/results.md ("Rotation").
        sobelnet: a SobelNet to use instead of the packaged/random one.
        desnet: a DesNet to use instead of the packaged/random one.
        **conf: other options of :data:`default_conf` (border, subpixel, laf_scale, desnet_precision,
            realtime, warm_malloc, threads, image_scales). ``realtime=True``: the thread policy and the malloc
            warm-up below, for latency on a busy machine (docs/results.md, speed); off by default, since both are
            process-wide. ``image_scales``: detect and describe on the image resized by each
            scale (keypoints of all scales share the ``num_features`` slots; each LAF's scale is
            ``laf_scale / s``); default :func:`default_image_scales` of ``config`` and ``upright``: ``(0.84, 0.5)``
            for the upright ``lite`` default, ``(1.0,)`` (one scale, the image as it is) for the others.
            ``describe_scale`` (default 1.0): describe the keypoints found at scale ``s`` on the image resized by
            ``describe_scale * s`` (:func:`~kornia_sobelnet.detector.description_levels`), e.g.
            ``image_scales=(1.0, 0.7071), describe_scale=0.7071``: keypoints found at full resolution, DesNet run
            on the two coarser images only (docs/results.md, "Describing on a coarser image").

    Returns:
        ``forward(img)`` gives ``lafs (B, N, 2, 3)``, ``responses (B, N)`` and ``descs (B, N, D)``; slots that no
        keypoint filled hold zero LAFs, responses and descriptors (:func:`kornia.feature.laf_is_filled`).

    Shape:
        - Input: :math:`(B, 1, H, W)` or :math:`(B, 3, H, W)` (RGB), float in [0, 1]

    Example:
        >>> feat = SobelNetDesNet(pretrained=False, num_features=64).eval()
        >>> lafs, responses, descs = feat(torch.rand(2, 1, 96, 128))
        >>> lafs.shape, responses.shape, descs.shape
        (torch.Size([2, 64, 2, 3]), torch.Size([2, 64]), torch.Size([2, 64, 128]))
    """

    def __init__(
        self,
        pretrained: bool = True,
        num_features: int = detector_default_conf["num_features"],
        nms_size: int = detector_default_conf["nms_size"],
        score_ratio: float | None = None,
        sobelnet: SobelNet | None = None,
        desnet: DesNet | None = None,
        config: str = DEFAULT_CONFIG,
        upright: bool = True,
        **conf: Any,
    ) -> None:
        _check_config(config)
        score_ratio = default_score_ratio(config) if score_ratio is None else score_ratio
        conf = check_conf({"num_features": num_features, "nms_size": nms_size, "score_ratio": score_ratio,
                           "upright": upright, "image_scales": default_image_scales(config, upright), **conf})
        if sobelnet is None:
            sobelnet = SobelNet(pretrained=pretrained, config=config)
        if desnet is None:
            dconf = desnet_config(config, upright)
            desnet = DesNet(pretrained=pretrained and upright, config=dconf)
            if pretrained and not upright:
                desnet.load_from(_desnet_weights(config, upright=False))
        self._thread_policy = ThreadPolicy() if conf["threads"] == "auto" else None
        detector = SobelNetDetector(sobelnet, **{k: conf[k] for k in detector_default_conf})
        super().__init__(detector, DesNetDescriptor(desnet, conf["desnet_precision"], conf["image_scales"],
                                                    conf["laf_scale"], in_frames=not upright,
                                                    describe_scale=conf["describe_scale"]))
        self.conf = conf
        warm = conf["warm_malloc"]
        if warm:
            warm_malloc()
        self.pretrained = bool(pretrained)
        self.config = config

    @property
    def sobelnet(self) -> SobelNet:
        return self.detector.sobelnet

    @property
    def desnet(self) -> DesNet:
        return self.descriptor.desnet

    def macs(self, height: int = 480, width: int = 640) -> dict[str, int]:
        """Multiply-accumulates of each network for one ``height x width`` image, summed over ``image_scales``
        (DesNet: over the image that describes each level, :func:`description_levels`)."""
        img, scales = torch.empty(1, 1, height, width), self.detector.conf["image_scales"]
        levels = image_levels(img, scales)
        described = description_levels(img, levels, scales, self.descriptor.describe_scale)
        return {"SobelNet": sum(self.sobelnet.macs(*im.shape[-2:]) for _, im in levels),
                "DesNet": sum(self.desnet.macs(*im.shape[-2:]) for _, im in described)}

    @property
    def upright(self) -> bool:
        """False when orientations are estimated (and the rotation-trained DesNet is the packaged one)."""
        return self.detector.conf["upright"]

    @staticmethod
    def has_packaged_weights(config: str = DEFAULT_CONFIG, upright: bool = True) -> bool:
        """True when the package ships trained SobelNet and DesNet weights for ``config`` (``upright=False``: the
        rotation-trained DesNet)."""
        return (packaged_weights(config_weights_name("sobelnet", config)) is not None
                and packaged_weights(_desnet_weights(config, upright)) is not None)

    @classmethod
    def from_pretrained(cls, path: str | Path | None = None, *, sobelnet: str | Path | None = None,
                        desnet: str | Path | None = None, config: str = DEFAULT_CONFIG, upright: bool = True,
                        **conf: Any) -> SobelNetDesNet:
        r"""Build from weight files: a folder holding ``sobelnet.pth`` and ``desnet.pth`` (what ``train.py``
        exports), or explicit ``sobelnet=`` / ``desnet=`` paths. Each file carries its architecture; a network not
        given comes from the package's weights for ``config`` (and ``upright``)."""
        check_upright(upright)
        if path is not None:
            folder = Path(path)
            if not folder.is_dir():
                raise FileNotFoundError(f"{path} is not a folder with sobelnet.pth / desnet.pth")
            for name in ("sobelnet.pth", "desnet.pth"):  # a link to a file not there is a mistake, not "absent"
                if (folder / name).is_symlink() and not (folder / name).exists():
                    raise FileNotFoundError(f"{folder / name} links to {(folder / name).readlink()}, which does "
                                            "not exist")
            sobelnet = sobelnet or (folder / "sobelnet.pth" if (folder / "sobelnet.pth").is_file() else None)
            desnet = desnet or (folder / "desnet.pth" if (folder / "desnet.pth").is_file() else None)
            if sobelnet is None and desnet is None:
                raise FileNotFoundError(f"{path} holds neither sobelnet.pth nor desnet.pth")
        _check_config(config)
        sn = SobelNet.from_pretrained(sobelnet if sobelnet is not None else config_weights_name("sobelnet", config))
        dn = DesNet.from_pretrained(desnet if desnet is not None else _desnet_weights(config, upright))
        return cls(pretrained=False, sobelnet=sn, desnet=dn, config=config, upright=upright, **conf).eval()

    def compile_networks(self, **compile_kwargs: Any) -> SobelNetDesNet:
        r"""Opt-in ``torch.compile`` of the two networks' computation (the input checks stay eager).

        ``compile_kwargs`` go to :func:`torch.compile` (e.g. ``mode="max-autotune"``, ``backend="inductor"``). The
        first call per input size compiles (seconds to minutes); later calls are faster. Returns ``self``.
        """
        # the detector runs SobelNet's logits (its activation only at the NMS maxima), which forward_unchecked calls
        self.sobelnet.logits_unchecked = torch.compile(self.sobelnet.logits_unchecked, **compile_kwargs)
        self.desnet.forward_unchecked = torch.compile(self.desnet.forward_unchecked, **compile_kwargs)
        return self

    def _checked_gray(self, img: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """``img`` as gray (B, 1, H, W) (an RGB batch through :func:`kornia.color.rgb_to_grayscale`), after the one
        check of its pixels, dtype and ``mask`` (:meth:`~kornia_sobelnet.detector.SobelNetDetector.check_input`);
        nothing behind it checks the image again."""
        if isinstance(img, torch.Tensor) and img.dim() == 4 and img.shape[1] == 3:
            img = rgb_to_grayscale(img)
        self.detector.check_input(img, mask)
        check_dtype(img, self.desnet)
        return img

    def _threads(self, device: torch.device, pixels: int | None):
        """The thread policy's block for a CPU call on ``pixels`` pixels (a no-op on GPUs, with ``threads=None``, or
        for an input whose size is unknown: its checks raise before any work). The block holds the whole call, the
        conversion and the pixel checks too: under load, every parallel region at torch's thread count can wait a
        scheduler slice for a parked thread, and 0.6.7 ran those before the policy."""
        if self._thread_policy is None or pixels is None or torch.device(device).type != "cpu":
            return contextlib.nullcontext()
        return self._thread_policy(pixels)

    def forward(self, img: torch.Tensor, mask: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:  # type: ignore[override]
        """``(lafs (B, N, 2, 3), responses (B, N), descs (B, N, D))`` of ``img``, as kornia's
        :class:`~kornia.feature.LocalFeature` gives them (detector, then the descriptor on the LAFs), in one pass:
        the levels of a multi-scale feature are made once for both networks and the image is checked once."""
        known = isinstance(img, torch.Tensor) and img.dim() == 4  # else _checked_gray names the problem
        with self._threads(img.device if known else "cpu", img.shape[0] * img.shape[-2] * img.shape[-1] if known
                           else None):
            img = self._checked_gray(img, mask)
            if self.scaling_coef != 1.0:  # the descriptor sees LAFs scaled by scaling_coef: kornia's two calls
                return super().forward(img, mask)
            kp, descs, ori, level = self._detect_describe(img, mask)
            return self.detector.lafs(kp, level, ori), kp.scores, descs

    def detect_and_describe(self, img: torch.Tensor, mask: torch.Tensor | None = None
                            ) -> tuple[Keypoints, torch.Tensor]:
        """Keypoint slots and their descriptors ``(B, N, D)`` (zero where a slot is empty), in one pass."""
        kp, descs, _, _ = self._detect_describe(self._checked_gray(img, mask), mask)
        return kp, descs

    def _detect_describe(self, img: torch.Tensor, mask: torch.Tensor | None = None
                         ) -> tuple[Keypoints, torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """:meth:`detect_and_describe` of a checked gray image, plus the slots' orientations (None if upright) and
        levels (None for one scale)."""
        det, size, c = self.detector, tuple(img.shape[-2:]), self.descriptor.describe_scale
        scales = det.conf["image_scales"]
        levels = image_levels(img, scales) if det.multiscale or c != 1.0 else None  # made once for both
        kp, level = det._detect_checked(img, mask) if levels is None else det.detect_levels(levels, size, mask)
        described = None if levels is None else description_levels(img, levels, scales, c)
        ori = det.orientations(img, kp, level)
        if ori is None:
            descs = (self.descriptor._describe(img, kp.xy) if levels is None else
                     self.descriptor.describe_levels(described, kp.xy, level, size))
        else:
            descs = self.descriptor._describe_lafs(img, det.lafs(kp, level, ori), level, described)
        return kp, descs * kp.mask[..., None].to(img.dtype), ori, level

    @torch.inference_mode()
    def extract(self, image: ArrayLike, channel_order: str = "rgb") -> dict[str, torch.Tensor]:
        r"""Features of one image of any size and layout (see :func:`kornia_sobelnet.ops.to_gray_tensor`);
        ``channel_order="bgr"`` for a colour image as ``cv2.imread`` gives it.

        Args:
            image: one image: a numpy array or tensor, ``HxW``, ``HxWx3`` (numpy), ``3xHxW`` / ``1xHxW`` (torch)
                or a batch of one; ``uint8`` (0..255) or float in [0, 1].
            channel_order: ``"rgb"`` (kornia, PIL) or ``"bgr"`` (OpenCV) for three channels.

        Returns:
            ``{"keypoints": (N, 2) px (x, y), "scores": (N,), "descriptors": (N, D), "scales": (N,),
            "image_size": (2,) (W, H)}`` with only the filled slots, best score first; ``"scales"`` is each
            keypoint's LAF scale in pixels, ``laf_scale / s`` of the image scale ``s`` that found it (the LAFs'
            :func:`kornia.feature.get_laf_scale`; for scale-consistent matching,
            :func:`~kornia_sobelnet.matching.scale_consistent_pairs`); with ``upright=False`` also ``"orientations": (N,)``
            in degrees (kornia's LAF convention, :func:`~kornia_sobelnet.ops.centroid_orientation`). The
            descriptors are L2-normalised float32, DesNet run in ``desnet_precision`` (``fp32`` by default: the
            same on every machine).

        Shape:
            - keypoints: :math:`(N, 2)`, scores: :math:`(N,)`, descriptors: :math:`(N, D)`, :math:`N \leq`
              ``num_features``

        Example:
            >>> import numpy as np
            >>> feat = SobelNetDesNet(pretrained=False, num_features=100).eval()
            >>> image = np.random.default_rng(0).integers(0, 256, (96, 128, 3), dtype=np.uint8)  # as read from disk
            >>> out = feat.extract(image)
            >>> sorted(out), out["keypoints"].shape[1], out["descriptors"].shape[1], out["image_size"].tolist()
            (['descriptors', 'image_size', 'keypoints', 'scales', 'scores'], 2, 128, [128, 96])
            >>> len(out["keypoints"]) == len(out["descriptors"]) <= 100
            True
        """
        p = next(self.parameters())
        hw = gray_size(image)  # the size before the conversion: the thread policy holds the whole call
        with self._threads(p.device, None if hw is None else hw[0] * hw[1]):
            img = to_gray_tensor(image, channel_order).to(device=p.device, dtype=p.dtype)
            img = self._checked_gray(img)  # the one check of the pixels (to_gray_tensor checked the layout)
            kp, descs, ori, level = self._detect_describe(img)
            return single_image_features(kp, descs, img, ori, self.detector.laf_scales(kp, level))
