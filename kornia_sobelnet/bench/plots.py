r"""Plots of the benchmark results (matplotlib, optional: without it, no plot is written and nothing fails)."""

from __future__ import annotations

from pathlib import Path

from .homography import SPLITS

__all__ = ["plot_mma", "plot_speed_accuracy", "plot_training_log", "plot_sfm_models"]


def _plt():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


def plot_mma(summary: dict, path: Path) -> list[Path]:
    """MMA vs threshold curves per method and split (as in the D2-Net / ASLFeat papers)."""
    plt = _plt()
    if plt is None:
        return []
    splits = [s for s in (*SPLITS, "other", "all") if any(s in v for v in summary.values())]
    fig, axes = plt.subplots(1, len(splits), figsize=(4.2 * len(splits), 3.6), squeeze=False)
    names = {**SPLITS, "other": "other", "all": "all"}
    for ax, split in zip(axes[0], splits):
        for method, by in summary.items():
            if split in by:
                curve = by[split]["mma_curve"]
                ax.plot(range(1, len(curve) + 1), curve, marker="o", ms=3, label=method,
                        lw=2.5 if method == "sobelnet" else 1.3)
        ax.set_title(f"{names[split]} ({next(iter(summary.values())).get(split, {}).get('pairs', '?')} pairs)")
        ax.set_xlabel("threshold [px]")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("MMA [%]")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def plot_speed_accuracy(summary: dict, path: Path) -> list[Path]:
    """Extraction time per image vs MMA@3 over all pairs: up and to the left is better."""
    plt = _plt()
    if plt is None:
        return []
    fig, ax = plt.subplots(figsize=(5, 4))
    for method, by in summary.items():
        s = by.get("all")
        if s:
            ax.scatter(s["time_ms"], s["mma3"], s=60)
            ax.annotate(method, (s["time_ms"], s["mma3"]), textcoords="offset points", xytext=(5, 4), fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("extraction time per image [ms]")
    ax.set_ylabel("MMA@3 [%] (all pairs)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def plot_training_log(csv_paths: list[str | Path], keys: list[str], path: str | Path) -> list[Path]:
    """Curves of logged metrics (Lightning CSVLogger ``metrics.csv`` files, e.g. one per resumed version)."""
    import csv

    plt = _plt()
    if plt is None:
        return []
    rows = []
    for csv_path in csv_paths:
        with open(csv_path, newline="") as f:
            rows += list(csv.DictReader(f))
    fig, axes = plt.subplots(1, len(keys), figsize=(4.5 * len(keys), 3.4), squeeze=False)
    for ax, key in zip(axes[0], keys):
        pts = sorted((int(r["step"]) + 1, float(r[key])) for r in rows if r.get(key) not in (None, ""))
        if pts:
            xs, ys = zip(*pts)
            ax.plot(xs, ys, marker="o" if len(pts) < 50 else None, ms=3)
        ax.set_xlabel("step")
        ax.set_title(key)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def plot_sfm_models(results: list, path: Path) -> Path | None:
    """Top views (x-z of the ground-truth frame where known) of each sparse model: points, estimated camera
    centres (aligned to the ground truth) and the true centres; one row per (scene, budget), one column per
    method."""
    plt = _plt()
    if plt is None or not results:
        return None
    import numpy as np

    from .sfm import align_to_truth

    scenes = list(dict.fromkeys((r.scene, r.budget) for r in results))
    methods = list(dict.fromkeys(r.method for r in results))
    fig, axes = plt.subplots(len(scenes), len(methods), figsize=(3.2 * len(methods), 3.0 * len(scenes)),
                             squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for r in results:
        ax = axes[scenes.index((r.scene, r.budget))][methods.index(r.method)]
        ax.set_axis_on()
        budget = "" if r.budget is None else f"budget {r.budget}, "
        ax.set_title(f"{r.scene}: {r.method}\n({budget}{r.keypoints} kp / img): {r.registered}/{r.num_images} img, "
                     f"{r.points} pts", fontsize=7)
        m = r.model
        if not m or not len(m["points"]):
            ax.text(0.5, 0.5, "no model", ha="center", va="center", transform=ax.transAxes)
            continue
        pts, cen, true = m["points"], m["centres"], m["true_centres"]
        sim = align_to_truth(m["poses"], m["true_poses"])
        if sim is not None:  # in the ground-truth frame
            s, rot, t = sim
            pts = (s * (rot @ pts.T)).T + t
            cen = {n: s * rot @ c + t for n, c in cen.items()}
        c = np.stack(list(cen.values()))
        lo, hi = np.percentile(pts, 2, axis=0), np.percentile(pts, 98, axis=0)
        keep = np.all((pts >= lo) & (pts <= hi), axis=1)
        ax.scatter(pts[keep, 0], pts[keep, 2], s=0.3, c="0.35", alpha=0.5, rasterized=True)
        ax.scatter(c[:, 0], c[:, 2], s=14, c="tab:red", marker="^", label="cameras")
        if true and sim is not None:
            tc = np.stack(list(true.values()))
            ax.scatter(tc[:, 0], tc[:, 2], s=22, facecolors="none", edgecolors="tab:blue", label="ground truth")
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=6)
    axes[0][0].legend(fontsize=6, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
