r"""Speed benchmark (Table IV / Sec. V.D): median time per image of SobelNet, DesNet and the whole extraction,
next to the peers, all in one process, after warm-up, on the same image.

CPU timings use ``time.perf_counter`` with ``torch.set_num_threads(threads)`` (and OpenCV's thread count set to the
same); CUDA timings use CUDA events after synchronisation, optionally under fp16 / bf16 autocast.
"""

from __future__ import annotations

import contextlib
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch
import torch.nn.functional as F

__all__ = ["SpeedRow", "time_fn", "peak_rss_mb", "run_speed"]


@dataclass
class SpeedRow:
    method: str
    part: str
    size: str
    batch: int
    median_ms: float
    ms_per_image: float
    ratio_to_sift: float | None = None
    gmacs: float | None = None
    peak_mb: float | None = None


def _reset_peak_rss() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def peak_rss_mb() -> float | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def time_fn(fn: Callable[[], object], warmup: int, repeats: int, device: str = "cpu") -> float:
    """Median wall time (ms) of ``fn()`` over ``repeats`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    if device.startswith("cuda"):
        torch.cuda.synchronize()
        for _ in range(repeats):
            s, e = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            s.record()
            fn()
            e.record()
            torch.cuda.synchronize()
            times.append(s.elapsed_time(e))
    else:
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(1000 * (time.perf_counter() - t0))
    return statistics.median(times)


def _test_image(h: int, w: int) -> torch.Tensor:
    from ..cli import sample_pair
    from ..io import read_image

    rgb = read_image(sample_pair()[0])
    return F.interpolate(rgb[None], size=(h, w), mode="bilinear", align_corners=False)[0].clamp(0, 1)


def run_speed(methods: list[str], sizes: list[tuple[int, int]], num_features: int = 2048, threads: int = 2,
              warmup: int = 3, repeats: int = 10, batch: int = 1, device: str = "cpu", precision: str = "fp32",
              weights: str | None = None, nms_size: int = 15, skipped: dict | None = None) -> list[SpeedRow]:
    """Rows of (method, part, size) timings. Methods other than ours (``sobelnet*``) are timed on the whole
    extraction only."""
    from kornia.color import rgb_to_grayscale

    from ..cli import build_feature
    from ..feature import AUTOCAST_DTYPES
    from .extractors import SOBELNET_METHODS, PeerUnavailable, build_extractor

    torch.set_num_threads(threads)
    with contextlib.suppress(ImportError):
        import cv2

        cv2.setNumThreads(threads)
    skipped = skipped if skipped is not None else {}
    rows: list[SpeedRow] = []
    amp = AUTOCAST_DTYPES[precision]

    def ctx():
        if amp is None:
            return contextlib.nullcontext()
        return torch.autocast(device_type="cuda" if device.startswith("cuda") else "cpu", dtype=amp)

    for h, w in sizes:
        size = f"{w}x{h}"
        rgb = _test_image(h, w)
        sift_ms = None
        for name in methods:
            if name in SOBELNET_METHODS:
                config, desnet_precision = SOBELNET_METHODS[name]
                feat = build_feature(weights, num_features, nms_size, device, say=lambda *_: None, config=config,
                                     desnet_precision=desnet_precision)
                gray = rgb_to_grayscale(rgb)[None].to(device).repeat(batch, 1, 1, 1)
                parts = {
                    "SobelNet": lambda: feat.sobelnet(gray),
                    "DesNet": lambda: feat.descriptor.describe(gray, gray.new_zeros(batch, 1, 2)),
                    "extract": lambda: feat.detect_and_describe(gray),
                }
                for part, fn in parts.items():
                    _reset_peak_rss()
                    with torch.inference_mode(), ctx():
                        ms = time_fn(fn, warmup, repeats, device)
                    macs = {"SobelNet": feat.sobelnet.macs(h, w), "DesNet": feat.desnet.macs(h, w)}
                    g = macs.get(part, macs["SobelNet"] + macs["DesNet"]) / 1e9
                    rows.append(SpeedRow(name, part, size, batch, ms, ms / batch, gmacs=g,
                                         peak_mb=peak_rss_mb() if device == "cpu" else None))
                continue
            if device != "cpu" and name in ("sift", "orb"):
                skipped[name] = f"OpenCV runs on the CPU only (asked for {device})"
                continue
            try:
                ex = build_extractor(name, num_features)
            except PeerUnavailable as e:
                skipped[name] = str(e)
                continue
            img = rgb.to(device) if name not in ("sift", "orb") else rgb
            _reset_peak_rss()
            with ctx():
                ms = time_fn(lambda: ex(img), warmup, repeats, device)
            rows.append(SpeedRow(name, "extract", size, 1, ms, ms, peak_mb=peak_rss_mb() if device == "cpu" else None))
            if name == "sift":
                sift_ms = ms
        if sift_ms:
            for r in rows:
                if r.size == size:
                    r.ratio_to_sift = r.ms_per_image / sift_ms
    return rows
