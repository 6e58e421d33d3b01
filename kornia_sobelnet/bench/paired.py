r"""Paired differences between two runs of ``bench homography`` on the same pairs, with bootstrap intervals.

Two snapshots of a network, or two settings, are measured on the same validation pairs; a difference of half a
point in a mean over 200 pairs may be noise or not. Pairing removes what the pairs share (a hard pair is hard for
both), and resampling the pairs (the percentile bootstrap, pairs drawn with replacement) gives the interval the
mean difference would move in over another draw of pairs like these. An interval that excludes 0 is a difference
the validation set can see; one that contains it is not evidence either way. The interval is over the pairs only:
two snapshots of one training run also differ by the run's own noise, which it does not hold (a difference that
flips sign between neighbouring snapshots is that noise, whatever its interval).

The metrics are each pair's MMA@1, MMA@3 and H@3 (corner error at most 3 px: 0 or 100 per pair) in percent, and
their mean (the snapshot rule's number).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["METRICS", "paired_differences", "read_pairs"]

#: metric name -> its value in percent from one per-pair row of ``bench homography``'s JSON
METRICS = {
    "mma1": lambda r: 100.0 * r["mma"][0],
    "mma3": lambda r: 100.0 * r["mma"][2],
    "h3": lambda r: 100.0 * (r["h_error"] <= 3),
}


def read_pairs(path: str | Path, method: str) -> dict[tuple[str, str], dict]:
    """``(sequence, pair) -> row`` of ``method`` in a ``bench homography`` JSON (``--out``'s homography.json, which
    keeps the per-pair rows; the files under docs/results keep only the summary)."""
    data = json.loads(Path(path).read_text())
    if "pairs" not in data:
        raise ValueError(f"{path}: no per-pair rows (a bench homography --out JSON is needed, not an imported "
                         "summary)")
    rows = {(r["sequence"], r["pair"]): r for r in data["pairs"] if r["method"] == method}
    if not rows:
        found = sorted({r["method"] for r in data["pairs"]})
        raise ValueError(f"{path}: no rows of method {method!r}; it has {', '.join(found) or 'none'}")
    return rows


def paired_differences(base: dict, other: dict, rounds: int = 2000, seed: int = 0, level: float = 0.95
                       ) -> dict[str, dict[str, float]]:
    """``metric -> {"mean", "lo", "hi"}``: the mean over pairs of ``other - base`` (rows of :func:`read_pairs`) and
    its percentile-bootstrap interval at ``level``, for each of :data:`METRICS` and their mean (``"mean3"``).
    Both must hold the same pairs."""
    if set(base) != set(other):
        raise ValueError(f"the runs do not hold the same pairs: {len(set(base) - set(other))} only in the base, "
                         f"{len(set(other) - set(base))} only in the other")
    if rounds < 1 or not 0.0 < level < 1.0:
        raise ValueError(f"rounds must be >= 1 and level in (0, 1), got {rounds}, {level}")
    keys = sorted(base)
    diffs = {name: np.array([f(other[k]) - f(base[k]) for k in keys]) for name, f in METRICS.items()}
    diffs["mean3"] = sum(diffs[name] for name in METRICS) / len(METRICS)
    draws = np.random.default_rng(seed).integers(0, len(keys), (rounds, len(keys)))
    tail = 100.0 * (1.0 - level) / 2.0
    out = {}
    for name, d in diffs.items():
        means = d[draws].mean(axis=1)
        out[name] = {"mean": float(d.mean()), "lo": float(np.percentile(means, tail)),
                     "hi": float(np.percentile(means, 100.0 - tail))}
    return out
