r"""Extraction beyond one machine on Ray (the ``distributed`` extra): ``kornia-sobelnet extract --engine ray``.

Ray Data reads the list of images as a dataset and runs :class:`RayExtractor` over it with ``map_batches``:
a callable class, so each Ray worker builds **one** model when it starts and keeps it for every batch it gets.
Each batch's features go to one HDF5 shard of their own in the output folder (written by the worker, on the
worker's disk -- a shared filesystem on a multi-node cluster), and the driver merges the shards into
``features.h5`` (:func:`~kornia_sobelnet.interop.merge_features_h5`) as they arrive, then deletes them. A run
started again skips the images already in ``features.h5``, as the local engine does.

Without a cluster, :func:`extract_with_ray` starts a local Ray instance with ``workers`` CPUs; with
``--ray-address auto`` (or ``ray://host:10001``) it joins the user's cluster. On a job scheduler without Ray,
``extract --shard K/N`` and ``merge-features`` do the same split by hand (:mod:`kornia_sobelnet.collection`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

__all__ = ["RayExtractor", "extract_with_ray"]


class RayExtractor:
    """The callable class of ``map_batches``: one feature extractor per Ray worker, one shard per batch.

    Args:
        feature_kwargs: keyword arguments of :func:`kornia_sobelnet.factory.build_feature` (the same extractor
            as the driver's, which checks the settings it records).
        shard_dir: where the shards go.
        settings: what the driver records in ``features.h5``; a worker whose extractor gives other settings
            (another package version or weights on that node) raises.
        threads: torch threads per worker.
    """

    def __init__(self, feature_kwargs: dict, shard_dir: str, settings: dict, threads: int = 1) -> None:
        import torch

        from .collection import extraction_settings
        from .factory import build_feature

        torch.set_num_threads(threads)  # a Ray worker process of ours: its own thread count
        self.feat = build_feature(say=lambda *a: None, **feature_kwargs)
        mine = extraction_settings(self.feat)
        if mine != settings:
            diff = sorted(k for k in set(mine) | set(settings) if mine.get(k) != settings.get(k))
            raise RuntimeError(f"a Ray worker's extractor differs from the driver's in {diff}: install the same "
                               f"kornia-sobelnet and weights on every node")
        self.shard_dir, self.settings = Path(shard_dir), settings

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        from .collection import FEATURE_KEYS
        from .interop import H5FeatureWriter
        from .io import read_image_u8

        names = [str(n) for n in batch["name"]]
        tag = hashlib.sha1("\n".join(names).encode()).hexdigest()[:16]
        shard = self.shard_dir / f"shard-{tag}.h5"
        errors = []
        with H5FeatureWriter(shard, self.settings, overwrite=True) as w:
            for path, name in zip(batch["path"], names):
                try:
                    f = self.feat.extract(read_image_u8(str(path)))
                except (ValueError, TypeError, OSError) as e:
                    errors.append(f"{path}: {e}")
                    continue
                w.write(name, {k: f[k].cpu().numpy() for k in FEATURE_KEYS if k in f})
                errors.append("")
        return {"shard": np.array([str(shard)] * len(names)), "name": np.array(names),
                "error": np.array(errors + [""] * (len(names) - len(errors)))}


def extract_with_ray(args, jobs, writer, settings: dict):
    """Extract ``jobs`` not yet in ``writer`` (the driver's :class:`~kornia_sobelnet.interop.H5FeatureWriter`)
    on Ray and merge every shard into it as it arrives; returns an
    :class:`~kornia_sobelnet.collection.ExtractionReport`."""
    import time

    import h5py
    import ray
    from tqdm import tqdm

    from .collection import ExtractionReport
    from .interop import feature_names_h5

    report = ExtractionReport()
    todo = [j for j in jobs if j.name not in writer.done]
    report.skipped = len(jobs) - len(todo)
    if not todo:
        return report
    workers = max(1, int(args.workers))
    started = not ray.is_initialized()
    if started:
        ray.init(address=args.ray_address, num_cpus=None if args.ray_address else workers,
                 include_dashboard=False, log_to_driver=False, configure_logging=False)
    shard_dir = Path(args.out) / ".ray_shards"
    shard_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        ctx = ray.data.DataContext.get_current()
        ctx.enable_progress_bars = False
        batch = max(1, min(args.ray_batch, -(-len(todo) // workers)))
        ds = ray.data.from_items([{"path": str(j.path.resolve()), "name": j.name} for j in todo],
                                 override_num_blocks=max(1, -(-len(todo) // batch)))
        kwargs = {"weights": args.weights, "max_keypoints": args.max_keypoints, "nms_size": args.nms_size,
                  "device": "cpu", "config": args.config, "desnet_precision": args.desnet_precision,
                  "image_scales": args.image_scales, "upright": args.upright}
        out = ds.map_batches(RayExtractor, fn_constructor_kwargs={"feature_kwargs": kwargs,
                                                                  "shard_dir": str(shard_dir.resolve()),
                                                                  "settings": settings},
                             batch_size=batch, compute=ray.data.ActorPoolStrategy(size=workers), num_cpus=1,
                             batch_format="numpy")
        seen = set()
        with tqdm(total=len(todo), desc="extract (ray)", unit="img", disable=args.no_progress) as bar:
            for b in out.iter_batches(batch_format="numpy", batch_size=None):
                for shard, name, err in zip(b["shard"], b["name"], b["error"]):
                    name = str(name)
                    if err:
                        report.failures.append((str(err).split(": ", 1)[0], str(err).split(": ", 1)[-1]))
                    bar.update()
                    if shard in seen:
                        continue
                    seen.add(shard)
                    with h5py.File(shard, "r") as f:
                        for n in feature_names_h5(f)[0]:
                            writer.copy_from(f, n)
                            report.written.append(n)
                    Path(shard).unlink()
    finally:
        report.seconds = time.perf_counter() - t0
        if started:
            ray.shutdown()
        if shard_dir.is_dir() and not any(shard_dir.iterdir()):
            shard_dir.rmdir()
    return report
