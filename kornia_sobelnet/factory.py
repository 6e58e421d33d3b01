r"""Options → a ready :class:`~kornia_sobelnet.feature.SobelNetDesNet`, and the shipped demo pair.

Below both the command line (:mod:`kornia_sobelnet.cli`) and the benchmarks (:mod:`kornia_sobelnet.bench`), so
that neither imports the other: imports flow ops → models → feature → factory → bench → cli.
"""

from __future__ import annotations

import argparse
import importlib.resources
from pathlib import Path

import torch

from .detector import check_image_scales
from .feature import DEFAULT_CONFIG, SobelNetDesNet
from .sobelnet import SobelNet

__all__ = ["build_feature", "check_device", "describe_scale_arg", "image_scales_arg", "image_scales_text",
           "upright_arg", "sample_pair"]


def check_device(device: str) -> torch.device:
    """``torch.device(device)``, or a ValueError that says what is wrong (unknown name, no CUDA / MPS here)."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"unknown device {device!r}: use cpu, cuda, cuda:N or mps") from None
    if dev.type == "cuda":
        if not torch.backends.cuda.is_built():
            raise ValueError(f"--device {device}: this torch {torch.__version__} is a CPU-only build; use --device cpu")
        if not torch.cuda.is_available() or (dev.index or 0) >= torch.cuda.device_count():
            raise ValueError(f"--device {device}: no such CUDA GPU is visible here; use --device cpu")
    elif dev.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"--device {device}: MPS is not available here; use --device cpu")
    elif dev.type not in ("cpu", "cuda", "mps"):
        raise ValueError(f"--device {device}: not supported; use cpu, cuda or mps")
    return dev


def image_scales_arg(text: str) -> tuple[float, ...]:
    """``--image-scales`` ("0.84,0.6") as a tuple, or argparse's error naming the problem."""
    try:
        return check_image_scales([float(v) for v in text.split(",") if v.strip()])
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).replace("could not convert string to float", "not a number")) from None


def describe_scale_arg(text: str) -> float:
    """``--describe-scale`` ("0.7071") as a float in (0, 1], or argparse's error naming the problem."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 < value <= 1.0:  # NaN fails too
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1], got {text}")
    return value


def image_scales_text(scales) -> str:
    """A set of image scales as ``--image-scales`` takes it and result files record it (``"0.84,0.5"``): the
    inverse of :func:`image_scales_arg`."""
    return ",".join(f"{s:g}" for s in scales)


def upright_arg(text: str) -> bool:
    """``--upright true|false`` (also yes / no, 1 / 0) as a bool, or argparse's error naming the problem."""
    value = {"true": True, "yes": True, "1": True, "false": False, "no": False, "0": False}.get(text.strip().lower())
    if value is None:
        raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")
    return value


def sample_pair() -> tuple[Path, Path, Path]:
    """The shipped demo pair (HPatches v_graffiti 1 and 3 at 640x512) and its ground-truth homography file."""
    root = Path(str(importlib.resources.files("kornia_sobelnet").joinpath("assets")))
    return root / "graffiti_1.jpg", root / "graffiti_3.jpg", root / "graffiti_H_1_3.txt"


def build_feature(weights: str | None, max_keypoints: int, nms_size: int, device: str, say=print,
                  config: str | None = None, desnet_precision: str = "fp32", untrained: int | None = None,
                  threads: str | None = "auto", image_scales: tuple[float, ...] | None = None,
                  score_ratio: float | None = None, upright: bool = True,
                  describe_scale: float | None = None) -> SobelNetDesNet:
    """The extractor a command uses: ``--weights`` folder, else packaged weights of ``config`` (default:
    :data:`~kornia_sobelnet.feature.DEFAULT_CONFIG`), else random (and says so).

    ``untrained=seed`` builds the same architecture with a randomly initialised **SobelNet** (seeded) and the
    packaged DesNet: the baseline that shows what the detector's training adds (``bench ... sobelnet-untrained``).
    ``image_scales``: the multi-scale option of :data:`~kornia_sobelnet.detector.detector_default_conf` (None: the
    default). ``score_ratio``: the detector's relative score threshold (None: the default). ``upright=False``: the
    rotation variant (the rotation-trained DesNet where no ``--weights`` DesNet is given, orientations in the LAFs).
    ``describe_scale``: describe on the images resized by it times each image scale (None: the default, 1.0).
    """
    config = config or DEFAULT_CONFIG
    check_device(device)
    kw = {"num_features": max_keypoints, "nms_size": nms_size, "config": config, "desnet_precision": desnet_precision,
          "realtime": True, "threads": threads, "upright": upright}  # a program's own process: realtime on
    variant = f"{config} configuration" + ("" if upright else ", rotation-trained DesNet")
    if image_scales is not None:
        kw["image_scales"] = tuple(image_scales)
    if score_ratio is not None:
        kw["score_ratio"] = float(score_ratio)
    if describe_scale is not None:
        kw["describe_scale"] = float(describe_scale)
    if untrained is not None:
        feat = SobelNetDesNet(pretrained=SobelNetDesNet.has_packaged_weights(config, upright), **kw)
        torch.manual_seed(untrained)
        feat.sobelnet.load_state_dict(SobelNet(pretrained=False, config=config).state_dict())
        say(f"Using an UNTRAINED SobelNet (seed {untrained}) with the packaged DesNet ({variant})")
    elif weights:
        feat = SobelNetDesNet.from_pretrained(weights, **kw)
        folder = Path(weights)
        missing = [n for n in ("sobelnet.pth", "desnet.pth") if not (folder / n).is_file()]
        if missing:
            say(f"Using {', '.join(n for n in ('sobelnet.pth', 'desnet.pth') if n not in missing)} from {weights}; "
                f"{missing[0]} is not there: that network uses the packaged weights ({variant})")
        else:
            say(f"Using weights from {weights}")
    elif SobelNetDesNet.has_packaged_weights(config, upright):
        feat = SobelNetDesNet(pretrained=True, **kw)
        say(f"Using the packaged trained SobelNet + DesNet weights ({variant})")
    else:
        torch.manual_seed(0)
        feat = SobelNetDesNet(pretrained=False, **kw)
        say("WARNING: no trained weights are packaged: using RANDOMLY INITIALISED SobelNet + DesNet "
            "(train them with `python train.py stage=detector` then `stage=descriptor`, or pass --weights DIR)")
    return feat.to(device).eval()
