r"""The validation benchmark: HPatches-style sequences made with kornia from photos the training never sees.

``kornia-sobelnet bench make-val ROOT --out DIR`` takes the held-out split of the photo folder ``ROOT`` (the
collection's own split, :func:`~kornia_sobelnet.data.split.split_files`: a hash of each photo's path or video
sequence, the same for every seed, so ``python train.py data=folder data.root=ROOT`` with the same
``data.val_fraction`` never sees these photos) and writes ``DIR/held_out.txt`` (every held-out file, relative to
``ROOT``; ``data.held_out=DIR/held_out.txt`` makes a training run refuse any of them) and, per photo, one sequence
in the HPatches folder layout that ``bench homography`` reads:

* ``v_<folder>_<photo>`` (viewpoint, even-numbered photos): ``1.png`` is a window of the photo, ``k.png``
  (k = 2..6) another window of it seen through a homography with in-plane rotation up to
  ``max_rotation`` degrees, scale change up to ``max_scale`` (zoom in or out), perspective and translation,
  harder with k; every target pixel comes from inside the photo (no black borders: a homography whose window
  leaves the photo is drawn again, milder);
* ``i_<folder>_<photo>`` (illumination, odd-numbered photos): the same window under gamma, contrast and
  brightness changes, Gaussian blur and Gaussian noise, stronger with k; ``H_1_k`` is the identity;
* ``r_<folder>_<photo>`` (rotation, every photo, only with ``families=("rotation",)``): ``1.png`` is a square
  window of the photo, ``k.png`` the same window turned in-plane by ``60 (k - 1) ± U(0, 15)`` degrees about
  its centre (45 to 315 degrees over k = 2..6: the full circle), no scale or perspective change, every pixel
  from inside the photo.

``H_1_k`` maps pixels of ``1.png`` to ``k.png`` (origin at the centre of the top-left pixel, as HPatches).
Everything is drawn from ``torch.Generator`` seeded by (seed, sequence index): the same command writes the same
files. ``manifest.json`` records the source photos and every drawn parameter. This is the split on which
settings and checkpoints are chosen; ``../shared/data/homography`` and ``../shared/data/multiview`` are test sets.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch
import torch.nn.functional as F
from kornia.geometry.transform import get_perspective_transform, warp_perspective

from ..data.dataset import list_images
from ..data.split import HELD_OUT_FILE, split_files, write_file_list
from ..data.homographic import blur_and_noise
from ..io import read_image, write_rgb
from .homography import SPLITS

__all__ = ["make_validation_set", "viewpoint_homography", "illumination_change", "rotation_homography",
           "FAMILIES"]

#: Sequence families of :func:`make_validation_set`: name -> sequence-name prefix (the splits of ``bench homography``).
FAMILIES: dict[str, str] = {name: prefix for prefix, name in SPLITS.items()}

#: difficulty of target k (2..6) in (0, 1]
_DIFFICULTY = {k: (k - 1) / 5.0 for k in range(2, 7)}


def _u(g: torch.Generator, lo: float = 0.0, hi: float = 1.0) -> float:
    return float(lo + (hi - lo) * torch.rand((), generator=g))


def _sign(g: torch.Generator) -> float:
    return 1.0 if torch.rand((), generator=g) < 0.5 else -1.0


def _corners(w: int, h: int) -> torch.Tensor:
    return torch.tensor([[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]], dtype=torch.float64)


def viewpoint_homography(src_size: tuple[int, int], out_size: tuple[int, int], difficulty: float,
                         g: torch.Generator, max_rotation: float = 30.0, max_scale: float = 2.0,
                         perspective: float = 0.12, tries: int = 400) -> tuple[torch.Tensor, dict]:
    r"""(3, 3) float64 homography taking target pixels (an ``out_size`` = (W, H) image) into the source photo
    (``src_size`` = (W, H)), with all four target corners inside the photo, and the drawn parameters.

    Rotation ``±U(0.5, 1) * difficulty * max_rotation`` degrees, scale ``max_scale ** (±U(0.5, 1) * difficulty)``
    (> 1 zooms in), corners moved by up to ``perspective * difficulty`` of the window size, a random shift of
    the window centre. A draw whose window leaves the photo is drawn again; every 50 failed draws the ranges
    shrink by 10 %.
    """
    sw, sh = src_size
    ow, oh = out_size
    c_out = torch.tensor([(ow - 1) / 2.0, (oh - 1) / 2.0], dtype=torch.float64)
    c_src = torch.tensor([(sw - 1) / 2.0, (sh - 1) / 2.0], dtype=torch.float64)
    tgt = _corners(ow, oh)
    shrink = 1.0
    for i in range(tries):
        if i and i % 50 == 0:
            shrink *= 0.9
        d = difficulty * shrink
        theta = math.radians(_sign(g) * _u(g, 0.5, 1.0) * d * max_rotation)
        scale = max_scale ** (_sign(g) * _u(g, 0.5, 1.0) * d)
        rot = torch.tensor([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]],
                           dtype=torch.float64)
        jitter = torch.tensor([[_u(g, -1, 1) * ow, _u(g, -1, 1) * oh] for _ in range(4)],
                              dtype=torch.float64) * perspective * d
        shift = torch.tensor([_u(g, -1, 1) * sw, _u(g, -1, 1) * sh], dtype=torch.float64) * 0.15
        q = c_src + shift + ((tgt - c_out + jitter) @ rot.T) / scale
        if bool(((q[:, 0] >= 1) & (q[:, 0] <= sw - 2) & (q[:, 1] >= 1) & (q[:, 1] <= sh - 2)).all()):
            h = get_perspective_transform(tgt[None].float(), q[None].float())[0].double()
            return h / h[2, 2], {"rotation_deg": math.degrees(theta), "scale": scale, "shrink": shrink}
    raise ValueError(f"could not fit a {ow}x{oh} window into a {sw}x{sh} photo after {tries} draws")


def rotation_homography(src_size: tuple[int, int], side: int, k: int, g: torch.Generator
                        ) -> tuple[torch.Tensor, dict]:
    r"""(3, 3) float64 homography taking the pixels of a ``side`` x ``side`` target into the source photo
    (``src_size`` = (W, H)): the central square window turned by ``60 (k - 1) ± U(0, 15)`` degrees about its centre.

    The square's side is at most ``min(W, H) / sqrt(2)``, so the turned window stays inside the photo at every angle.
    """
    sw, sh = src_size
    if side * math.sqrt(2) > min(sw, sh) - 2:
        raise ValueError(f"a {side} px square does not stay inside a {sw}x{sh} photo when turned")
    deg = 60.0 * (k - 1) + _sign(g) * _u(g, 0.0, 15.0)
    theta = math.radians(deg)
    rot = torch.tensor([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]], dtype=torch.float64)
    c = (side - 1) / 2.0
    c_src = torch.tensor([(sw - 1) / 2.0, (sh - 1) / 2.0], dtype=torch.float64)
    q = c_src + (_corners(side, side) - c) @ rot.T
    h = get_perspective_transform(_corners(side, side)[None].float(), q[None].float())[0].double()
    return h / h[2, 2], {"rotation_deg": deg}


def illumination_change(rgb: torch.Tensor, difficulty: float, g: torch.Generator) -> tuple[torch.Tensor, dict]:
    r"""An RGB (3, H, W) image in [0, 1] under a random illumination / sensor change, and its parameters.

    Gamma ``2.2 ** (±U(0.5, 1) d)``, contrast about the mean ``1.8 ** (±U(0.5, 1) d)``, brightness
    ``±0.1 U d``, Gaussian blur sigma ``U * 1.5 d`` (none below 0.3) and Gaussian noise sigma ``U * 0.03 d``;
    ``d`` = difficulty.
    """
    gamma = 2.2 ** (_sign(g) * _u(g, 0.5, 1.0) * difficulty)
    contrast = 1.8 ** (_sign(g) * _u(g, 0.5, 1.0) * difficulty)
    bright = _sign(g) * _u(g) * 0.1 * difficulty
    blur = _u(g) * 1.5 * difficulty
    noise = _u(g) * 0.03 * difficulty
    x = rgb.clamp(0, 1) ** gamma
    x = (x - x.mean()) * contrast + x.mean() + bright
    x = blur_and_noise(x, blur, noise, g)
    params = {"gamma": gamma, "contrast": contrast, "brightness": bright, "blur_sigma": blur if blur >= 0.3 else 0.0,
              "noise_sigma": noise}
    return x.clamp(0, 1), params


def _source(path: Path, longest: int) -> torch.Tensor:
    """The photo as float RGB, resized so that its longest side is ``longest`` (``0``: as it is, no resampling)."""
    rgb = read_image(path)
    h, w = rgb.shape[-2:]
    if longest == 0:
        return rgb.clamp(0, 1)
    f = longest / max(h, w)
    size = (max(1, round(h * f)), max(1, round(w * f)))
    return F.interpolate(rgb[None], size=size, mode="bilinear", align_corners=False, antialias=f < 1)[0].clamp(0, 1)


def make_validation_set(root: str | Path, out: str | Path, sequences: int = 40, val_fraction: float = 0.05,
                        seed: int = 0, exclude_dirs: tuple[str, ...] = (), longest: int = 800,
                        window: float = 0.6, min_side: int = 300, overwrite: bool = False,
                        progress: bool = True, families: tuple[str, ...] = ("viewpoint", "illumination")) -> dict:
    r"""Write the validation benchmark (see the module docstring) and return its manifest.

    Args:
        root: the training photo folder (searched recursively).
        out: output folder; must not exist or be empty unless ``overwrite``.
        sequences: how many sequences (half viewpoint, half illumination), one per held-out photo.
        val_fraction: the held-out share of ``root`` (the training config's ``data.val_fraction``).
        seed: seeds the drawn homographies and illumination changes (not the split).
        exclude_dirs: top-level folders of ``root`` never used (e.g. ones that earlier weights trained on).
        longest: the photo is resized so that its longest side is this many pixels; ``0`` keeps every photo at
            its own resolution (no resampling: the default 800 enlarges photos of at most 640 px, which blurs them).
        window: the reference image is the central ``window`` share of the resized photo (each side).
        min_side: held-out photos whose shorter side (before resizing) is smaller are skipped.
        families: ``("viewpoint", "illumination")`` (default): viewpoint and illumination sequences on alternate
            photos; ``("rotation",)``: one full-circle rotation sequence per photo (with the same photos, the
            drawn angles seeded apart from the other families').
    """
    from tqdm import tqdm

    root, out = Path(root), Path(out)
    families = tuple(families)
    if families not in (("viewpoint", "illumination"), ("rotation",)):
        raise ValueError(f"families must be viewpoint,illumination or rotation, got {','.join(families)}")
    if longest < 0:
        raise ValueError(f"longest must be a positive number of pixels or 0 (the photos' own size), got {longest}")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} exists and is not empty: pass --overwrite to replace it")
    _, held = split_files(list_images(root), root, val_fraction)
    skip = set(exclude_dirs)
    chosen = []
    for p in held:
        rel = p.relative_to(root)
        if rel.parts[0] in skip and len(rel.parts) > 1:
            continue
        h, w = read_image(p).shape[-2:]
        if min(h, w) >= min_side:
            chosen.append(p)
        if len(chosen) == sequences:
            break
    if not chosen:
        raise ValueError(f"no held-out photo of {root} qualifies (val_fraction {val_fraction}, "
                         f"excluded {sorted(skip)}, min side {min_side})")
    out.mkdir(parents=True, exist_ok=True)
    write_file_list(out / HELD_OUT_FILE, held, root,
                    header=f"held-out photos of {root} at val_fraction {val_fraction} (kornia_sobelnet.data.split)")
    manifest = {"root": str(root), "val_fraction": val_fraction, "seed": seed, "exclude_dirs": sorted(skip),
                "split": "kornia_sobelnet.data.split (hash of path / video sequence)", "held_out": len(held),
                "longest": longest, "window": window, "families": list(families), "sequences": []}
    rotation = families == ("rotation",)
    for i, path in enumerate(tqdm(chosen, desc="make-val", unit="seq", disable=not progress)):
        g = torch.Generator().manual_seed(seed * 1_000_003 + i + (500_000 if rotation else 0))
        src = _source(path, longest)
        sh, sw = src.shape[-2:]
        if rotation:  # the largest square that stays inside the photo when turned, less a pixel
            oh = ow = int((min(sh, sw) - 3) / math.sqrt(2))
        else:
            oh, ow = round(window * sh), round(window * sw)
        y0, x0 = (sh - oh) // 2, (sw - ow) // 2
        ref = src[:, y0 : y0 + oh, x0 : x0 + ow]
        kind = "r" if rotation else "v" if i % 2 == 0 else "i"
        rel = path.relative_to(root)
        name = f"{kind}_{'_'.join(rel.parts[:-1] + (path.stem,))}".replace(" ", "_")
        seq = out / name
        seq.mkdir(parents=True, exist_ok=True)
        write_rgb(seq / "1.png", ref)
        entry = {"name": name, "source": str(rel), "size": [ow, oh], "targets": {}}
        h_src_ref = torch.tensor([[1.0, 0, x0], [0, 1.0, y0], [0, 0, 1.0]], dtype=torch.float64)
        for k, d in _DIFFICULTY.items():
            if kind in "vr":
                h_src_tgt, params = (viewpoint_homography((sw, sh), (ow, oh), d, g) if kind == "v" else
                                     rotation_homography((sw, sh), ow, k, g))
                h_tgt_src = torch.linalg.inv(h_src_tgt)
                img = warp_perspective(src[None], h_tgt_src[None].float(), (oh, ow), align_corners=True)[0]
                h_1k = h_tgt_src @ h_src_ref
            else:
                img, params = illumination_change(ref, d, g)
                h_1k = torch.eye(3, dtype=torch.float64)
            write_rgb(seq / f"{k}.png", img.clamp(0, 1))
            (seq / f"H_1_{k}").write_text("\n".join(" ".join(f"{v:.10g}" for v in row)
                                                     for row in (h_1k / h_1k[2, 2]).tolist()) + "\n")
            entry["targets"][str(k)] = params
        manifest["sequences"].append(entry)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest
