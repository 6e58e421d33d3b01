r"""Features of a collection of photos: names as hloc gives them, written as they are computed, resumable,
with decoding beside the network, and split into shards for job schedulers.

* **Names**: an image found in a folder given on the command line is named by its path relative to that folder
  (``extract photos/`` names ``photos/a/1.jpg`` ``a/1.jpg``), a file given on its own by its file name: hloc's rule
  for ``image_dir``, so ``features.h5`` plugs into hloc's matching and ``reconstruction`` unchanged. Two inputs
  with one name are an error (one name, one image).
* **Streaming, resumable**: :class:`~kornia_sobelnet.interop.H5FeatureWriter` (one group per image, flushed) or
  :class:`NpzFeatureWriter` (one file per image, written atomically); memory stays flat in the number of images,
  a run started again skips the images already complete in its output (and says how many), a run stopped with
  Ctrl-C or SIGTERM leaves every completed image readable. The settings of the extractor are recorded beside the
  features (:func:`extraction_settings`) and a resumed run must match them.
* **Throughput**: :func:`decoded` reads and decodes images in ``workers`` threads ahead of the network (the
  decoder releases the GIL), in order.
* **Shards**: :func:`shard_jobs` keeps every N-th image of the sorted list, the same split on every machine,
  for SLURM arrays or Kubernetes jobs; ``merge-features`` (:func:`~kornia_sobelnet.interop.merge_features_h5`)
  joins the shards' files.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .io import IMAGE_SUFFIXES, read_image_u8

__all__ = ["ImageJob", "find_images", "shard_arg", "shard_jobs", "extraction_settings", "NpzFeatureWriter",
           "BackgroundH5Writer", "open_feature_writer",
           "decoded", "extract_collection", "ExtractionReport", "FEATURE_KEYS"]

#: what each image's output holds (``orientations`` only with ``upright=False``)
FEATURE_KEYS = ("keypoints", "scores", "descriptors", "image_size", "orientations")


@dataclass(frozen=True)
class ImageJob:
    """One image of a collection: its file and its name in the outputs (posix, relative to the folder given)."""

    path: Path
    name: str


def find_images(paths: Iterable[str | Path]) -> tuple[list[ImageJob], list[str]]:
    """The images under ``paths`` (folders searched recursively, sorted) named by hloc's rule, and the arguments
    that do not exist. Two inputs that would get one name raise a ValueError naming both."""
    jobs, missing, seen = [], [], {}
    for arg in paths:
        p = Path(arg)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES)
            new = [ImageJob(q, q.relative_to(p).as_posix()) for q in found]
        elif p.is_file():
            new = [ImageJob(p, p.name)]
        else:
            missing.append(str(arg))
            continue
        for job in new:
            if job.name in seen and seen[job.name] != job.path.resolve():
                raise ValueError(f"{seen[job.name]} and {job.path} would both be named {job.name!r} in the outputs "
                                 f"(names are relative to the folder given): extract them into separate --out "
                                 f"folders")
            if job.name not in seen:
                seen[job.name] = job.path.resolve()
                jobs.append(job)
    return jobs, missing


def shard_arg(text: str) -> tuple[int, int]:
    """``--shard K/N`` (1 <= K <= N) as ``(K, N)``, or a ValueError naming the problem."""
    try:
        k, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ValueError(f"--shard takes K/N, e.g. 3/8 (the third of eight shards), got {text!r}") from None
    if not 1 <= k <= n:
        raise ValueError(f"--shard {text}: K must be between 1 and N")
    return k, n


def shard_jobs(jobs: list[ImageJob], shard: tuple[int, int] | None) -> list[ImageJob]:
    """Shard ``K/N`` of ``jobs``: every N-th image by name from the K-th (all of them for None). The N shards
    are disjoint, cover every image and do not depend on the machine or on the order the inputs were listed."""
    if shard is None:
        return jobs
    k, n = shard
    ordered = sorted(jobs, key=lambda j: j.name)
    return ordered[k - 1::n]


def _weights_digest(module: torch.nn.Module) -> str:
    h = hashlib.sha256()
    for name, t in sorted(module.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def extraction_settings(feat) -> dict:
    """What the features of ``feat`` (a :class:`~kornia_sobelnet.feature.SobelNetDesNet`) depend on, as JSON
    values: recorded in every output and compared when a run resumes or shards are merged."""
    from . import __version__
    from .feature import resolve_precision

    conf = feat.detector.conf
    device = next(feat.parameters()).device
    detector = {k: (list(v) if isinstance(v, tuple) else v) for k, v in sorted(conf.items())}
    return {"version": __version__, "config": feat.config, **detector,
            "desnet_precision": resolve_precision(feat.conf["desnet_precision"], device),
            "weights_sha256": _weights_digest(feat)}


def npz_names(jobs: list[ImageJob]) -> dict[str, str]:
    """Image name -> its .npz path relative to the output folder: the name with ``.npz`` for its suffix; names
    that still collide (``a.jpg`` and ``a.png``) get ``_2``, ``_3``... in name order, on every shard alike."""
    out, taken = {}, set()
    for name in sorted(j.name for j in jobs):
        rel = Path(name).with_suffix(".npz")
        k = 2
        while rel.as_posix() in taken:
            rel = rel.with_name(f"{Path(name).stem}_{k}.npz")
            k += 1
        taken.add(rel.as_posix())
        out[name] = rel.as_posix()
    return out


def _write_atomic(path: Path, write: Callable) -> None:
    """``write(file)`` into a new file beside ``path`` (the umask's permissions), then rename it to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.part")
    try:
        with open(tmp, "xb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


class NpzFeatureWriter:
    """One ``.npz`` per image under ``out`` (:func:`npz_names`), each written through a temporary file and a
    rename, so a file that exists is complete; ``out/settings.json`` records the settings, which a resumed run
    must match. The same interface as :class:`~kornia_sobelnet.interop.H5FeatureWriter`.

    Example:
        >>> import tempfile, numpy as np
        >>> out = Path(tempfile.mkdtemp())
        >>> jobs = [ImageJob(Path("photos/a.jpg"), "a.jpg")]
        >>> with NpzFeatureWriter(out, {"max_keypoints": 2}, jobs) as w:
        ...     w.write("a.jpg", {"keypoints": np.zeros((2, 2)), "descriptors": np.ones((2, 4))})
        >>> sorted(p.name for p in out.iterdir()), sorted(NpzFeatureWriter(out, {"max_keypoints": 2}, jobs).done)
        (['a.npz', 'settings.json'], ['a.jpg'])
    """

    def __init__(self, out: str | Path, settings: dict, jobs: list[ImageJob], overwrite: bool = False) -> None:
        from .interop import settings_mismatch

        self.out = Path(out)
        self.settings = dict(settings)
        self.paths = npz_names(jobs)
        self.path = self.out / "settings.json"
        done = {n for n, rel in self.paths.items() if (self.out / rel).is_file()} if not overwrite else set()
        if done and self.path.is_file():
            why = settings_mismatch(json.loads(self.path.read_text()), self.settings)
            if why:
                raise ValueError(f"{self.out} holds features of other settings ({self.path}): {why}; pass "
                                 f"--overwrite to replace them or choose another --out")
        elif done:
            raise ValueError(f"{self.out} holds .npz files but no settings.json: pass --overwrite to replace them "
                             f"or choose another --out")
        _write_atomic(self.path, lambda f: f.write(json.dumps(self.settings, indent=1, sort_keys=True).encode()))
        self.done: set[str] = done
        self.partial: list[str] = []

    def write(self, name: str, features: dict) -> None:
        _write_atomic(self.out / self.paths[name], lambda f: np.savez(f, **features))
        self.done.add(name)

    def close(self) -> None:
        pass

    def __enter__(self) -> NpzFeatureWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _writer_process(conn, queue, path: str, settings: dict, overwrite: bool) -> None:  # pragma: no cover - child
    """The body of :class:`BackgroundH5Writer`'s process: open the file, say what it holds, write until told to
    stop (or until the parent is gone), close."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops it, after handing over what it has
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    from .interop import H5FeatureWriter

    parent = os.getppid()
    try:
        w = H5FeatureWriter(path, settings, overwrite=overwrite)
    except Exception as e:  # noqa: BLE001 - told to the parent, which raises it
        conn.send(("error", type(e).__name__, str(e)))
        return
    conn.send(("ok", sorted(w.done), w.partial))
    try:
        while True:
            try:
                item = queue.get(timeout=1.0)
            except Exception:  # noqa: BLE001 - queue.Empty: is the parent still there?
                if os.getppid() != parent:
                    break
                continue
            if item is None:
                break
            if item == "flush":
                w.flush()
                conn.send(("flushed",))
                continue
            try:
                w.write(*item)
            except Exception as e:  # noqa: BLE001
                conn.send(("error", type(e).__name__, f"writing {item[0]} to {path}: {e}"))
                break
    finally:
        w.close()
        conn.send(("closed",))


class BackgroundH5Writer:
    """:class:`~kornia_sobelnet.interop.H5FeatureWriter` in a forked child process, fed through a queue.

    Why a process: HDF5's small long-lived allocations, made between the network's large short-lived buffers in
    one C heap, fragment it -- resident memory grew by about 0.7 MB per image (1.2 GB over 1 952 photos) although
    the live data stayed flat. In a process of its own the writer's heap and the network's stay flat
    (``docs/collections.md``). It ignores SIGINT / SIGTERM: the parent, stopped, hands over what it has and
    waits for the file to be closed; it also closes the file if the parent dies. Where ``fork`` is not available
    (macOS, Windows), :func:`open_feature_writer` writes in the calling process instead.
    """

    def __init__(self, path: str | Path, settings: dict, overwrite: bool = False) -> None:
        import multiprocessing as mp

        from .errors import require_extra

        require_extra("h5py", "sfm", "HDF5 feature files")
        self.path, self.settings = Path(path), dict(settings)
        ctx = mp.get_context("fork")
        self._queue = ctx.Queue(maxsize=8)
        self._conn, child = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_writer_process, args=(child, self._queue, str(path), self.settings,
                                                                overwrite), daemon=True, name="kornia-sobelnet-h5")
        self._proc.start()
        child.close()
        msg = self._recv(timeout=60)
        if msg[0] == "error":
            self._proc.join(5)
            raise (ValueError if msg[1] == "ValueError" else OSError)(msg[2])
        self.done: set[str] = set(msg[1])
        self.partial: list[str] = list(msg[2])
        self._closed = False

    def _recv(self, timeout: float | None = None):
        if not self._conn.poll(timeout):
            raise RuntimeError(f"the HDF5 writer process for {self.path} did not answer")
        return self._conn.recv()

    def _check(self) -> None:
        if self._conn.poll():
            msg = self._conn.recv()
            if msg[0] == "error":
                self._closed = True
                raise OSError(msg[2])
        if not self._proc.is_alive():
            self._closed = True
            raise RuntimeError(f"the HDF5 writer process for {self.path} stopped (exit code {self._proc.exitcode})")

    def write(self, name: str, features: dict) -> None:
        self._check()
        self._queue.put((name, {k: np.ascontiguousarray(v) for k, v in features.items()}))
        self.done.add(name)

    def flush(self) -> None:
        """Wait until every image handed over so far is written and flushed to the file."""
        self._check()
        self._queue.put("flush")
        while True:
            msg = self._recv(timeout=300)
            if msg[0] == "error":
                self._closed = True
                raise OSError(msg[2])
            if msg[0] == "flushed":
                return

    def close(self) -> None:
        """Hand over the rest, wait until the file is closed (every image written so far is in it)."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        err = None
        while self._proc.is_alive() or self._conn.poll():
            if not self._conn.poll(1.0):
                continue
            msg = self._conn.recv()
            if msg[0] == "error":
                err = msg[2]
            if msg[0] == "closed":
                break
        self._proc.join(30)
        self._queue.close()
        if err:
            raise OSError(err)

    def __enter__(self) -> BackgroundH5Writer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_feature_writer(path: str | Path, settings: dict, overwrite: bool = False, background: bool | None = None):
    """The features-file writer for a collection: :class:`BackgroundH5Writer` where ``fork`` exists (Linux) and
    ``background`` is not False, else :class:`~kornia_sobelnet.interop.H5FeatureWriter` in this process."""
    import multiprocessing as mp

    from .interop import H5FeatureWriter

    if background is None:
        background = "fork" in mp.get_all_start_methods()
    return BackgroundH5Writer(path, settings, overwrite) if background else H5FeatureWriter(path, settings, overwrite)


def decoded(jobs: list[ImageJob], workers: int = 1, read: Callable[[Path], np.ndarray] = read_image_u8
            ) -> Iterator[tuple[ImageJob, np.ndarray | Exception]]:
    """``(job, image)`` in the order of ``jobs``, each image read by ``read`` -- in ``workers`` threads, up to
    ``2 * workers`` images ahead of the consumer (0: in the calling thread, one after the other). A file that
    cannot be read gives its exception in place of the image."""

    def load(job: ImageJob):
        try:
            return read(job.path)
        except (ValueError, TypeError, OSError) as e:
            return e

    if workers <= 0:
        for job in jobs:
            yield job, load(job)
        return
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="kornia-sobelnet-decode")
    try:
        todo, pending = iter(jobs), deque()
        for job in todo:
            pending.append((job, pool.submit(load, job)))
            if len(pending) >= 2 * workers:
                break
        while pending:
            job, fut = pending.popleft()
            nxt = next(todo, None)
            if nxt is not None:
                pending.append((nxt, pool.submit(load, nxt)))
            yield job, fut.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


@dataclass
class ExtractionReport:
    """What :func:`extract_collection` did: images written, skipped (complete already), failed (path, why)."""

    written: list[str] = field(default_factory=list)
    skipped: int = 0
    failures: list[tuple[str, str]] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def images_per_second(self) -> float:
        return len(self.written) / self.seconds if self.seconds > 0 else 0.0


def extract_collection(feat, jobs: list[ImageJob], writer, workers: int = 1, progress: bool = True,
                       fail_fast: bool = False, on_image: Callable[[int], None] | None = None,
                       report: ExtractionReport | None = None) -> ExtractionReport:
    """Extract every image of ``jobs`` not yet complete in ``writer`` and write it there, one at a time.

    Args:
        feat: a :class:`~kornia_sobelnet.feature.SobelNetDesNet` (anything with ``extract(image) -> dict``).
        jobs: from :func:`find_images` (and :func:`shard_jobs`).
        writer: :class:`~kornia_sobelnet.interop.H5FeatureWriter` or :class:`NpzFeatureWriter`.
        workers: decoding threads beside the network (:func:`decoded`); 0 decodes in this thread.
        progress: a tqdm bar with images/s.
        fail_fast: raise at the first unreadable image (default: record it in the report and go on).
        on_image: called with the number of images written so far after each one (memory tests, logging).
        report: filled as the run goes (what a caller still has after an interruption).
    """
    from tqdm import tqdm

    report = report if report is not None else ExtractionReport()
    todo = [j for j in jobs if j.name not in writer.done]
    report.skipped = len(jobs) - len(todo)
    t0 = time.perf_counter()
    try:
        with tqdm(total=len(todo), desc="extract", unit="img", disable=not progress or len(todo) < 2) as bar:
            for job, image in decoded(todo, workers):
                try:
                    if isinstance(image, Exception):
                        raise image
                    f = feat.extract(image)
                except (ValueError, TypeError, OSError) as e:
                    if fail_fast:
                        raise
                    report.failures.append((str(job.path), str(e)))
                    bar.update()
                    continue
                writer.write(job.name, {k: f[k].cpu().numpy() for k in FEATURE_KEYS if k in f})
                report.written.append(job.name)
                bar.update()
                if on_image is not None:
                    on_image(len(report.written))
    finally:
        report.seconds = time.perf_counter() - t0
    return report
