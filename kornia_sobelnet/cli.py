r"""The ``kornia-sobelnet`` command: ``demo``, ``match``, ``extract``, ``export``, ``bench`` and ``plot-log``."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import signal
import sys
import time
from pathlib import Path

import numpy as np
import torch

from .errors import require_extra
from .factory import build_feature, describe_scale_arg, image_scales_arg, image_scales_text, sample_pair, upright_arg
from .feature import CONFIGS, DEFAULT_CONFIG, default_image_scales

__all__ = ["main", "BAD_INPUT", "check_output_file"]

#: Exit codes: 0 success; 2 usage or bad input (these exceptions, and argparse's own errors), before work is
#: wasted where it can be checked first; 1 a runtime failure (or some inputs of ``extract`` failed); 130 Ctrl-C.
BAD_INPUT = (ValueError, TypeError, FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError,
             PermissionError, ImportError)


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--weights", default=None, help="folder with sobelnet.pth / desnet.pth (default: packaged)")
    p.add_argument("--config", default=None, choices=CONFIGS,
                   help=f"named architecture whose packaged weights to use (default: {DEFAULT_CONFIG})")
    p.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    p.add_argument("--desnet-precision", default="fp32", choices=["fp32", "bf16", "auto"],
                   help="DesNet under bf16 autocast (fast on CPUs with AMX) or float32; auto: bf16 on a CPU with "
                        "native bf16 (AMX / AVX512-BF16), else fp32")
    p.add_argument("--max-keypoints", type=int, default=2048, help="keypoints per image (top-k)")
    p.add_argument("--nms-size", type=int, default=5, help="NMS window in pixels, odd (paper: 15 HPatches, 3 ETH)")
    p.add_argument("--upright", type=upright_arg, default=True, metavar="true|false",
                   help="false: the rotation variant for images turned by any angle (rotation-trained DesNet, "
                        "orientations in the outputs); default: true")
    p.add_argument("--image-scales", type=image_scales_arg, default=None, metavar="S[,S...]",
                   help="detect and describe on the image resized by each scale, e.g. 1,0.7071 (wide baselines, "
                        "slower: docs/results.md); default: the config's ("
                        + image_scales_text(default_image_scales()) + " for lite, the default; 1, the image "
                        "as it is, for fast, paper and --upright false)")
    p.add_argument("--describe-scale", type=describe_scale_arg, default=None, metavar="C",
                   help="describe the keypoints found at each image scale s on the image resized by C * s, e.g. "
                        "--image-scales 1,0.7071 --describe-scale 0.7071 (keypoints at full resolution, DesNet on "
                        "the coarser images; docs/results.md); default: 1, the image each keypoint was found on")


#: where ``demo`` and ``plot-log`` write by default (ignored by git)
DEFAULT_OUT_DIR = Path("outputs")
PICTURE_SUFFIXES = (".png", ".jpg", ".jpeg")


def check_output_file(path: str | Path, suffixes: tuple[str, ...] = PICTURE_SUFFIXES) -> Path:
    """Fail before any work when ``--out`` cannot be written: a folder, an unsupported or missing extension, a
    parent that is a file or not writable."""
    p = Path(path)
    if p.is_dir() or str(path).endswith(("/", os.sep)):
        raise ValueError(f"--out {path} is a folder: give a file name, e.g. {p / ('matches' + suffixes[0])}")
    if p.suffix.lower() not in suffixes:
        raise ValueError(f"--out {path}: {'no extension' if not p.suffix else repr(p.suffix)} is not a supported "
                         f"picture type; use {' or '.join(suffixes)}")
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"--out {path}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"--out {path}: {parent} is not writable")
    return p


def cmd_match(args: argparse.Namespace, feat=None) -> dict:
    from .io import check_image_file, read_image, write_rgb
    from .matching import fit_geometry, geometry_backend, match_descriptors
    from .viz import draw_matches

    if args.out:
        check_output_file(args.out)
    for p in (args.image0, args.image1):  # before the network is built
        check_image_file(p)
    if feat is None:
        feat = build_feature(args.weights, args.max_keypoints, args.nms_size, args.device, config=args.config,
                         desnet_precision=args.desnet_precision, image_scales=args.image_scales,
                         upright=args.upright, describe_scale=args.describe_scale)
    rgb = [read_image(p) for p in (args.image0, args.image1)]
    arrays = [im.permute(1, 2, 0).numpy() for im in rgb]
    t0 = time.perf_counter()
    f0, f1 = (feat.extract(a) for a in arrays)  # the first calls: warm-up (allocations, oneDNN primitives, threads)
    t_first = (time.perf_counter() - t0) / 2
    steady = []
    for _ in range(3):  # what every later call of a program costs
        t0 = time.perf_counter()
        for a in arrays:
            feat.extract(a)
        steady.append((time.perf_counter() - t0) / 2)
    t_extract = sorted(steady)[1]
    t0 = time.perf_counter()
    idx = match_descriptors(f0["descriptors"], f1["descriptors"], mode="smnn", th=args.ratio)
    t_match = time.perf_counter() - t0
    k0, k1 = f0["keypoints"][idx[:, 0]].cpu(), f1["keypoints"][idx[:, 1]].cpu()
    backend = geometry_backend(getattr(args, "ransac", "auto"))
    fits = []
    for _ in range(4):  # the first: warm-up (OpenCV's import); then the median of 3, as for extract
        t0 = time.perf_counter()
        hfit = fit_geometry(k0, k1, "homography", inl_th=args.inlier_th, backend=backend)
        ffit = fit_geometry(k0, k1, "fundamental", inl_th=args.inlier_th, backend=backend)
        fits.append(time.perf_counter() - t0)
    t_ransac = sorted(fits[1:])[1]
    res = {
        "keypoints0": int(f0["keypoints"].shape[0]), "keypoints1": int(f1["keypoints"].shape[0]),
        "matches": int(idx.shape[0]), "homography_inliers": int(hfit.inliers.sum()),
        "fundamental_inliers": int(ffit.inliers.sum()),
    }
    print(f"keypoints: {res['keypoints0']} / {res['keypoints1']}   matches (smnn {args.ratio}): {res['matches']}")
    print(f"homography inliers: {res['homography_inliers']}   fundamental inliers: {res['fundamental_inliers']} "
          f"(RANSAC, {args.inlier_th} px)")
    print(f"time: extract {1000 * t_extract:.1f} ms/image (median of 3 repeats; the first call {1000 * t_first:.0f} "
          f"ms: warm-up), match {1000 * t_match:.1f} ms, RANSAC H + F {1000 * t_ransac:.1f} ms ({backend})")
    if getattr(args, "gt_homography", None) and hfit.model is not None:
        from .metrics import corner_error

        h_gt = torch.from_numpy(np.loadtxt(args.gt_homography)).float()
        w, h = rgb[0].shape[-1], rgb[0].shape[-2]
        res["corner_error_px"] = float(corner_error(hfit.model, h_gt, w, h))
        print(f"homography mean corner error vs ground truth: {res['corner_error_px']:.2f} px")
    if args.out:
        if hfit.model is not None:  # the inlier matches of the homography
            pic, what = draw_matches(rgb[0], rgb[1], k0[hfit.inliers], k1[hfit.inliers]), "homography inliers"
        else:
            pic, what = draw_matches(rgb[0], rgb[1], k0, k1), "all matches (too few for RANSAC)"
        print(f"wrote {write_rgb(args.out, pic)} ({what})")
    return res


def cmd_demo(args: argparse.Namespace) -> dict:
    check_output_file(args.out)
    feat = build_feature(args.weights, args.max_keypoints, args.nms_size, args.device, config=args.config,  # says
                         desnet_precision=args.desnet_precision, image_scales=args.image_scales,
                         upright=args.upright, describe_scale=args.describe_scale)  # which weights
    im0, im1, h = sample_pair()
    print(f"demo: matching the shipped pair {im0.name} -> {im1.name} (HPatches v_graffiti, viewpoint change)")
    args.image0, args.image1, args.gt_homography = str(im0), str(im1), str(h)
    return cmd_match(args, feat)


class Terminated(KeyboardInterrupt):
    """SIGTERM (a job scheduler's stop, ``kill``), raised where the program is, so files are closed cleanly."""


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Within: SIGTERM raises :class:`Terminated` (in the main thread; elsewhere nothing changes)."""
    def stop(signum, frame):
        raise Terminated()

    try:
        old = signal.signal(signal.SIGTERM, stop)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _shard_suffix(shard) -> str:
    return "" if shard is None else f".shard-{shard[0]}-of-{shard[1]}"


def cmd_extract(args: argparse.Namespace) -> int:
    from .collection import NpzFeatureWriter, extract_collection, extraction_settings, find_images, shard_jobs

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file: give a folder")
    if args.workers < 0:
        raise ValueError(f"--workers must be 0 or more, got {args.workers}")
    if args.format == "h5" or args.engine == "ray":
        require_extra("h5py", "sfm", "extract --format h5")
    if args.engine == "ray":
        require_extra("ray", "distributed", "extract --engine ray")
        if args.format != "h5" or args.shard is not None:
            raise ValueError("--engine ray writes OUT/features.h5: use it with --format h5 and without --shard")
    jobs, missing = find_images(args.paths)
    if missing and args.fail_fast:
        raise FileNotFoundError(f"{missing[0]} does not exist")
    if not jobs:
        raise FileNotFoundError("no images found" + (f" ({', '.join(missing)} do not exist)" if missing else ""))
    jobs = shard_jobs(jobs, args.shard)
    feat = build_feature(args.weights, args.max_keypoints, args.nms_size, args.device, config=args.config,
                         desnet_precision=args.desnet_precision, image_scales=args.image_scales,
                         upright=args.upright, describe_scale=args.describe_scale)
    settings = extraction_settings(feat)
    suffix = _shard_suffix(args.shard)
    failures = [(m, "does not exist") for m in missing]
    if args.format == "h5":
        from .collection import open_feature_writer

        # the Ray driver only merges shards: it writes in this process; the local engine in a writer process
        # --workers 0 is the plain loop: decode, extract and write in turn, in this process
        writer = open_feature_writer(out / f"features{suffix}.h5", settings, overwrite=args.overwrite,
                                     background=False if args.engine == "ray" or args.workers == 0 else None)
    else:
        writer = NpzFeatureWriter(out, settings, jobs, overwrite=args.overwrite)
    if writer.partial:
        print(f"{len(writer.partial)} image(s) cut short in {writer.path} by an earlier run: redoing them")
    n_done = sum(j.name in writer.done for j in jobs)
    if n_done:
        where = writer.path if args.format == "h5" else out
        print(f"skipping {n_done} of {len(jobs)} images already complete in {where} (--overwrite redoes them)")
    report = None
    try:
        with sigterm_as_interrupt(), writer:
            if args.engine == "ray":
                from .distributed import extract_with_ray

                report = extract_with_ray(args, jobs, writer, settings)
            else:
                from .collection import ExtractionReport

                report = ExtractionReport()
                extract_collection(feat, jobs, writer, workers=args.workers, progress=not args.no_progress,
                                   fail_fast=args.fail_fast, report=report)
    finally:  # also when stopped: the index of what is complete, and what happened
        index_path = out / f"index{suffix}.json"
        if writer.done:
            rel = {j.name: j.name if args.format == "h5" else writer.paths[j.name] for j in jobs}
            old = json.loads(index_path.read_text()) if index_path.is_file() and not args.overwrite else {}
            index = {**old, **{str(j.path): rel[j.name] for j in jobs if j.name in writer.done}}
            index_path.write_text(json.dumps(index, indent=1))
        if report is not None:
            rate = f" ({report.images_per_second:.1f} images/s)" if report.written else ""
            where = writer.path if args.format == "h5" else f"{out} (.npz)"
            print(f"wrote {len(report.written)} images to {where}{rate}; {len(writer.done)} complete in all "
                  f"(index: {index_path})")
    failures += report.failures
    if failures:
        print(f"{len(failures)} input(s) failed:", file=sys.stderr)
        for src, why in failures:
            print(f"  {src}: {why}", file=sys.stderr)
        return 1
    return 0


def cmd_merge_features(args: argparse.Namespace) -> int:
    from .interop import merge_features_h5

    require_extra("h5py", "sfm", "merge-features")
    merge_features_h5(args.shards, args.out, overwrite=args.overwrite)
    return 0


def cmd_match_pairs(args: argparse.Namespace) -> int:
    from .sfm import match_pairs, read_pairs

    require_extra("h5py", "sfm", "match-pairs")
    stats = match_pairs(args.features, read_pairs(args.pairs), args.out, ratio=args.ratio, overwrite=args.overwrite,
                        progress=not args.no_progress)
    print(f"wrote {args.out}: {stats['matched']} pairs matched ({stats['matches']} matches)"
          + (f", {stats['skipped']} already there" if stats["skipped"] else ""))
    return 0


def cmd_reconstruct(args: argparse.Namespace) -> int:
    from .sfm import reconstruct_images, summary_table

    require_extra("pycolmap", "sfm", "reconstruct (COLMAP verification and mapping)")
    if not Path(args.images).is_dir():
        raise NotADirectoryError(f"{args.images} is not a folder of photos")
    feat = build_feature(args.weights, args.max_keypoints, args.nms_size, args.device, config=args.config,
                         desnet_precision=args.desnet_precision, image_scales=args.image_scales,
                         upright=args.upright, describe_scale=args.describe_scale)
    if not args.verbose:  # COLMAP's INFO lines (hundreds per run) off; its warnings stay
        import pycolmap

        pycolmap.logging.minloglevel = max(int(pycolmap.logging.minloglevel), 1)
    t0 = time.perf_counter()
    with sigterm_as_interrupt():
        s = reconstruct_images(feat, args.images, args.out, pairs=args.pairs, max_exhaustive=args.max_exhaustive,
                               sequential=args.sequential, camera=args.camera, threads=args.threads,
                               workers=args.workers, overwrite=args.overwrite, progress=not args.no_progress)
    print(summary_table(s))
    out = Path(args.out)
    print(f"wrote {out / s['model'] if s['model'] else 'no model'}, {out / 'summary.md'}"
          + (f", {out / 'model.png'}" if s["model"] else "") + f" in {time.perf_counter() - t0:.0f} s")
    return 0 if s["registered"] else 1


def cmd_export(args: argparse.Namespace) -> None:
    from .export import export_onnx

    feat = build_feature(args.weights, args.max_keypoints, args.nms_size, "cpu", config=args.config,
                         desnet_precision=args.desnet_precision, image_scales=args.image_scales,
                         upright=args.upright, describe_scale=args.describe_scale)
    for p in export_onnx(feat, args.out, args.opset):
        print(f"wrote {p}")


def shard_arg_type(text: str) -> tuple[int, int]:
    from .collection import shard_arg

    try:
        return shard_arg(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


#: oneDNN's cache of convolution primitives, one set per input shape (default 1024 sets): over a collection of
#: photos of many sizes it held hundreds of MB (docs/collections.md); a program's setting, made by the command
#: line only (never by the library), where the user has not set it. 64: the default's ~15 convolutions at two
#: image sizes with two scales each (16 made every second size rebuild its primitives: docs/results.md). A command
#: whose parser sets ``onednn_cache=None`` leaves oneDNN's own default: ``bench speed``, which times the library as
#: a program that sets nothing runs it (64 did not hold its sizes and methods: docs/results.md, "The speed budget")
ONEDNN_CACHE_CAPACITY = "64"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kornia-sobelnet", description=__doc__)
    sub = parser.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("demo", help="match the shipped sample pair and write a picture of the matches")
    _add_common(p)
    p.add_argument("--out", default=str(DEFAULT_OUT_DIR / "demo_matches.png"),
                   help=f"picture of the matches (default: {DEFAULT_OUT_DIR / 'demo_matches.png'})")
    p.add_argument("--ratio", type=float, default=0.95, help="smnn ratio threshold")
    p.add_argument("--inlier-th", type=float, default=3.0, help="RANSAC inlier threshold in px")
    p.add_argument("--ransac", choices=["auto", "opencv", "kornia"], default="auto",
                   help="RANSAC of H and F: OpenCV's (faster) or kornia's; auto: OpenCV where it is installed")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("match", help="match two images, fit H and F with RANSAC, draw the inliers")
    p.add_argument("image0")
    p.add_argument("image1")
    _add_common(p)
    p.add_argument("--out", default=None, help="write a picture of the matches here (.png/.jpg)")
    p.add_argument("--ratio", type=float, default=0.95, help="smnn ratio threshold")
    p.add_argument("--inlier-th", type=float, default=3.0, help="RANSAC inlier threshold in px")
    p.add_argument("--ransac", choices=["auto", "opencv", "kornia"], default="auto",
                   help="RANSAC of H and F: OpenCV's (faster) or kornia's; auto: OpenCV where it is installed")
    p.add_argument("--gt-homography", default=None, help="3x3 text file: report the corner error of the fit")
    p.set_defaults(func=cmd_match)

    p = sub.add_parser("extract", help="features of images or folders of photos: one .npz per image or one "
                                       "hloc-layout features.h5, written as they are computed, resumable")
    p.add_argument("paths", nargs="+", help="images or folders (searched recursively); an image is named by its "
                                            "path relative to the folder given (hloc's image_dir rule)")
    p.add_argument("--out", required=True, help="output folder: OUT/features.h5 or one .npz per image (named as the "
                                                 "images, .npz for their suffix); index.json maps each file given "
                                                 "to its name")
    p.add_argument("--fail-fast", action="store_true", help="stop at the first unreadable image (default: go on, "
                                                            "list the failures at the end, exit 1)")
    p.add_argument("--format", choices=["npz", "h5"], default="npz",
                   help="npz: one file per image; h5: OUT/features.h5 in hloc's layout (needs the [sfm] extra)")
    p.add_argument("--overwrite", action="store_true",
                   help="redo every image (default: a run started again skips the images already complete in OUT)")
    p.add_argument("--workers", type=int, default=1,
                   help="threads that decode images ahead of the network, and features.h5 written by a writer "
                        "process (flat memory); 0: the plain loop, all in this process (memory grows with the "
                        "C heap's fragmentation: docs/collections.md); with --engine ray: Ray workers, one model "
                        "each (default: 1)")
    p.add_argument("--shard", type=shard_arg_type, default=None, metavar="K/N",
                   help="only shard K of N (every N-th image by name; for job arrays), written to "
                        "OUT/features.shard-K-of-N.h5 (merge them with merge-features)")
    p.add_argument("--engine", choices=["local", "ray"], default="local",
                   help="ray: Ray Data workers on a Ray cluster (the [distributed] extra), one shard per block, "
                        "merged into OUT/features.h5")
    p.add_argument("--ray-address", default=None,
                   help="with --engine ray: the cluster to join (e.g. auto); default: start a local one")
    p.add_argument("--ray-batch", type=int, default=16, help="with --engine ray: images per Ray block (one shard each)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_common(p)
    p.set_defaults(func=cmd_extract)

    p = sub.add_parser("merge-features", help="merge features.h5 shards (extract --shard K/N) into one file")
    p.add_argument("shards", nargs="+", help="features files to merge (same settings)")
    p.add_argument("--out", required=True, help="the merged features.h5 (images already in it are kept)")
    p.add_argument("--overwrite", action="store_true", help="start --out afresh")
    p.set_defaults(func=cmd_merge_features)

    p = sub.add_parser("match-pairs", help="match the pairs of an hloc pairs.txt from a features.h5 into an hloc "
                                           "matches.h5 (mutual nearest neighbours + ratio test)")
    p.add_argument("features", help="features.h5 (kornia-sobelnet extract --format h5, or hloc's)")
    p.add_argument("pairs", help="pairs.txt: 'name0 name1' per line, names as in the features file")
    p.add_argument("--out", required=True, help="matches.h5 (pairs already in it are skipped)")
    p.add_argument("--ratio", type=float, default=0.9, help="Lowe's ratio (default 0.9)")
    p.add_argument("--overwrite", action="store_true", help="start --out afresh")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_match_pairs)

    p = sub.add_parser("reconstruct", help="photos to a sparse COLMAP model: extract, pairs, match, verify, map "
                                           "(pycolmap; the [sfm] extra)")
    p.add_argument("images", help="folder of photos")
    p.add_argument("--out", required=True, help="output folder: features.h5, pairs.txt, matches.h5, database.db, "
                                                 "sparse/N (COLMAP models), summary.md / .json, model.png")
    p.add_argument("--pairs", default=None, help="an hloc pairs.txt to match (retrieval, covisibility...); "
                                                 "default: every pair up to --max-exhaustive photos")
    p.add_argument("--sequential", type=int, default=None, metavar="N",
                   help="match each photo with the next N in name order (video, a walk)")
    p.add_argument("--max-exhaustive", type=int, default=200, help="most photos matched pair by pair (default 200)")
    p.add_argument("--camera", choices=["auto", "single", "per-image"], default="auto",
                   help="one camera for all photos, one per photo, or auto: single when all have one size")
    p.add_argument("--threads", type=int, default=2, help="COLMAP's mapping threads (default 2)")
    p.add_argument("--workers", type=int, default=1, help="threads that decode photos ahead of the network")
    p.add_argument("--overwrite", action="store_true", help="redo features and matches already in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--verbose", action="store_true", help="COLMAP's own log lines too")
    _add_common(p)
    p.set_defaults(func=cmd_reconstruct)

    p = sub.add_parser("export", help="export the networks (onnx) for deployment")
    p.add_argument("format", choices=["onnx"])
    p.add_argument("--out", default="onnx", help="output folder (sobelnet.onnx, desnet.onnx)")
    p.add_argument("--opset", type=int, default=18)
    _add_common(p)
    p.set_defaults(func=cmd_export)

    try:
        from .bench.cli import add_bench_parser

        add_bench_parser(sub)
    except ImportError:  # pragma: no cover - bench is part of the package; keep the core CLI usable regardless
        pass

    args = parser.parse_args(argv)  # usage errors exit 2 (argparse)
    cap = getattr(args, "onednn_cache", ONEDNN_CACHE_CAPACITY)  # before the first convolution reads it
    if cap is not None:
        os.environ.setdefault("ONEDNN_PRIMITIVE_CACHE_CAPACITY", cap)
    args.command = "kornia-sobelnet " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    try:
        rc = args.func(args)
    except KeyboardInterrupt as e:
        print("terminated" if isinstance(e, Terminated) else "interrupted", file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130
    except BAD_INPUT as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # a runtime failure: one line (KORNIA_SOBELNET_DEBUG=1 shows the traceback)
        if os.environ.get("KORNIA_SOBELNET_DEBUG"):
            raise
        print(f"error: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    return rc if isinstance(rc, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
