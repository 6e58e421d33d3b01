r"""``bench collection ROOT``: ``kornia-sobelnet extract ROOT --format h5`` as a user runs it on a photo collection,
stopped with SIGTERM part-way and started again.

The command runs as a subprocess (the same as typed in a shell); every ``--interval`` seconds the benchmark reads
the progress bar's image count and the resident memory (``/proc``, Linux) of the extracting process and of its
writer process. After ``--stop-after`` seconds it sends SIGTERM, waits for the exit, checks the file (readable,
how many complete images, none cut short), then runs the same command again to the end and checks it once more.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["run_collection"]


def _rss(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _complete(path: Path) -> tuple[int, int]:
    import h5py

    from ..interop import feature_names_h5

    with h5py.File(path, "r") as f:
        done, partial = feature_names_h5(f)
    return len(done), len(partial)


def _run(cmd: list[str], stop_after: float | None, interval: float) -> dict:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    os.set_blocking(proc.stderr.fileno(), False)
    samples, buf, shown, stopped = [], b"", 0, False
    while proc.poll() is None:
        time.sleep(interval)
        try:
            chunk = proc.stderr.read() or b""
        except (BlockingIOError, TypeError):
            chunk = b""
        buf = (buf + chunk)[-4096:]
        counts = [int(m) for m in re.findall(rb"\| *(\d+)/\d+", buf)]
        shown = max(counts + [shown])
        kids = _children(proc.pid)
        samples.append({"t": round(time.perf_counter() - t0, 2), "images": shown, "rss_main": _rss(proc.pid),
                        "rss_writer": _rss(kids[0]) if kids else None})
        if stop_after is not None and not stopped and time.perf_counter() - t0 > stop_after:
            proc.send_signal(signal.SIGTERM)
            stopped = True
    out, err = proc.communicate()
    text = out.decode(errors="replace")
    m = re.search(r"wrote (\d+) images .*?\(([\d.]+) images/s\)", text)
    skip = re.search(r"skipping (\d+) of (\d+)", text)
    return {"returncode": proc.returncode, "seconds": round(time.perf_counter() - t0, 1),
            "written": int(m.group(1)) if m else 0, "images_per_second": float(m.group(2)) if m else None,
            "skipped": int(skip.group(1)) if skip else 0, "sigterm": stopped, "samples": samples,
            "stdout": text[-2000:], "stderr_tail": err.decode(errors="replace")[-500:]}


def _at(samples: list[dict], frac: float, total: int, key: str) -> float | None:
    """Resident MB of ``key`` at the first sample with at least ``frac`` of ``total`` images done."""
    for s in samples:
        if s["images"] >= frac * total and s[key]:
            return round(s[key] / 2**20, 1)
    return None


def run_collection(root: str | Path, out: str | Path, stop_after: float, interval: float = 0.5,
                   extra: list[str] | None = None) -> dict:
    """The two runs (stopped, resumed) and their summary (see the module docstring)."""
    out = Path(out)
    if (out / "features.h5").exists():
        (out / "features.h5").unlink()
    cmd = [sys.executable, "-m", "kornia_sobelnet.cli", "extract", str(root), "--out", str(out), "--format", "h5",
           *(extra or [])]
    first = _run(cmd, stop_after, interval)
    done_first, cut_first = _complete(out / "features.h5")
    second = _run(cmd, None, interval)
    done_second, cut_second = _complete(out / "features.h5")
    total = done_second
    summary = {}
    for name, run, done, cut in (("stopped", first, done_first, cut_first), ("resumed", second, done_second,
                                                                             cut_second)):
        n = max(run["written"], 1)
        summary[name] = {"returncode": run["returncode"], "written": run["written"], "skipped": run["skipped"],
                         "complete_after": done, "cut_short_after": cut, "images_per_second": run["images_per_second"],
                         "seconds": run["seconds"],
                         **{f"rss_main_{int(100 * f)}": _at(run["samples"], f, n, "rss_main") for f in (0.1, 0.5, 0.9)},
                         **{f"rss_writer_{int(100 * f)}": _at(run["samples"], f, n, "rss_writer")
                            for f in (0.1, 0.5, 0.9)},
                         "rss_main_max": round(max((s["rss_main"] or 0) for s in run["samples"]) / 2**20, 1)
                         if run["samples"] else None}
    return {"extract_command": " ".join(cmd[2:]), "total": total, "summary": {"extract": summary},
            "runs": {"stopped": first, "resumed": second}}
