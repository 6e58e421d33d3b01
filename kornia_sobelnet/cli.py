r"""The ``kornia-sobelnet`` command: ``demo``, ``match``, ``extract``, ``export``, ``bench`` and ``plot-log``."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from .errors import require_extra
from .factory import build_feature, image_scales_arg, sample_pair, upright_arg
from .feature import CONFIGS, DEFAULT_CONFIG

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
    p.add_argument("--desnet-precision", default="auto", choices=["auto", "fp32", "bf16"],
                   help="DesNet under bf16 autocast (fast on CPUs with AMX) or float32; auto: bf16 on a CPU with "
                        "native bf16 (AMX / AVX512-BF16), else fp32")
    p.add_argument("--max-keypoints", type=int, default=2048, help="keypoints per image (top-k)")
    p.add_argument("--nms-size", type=int, default=5, help="NMS window in pixels, odd (paper: 15 HPatches, 3 ETH)")
    p.add_argument("--upright", type=upright_arg, default=True, metavar="true|false",
                   help="false: the rotation variant for images turned by any angle (rotation-trained DesNet, "
                        "orientations in the outputs); default: true")
    p.add_argument("--image-scales", type=image_scales_arg, default=None, metavar="S[,S...]",
                   help="detect and describe on the image resized by each scale, e.g. 1,0.7071 (wide baselines, "
                        "slower: docs/results.md); default: 1 (the image as it is)")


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
    from .matching import fit_geometry, match_descriptors
    from .viz import draw_matches

    if args.out:
        check_output_file(args.out)
    for p in (args.image0, args.image1):  # before the network is built
        check_image_file(p)
    if feat is None:
        feat = build_feature(args.weights, args.max_keypoints, args.nms_size, args.device, config=args.config,
                         desnet_precision=args.desnet_precision, image_scales=args.image_scales,
                         upright=args.upright)
    rgb = [read_image(p) for p in (args.image0, args.image1)]
    t0 = time.perf_counter()
    f0, f1 = (feat.extract(im.permute(1, 2, 0).numpy()) for im in rgb)
    t_extract = (time.perf_counter() - t0) / 2
    t0 = time.perf_counter()
    idx = match_descriptors(f0["descriptors"], f1["descriptors"], mode="smnn", th=args.ratio)
    t_match = time.perf_counter() - t0
    k0, k1 = f0["keypoints"][idx[:, 0]].cpu(), f1["keypoints"][idx[:, 1]].cpu()
    t0 = time.perf_counter()
    hfit = fit_geometry(k0, k1, "homography", inl_th=args.inlier_th)
    ffit = fit_geometry(k0, k1, "fundamental", inl_th=args.inlier_th)
    t_ransac = time.perf_counter() - t0
    res = {
        "keypoints0": int(f0["keypoints"].shape[0]), "keypoints1": int(f1["keypoints"].shape[0]),
        "matches": int(idx.shape[0]), "homography_inliers": int(hfit.inliers.sum()),
        "fundamental_inliers": int(ffit.inliers.sum()),
    }
    print(f"keypoints: {res['keypoints0']} / {res['keypoints1']}   matches (smnn {args.ratio}): {res['matches']}")
    print(f"homography inliers: {res['homography_inliers']}   fundamental inliers: {res['fundamental_inliers']} "
          f"(RANSAC, {args.inlier_th} px)")
    print(f"time: extract {1000 * t_extract:.1f} ms/image, match {1000 * t_match:.1f} ms, "
          f"RANSAC {1000 * t_ransac:.1f} ms")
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
                         upright=args.upright)  # which weights
    im0, im1, h = sample_pair()
    print(f"demo: matching the shipped pair {im0.name} -> {im1.name} (HPatches v_graffiti, viewpoint change)")
    args.image0, args.image1, args.gt_homography = str(im0), str(im1), str(h)
    return cmd_match(args, feat)


def _extract_jobs(args_paths: list[str], out: Path) -> tuple[list[tuple[Path, Path]], list[str]]:
    """(image, output .npz) pairs whose outputs mirror the inputs' relative paths: ``DIR/a/1.jpg`` given as ``DIR``
    goes to ``OUT/DIR/a/1.npz``, a file argument to ``OUT/<name>.npz``; a name that would still collide gets
    ``_2``, ``_3``... Also the arguments that do not exist."""
    from .io import IMAGE_SUFFIXES

    jobs, missing, taken = [], [], set()

    def add(src: Path, rel: Path) -> None:
        dst = out / rel.with_suffix(".npz")
        k = 2
        while dst in taken:
            dst = out / rel.with_name(f"{rel.stem}_{k}.npz")
            k += 1
        taken.add(dst)
        jobs.append((src, dst))

    for arg in args_paths:
        p = Path(arg)
        if p.is_dir():
            base = Path(p.resolve().name or "root")
            for q in sorted(q for q in p.rglob("*") if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES):
                add(q, base / q.relative_to(p))
        elif p.is_file():
            add(p, Path(p.name))
        else:
            missing.append(arg)
    return jobs, missing


def _save_npz_atomic(path: Path, **arrays: np.ndarray) -> None:
    """Write ``path`` through a temporary file in the same folder and a rename: never a half-written .npz."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def cmd_extract(args: argparse.Namespace) -> int:
    import json

    from tqdm import tqdm

    from .io import read_image

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file: give a folder")
    h5_path = out / "features.h5"
    if args.format == "h5":
        require_extra("h5py", "sfm", "extract --format h5")
        if h5_path.exists() and not args.overwrite:
            raise ValueError(f"{h5_path} exists: choose another --out or pass --overwrite to replace it")
    jobs, missing = _extract_jobs(args.paths, out)
    if missing and args.fail_fast:
        raise FileNotFoundError(f"{missing[0]} does not exist")
    if not jobs:
        raise FileNotFoundError("no images found" + (f" ({', '.join(missing)} do not exist)" if missing else ""))
    feat = build_feature(args.weights, args.max_keypoints, args.nms_size, args.device, config=args.config,
                         desnet_precision=args.desnet_precision, image_scales=args.image_scales,
                         upright=args.upright)
    failures = [(m, "does not exist") for m in missing]
    index, h5_features = {}, {}
    for src, dst in tqdm(jobs, desc="extract", unit="img", disable=len(jobs) < 2):
        try:
            f = feat.extract(read_image(src).permute(1, 2, 0).numpy())
        except (ValueError, TypeError, OSError) as e:
            if args.fail_fast:
                raise
            failures.append((str(src), str(e)))
            continue
        arrays = {k: f[k].cpu().numpy() for k in ("keypoints", "scores", "descriptors", "image_size", "orientations")
                  if k in f}  # orientations: --upright false
        if args.format == "h5":  # hloc's layout; the image's name is its mirrored path with its own suffix
            name = dst.relative_to(out).with_suffix(src.suffix).as_posix()
            h5_features[name] = arrays
            index[str(src)] = name
        else:
            _save_npz_atomic(dst, **arrays)
            index[str(src)] = str(dst.relative_to(out))
    if h5_features:
        from .interop import write_features_h5

        out.mkdir(parents=True, exist_ok=True)
        write_features_h5(h5_path, h5_features, overwrite=args.overwrite)
    if index:
        index_path = out / "index.json"
        old = json.loads(index_path.read_text()) if index_path.is_file() and args.format == "npz" else {}
        index_path.write_text(json.dumps({**old, **index}, indent=1))
    what = f"{len(index)} images to {h5_path}" if args.format == "h5" else f"{len(index)} .npz files to {out}"
    print(f"wrote {what} (index: {out / 'index.json'})")
    if failures:
        print(f"{len(failures)} input(s) failed:", file=sys.stderr)
        for src, why in failures:
            print(f"  {src}: {why}", file=sys.stderr)
        return 1
    return 0


