r"""Images per second over a folder of photos, the way ``kornia-sobelnet extract --format h5`` runs them.

Every row reads the same JPEG files from disk, decodes them, extracts features and writes them to a fresh
hloc ``features.h5`` (:func:`kornia_sobelnet.collection.extract_collection`); only the extractor and the
pipeline's mode differ:

* ``plain loop``: decode, extract, write, one after the other in one thread (what ``extract`` did before
  version 0.4.0);
* ``workers N``: N threads decode ahead of the network and a writer process writes the file
  (:func:`~kornia_sobelnet.collection.decoded`, :class:`~kornia_sobelnet.collection.BackgroundH5Writer`): the
  ``extract`` command's default with ``N = 1``.

* ``ray N`` (``--ray N``): ``extract --engine ray`` with N Ray workers of one torch thread each on a local Ray
  (started before each run, outside the time, and stopped after it; each run starts its workers and builds their
  models inside it). These rows run after all the others: a running Ray's own processes slowed the rows measured
  beside it (by a third in a first try).

OpenCV SIFT (RootSIFT) goes through the same loop, writer and threads. ``torch`` and OpenCV both get
``--threads``. A few images are extracted first (not timed); the rows alternate over ``--rounds`` so that a
machine's drift falls on every row alike; the images/s of a row is its median over the rounds.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..collection import (
    ExtractionReport,
    extract_collection,
    find_images,
    open_feature_writer,
)
from ..io import read_image, write_rgb

__all__ = ["make_photo_folder", "ThroughputRow", "run_throughput", "add_ratios", "throughput_table"]


def make_photo_folder(src: str | Path, out: str | Path, count: int, size: tuple[int, int] = (640, 480)) -> Path:
    """``count`` photos of ``src`` (evenly spread over its sorted list), each resized to cover ``size`` (W, H)
    and centre-cropped to it, as JPEG files ``00000.jpg``... in ``out`` (kept when already there)."""
    import kornia

    out = Path(out)
    jobs, _ = find_images([src])
    if not jobs:
        raise ValueError(f"no photos under {src}")
    picked = jobs[::max(1, len(jobs) // count)][:count]
    w, h = size
    for i, job in enumerate(picked):
        dst = out / f"{i:05d}.jpg"
        if dst.is_file():
            continue
        im = read_image(job.path)[None]
        s = max(h / im.shape[-2], w / im.shape[-1])
        im = kornia.geometry.resize(im, (max(h, round(im.shape[-2] * s)), max(w, round(im.shape[-1] * s))),
                                    antialias=True)
        y, x = (im.shape[-2] - h) // 2, (im.shape[-1] - w) // 2
        write_rgb(dst, im[0, :, y:y + h, x:x + w])
    return out


class _AsFeature:
    """A benchmark :class:`~kornia_sobelnet.bench.extractors.Extractor` with ``extract(image) -> dict``."""

    def __init__(self, extractor) -> None:
        self.extractor = extractor

    def extract(self, image: np.ndarray) -> dict:
        f = self.extractor(image)
        return {"keypoints": f.keypoints, "scores": f.scores, "descriptors": f.descriptors,
                "image_size": torch.tensor([image.shape[1], image.shape[0]])}


@dataclass
class ThroughputRow:
    method: str
    mode: str
    images: int
    images_per_second: float  # median over the rounds
    rounds: list[float]
    x_plain_loop: float | None = None  # images/s over the same method's plain loop
    time_vs_reference: float | None = None  # time per image over the reference method's plain loop (SIFT)


def _run_once(feat, jobs, workers: int, background: bool, settings: dict) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        report = ExtractionReport()
        with open_feature_writer(Path(tmp) / "features.h5", settings, background=background) as w:
            t0 = time.perf_counter()
            extract_collection(feat, jobs, w, workers=workers, progress=False, report=report)
        seconds = time.perf_counter() - t0  # the file closed: every image is on disk
    if report.failures:
        raise ValueError(f"{len(report.failures)} photos failed, e.g. {report.failures[0]}")
    return len(report.written) / seconds


def _run_ray(args, jobs, ray_workers: int) -> float:
    """Images/s of ``extract --engine ray`` (an already started Ray), into a fresh features.h5; the actors' model
    building is inside the time, as it is in every run."""
    from ..collection import extraction_settings
    from ..distributed import extract_with_ray
    from ..factory import build_feature
    from ..interop import H5FeatureWriter

    feat = build_feature(args.weights, args.max_keypoints, args.nms_size, "cpu", say=lambda *a: None)
    with tempfile.TemporaryDirectory() as tmp:
        ns = argparse.Namespace(workers=ray_workers, ray_address=None, ray_batch=16, out=tmp, no_progress=True,
                                weights=args.weights, max_keypoints=args.max_keypoints, nms_size=args.nms_size,
                                config=None, desnet_precision="fp32", image_scales=None, upright=True)
        with H5FeatureWriter(Path(tmp) / "features.h5", extraction_settings(feat)) as w:
            t0 = time.perf_counter()
            report = extract_with_ray(ns, jobs, w, extraction_settings(feat))
        seconds = time.perf_counter() - t0
    return len(report.written) / seconds


def run_throughput(extractors: list, folder: str | Path, workers: list[int], rounds: int = 3, warmup: int = 5,
                   progress=lambda msg: None, ray_workers: int = 0, args=None) -> list[ThroughputRow]:
    """One row per (extractor, mode): ``plain loop`` and ``workers N`` for each N in ``workers`` (N >= 1); with
    ``ray_workers``, also ``ray N`` for the default extractor (``extract --engine ray`` on a local Ray)."""
    jobs, _ = find_images([folder])
    if len(jobs) < 2:
        raise ValueError(f"{folder}: the throughput benchmark needs a folder of photos, found {len(jobs)}")
    from ..io import read_image_u8

    modes = [("plain loop", 0, False)] + [(f"workers {n}", n, True) for n in workers if n >= 1]
    feats = [(ex.name, _AsFeature(ex)) for ex in extractors]
    for _, f in feats:  # warm-up, not timed
        for job in jobs[:warmup]:
            f.extract(read_image_u8(job.path))
    rates: dict[tuple[str, str], list[float]] = {}
    for r in range(rounds):
        for name, f in feats:
            for mode, n, background in modes:
                rate = _run_once(f, jobs, n, background, {"method": name})
                rates.setdefault((name, mode), []).append(rate)
                progress(f"round {r + 1}/{rounds} {name} {mode}: {rate:.1f} images/s")
    if ray_workers:  # after every other row: a running Ray's own processes slowed the rows measured beside it
        import ray

        for r in range(rounds):
            ray.init(num_cpus=ray_workers, include_dashboard=False, log_to_driver=False, configure_logging=False)
            try:  # the cluster's start is outside the time; each run starts its workers and models inside it
                rate = _run_ray(args, jobs, ray_workers)
            finally:
                ray.shutdown()
            rates.setdefault(("sobelnet", f"ray {ray_workers}"), []).append(rate)
            progress(f"round {r + 1}/{rounds} sobelnet ray {ray_workers}: {rate:.1f} images/s")
    rows = [ThroughputRow(name, mode, len(jobs), statistics.median(v), [round(x, 2) for x in v])
            for (name, mode), v in rates.items()]
    return add_ratios(rows)


def add_ratios(rows: list[ThroughputRow], reference: str = "sift") -> list[ThroughputRow]:
    """Fill each row's ratios to its own plain loop and to the reference method's plain loop."""
    plain = {r.method: r.images_per_second for r in rows if r.mode == "plain loop"}
    for r in rows:
        r.x_plain_loop = round(r.images_per_second / plain[r.method], 3) if r.method in plain else None
        r.time_vs_reference = round(plain[reference] / r.images_per_second, 3) if reference in plain else None
    return rows


def throughput_table(rows: list[ThroughputRow], reference: str = "sift") -> tuple[list[str], list[list]]:
    """(header, rows): images/s, against the same method's plain loop, and time per image against the
    reference method's plain loop (lower is faster)."""
    header = ["method", "mode", "images", "images/s", "x plain loop", f"time / {reference} plain loop"]
    return header, [[r.method, r.mode, r.images, round(r.images_per_second, 2),
                     "-" if r.x_plain_loop is None else r.x_plain_loop,
                     "-" if r.time_vs_reference is None else r.time_vs_reference] for r in rows]
