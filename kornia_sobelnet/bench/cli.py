r"""``kornia-sobelnet bench homography|multiview|speed|memory|make-val``: Markdown on stdout, JSON + plots in ``--out``."""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import torch

from .. import __version__
from ..errors import require_extra
from ..factory import image_scales_arg, image_scales_text, upright_arg
from ..feature import CONFIG_SCORE_RATIO, default_image_scales
from .extractors import DEFAULT_METHODS, METHODS, PeerUnavailable, build_extractor, method_image_scales

__all__ = ["add_bench_parser", "markdown_table"]


def markdown_table(header: list[str], rows: list[list]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.2f}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def _methods(arg: str) -> list[str]:
    names = [m.strip() for m in arg.split(",") if m.strip()]
    unknown = [m for m in names if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; known: {', '.join(METHODS)}")
    return names


def _build(names: list[str], args) -> tuple[list, dict[str, str]]:
    extractors, skipped = [], {}
    for n in names:
        try:
            extractors.append(build_extractor(n, args.max_keypoints, nms_size=args.nms_size, weights=args.weights,
                                              precision=getattr(args, "precision", "fp32"),
                                              image_scales=getattr(args, "image_scales", None),
                                              score_ratio=getattr(args, "score_ratio", None),
                                              upright=getattr(args, "upright", True)))
        except PeerUnavailable as e:
            skipped[n] = str(e)
    if not extractors:
        raise ValueError("no method could be built: " + "; ".join(f"{k}: {v}" for k, v in skipped.items()))
    return extractors, skipped


def _report_skipped(skipped: dict[str, str]) -> str:
    return "\n".join(f"skipped {k}: {v}" for k, v in skipped.items())


def run_meta(args, methods=()) -> dict:
    """What a result file needs to be read without its log: the command, when, the package and torch versions,
    threads, the CPU's native bf16 and the vector instructions torch's CPU kernels use (``cpu_capability``:
    ``AVX2``, ``AVX512``, ...; speed ratios to peers move with it), and, for our methods, the DesNet precision
    that ran (``auto`` resolved), the ``image_scales`` each extracted at (``"0.75,0.5"``), the ``describe_scale``
    of those that set one and the detector's ``score_ratio`` of each."""
    from ..feature import native_cpu_bf16, resolve_precision
    from .extractors import SOBELNET_METHODS, method_describe_scale, method_score_ratio

    amp = getattr(args, "precision", "fp32")
    cpu = torch.device("cpu")
    precision = {m: amp if amp != "fp32" else resolve_precision(SOBELNET_METHODS.get(m, (None, "fp32"))[1], cpu)
                 for m in methods if m.startswith("sobelnet")}
    if "sobelnet-bf16-vs-fp32" in precision and amp == "fp32":  # a pair's first image in bf16, its second in fp32
        precision["sobelnet-bf16-vs-fp32"] = "bf16 / fp32"
    scales = {m: image_scales_text(method_image_scales(m, getattr(args, "image_scales", None),
                                                       getattr(args, "upright", True)))
              for m in methods if m.startswith("sobelnet")}
    described = {m: method_describe_scale(m) for m in methods  # recorded only where a method of ours sets it
                 if m.startswith("sobelnet") and method_describe_scale(m) != 1.0}
    return {"command": getattr(args, "command", None), "date": time.strftime("%Y-%m-%d"),
            "torch": torch.__version__, "threads": getattr(args, "threads", torch.get_num_threads()),
            "cpu": platform.processor() or platform.machine(), "cpu_native_bf16": native_cpu_bf16(),
            "cpu_capability": cpu_capability(),
            "desnet_precision": precision, "image_scales": scales, "version": __version__,
            **({"describe_scale": described} if described else {}),
            "score_ratio": {m: method_score_ratio(m, getattr(args, "score_ratio", None))
                            for m in methods if m.startswith("sobelnet")}}


def _finish(args, name: str, payload: dict, skipped: dict[str, str]) -> Path:
    """Print the skipped peers and write ``<out>/<name>.json`` (meta, summary, per-pair numbers, skipped)."""
    if skipped:
        print(_report_skipped(skipped))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.json"
    path.write_text(json.dumps({"meta": run_meta(args, _methods(getattr(args, "methods", ""))), **payload,
                                "skipped": skipped}, indent=1))
    return path


def cpu_capability() -> str:
    """The vector instruction set torch's CPU kernels dispatch to here (``AVX2``, ``AVX512``, ``DEFAULT`` ...)."""
    return str(torch.backends.cpu.get_cpu_capability())


def _header(args, what: str) -> str:
    return (f"# bench {what} | {time.strftime('%Y-%m-%d %H:%M')} | torch {torch.__version__}, "
            f"{torch.get_num_threads()} threads, {platform.processor() or platform.machine()} ({cpu_capability()})")


def cmd_homography(args) -> None:
    require_extra("cv2", "bench", "bench homography (RANSAC, SIFT, ORB)")
    from .homography import evaluate_homography, read_sequences, summarize, to_json
    from .plots import plot_mma, plot_speed_accuracy

    torch.set_num_threads(args.threads)
    pairs = read_sequences(args.root)
    extractors, skipped = _build(_methods(args.methods), args)
    results = evaluate_homography(extractors, pairs, progress=not args.no_progress, equal_count=args.equal_count,
                                  matcher=args.matcher)
    summary = summarize(results)
    print(_header(args, "homography"))
    print(f"{len(pairs)} pairs from {args.root}; max {args.max_keypoints} keypoints, NMS {args.nms_size} (SobelNet), "
          + ("mutual-NN" if args.matcher == "mnn" else "scale-consistent mutual-NN")
          + f" matching, RANSAC 3 px; SobelNet precision {args.precision}"
          + (f"; rows '@{args.equal_count}-count': each image capped at the keypoints {args.equal_count} returns there"
             if args.equal_count else ""))
    rows = []
    for m, by_split in summary.items():
        for split, s in by_split.items():
            rows.append([m, split, s["pairs"], s["rep"], s["loc1"], s.get("ori15", "-"), s["ms"], s["mma1"], s["mma3"],
                         s["mma5"], s["h1"], s["h3"], s["h5"], s["kpts"], s["time_ms"]])
    print(markdown_table(["method", "split", "pairs", "%Rep@3", "%Loc@1", "%Ori@15", "%M.S@5", "%MMA@1", "%MMA@3",
                          "%MMA@5", "H@1", "H@3", "H@5", "kpts", "ms/img"], rows))
    written = [_finish(args, "homography", {"summary": summary, "pairs": to_json(results)}, skipped)]
    out = Path(args.out)
    written += plot_mma(summary, out / "homography_mma.png")
    written += plot_speed_accuracy(summary, out / "homography_speed_accuracy.png")
    print("wrote " + ", ".join(str(p) for p in written))


def cmd_multiview(args) -> None:
    require_extra("cv2", "bench", "bench multiview (essential / fundamental matrix RANSAC)")
    from .multiview import evaluate_multiview, summarize_multiview, to_json

    torch.set_num_threads(args.threads)
    root = Path(args.root)
    scenes = [root] if (root / "cameras.json").is_file() else sorted(p for p in root.iterdir()
                                                                      if (p / "cameras.json").is_file())
    if not scenes:
        raise FileNotFoundError(f"no cameras.json under {root}")
    extractors, skipped = _build(_methods(args.methods), args)
    results = evaluate_multiview(extractors, scenes, args.max_angle, progress=not args.no_progress)
    summary = summarize_multiview(results)
    print(_header(args, "multiview"))
    print(f"scenes: {', '.join(s.name for s in scenes)}; pairs with relative rotation <= {args.max_angle} deg; "
          f"max {args.max_keypoints} keypoints, NMS {args.nms_size} (SobelNet), MNN + ratio 0.9")
    rows = []
    for m, by_scene in summary.items():
        for scene, s in by_scene.items():
            rows.append([m, scene, s["pairs"], s["auc5"], s["auc10"], s["auc20"], s["f_recall"],
                         f"{s['inlier']:.2f} ({s['inlier_m']:.2f})", f"{s['corrs']:.0f} ({s['corrs_m']:.0f})",
                         s["kpts"]])
    print(markdown_table(["method", "scene", "pairs", "AUC@5", "AUC@10", "AUC@20", "%F-recall", "%Inlier(-m)",
                          "#Corrs(-m)", "kpts"], rows))
    print(f"wrote {_finish(args, 'multiview', {'summary': summary, 'pairs': to_json(results)}, skipped)}")


def speed_table(rows) -> tuple[list[str], list[list]]:
    """One row per (method, size): the whole extraction (median, p90, x SIFT) and, for ours, the networks alone."""
    header = ["method", "size", "extract ms", "p90 ms", "x SIFT", "SobelNet ms", "DesNet ms", "networks ms",
              "GMACs", "peak RSS MB"]
    out = []
    for method, size in dict.fromkeys((r.method, r.size) for r in rows):
        by = {r.part: r for r in rows if r.method == method and r.size == size}
        e = by["extract"]
        net = [by[k].ms_per_image for k in ("SobelNet", "DesNet") if k in by]
        out.append([method, size, e.ms_per_image, e.p90_ms, "-" if e.ratio_to_sift is None else e.ratio_to_sift,
                    *(f"{by[k].ms_per_image:.2f}" if k in by else "-" for k in ("SobelNet", "DesNet")),
                    f"{sum(net):.2f}" if net else "-", "-" if e.gmacs is None else e.gmacs,
                    "-" if e.peak_mb is None else e.peak_mb])
    return header, out


def cmd_speed(args) -> None:
    from dataclasses import asdict

    from ..feature import DEFAULT_CONFIG, resolve_precision
    from ..perf import tune_malloc, warm_malloc
    from .speed import run_speed

    sizes = [tuple(int(v) for v in s.lower().split("x"))[::-1] for s in args.sizes.split(",")]
    # SobelNetDesNet(realtime=True) (our methods here, as on the command line) warms glibc's malloc when it is
    # built; warm it before any method so that the peers measured before it run in the same process state
    tuned = tune_malloc() if args.tune_malloc else False
    warmed = False if tuned else warm_malloc()
    skipped: dict[str, str] = {}
    rows = run_speed(_methods(args.methods), sizes, args.max_keypoints, args.threads, args.warmup, args.repeats,
                     args.batch, args.device, args.precision, args.weights, args.nms_size, skipped, args.schedule,
                     args.load, args.image_scales, args.upright)
    auto = resolve_precision("auto", torch.device(args.device))
    print(_header(args, "speed") + f" | device {args.device}, {args.precision}, batch {args.batch}, "
          f"{args.schedule} schedule ({args.repeats} rounds), {args.load} busy background process(es), "
          f"'sobelnet' = {DEFAULT_CONFIG}, DesNet auto = {auto} here, malloc "
          + ("tuned (kornia_sobelnet.perf.tune_malloc)" if tuned else
             "glibc default, warmed (kornia_sobelnet.perf.warm_malloc)" if warmed else "glibc default"))
    print(f"input: the same 8-bit RGB image (HxWx3 uint8, as read from disk) for every method, through its public "
          f"extraction path, conversions inside the timer; {args.max_keypoints} keypoints, NMS {args.nms_size} "
          f"(ours); network-only columns: SobelNet / DesNet alone on a prepared grey tensor, batch {args.batch}")
    print(markdown_table(*speed_table(rows)))
    for method in dict.fromkeys(r.method for r in rows):
        ext = {r.size: r.ms_per_image for r in rows if r.method == method and r.part == "extract"}
        if len(ext) >= 2:
            (s0, t0), (s1, t1) = list(ext.items())[0], list(ext.items())[-1]
            print(f"scaling: {method} extract {s1} / {s0} = {t1 / t0:.2f}x")
    print(f"wrote {_finish(args, 'speed', {'rows': [asdict(r) for r in rows]}, skipped)}")


def cmd_throughput(args) -> None:
    from dataclasses import asdict

    from tqdm import tqdm

    from .throughput import make_photo_folder, run_throughput, throughput_table

    require_extra("h5py", "sfm", "bench throughput (features.h5)")
    torch.set_num_threads(args.threads)
    try:
        import cv2

        cv2.setNumThreads(args.threads)
    except ImportError:
        pass
    w, h = (int(v) for v in args.size.lower().split("x"))
    if args.folder:
        folder = Path(args.folder)
    else:
        folder = Path(args.out) / f"throughput_photos_{w}x{h}_{args.count}"
        make_photo_folder(args.photos, folder, args.count, (w, h))
    workers = [int(v) for v in args.workers.split(",") if v.strip()]
    extractors, skipped = _build(_methods(args.methods), args)
    if args.ray:
        require_extra("ray", "distributed", "bench throughput --ray")
    with tqdm(total=args.rounds * (len(extractors) * (1 + len(workers)) + bool(args.ray)), desc="throughput",
              unit="run",
              disable=args.no_progress) as bar:
        def step(msg):
            bar.set_postfix_str(msg[-40:])
            bar.update()

        rows = run_throughput(extractors, folder, workers, rounds=args.rounds, progress=step,
                              ray_workers=args.ray, args=args)
    print(_header(args, "throughput"))
    print(f"{rows[0].images} photos of {folder} (JPEG, {w}x{h} unless --folder); decode + extract + write "
          f"features.h5, {args.max_keypoints} keypoints, NMS {args.nms_size} (ours); median of {args.rounds} "
          f"alternating rounds")
    print(markdown_table(*throughput_table(rows)))
    print(f"wrote {_finish(args, 'throughput', {'folder': str(folder), 'rows': [asdict(r) for r in rows]}, skipped)}")


def cmd_collection(args) -> None:
    from .collection import run_collection

    require_extra("h5py", "sfm", "bench collection (features.h5)")
    if not Path("/proc/self/statm").exists():
        raise ValueError("bench collection reads resident memory from /proc: Linux only")
    res = run_collection(args.root, Path(args.out) / "collection_features", args.stop_after, args.interval,
                         ["--max-keypoints", str(args.max_keypoints), "--nms-size", str(args.nms_size)])
    print(_header(args, "collection"))
    print(f"`{res['extract_command']}` over {res['total']} photos, SIGTERM after {args.stop_after:g} s, then the "
          f"same command again; resident MB of the extracting process (main) and its writer process at 10 / 50 / "
          f"90 % of each run's images")
    header = ["run", "exit", "written", "skipped", "complete after", "cut short", "images/s", "main MB 10/50/90 %",
              "main max MB", "writer MB 10/50/90 %"]
    rows = []
    for name, s in res["summary"]["extract"].items():
        rows.append([name, s["returncode"], s["written"], s["skipped"], s["complete_after"], s["cut_short_after"],
                     s["images_per_second"], " / ".join(str(s[f"rss_main_{p}"]) for p in (10, 50, 90)),
                     s["rss_main_max"], " / ".join(str(s[f"rss_writer_{p}"]) for p in (10, 50, 90))])
    print(markdown_table(header, rows))
    print(f"wrote {_finish(args, 'collection', res, {})}")


def cmd_sfm(args) -> None:
    require_extra("pycolmap", "sfm", "bench sfm (COLMAP verification and mapping)")
    require_extra("cv2", "bench", "bench sfm (SIFT, ORB)")
    from tqdm import tqdm

    from .plots import plot_sfm_models
    from .sfm import read_sfm_scene, reconstruct, summarize_sfm, to_json

    torch.set_num_threads(args.threads)
    root = Path(args.root)
    scenes = [root] if (root / "images").is_dir() or (root / "cameras.json").is_file() else sorted(
        p for p in root.iterdir() if p.is_dir())
    if not scenes:
        raise FileNotFoundError(f"{root} holds no scene folder (images/ [+ cameras.json])")
    scene_images = {s.name: read_sfm_scene(s) for s in scenes}
    if not args.verbose:
        import pycolmap

        pycolmap.logging.minloglevel = 2  # COLMAP's per-image log lines; errors still print
    out = Path(args.out)
    results, skipped = [], {}
    for n_kp in [int(v) for v in str(args.max_keypoints).split(",")]:
        args_n = argparse.Namespace(**{**vars(args), "max_keypoints": n_kp})
        extractors, sk = _build(_methods(args.methods), args_n)
        skipped.update(sk)
        total = len(extractors) * sum(len(v) * (len(v) - 1) // 2 for v in scene_images.values())
        with tqdm(total=total, desc=f"sfm {n_kp} kp", unit="pair", disable=args.no_progress) as bar:
            for ex in extractors:
                u8: dict = {}
                for scene, images in scene_images.items():
                    bar.set_postfix_str(f"{ex.name} / {scene}")
                    results.append(reconstruct(ex, images, out / "sfm" / f"{n_kp}" / scene / ex.name, scene,
                                               args.threads, lambda: bar.update(1), u8, budget=n_kp))
    print(_header(args, "sfm"))
    print(f"{len(scenes)} scene(s) from {root}; max {args.max_keypoints} keypoints, NMS {args.nms_size} (SobelNet); "
          "exhaustive pairs, mutual NN + ratio 0.9; pycolmap verification + incremental mapping (largest model); "
          "one SIMPLE_RADIAL camera per scene, focal prior from cameras.json; errors after a similarity "
          "alignment of the camera centres to the ground truth")
    print(markdown_table(*summarize_sfm(results)))
    for r in results:
        if r.note:
            print(f"note: {r.method} / {r.scene} ({r.keypoints} kp): {r.note}")
    plot = plot_sfm_models(results, out / "sfm_models.png")
    print(f"wrote {_finish(args, 'sfm', {'results': to_json(results)}, skipped)} and {plot}")


def cmd_train_step(args) -> None:
    require_extra("hydra", "train", "bench train-step (the training stages' configs)")
    from .train_step import time_training_steps

    torch.set_num_threads(args.threads)
    rows = []
    for stage in args.stages.split(","):
        for arch in args.archs.split(","):
            r = time_training_steps(args.conf, stage, arch, args.steps, overrides=tuple(args.override))
            rows.append(r)
            if not args.no_progress:
                print(f"  {stage} {arch}: {r['total_s']:.3f} s/step", flush=True)
    print(_header(args, "train-step") + f" | batch {rows[0]['batch_size']}, crop {rows[0]['crop']}, median of "
          f"{args.steps} steps after 2, outside a Trainer")
    print(markdown_table(["stage", "arch", "data s", "step s", "total s/step"],
                         [[r["method"], r["mode"], r["data_s"], r["step_s"], r["total_s"]] for r in rows]))
    print(f"wrote {_finish(args, 'train_step', {'rows': rows}, {})}")


def cmd_memory(args) -> None:
    from dataclasses import asdict

    from tqdm import tqdm

    from .memory import measure_in_child

    rows = []
    sizes = [tuple(int(v) for v in s.lower().split("x")) for s in args.sizes.split(",")]
    jobs = [(w, h, c, whole) for (w, h) in sizes for c in args.configs.split(",") for whole in
            ((False, True) if args.whole else (False,))]
    for w, h, config, whole in tqdm(jobs, desc="memory", disable=args.no_progress):
        rows.append(measure_in_child(w, h, config, args.max_keypoints, args.threads, whole))
    print(_header(args, "memory") + f" | one extract() per fresh process, {args.threads} thread(s)")
    print(f"input: a textured 8-bit grey image; {args.max_keypoints} keypoints; before = the process before the call "
          "(torch, networks, the 8-bit image); peak = the process's peak resident set (VmHWM)")
    print(markdown_table(["size", "config", "paths", "keypoints", "s", "before MB", "peak MB", "peak - before MB",
                          "bytes / pixel"],
                         [[r.size, r.config, r.tile_pixels, r.keypoints, r.seconds, r.before_mb, r.peak_mb,
                           round(r.peak_mb - r.before_mb, 1),
                           round((r.peak_mb - r.before_mb) * 2**20 / _pixels(r.size), 1)] for r in rows]))
    print(f"wrote {_finish(args, 'memory', {'rows': [asdict(r) for r in rows]}, {})}")


def _pixels(size: str) -> int:
    w, h = (int(v) for v in size.split("x"))
    return w * h


def cmd_make_val(args) -> None:
    from .make_val import FAMILIES, make_validation_set

    m = make_validation_set(args.root, args.out, args.sequences, args.val_fraction, args.seed,
                            tuple(d for d in args.exclude_dirs.split(",") if d), args.longest,
                            overwrite=args.overwrite, progress=not args.no_progress,
                            families=tuple(f for f in args.families.split(",") if f))
    kinds = [s["name"][0] for s in m["sequences"]]
    counts = ", ".join(f"{kinds.count(FAMILIES[f])} {f}" for f in m["families"])
    print(f"wrote {len(kinds)} sequences ({counts}, {5 * len(kinds)} pairs) to {args.out} from {len(kinds)} of the "
          f"{m['held_out']} held-out photos of "
          f"{args.root} (val_fraction {args.val_fraction}; drawn with seed {args.seed}), the held-out list to "
          f"{args.out}/held_out.txt; run: kornia-sobelnet bench homography {args.out}")


def cmd_report(args) -> int:
    from .report import REPORT_FILES, import_result, update_files

    root = Path(args.root)
    missing = [f for f in REPORT_FILES if not (root / f).is_file()]
    if missing:
        raise FileNotFoundError(f"--root {root} is not the project's folder: {', '.join(missing)} missing")
    if args.import_json:
        if not args.name:
            raise ValueError("--import needs --name (the docs/results/NAME.json to write)")
        print(f"wrote {import_result(args.import_json, args.name, root)}; regenerate the tables with: "
              "kornia-sobelnet bench report")
        return 0
    changed = update_files(root, check=args.check)
    if args.check:
        if changed:
            print("out of date (run kornia-sobelnet bench report): " + ", ".join(changed))
            return 1
        print("every report block matches docs/results/*.json")
        return 0
    print("regenerated " + (", ".join(changed) if changed else "nothing (all blocks up to date)"))
    return 0


def cmd_paired(args) -> None:
    from .paired import paired_differences, read_pairs

    base = read_pairs(args.base, args.method)
    summary = {}
    for spec in args.others:
        name, _, path = spec.rpartition("=")
        name = name or Path(path).parent.name
        diff = paired_differences(base, read_pairs(path, args.method), args.rounds, args.seed)
        summary[name] = {"all": {**diff, "pairs": len(base)}}
    keys = list(diff)
    header = ["run", *(f"{k} diff [95 % interval]" for k in keys), "pairs"]
    rows = [[name, *(f"{s['all'][k]['mean']:+.2f} [{s['all'][k]['lo']:+.2f}, {s['all'][k]['hi']:+.2f}]"
                     for k in keys), s["all"]["pairs"]] for name, s in summary.items()]
    print(f"# bench paired | {args.method}, each run minus {args.base}, pairs resampled {args.rounds} times")
    print(markdown_table(header, rows))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {**run_meta(args), "base": args.base, "method": args.method, "rounds": args.rounds, "seed": args.seed}
    out.write_text(json.dumps({"meta": meta, "summary": summary}, indent=1) + "\n")  # the runs in their order
    print(f"wrote {out}")


def cmd_plot_log(args) -> None:
    require_extra("matplotlib", "bench", "plot-log")
    from .plots import plot_training_log

    written = plot_training_log(args.csv, args.keys.split(","), args.out)
    print("wrote " + ", ".join(map(str, written)) if written else "matplotlib is not installed: no plot written")


def add_bench_parser(sub) -> None:
    p = sub.add_parser("plot-log", help="plot metrics of a training run (runs/<stage>/<name>/logs/*/metrics.csv)")
    p.add_argument("csv", nargs="+", help="metrics.csv files (several: the versions of a resumed run)")
    p.add_argument("--keys", default="train/loss,val/rep", help="comma-separated logged keys")
    p.add_argument("--out", default="outputs/training_curve.png", help="picture (default: outputs/training_curve.png)")
    p.set_defaults(func=cmd_plot_log)

    bench = sub.add_parser("bench", help="the paper's benchmarks, peers side by side").add_subparsers(
        dest="bench", required=True)

    def common(p: argparse.ArgumentParser, max_kp, nms: int, kp_type=int, kp_help: str | None = None) -> None:
        p.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                       help=f"comma-separated, from: {', '.join(METHODS)}")
        p.add_argument("--max-keypoints", type=kp_type, default=max_kp, help=kp_help)
        p.add_argument("--nms-size", type=int, default=nms, help="SobelNet NMS window")
        p.add_argument("--score-ratio", type=float, default=None,
                       help="SobelNet's relative score threshold (default: each config's own, "
                            + ", ".join(f"{c} {r:g}" for c, r in CONFIG_SCORE_RATIO.items()) + ")")
        p.add_argument("--weights", default=None, help="SobelNet/DesNet weights folder (default: packaged)")
        p.add_argument("--image-scales", type=image_scales_arg, default=None, metavar="S[,S...]",
                       help="our methods detect and describe on the image resized by each scale (default: each "
                            "config's own, " + image_scales_text(default_image_scales())
                            + " for the default; sobelnet-ms, sobelnet-ms-budget, sobelnet-ms-coarse-desc and "
                            "sobelnet-one-scale keep their own)")
        p.add_argument("--upright", type=upright_arg, default=True, metavar="true|false",
                       help="false: our methods (sobelnet*) as their rotation variant (default: true; the "
                            "sobelnet-rot / sobelnet-paper-rot methods are that variant whatever this says)")
        p.add_argument("--threads", type=int, default=2)
        p.add_argument("--out", default="bench_out", help="folder for JSON and plots")
        p.add_argument("--no-progress", action="store_true")

    p = bench.add_parser("homography", help="HPatches-layout folder: Rep, M.S, MMA, homography accuracy")
    p.add_argument("root")
    common(p, 5000, 15)
    p.add_argument("--precision", default="fp32", choices=["fp32", "bf16"],
                   help="our methods' DesNet precision (sobelnet*; SobelNet always runs float32): bf16 is fast on "
                        "CPUs with AMX / AVX512-BF16")
    p.add_argument("--equal-count", default=None, metavar="METHOD",
                   help="also evaluate every other method with, on each image, only its best keypoints up to the "
                        "number METHOD (one of --methods, e.g. sift) returns there: rows METHOD@<ref>-count")
    p.add_argument("--matcher", default="mnn", choices=["mnn", "scale-mnn"],
                   help="mnn: mutual nearest neighbours (every table's protocol); scale-mnn: mutual nearest "
                        "neighbours among the pairs whose keypoint-scale ratio agrees with the pair's dominant one, "
                        "for the methods that give keypoint scales (ours, OpenCV SIFT / ORB, kornia SIFT)")
    p.set_defaults(func=cmd_homography)

    p = bench.add_parser("sfm", help="scenes of images (+ cameras.json): COLMAP sparse reconstruction (Table III)")
    p.add_argument("root", help="a scene folder or a folder of scenes (images/ [+ cameras.json] each)")
    common(p, "20000,2048", 3, str, "comma-separated keypoint budgets (paper: 20000)")
    p.set_defaults(methods="sobelnet,sobelnet-paper,sift,aliked-n16")
    p.add_argument("--verbose", action="store_true", help="COLMAP's own log lines")
    p.set_defaults(func=cmd_sfm)

    p = bench.add_parser("memory", help="peak resident memory of one extract() on large images (fresh process)")
    p.add_argument("--sizes", default="10000x10000", help="WxH list")
    p.add_argument("--configs", default="lite", help="comma-separated: lite (the default feature, at its "
                   "image_scales), fast, paper")
    p.add_argument("--max-keypoints", type=int, default=2048)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--whole", action="store_true", help="also the whole-image paths (no strips), for comparison")
    p.add_argument("--out", default="bench_out", help="folder for memory.json")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_memory)

    p = bench.add_parser("train-step", help="seconds per training step of the detector / descriptor stage")
    p.add_argument("--stages", default="detector,descriptor", help="comma-separated: detector, descriptor")
    p.add_argument("--archs", default="fast,paper", help="comma-separated: lite, fast, paper")
    p.add_argument("--steps", type=int, default=12, help="steps timed (after 2 warm-up steps)")
    p.add_argument("--conf", default="conf", help="the repository's conf/ folder")
    p.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                   help="a Hydra override for every stage (repeatable), e.g. data.root=PHOTOS")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default="bench_out", help="folder for train_step.json")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_train_step)

    p = bench.add_parser("make-val", help="validation benchmark: HPatches-style sequences from held-out photos")
    p.add_argument("root", help="the training photo folder (its held-out split is used)")
    p.add_argument("--out", required=True, help="output folder (HPatches layout + manifest.json)")
    p.add_argument("--sequences", type=int, default=40, help="one per held-out photo, half viewpoint, half illum.")
    p.add_argument("--val-fraction", type=float, default=0.05, help="as the training's data.val_fraction")
    p.add_argument("--seed", type=int, default=0, help="seeds the drawn changes (the split has no seed)")
    p.add_argument("--exclude-dirs", default="", help="comma-separated top-level folders of ROOT never used")
    p.add_argument("--longest", type=int, default=800, help="photos resized to this longest side (0: their own size, no resampling)")
    p.add_argument("--families", default="viewpoint,illumination",
                   help="viewpoint,illumination (alternate photos) or rotation (full circle, every photo)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_make_val)

    p = bench.add_parser("report", help="regenerate the results tables of README.md / docs/results.md from "
                                        "docs/results/*.json")
    p.add_argument("--root", default=".", help="the project folder (default: the current one)")
    p.add_argument("--import", dest="import_json", default=None, metavar="JSON",
                   help="copy a benchmark's JSON (meta + summary) to docs/results/NAME.json (and nothing else)")
    p.add_argument("--name", default=None, help="with --import: the results file's name")
    p.add_argument("--check", action="store_true", help="change nothing; exit 1 if a table differs from its JSON")
    p.set_defaults(func=cmd_report)

    p = bench.add_parser("paired", help="paired differences of bench homography / multiview runs on the same pairs, "
                                        "with bootstrap intervals (is a difference more than the pairs' noise?)")
    p.add_argument("base", help="the reference run's homography.json or multiview.json (bench homography / "
                                "multiview --out)")
    p.add_argument("others", nargs="+", metavar="[NAME=]JSON", help="runs to compare with it (NAME: the row's name; "
                   "default: the JSON's folder name)")
    p.add_argument("--method", default="sobelnet", help="the method whose rows are compared (default: sobelnet)")
    p.add_argument("--rounds", type=int, default=2000, help="bootstrap resamplings of the pairs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="bench_out/paired.json", help="JSON of the differences (meta + summary)")
    p.set_defaults(func=cmd_paired)

    p = bench.add_parser("multiview", help="scenes with cameras.json: pose AUC, F recall, inliers")
    p.add_argument("root")
    common(p, 5000, 3)
    p.add_argument("--max-angle", type=float, default=30.0, help="pairs with relative rotation up to this (deg)")
    p.set_defaults(func=cmd_multiview)

    p = bench.add_parser("throughput", help="images/s over a folder of photos: decode + extract + write features.h5, "
                                            "plain loop vs decode workers, against SIFT")
    common(p, 2048, 5)
    p.set_defaults(methods="sobelnet,sift")
    p.add_argument("--photos", default="../shared/data/train",
                   help="photos to cut the benchmark folder from (--count of them, --size each)")
    p.add_argument("--folder", default=None, help="measure this folder of photos as it is instead")
    p.add_argument("--count", type=int, default=200)
    p.add_argument("--size", default="640x480", help="WxH of the cut photos")
    p.add_argument("--workers", default="1,2", help="decode-thread counts to measure beside the plain loop")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--ray", type=int, default=0, metavar="N", help="also extract --engine ray with N Ray workers")
    p.set_defaults(func=cmd_throughput)

    p = bench.add_parser("collection", help="extract --format h5 over a photo collection: stopped by SIGTERM, "
                                            "resumed; images/s and resident memory")
    p.add_argument("root", help="the photo folder (e.g. ../shared/data/train)")
    p.add_argument("--stop-after", type=float, default=30.0, help="seconds before the SIGTERM")
    p.add_argument("--interval", type=float, default=0.5, help="seconds between memory samples")
    p.add_argument("--max-keypoints", type=int, default=2048)
    p.add_argument("--nms-size", type=int, default=5)
    p.add_argument("--out", default="bench_out", help="folder for collection.json and the features")
    p.set_defaults(func=cmd_collection, methods="")

    p = bench.add_parser("speed", help="median / p90 time per image from an 8-bit image, MACs, peak memory")
    common(p, 2048, 5)
    p.set_defaults(methods="sobelnet,sobelnet-fast,sobelnet-paper,sift,orb,xfeat")
    p.add_argument("--schedule", default="interleaved", choices=["interleaved", "blocked"],
                   help="interleaved: every (method, part, size) once per round, so ratios see one machine state; "
                        "blocked: each one --repeats times in a row")
    p.add_argument("--tune-malloc", action="store_true",
                   help="keep freed memory in the process (kornia_sobelnet.perf.tune_malloc; helps every method)")
    p.add_argument("--sizes", default="640x480,1280x960", help="WxH list")
    p.add_argument("--load", type=int, default=0,
                   help="N busy background processes during the run (a machine that is not idle): p50 / p90")
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--batch", type=int, default=1, help="images per SobelNet call (throughput)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--precision", default="fp32", choices=["fp32", "bf16"])
    p.set_defaults(func=cmd_speed, onednn_cache=None)  # the library's setting: oneDNN's own primitive cache
