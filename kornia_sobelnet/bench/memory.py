r"""``kornia-sobelnet bench memory``: peak resident memory of one ``extract()`` on a large image.

Each measurement runs in a fresh Python process (``python -m kornia_sobelnet.bench.memory``), so the peak
(``VmHWM``, :func:`kornia_sobelnet.bench.speed.peak_rss_mb`) belongs to that call alone and not to whatever the benchmark process did before.
The child reports its resident set before the call (torch, the networks and the 8-bit image) and the peak.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from dataclasses import asdict, dataclass

__all__ = ["MemoryRow", "measure_in_child", "measure_here"]


@dataclass
class MemoryRow:
    size: str  # WxH
    config: str
    tile_pixels: str  # "default" or the SobelNet / DesNet override used
    keypoints: int
    seconds: float
    before_mb: float  # resident set before extract(): interpreter, torch, networks, the 8-bit image
    peak_mb: float  # the process's peak resident set (includes before_mb)
    image_mb: float  # the 8-bit input itself


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def measure_here(width: int, height: int, config: str, num_features: int, threads: int,
                 whole: bool = False) -> MemoryRow:
    """Build the packaged feature, run ``extract`` once on a textured ``height x width`` 8-bit grey image in this
    process and return the memory figures. ``whole``: the whole-image paths (no strips), for comparison."""
    import numpy as np
    import torch

    from ..feature import SobelNetDesNet
    from .speed import peak_rss_mb

    torch.set_num_threads(threads)
    # as the command line builds it (realtime: glibc's malloc warmed), without the thread policy's trials
    feat = SobelNetDesNet(config=config, num_features=num_features, realtime=True, threads=None).eval()
    if whole:  # every map of the image at once (the paths used before the strips)
        from .. import detector

        feat.sobelnet.conf["tile_pixels"] = feat.sobelnet.conf["stream_pixels"] = 0
        feat.desnet.conf["tile_pixels"] = 1 << 62
        detector.DETECT_STRIP_PIXELS = 1 << 62
    rng = np.random.default_rng(0)  # smooth blobs + fine noise: keypoints everywhere, like a photo
    small = rng.integers(0, 256, size=(height // 16 + 1, width // 16 + 1), dtype=np.uint8)
    image = np.kron(small, np.ones((16, 16), dtype=np.uint8))[:height, :width]
    image = np.ascontiguousarray(image) // 2 + rng.integers(0, 128, size=(height, width), dtype=np.uint8)
    before = _rss_mb()
    t0 = time.perf_counter()
    out = feat.extract(image)
    seconds = time.perf_counter() - t0
    return MemoryRow(f"{width}x{height}", config, "whole" if whole else "default", int(out["keypoints"].shape[0]),
                     round(seconds, 2), round(before, 1), round(peak_rss_mb(), 1), round(image.nbytes / 2**20, 1))


def measure_in_child(width: int, height: int, config: str, num_features: int, threads: int,
                     whole: bool = False) -> MemoryRow:
    """:func:`measure_here` in a fresh interpreter (its peak is that call's alone)."""
    cmd = [sys.executable, "-m", "kornia_sobelnet.bench.memory", str(width), str(height), config, str(num_features),
           str(threads)] + (["--whole"] if whole else [])
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        tail = (res.stderr or res.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise RuntimeError(f"memory measurement of {width}x{height} failed (exit {res.returncode}): {tail[0]}")
    return MemoryRow(**json.loads(res.stdout.strip().splitlines()[-1]))


def _main() -> None:
    p = argparse.ArgumentParser(description="one memory measurement (used by `kornia-sobelnet bench memory`)")
    p.add_argument("width", type=int)
    p.add_argument("height", type=int)
    p.add_argument("config")
    p.add_argument("num_features", type=int)
    p.add_argument("threads", type=int)
    p.add_argument("--whole", action="store_true")
    a = p.parse_args()
    print(json.dumps(asdict(measure_here(a.width, a.height, a.config, a.num_features, a.threads, a.whole))))


if __name__ == "__main__":
    _main()