def cmd_export(args: argparse.Namespace) -> None:
    from .export import export_onnx

    feat = build_feature(args.weights, args.max_keypoints, args.nms_size, "cpu", config=args.config,
                         desnet_precision=args.desnet_precision, image_scales=args.image_scales,
                         upright=args.upright)
    for p in export_onnx(feat, args.out, args.opset):
        print(f"wrote {p}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kornia-sobelnet", description=__doc__)
    sub = parser.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("demo", help="match the shipped sample pair and write a picture of the matches")
    _add_common(p)
    p.add_argument("--out", default=str(DEFAULT_OUT_DIR / "demo_matches.png"),
                   help=f"picture of the matches (default: {DEFAULT_OUT_DIR / 'demo_matches.png'})")
    p.add_argument("--ratio", type=float, default=0.95, help="smnn ratio threshold")
    p.add_argument("--inlier-th", type=float, default=3.0, help="RANSAC inlier threshold in px")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("match", help="match two images, fit H and F with RANSAC, draw the inliers")
    p.add_argument("image0")
    p.add_argument("image1")
    _add_common(p)
    p.add_argument("--out", default=None, help="write a picture of the matches here (.png/.jpg)")
    p.add_argument("--ratio", type=float, default=0.95, help="smnn ratio threshold")
    p.add_argument("--inlier-th", type=float, default=3.0, help="RANSAC inlier threshold in px")
    p.add_argument("--gt-homography", default=None, help="3x3 text file: report the corner error of the fit")
    p.set_defaults(func=cmd_match)

    p = sub.add_parser("extract", help="write one .npz per image (keypoints, scores, descriptors, image_size) or "
                                       "one hloc-layout features.h5")
    p.add_argument("paths", nargs="+", help="images or folders (searched recursively)")
    p.add_argument("--out", required=True, help="output folder: outputs mirror the inputs' relative paths, "
                                                 "index.json maps each image to its .npz")
    p.add_argument("--fail-fast", action="store_true", help="stop at the first unreadable image (default: go on, "
                                                            "list the failures at the end, exit 1)")
    p.add_argument("--format", choices=["npz", "h5"], default="npz",
                   help="npz: one file per image; h5: OUT/features.h5 in hloc's layout (needs the [sfm] extra)")
    p.add_argument("--overwrite", action="store_true", help="with --format h5: replace an existing features.h5")
    _add_common(p)
    p.set_defaults(func=cmd_extract)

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
    args.command = "kornia-sobelnet " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    try:
        rc = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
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
