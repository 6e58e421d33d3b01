r"""Paired differences between two runs of ``bench homography`` on the same pairs, with bootstrap intervals.

Two snapshots of a network, or two settings, are measured on the same validation pairs; a difference of half a
point in a mean over 200 pairs may be noise or not. Pairing removes what the pairs share (a hard pair is hard for
both), and resampling the pairs (the percentile bootstrap, pairs drawn with replacement) gives the interval the
mean difference would move in over another draw of pairs like these. An interval that excludes 0 is a difference
the validation set can see; one that contains it is not evidence either way. The interval is over the pairs only:
two snapshots of one training run also differ by the run's own noise, which it does not hold (a difference that
flips sign between neighbouring snapshots is that noise, whatever its interval).

The metrics of a homography run are each pair's MMA@1, MMA@3 and H@3 (corner error at most 3 px: 0 or 100 per
pair) in percent, and their mean (the snapshot rule's number). Those of a multi-view run (``bench multiview``) are
the pose AUC@5 / @10 / @20 of the pairs' pose errors, computed on each resampled set of pairs as on the whole
(:func:`~kornia_sobelnet.bench.multiview.pose_auc`, in percent), and the F-recall.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .multiview import pose_auc

__all__ = ["METRICS", "MULTIVIEW_METRICS", "paired_differences", "read_pairs"]

#: metric name -> its value in percent from one per-pair row of ``bench homography``'s JSON
METRICS = {
    "mma1": lambda r: 100.0 * r["mma"][0],
    "mma3": lambda r: 100.0 * r["mma"][2],
    "h3": lambda r: 100.0 * (r["h_error"] <= 3),
}


def _pose_auc_at(t: float):
    """The pose AUC@``t`` (percent) of a list of ``bench multiview`` rows."""
    return lambda rows: 100.0 * pose_auc([r["pose_error"] for r in rows], (t,))[0]


#: metric name -> its value in percent over a list of per-pair rows of ``bench multiview``'s JSON
MULTIVIEW_METRICS = {"auc5": _pose_auc_at(5.0), "auc10": _pose_auc_at(10.0), "auc20": _pose_auc_at(20.0),
                     "f_recall": lambda rows: 100.0 * float(np.mean([r["nsgd"] < 0.05 for r in rows]))}


def read_pairs(path: str | Path, method: str) -> dict[tuple[str, str], dict]:
    """``(sequence or scene, pair) -> row`` of ``method`` in a ``bench homography`` or ``bench multiview`` JSON
    (``--out``'s homography.json / multiview.json, which keep the per-pair rows; the files under docs/results keep
    only the summary)."""
    data = json.loads(Path(path).read_text())
    if "pairs" not in data:
        raise ValueError(f"{path}: no per-pair rows (a bench homography --out JSON is needed, not an imported "
                         "summary)")
    rows = {(r.get("sequence", r.get("scene")), r["pair"]): r for r in data["pairs"] if r["method"] == method}
    if not rows:
        found = sorted({r["method"] for r in data["pairs"]})
        raise ValueError(f"{path}: no rows of method {method!r}; it has {', '.join(found) or 'none'}")
    return rows


def paired_differences(base: dict, other: dict, rounds: int = 2000, seed: int = 0, level: float = 0.95
                       ) -> dict[str, dict[str, float]]:
    """``metric -> {"mean", "lo", "hi"}``: ``other`` minus ``base`` (rows of :func:`read_pairs`) and the
    percentile-bootstrap interval at ``level`` over resampled pairs. Homography rows: the mean over pairs of each
    of :data:`METRICS` and of their mean (``"mean3"``); multi-view rows: each of :data:`MULTIVIEW_METRICS` of the
    pairs, minus the base's of the same pairs. Both must hold the same pairs."""
    if set(base) != set(other):
        raise ValueError(f"the runs do not hold the same pairs: {len(set(base) - set(other))} only in the base, "
                         f"{len(set(other) - set(base))} only in the other")
    if rounds < 1 or not 0.0 < level < 1.0:
        raise ValueError(f"rounds must be >= 1 and level in (0, 1), got {rounds}, {level}")
    keys = sorted(base)
    draws = np.random.default_rng(seed).integers(0, len(keys), (rounds, len(keys)))
    tail = 100.0 * (1.0 - level) / 2.0

    def interval(value: float, resampled: np.ndarray) -> dict[str, float]:
        return {"mean": float(value), "lo": float(np.percentile(resampled, tail)),
                "hi": float(np.percentile(resampled, 100.0 - tail))}

    if "pose_error" in base[keys[0]]:  # multi-view: a metric of the set of pairs, recomputed on each resample
        b, o = [base[k] for k in keys], [other[k] for k in keys]
        return {name: interval(f(o) - f(b), np.array([f([o[i] for i in d]) - f([b[i] for i in d]) for d in draws]))
                for name, f in MULTIVIEW_METRICS.items()}
    diffs = {name: np.array([f(other[k]) - f(base[k]) for k in keys]) for name, f in METRICS.items()}
    diffs["mean3"] = sum(diffs[name] for name in METRICS) / len(METRICS)
    return {name: interval(d.mean(), d[draws].mean(axis=1)) for name, d in diffs.items()}
