r"""The ``kornia-sobelnet`` command: ``demo``, ``match``, ``extract``, ``export``, ``bench`` and ``plot-log``."""

from __future__ import annotations

import argparse
import importlib.resources
import sys
import time
from pathlib import Path

import numpy as np
import torch

from .feature import CONFIGS, DEFAULT_CONFIG

__all__ = ["main", "build_feature", "sample_pair"]


def sample_pair() -> tuple[Path, Path, Path]:
    """The shipped demo pair (HPatches v_graffiti 1 and 3 at 640x512) and its ground-truth homography file."""
    root = Path(str(importlib.resources.files("kornia_sobelnet").joinpath("assets")))
    return root / "graffiti_1.jpg", root / "graffiti_3.jpg", root / "graffiti_H_1_3.txt"


def build_feature(weights: str | None, max_keypoints: int, nms_size: int, device: str, say=print,
                  config: str | None = None, desnet_precision: str = "auto"):
    """The extractor a command uses: ``--weights`` folder, else packaged weights of ``config`` (default:
    :data:`~kornia_sobelnet.feature.DEFAULT_CONFIG`), else random (and says so)."""
    from .feature import SobelNetDesNet

    config = config or DEFAULT_CONFIG
    kw = dict(num_features=max_keypoints, nms_size=nms_size, config=config, desnet_precision=desnet_precision)
    if weights:
        feat = SobelNetDesNet.from_pretrained(weights, **kw)
        say(f"Using weights from {weights}")
    elif SobelNetDesNet.has_packaged_weights(config):
        feat = SobelNetDesNet(pretrained=True, **kw)
        say(f"Using the packaged trained SobelNet + DesNet weights ({config} configuration)")
    else:
        torch.manual_seed(0)
        feat = SobelNetDesNet(pretrained=False, **kw)
        say("WARNING: no trained weights are packaged: using RANDOMLY INITIALISED SobelNet + DesNet "
            "(train them with `python train.py stage=detector` then `stage=descriptor`, or pass --weights DIR)")
    return feat.to(device).eval()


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


def cmd_match(args: argparse.Namespace, feat=None) -> dict:
    from .io import read_image, write_rgb
    from .matching import fit_geometry, match_descriptors
    from .viz import draw_matches

    if feat is None:
        feat = build_feature(args.weights, args.max_keypoints, args.nms_size, args.device, config=args.config,
                         desnet_precision=args.desnet_precision)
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
    feat = build_feature(args.weights, args.max_keypoints, args.nms_size, args.device, config=args.config,
                         desnet_precision=args.desnet_precision)  # first line: which weights
    im0, im1, h = sample_pair()
    print(f"demo: matching the shipped pair {im0.name} -> {im1.name} (HPatches v_graffiti, viewpoint change)")
    args.image0, args.image1, args.gt_homography = str(im0), str(im1), str(h)
    return cmd_match(args, feat)


def cmd_extract(args: argparse.Namespace) -> None:
    from tqdm import tqdm

    from .io import IMAGE_SUFFIXES, read_image

    paths: list[Path] = []
    for p in map(Path, args.paths):
        if p.is_dir():
            paths += sorted(q for q in p.rglob("*") if q.suffix.lower() in IMAGE_SUFFIXES)
        elif p.is_file():
            paths.append(p)
        else:
            raise SystemExit(f"error: {p} does not exist")
    if not paths:
        raise SystemExit("error: no images found")
    feat = build_feature(args.weights, args.max_keypoints, args.nms_size, args.device, config=args.config,
                         desnet_precision=args.desnet_precision)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names: set[str] = set()
    for p in tqdm(paths, desc="extract", unit="img", disable=len(paths) < 2):
        name = p.stem if p.stem not in names else f"{p.parent.name}_{p.stem}"
        names.add(name)
        f = feat.extract(read_image(p).permute(1, 2, 0).numpy())
        np.savez(out / f"{name}.npz", keypoints=f["keypoints"].cpu().numpy(), scores=f["scores"].cpu().numpy(),
                 descriptors=f["descriptors"].cpu().numpy(), image_size=f["image_size"].numpy())
    print(f"wrote {len(paths)} .npz files to {out}")


def cmd_export(args: argparse.Namespace) -> None:
    from .export import export_onnx

    feat = build_feature(args.weights, args.max_keypoints, args.nms_size, "cpu", config=args.config,
                         desnet_precision=args.desnet_precision)
    for p in export_onnx(feat, args.out, args.opset):
        print(f"wrote {p}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kornia-sobelnet", description=__doc__)
    sub = parser.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("demo", help="match the shipped sample pair and write a picture of the matches")
    _add_common(p)
    p.add_argument("--out", default="matches.png", help="picture of the matches (default: matches.png)")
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

    p = sub.add_parser("extract", help="write one .npz (keypoints, scores, descriptors, image_size) per image")
    p.add_argument("paths", nargs="+", help="images or folders (searched recursively)")
    p.add_argument("--out", required=True, help="output folder")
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

    args = parser.parse_args(argv)
    try:
        args.func(args)
    except (ValueError, TypeError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
