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

__all__ = ["SpeedRow", "time_fn", "time_once", "peak_rss_mb", "run_speed"]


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


def time_once(fn: Callable[[], object], device: str = "cpu") -> float:
    """Wall time (ms) of one ``fn()``: ``time.perf_counter`` on the CPU, CUDA events after synchronisation on a GPU."""
    if device.startswith("cuda"):
        torch.cuda.synchronize()
        s, e = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
        s.record()
        fn()
        e.record()
        torch.cuda.synchronize()
        return s.elapsed_time(e)
    t0 = time.perf_counter()
    fn()
    return 1000 * (time.perf_counter() - t0)


def time_fn(fn: Callable[[], object], warmup: int, repeats: int, device: str = "cpu") -> float:
    """Median wall time (ms) of ``fn()`` over ``repeats`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    return statistics.median(time_once(fn, device) for _ in range(repeats))


@dataclass
class _Job:
    row: SpeedRow
    fn: Callable[[], object]
    times: list[float]


def _test_image(h: int, w: int) -> torch.Tensor:
    from ..cli import sample_pair
    from ..io import read_image

    rgb = read_image(sample_pair()[0])
    return F.interpolate(rgb[None], size=(h, w), mode="bilinear", align_corners=False)[0].clamp(0, 1)


def run_speed(methods: list[str], sizes: list[tuple[int, int]], num_features: int = 2048, threads: int = 2,
              warmup: int = 3, repeats: int = 10, batch: int = 1, device: str = "cpu", precision: str = "fp32",
              weights: str | None = None, nms_size: int = 15, skipped: dict | None = None,
              schedule: str = "interleaved") -> list[SpeedRow]:
    """Rows of (method, part, size) timings. Methods other than ours (``sobelnet*``) are timed on the whole
    extraction only.

    ``schedule="interleaved"`` (default) times every (method, part, size) once per round, ``repeats`` rounds, so
    that all of them see the same machine: a ratio (to SIFT, 1280x960 to 640x480) is not moved by the machine
    getting slower or faster between two blocks of calls (on the 2-core VM of docs/benchmarks.md, the same code
    gave 1280x960 / 640x480 ratios 4.08-4.59 measured block after block). ``"blocked"`` times each one
    ``repeats`` times in a row (caches stay warm with one method's data: faster absolute times). Warm-up calls
    (and the peak RSS) are per job in both schedules."""
    from kornia.color import rgb_to_grayscale

    from ..cli import build_feature
    from ..feature import AUTOCAST_DTYPES
    from .extractors import SOBELNET_METHODS, PeerUnavailable, build_extractor

    if schedule not in ("interleaved", "blocked"):
        raise ValueError(f"schedule must be 'interleaved' or 'blocked', got {schedule!r}")
    torch.set_num_threads(threads)
    with contextlib.suppress(ImportError):
        import cv2

        cv2.setNumThreads(threads)
    skipped = skipped if skipped is not None else {}
    amp = AUTOCAST_DTYPES[precision]

    def in_ctx(fn: Callable[[], object], inference: bool) -> Callable[[], object]:
        def run():
            with torch.inference_mode() if inference else contextlib.nullcontext(), \
                    torch.autocast(device_type="cuda" if device.startswith("cuda") else "cpu", dtype=amp) \
                    if amp is not None else contextlib.nullcontext():
                return fn()

        return run

    built: dict[str, object] = {}  # one model per method, shared by the sizes
    jobs: list[_Job] = []
    for h, w in sizes:
        size = f"{w}x{h}"
        rgb = _test_image(h, w)
        for name in methods:
            if name in SOBELNET_METHODS:
                config, desnet_precision = SOBELNET_METHODS[name]
                if name not in built:
                    built[name] = build_feature(weights, num_features, nms_size, device, say=lambda *_: None,
                                                config=config, desnet_precision=desnet_precision)
                feat = built[name]
                gray = rgb_to_grayscale(rgb)[None].to(device).repeat(batch, 1, 1, 1)
                macs = {"SobelNet": feat.sobelnet.macs(h, w), "DesNet": feat.desnet.macs(h, w)}
                parts = {
                    "SobelNet": lambda feat=feat, gray=gray: feat.sobelnet(gray),
                    "DesNet": lambda feat=feat, gray=gray: feat.descriptor.describe(gray, gray.new_zeros(batch, 1, 2)),
                    "extract": lambda feat=feat, gray=gray: feat.detect_and_describe(gray),
                }
                for part, fn in parts.items():
                    g = macs.get(part, macs["SobelNet"] + macs["DesNet"]) / 1e9
                    jobs.append(_Job(SpeedRow(name, part, size, batch, 0.0, 0.0, gmacs=g), in_ctx(fn, True), []))
                continue
            if device != "cpu" and name in ("sift", "orb"):
                skipped[name] = f"OpenCV runs on the CPU only (asked for {device})"
                continue
            if name not in built:
                try:
                    built[name] = build_extractor(name, num_features)
                except PeerUnavailable as e:
                    skipped[name] = str(e)
                    continue
            img = rgb.to(device) if name not in ("sift", "orb") else rgb
            jobs.append(_Job(SpeedRow(name, "extract", size, 1, 0.0, 0.0),
                             in_ctx(lambda ex=built[name], img=img: ex(img), False), []))
    for job in jobs:  # warm-up, and the peak memory of each job on its own
        _reset_peak_rss()
        for _ in range(warmup):
            job.fn()
        job.row.peak_mb = peak_rss_mb() if device == "cpu" else None
    if schedule == "interleaved":
        for _ in range(repeats):
            for job in jobs:
                job.times.append(time_once(job.fn, device))
    else:
        for job in jobs:
            job.times = [time_once(job.fn, device) for _ in range(repeats)]
    rows = []
    for job in jobs:
        job.row.median_ms = statistics.median(job.times)
        job.row.ms_per_image = job.row.median_ms / job.row.batch
        rows.append(job.row)
    for size in {r.size for r in rows}:
        sift = [r.ms_per_image for r in rows if r.size == size and r.method == "sift"]
        for r in rows:
            if sift and r.size == size:
                r.ratio_to_sift = r.ms_per_image / sift[0]
    return rows
