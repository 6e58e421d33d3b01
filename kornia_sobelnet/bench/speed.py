r"""Speed benchmark (Table IV / Sec. V.D): median and p90 time per image of the whole extraction of every method
from the same 8-bit RGB image through its public path, plus SobelNet and DesNet alone, all in one process, after
warm-up.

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

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["SpeedRow", "busy_load", "peak_rss_mb", "percentile", "run_speed", "time_fn", "time_once"]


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
    p90_ms: float | None = None
    p90_ratio_to_sift: float | None = None  # p90 per image over SIFT's p90 in the same run (the budget's p90 test)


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


def _test_image(h: int, w: int) -> np.ndarray:
    """The shipped demo image resized to ``h x w``, as 8-bit ``HxWx3`` RGB: what a user holds after reading a file."""
    from ..factory import sample_pair
    from ..io import read_image
    from .extractors import to_u8

    rgb = read_image(sample_pair()[0])
    return to_u8(F.interpolate(rgb[None], size=(h, w), mode="bilinear", align_corners=False)[0].clamp(0, 1))


@contextlib.contextmanager
def busy_load(n: int, max_seconds: float = 3600.0):
    """``n`` background processes that each keep one core busy (a plain Python loop) while the block runs: the
    "machine that is not idle" of a real-time user. They stop when the block ends (and by themselves after
    ``max_seconds`` whatever happens)."""
    import subprocess
    import sys

    code = f"import time\nend = time.time() + {max_seconds}\nwhile time.time() < end:\n    pass\n"
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(max(0, int(n)))]
    try:
        if procs:
            time.sleep(0.5)  # let them reach the loop
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def percentile(values: list[float], q: float) -> float:
    """The ``q``-th percentile (0..100) with linear interpolation (numpy's default)."""
    return float(np.percentile(np.asarray(values, float), q))


def _rotated(jobs: list, r: int) -> list:
    """The jobs in round ``r``'s order: the list rotated by ``r`` (every job takes every place in turn)."""
    k = r % len(jobs) if jobs else 0
    return jobs[k:] + jobs[:k]


def run_speed(methods: list[str], sizes: list[tuple[int, int]], num_features: int = 2048, threads: int = 2,
              warmup: int = 3, repeats: int = 10, batch: int = 1, device: str = "cpu", precision: str = "fp32",
              weights: str | None = None, nms_size: int = 5, skipped: dict | None = None,
              schedule: str = "interleaved", load: int = 0, image_scales: tuple[float, ...] | None = None,
              upright: bool = True) -> list[SpeedRow]:
    """Rows of (method, part, size) timings.

    Every method's ``extract`` row starts from the same thing: the 8-bit ``HxWx3`` RGB array of a file, through
    the method's public extraction path (ours: :meth:`SobelNetDesNet.extract`), every conversion inside the timer.
    Ours also get network-only rows: ``SobelNet`` and ``DesNet`` on a prepared grey tensor of ``batch`` images
    (``ms_per_image`` divides by it).

    ``schedule="interleaved"`` (default) times every (method, part, size) once per round, ``repeats`` rounds, so
    that all of them see the same machine: a ratio (to SIFT, 1280x960 to 640x480) is not moved by the machine
    getting slower or faster between two blocks of calls. Each round starts one job further on (:func:`_rotated`),
    so every job takes every place in a round (the jobs' cyclic order stays the same). ``"blocked"`` times each
    one ``repeats`` times in a row (caches stay warm with one method's data: faster absolute times). Warm-up calls
    (and the peak RSS) are per job in both schedules. ``load`` busy processes (:func:`busy_load`) run during
    warm-up and timing. ``image_scales``: our methods' multi-scale option (the network rows then sum every
    scale's pass)."""
    from ..detector import description_levels, image_levels
    from ..feature import AUTOCAST_DTYPES
    from ..ops import to_gray_tensor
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
    for name in methods:
        if device != "cpu" and name not in SOBELNET_METHODS:
            skipped[name] = f"peers are timed on the CPU only (asked for {device})"
            continue
        try:
            built[name] = build_extractor(name, num_features, nms_size=nms_size, weights=weights,
                                          image_scales=image_scales, upright=upright)
        except PeerUnavailable as e:
            skipped[name] = str(e)
            continue
        if built[name].feature is not None:
            built[name].feature.to(device)
    jobs: list[_Job] = []
    for h, w in sizes:
        size = f"{w}x{h}"
        image = _test_image(h, w)
        for name, ex in built.items():
            feat = ex.feature
            macs = None if feat is None else feat.macs(h, w)
            g = None if macs is None else (macs["SobelNet"] + macs["DesNet"]) / 1e9
            jobs.append(_Job(SpeedRow(name, "extract", size, 1, 0.0, 0.0, gmacs=g),
                             in_ctx(lambda ex=ex, image=image: ex(image), False), []))
            if feat is None:
                continue
            gray = to_gray_tensor(image).to(device).repeat(batch, 1, 1, 1)
            scales = feat.detector.conf["image_scales"]
            levels = image_levels(gray, scales)  # [(0, gray)] for one scale
            # the image DesNet runs on for each level: the level itself, or a coarser one with describe_scale
            described = description_levels(gray, levels, scales, feat.descriptor.describe_scale)
            one = gray.new_zeros(batch, 1, 2)
            parts = {
                "SobelNet": lambda feat=feat, levels=levels: [feat.sobelnet(im) for _, im in levels],
                "DesNet": lambda feat=feat, levels=described, one=one, size=tuple(gray.shape[-2:]): [
                    feat.descriptor.describe_levels([(i, im)], one, torch.full_like(one[..., 0], i, dtype=torch.long),
                                                    size) for i, im in levels],
            }
            for part, fn in parts.items():
                jobs.append(_Job(SpeedRow(name, part, size, batch, 0.0, 0.0, gmacs=macs[part] / 1e9),
                                 in_ctx(fn, True), []))
    with busy_load(load):
        for job in jobs:  # warm-up, and the peak memory of each job on its own
            _reset_peak_rss()
            for _ in range(warmup):
                job.fn()
            job.row.peak_mb = peak_rss_mb() if device == "cpu" else None
        if schedule == "interleaved":
            for r in range(repeats):
                for job in _rotated(jobs, r):
                    job.times.append(time_once(job.fn, device))
        else:
            for job in jobs:
                job.times = [time_once(job.fn, device) for _ in range(repeats)]
    rows = []
    for job in jobs:
        job.row.median_ms = statistics.median(job.times)
        job.row.p90_ms = percentile(job.times, 90)
        job.row.ms_per_image = job.row.median_ms / job.row.batch
        rows.append(job.row)
    for size in {r.size for r in rows}:
        sift = [r for r in rows if r.size == size and r.method == "sift"]
        for r in rows:
            if sift and r.size == size:
                r.ratio_to_sift = r.ms_per_image / sift[0].ms_per_image
                r.p90_ratio_to_sift = (r.p90_ms / r.batch) / (sift[0].p90_ms / sift[0].batch)
    return rows
