r"""From a SobelNet score map to keypoints: threshold, NMS, border removal, top-k, sub-pixel refinement.

Everything works on a batch (B > 1) and each image is treated independently, so a batch gives the same keypoints
as the images one by one (kornia's MultiResolutionDetector is batch-1 only).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from kornia.feature import laf_from_center_scale_ori
from torch import nn

from .ops import (
    centroid_orientation,
    check_dtype,
    check_image,
    level_to_image_xy,
    min_image_size,
    rescale_image,
    scaled_size,
    strict_local_maxima,
    strips,
)
from .sobelnet import SobelNet

__all__ = ["Keypoints", "detect_keypoints", "detect_with_conf", "edge_like", "normalize_scores", "SobelNetDetector",
           "detector_default_conf", "image_levels", "description_levels", "merge_levels", "detect_levels",
           "check_image_scales", "check_upright", "check_detector_conf", "keypoint_laf_scales", "keypoint_orientations",
           "keypoint_lafs"]

detector_default_conf: dict[str, Any] = {
    "num_features": 2048,  # top-k slots per image (paper: 5k for HPatches / FM-Bench, 20k for ETH)
    "nms_size": 5,  # best of 3 / 5 / 9 / 15 on validation (docs/results.md; paper: 15 on HPatches, 3 on FM-Bench / ETH)
    "score_ratio": 0.01,  # zero scores below ratio * max (per image), Sec. III.A ("a certain ratio"); 0.01 since 0.6.3:
    # best of 0.0001-0.05 on validation among those keeping >= 75 % of 0.001's keypoints (docs/results.md)
    "border": 8,  # px removed on each side
    "subpixel": "quadratic",  # refinement of the integer peak: quadratic (2-D Newton step) | False
    "edge_ratio": 0.0,  # > 0: drop peaks whose score-map Hessian is edge-like (SIFT's test, r = edge_ratio); 0 = off
    "laf_scale": 16.0,  # LAF scale of a keypoint found at image scale 1 (at image scale s: laf_scale / s)
    "image_scales": (1.0,),  # detect on the image resized by each of these (1.0: the image as it is); the keypoints
    # of all scales compete for the num_features slots by their normalised score (image_levels / merge_levels).
    # SobelNetDesNet's default depends on its config and upright (feature.default_image_scales)
    "describe_scale": 1.0,  # the keypoints found on the image resized by s are described on it resized by
    # describe_scale * s (1.0: as they were found; description_levels); the detector itself does not use it
    "upright": True,  # False: each LAF carries its keypoint's intensity-centroid orientation (ops.centroid_orientation,
    # over the LAF's circle); True: orientation 0 (SobelNetDesNet(upright=False) also loads the rotation-trained DesNet)
}


def check_detector_conf(conf: dict[str, Any]) -> dict[str, Any]:
    """``conf`` (:data:`detector_default_conf`'s keys) with ``image_scales`` as a tuple, after checking every value:
    one ValueError that names the option, the value and what it may be (at construction, not at the first call)."""
    unknown = set(conf) - set(detector_default_conf)
    if unknown:
        raise ValueError(f"unknown detector options {sorted(unknown)}; known: {sorted(detector_default_conf)}")

    def need(ok: bool, key: str, what: str) -> None:
        if not ok:
            raise ValueError(f"{key} must be {what}, got {conf[key]!r}")

    def integer(v: Any) -> bool:  # numpy integers too
        return isinstance(v, numbers.Integral) and not isinstance(v, bool)

    def number(v: Any) -> bool:
        return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)

    need(integer(conf["num_features"]) and conf["num_features"] >= 1, "num_features", "a positive integer")
    need(integer(conf["nms_size"]) and conf["nms_size"] >= 1 and conf["nms_size"] % 2 == 1, "nms_size",
         "a positive odd integer (the NMS window in pixels)")
    need(number(conf["score_ratio"]) and 0.0 <= conf["score_ratio"] < 1.0, "score_ratio", "a number in [0, 1)")
    need(integer(conf["border"]) and conf["border"] >= 0, "border", "an integer >= 0 (pixels)")
    need(conf["subpixel"] in ("quadratic", True, False), "subpixel", "'quadratic' (or True) or False")
    need(number(conf["edge_ratio"]) and conf["edge_ratio"] >= 0.0, "edge_ratio", "a number >= 0 (0: off)")
    need(number(conf["laf_scale"]) and conf["laf_scale"] > 0.0, "laf_scale", "a positive number (pixels)")
    need(number(conf["describe_scale"]) and 0.0 < conf["describe_scale"] <= 1.0, "describe_scale",
         "a number in (0, 1] (1.0: describe each keypoint on the image it was found on)")
    check_upright(conf["upright"])
    return {**conf, "image_scales": check_image_scales(conf["image_scales"]),
            "describe_scale": float(conf["describe_scale"])}


def check_upright(upright: Any) -> bool:
    """``upright`` if it is a bool; raises one clear error otherwise (``"false"`` is not ``False``)."""
    if not isinstance(upright, bool):
        raise ValueError(f"upright must be True (orientation 0, the upright DesNet) or False (orientation per "
                         f"keypoint, the rotation-trained DesNet), got {upright!r}")
    return upright


class Keypoints(NamedTuple):
    """Fixed-size keypoint slots: ``xy (B,N,2)`` px, ``scores (B,N)``, ``mask (B,N)`` true where filled."""

    xy: torch.Tensor
    scores: torch.Tensor
    mask: torch.Tensor


def normalize_scores(score: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Score map divided by its per-image maximum ("norm_output" of Table IV), in [0, 1]."""
    m = score.flatten(1).amax(dim=1).clamp_min(eps)
    return score / m.view(-1, 1, 1, 1)


#: An element-wise non-decreasing function (the score network's final activation), or None for the identity.
Activation = Callable[[torch.Tensor], torch.Tensor] | None


def _gather(score: torch.Tensor, idx: torch.Tensor, w: int, scale: torch.Tensor, activation: Activation = None):
    """``at(dy, dx)`` for ``dy, dx`` in {-1, 0, 1}: the values at ``idx`` (B, K) shifted by (dy, dx) (replicated at
    the border), through ``activation`` (when ``score`` is the map before it), divided by each image's ``scale``
    (B,): the normalised map's values without building it. The 3x3 neighbourhoods are read in one gather (nine reads
    of a few thousand values each cost more in fixed overhead)."""
    h = score.shape[-2]
    flat = score.reshape(score.shape[0], -1)
    step = torch.arange(-1, 2, device=idx.device)
    rows = (idx // w)[..., None].add(step).clamp_(0, h - 1).mul_(w)
    cols = (idx % w)[..., None].add(step).clamp_(0, w - 1)
    near = flat.gather(1, (rows[..., :, None] + cols[..., None, :]).flatten(1))
    if activation is not None:
        near = activation(near)
    near = near.view(*idx.shape, 3, 3) / scale.view(-1, 1, 1, 1)

    def at(dy: int, dx: int) -> torch.Tensor:
        return near[..., dy + 1, dx + 1]

    return at


def _cross_derivative(at) -> torch.Tensor:
    """The mixed second derivative of the score at the gathered peaks (central differences), for the 2x2 Hessian
    of the sub-pixel step and of the edge test."""
    return 0.25 * (at(1, 1) - at(1, -1) - at(-1, 1) + at(-1, -1))


def _subpixel_offsets(score: torch.Tensor, idx: torch.Tensor, w: int, scale: torch.Tensor,
                      activation: Activation = None) -> torch.Tensor:
    """Sub-pixel offsets (B, K, 2) of the peaks at ``idx``, clamped to [-0.5, 0.5]: one Newton step of the 2-D
    Taylor expansion over the 3x3 neighbourhood, ``-H^{-1} g`` with central differences (the refinement of SIFT,
    Lowe 2004, Sec. 4), falling back to no shift where the Hessian is not negative definite. Chosen on the 0.1.x
    validation benchmark (+0.9 MMA@1 over a parabola per axis, which 0.5.0 removed; CHANGELOG.md)."""
    at = _gather(score, idx, w, scale, activation)
    c = at(0, 0)
    lx, hx, ly, hy = at(0, -1), at(0, 1), at(-1, 0), at(1, 0)
    dxx, dyy = lx - 2 * c + hx, ly - 2 * c + hy
    gx, gy = 0.5 * (hx - lx), 0.5 * (hy - ly)
    dxy = _cross_derivative(at)
    det = dxx * dyy - dxy * dxy
    ok = (dxx < 0) & (det > 1e-12)
    inv = 1.0 / torch.where(ok, det, torch.ones_like(det))
    ox = torch.where(ok, -(dyy * gx - dxy * gy) * inv, torch.zeros_like(c))
    oy = torch.where(ok, -(dxx * gy - dxy * gx) * inv, torch.zeros_like(c))
    return torch.stack([ox, oy], dim=-1).clamp(-0.5, 0.5)


#: Score maps above this many pixels are thresholded and NMS-ed in row strips (same keypoints, bit for bit): the
#: normalised map, the NMS's running maxima and the masks are strip-sized, not image-sized (a 100 MP image).
DETECT_STRIP_PIXELS: int = 1 << 22


def _survivors(score: torch.Tensor, scale: torch.Tensor | None, nms_size: int, score_ratio: float, border: int,
               strip_pixels: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Per image, the flat indices (ascending) and normalised scores of the positions that pass the threshold,
    the strict NMS and the border, computed in row strips of about ``strip_pixels`` pixels: a strip reads the
    ``nms_size // 2`` rows around it that its maxima compare with; one strip for ordinary images.

    ``scale`` None: ``score`` is the map before a non-decreasing activation; the NMS runs on it (its strict maxima
    are the activated map's: such a function keeps the order, only values that it rounds to equal ones could
    differ) and the values are its own, neither normalised nor thresholded (:func:`_activated_survivors`)."""
    h, w = score.shape[-2:]
    r = nms_size // 2
    found: list[list[tuple[torch.Tensor, torch.Tensor]]] = [[] for _ in range(score.shape[0])]
    for s in strips(h, w, max(strip_pixels, nms_size * w), r):
        a = s.a
        if scale is not None:
            norm = score[..., s.ra : s.re, :] / scale.view(-1, 1, 1, 1)  # the normalised map's rows, bit for bit
            keep = norm >= score_ratio
            if nms_size > 1:
                keep &= strict_local_maxima(norm, nms_size)  # a position below the threshold is never kept anyway
        else:  # the maxima of the map before the activation, thresholded once activated
            norm = score[..., s.ra : s.re, :]
            keep = (strict_local_maxima(norm, nms_size) if nms_size > 1
                    else torch.ones(norm.shape, dtype=torch.bool, device=norm.device))
        keep, norm = s.own(keep), s.own(norm)
        if border > 0:  # rows and columns within ``border`` of the image's sides
            keep[..., : max(0, border - a), :] = False
            keep[..., max(0, h - border - a) :, :] = False
            keep[..., :, :border] = False
            keep[..., :, w - border :] = False
        for b in range(score.shape[0]):
            cand = keep[b].flatten().nonzero().squeeze(1)
            found[b].append((cand + a * w, norm[b].flatten()[cand]))
    return [(torch.cat([c for c, _ in f]), torch.cat([v for _, v in f])) for f in found]


def _activated_survivors(found: list[tuple[torch.Tensor, torch.Tensor]], top: torch.Tensor, activation: Activation,
                         score_ratio: float) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor]:
    """The survivors of :func:`_survivors` without ``scale`` (values before the ``activation``) activated,
    normalised and thresholded, and each image's activated maximum (B,) (the divisor once clamped as in
    :func:`normalize_scores`): ``activation(top)`` of the map's maximum ``top`` (B,), or the maximum survivor's
    activated value itself where that is the map's maximum (one evaluation of the activation for both: the best
    keypoint scores exactly 1, none above it)."""
    out, his = [], []
    for (c, v), t in zip(found, top):
        a = activation(v)
        hi = activation(t)
        if v.numel():
            hi = a.max() if bool(v.max() == t) else torch.maximum(hi, a.max())
        a = a / hi.clamp_min(1e-12)
        keep = a >= score_ratio
        out.append((c[keep], a[keep]))
        his.append(hi)
    return out, torch.stack(his)


def edge_like(score: torch.Tensor, idx: torch.Tensor, ratio: float, activation: Activation = None) -> torch.Tensor:
    r"""Mask of the peaks at flat indices ``idx`` (B, K) of ``score`` (B, 1, H, W) that lie on an edge rather than
    a corner: the principal-curvature test of SIFT (Lowe 2004, Sec. 4.1) on the score map's 2x2 Hessian
    :math:`H` (central differences), edge-like where :math:`\det H \le 0` or
    :math:`\operatorname{tr}(H)^2 / \det H \ge (r + 1)^2 / r`. Along an edge a peak can slide, so its position
    repeats only to a few pixels; rejecting such peaks is a localisation choice (off by default: it lowered MMA@3 on
    the 0.1.x validation benchmark). ``activation``: ``score`` is the map before it (as in :func:`detect_keypoints`)."""
    at = _gather(score, idx, score.shape[-1], score.new_ones(score.shape[0]), activation)
    c = at(0, 0)
    dxx = at(0, 1) + at(0, -1) - 2 * c
    dyy = at(1, 0) + at(-1, 0) - 2 * c
    dxy = _cross_derivative(at)
    det = dxx * dyy - dxy * dxy
    tr = dxx + dyy
    return (det <= 0) | (tr * tr * ratio >= (ratio + 1) ** 2 * det)


def _top_survivors(found: list[tuple[torch.Tensor, torch.Tensor]], k: int, like: torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``k`` largest survivors of each image (:func:`_survivors`), sorted descending, with their flat indices;
    zero-padded to ``k`` slots. Only the NMS survivors (a few thousand of 0.3-1.2 M pixels) are ranked, which is
    2-5x cheaper than ``topk`` over every pixel; the result is the same up to the order of exactly equal scores."""
    vals = like.new_zeros(len(found), k)
    idx = torch.zeros(len(found), k, dtype=torch.long, device=like.device)
    for b, (cand, v) in enumerate(found):
        n = min(k, v.numel())
        top, order = v.topk(n) if n < v.numel() else v.sort(descending=True)
        vals[b, :n], idx[b, :n] = top, cand[order]
    return vals, idx


def detect_keypoints(
    score: torch.Tensor,
    num_features: int = 2048,
    nms_size: int = 5,
    score_ratio: float = 0.001,
    border: int = 8,
    subpixel: bool | str = "quadratic",
    edge_ratio: float = 0.0,
    activation: Activation = None,
) -> Keypoints:
    r"""Keypoints of a score map: ``score < ratio * max`` zeroed per image, strict NMS, border removal, top-k.

    Slots beyond the number of surviving maxima are padding (``mask`` false, zero ``xy`` and score). Scores are
    the normalised map (:func:`normalize_scores`) at the peaks, sorted in decreasing order.

    Args:
        score: SobelNet output.
        num_features: slots per image (top-k).
        nms_size: odd NMS window (strict maxima survive).
        score_ratio: relative threshold in [0, 1).
        border: pixels removed at each image side.
        subpixel: refine each peak: ``"quadratic"`` (or True) the 2-D Taylor step (:func:`_subpixel_offsets`),
            False none.
        edge_ratio: > 0 drops edge-like peaks (:func:`edge_like`) before the top-k; 0 keeps every peak.
        activation: None, or an element-wise non-decreasing function (SobelNet's ``activate``): ``score`` is the
            map before it, and the keypoints are those of ``activation(score)`` (to float rounding: values the
            activation rounds to equal ones may tie there and not here), from ``activation`` at the NMS maxima and
            their 3x3 neighbourhoods only, not at every pixel (:func:`_survivors`).

    Shape:
        - score: :math:`(B, 1, H, W)`
        - Output: ``xy`` :math:`(B, N, 2)`, ``scores`` :math:`(B, N)`, ``mask`` :math:`(B, N)`

    Example:
        >>> score = torch.zeros(1, 1, 32, 32); score[0, 0, 10, 12] = 1.0; score[0, 0, 20, 5] = 0.5
        >>> kp = detect_keypoints(score, num_features=3, nms_size=3, border=4, subpixel=False)
        >>> kp.xy[kp.mask].tolist(), kp.scores.tolist(), kp.mask.tolist()
        ([[12.0, 10.0], [5.0, 20.0]], [[1.0, 0.5, 0.0]], [[True, True, False]])
    """
    check_image(score, "score map", value_range=None)
    if nms_size < 1 or nms_size % 2 == 0:
        raise ValueError(f"nms_size must be a positive odd number, got {nms_size}")
    if num_features < 1:
        raise ValueError(f"num_features must be >= 1, got {num_features}")
    if not 0.0 <= score_ratio < 1.0:
        raise ValueError(f"score_ratio must be in [0, 1), got {score_ratio}")
    if subpixel not in ("quadratic", True, False):
        raise ValueError(f"subpixel must be 'quadratic' (or True) or False, got {subpixel!r}")
    h, w = score.shape[-2:]
    flat = score.flatten(1)
    lo, hi = flat.amin(dim=1), flat.amax(dim=1)  # aminmax(dim=1) is ~20x slower on CPU (torch 2.13)
    if activation is None:
        scale = hi.clamp_min(1e-12)  # normalize_scores' divisor
        found = _survivors(score, scale, nms_size, score_ratio, border, DETECT_STRIP_PIXELS)
    else:  # a non-decreasing function's extremes are those of its argument's
        found = _survivors(score, None, nms_size, score_ratio, border, DETECT_STRIP_PIXELS)
        found, hi = _activated_survivors(found, hi, activation, score_ratio)
        lo, scale = activation(lo), hi.clamp_min(1e-12)
    # a flat map (no texture) has no peaks; max/min commute with the division by a positive scale
    no_contrast = (hi / scale - lo / scale) <= 1e-5
    found = [(c[:0], v[:0]) if flat else (c, v) for (c, v), flat in zip(found, no_contrast.tolist())]
    if edge_ratio > 0:
        found = [(c[keep], v[keep]) for b, (c, v) in enumerate(found)
                 for keep in [~edge_like(score[b : b + 1], c[None], edge_ratio, activation)[0]]]
    vals, idx = _top_survivors(found, num_features, score)
    mask = vals > 0
    xy = torch.stack([idx % w, idx // w], dim=-1).to(score.dtype)
    if subpixel:
        xy = xy + _subpixel_offsets(score, idx, w, scale, activation).to(score.dtype)
    xy = xy * mask[..., None]
    vals = vals * mask
    return Keypoints(xy, vals, mask)


def detect_with_conf(score: torch.Tensor, conf: dict[str, Any], activation: Activation = None) -> Keypoints:
    """:func:`detect_keypoints` with the detection options of a :data:`detector_default_conf`-style dict."""
    return detect_keypoints(score, conf["num_features"], conf["nms_size"], conf["score_ratio"], conf["border"],
                            conf["subpixel"], conf.get("edge_ratio", 0.0), activation)


def check_image_scales(scales: Any) -> tuple[float, ...]:
    """``image_scales`` as a tuple of floats; raises naming the problem (empty, not positive, repeated)."""
    try:
        out = tuple(float(v) for v in ((scales,) if isinstance(scales, (int, float)) else scales))
    except (TypeError, ValueError):
        raise ValueError(f"image_scales must be a sequence of positive numbers, got {scales!r}") from None
    if not out or any(not 0.0 < v <= 4.0 for v in out) or len(set(out)) != len(out):
        raise ValueError(f"image_scales must be distinct numbers in (0, 4], e.g. (1.0,) or (0.84, 0.6); got {scales!r}")
    return out


def image_levels(image: torch.Tensor, scales: tuple[float, ...]) -> list[tuple[int, torch.Tensor]]:
    r"""``(i, image resized by scales[i])`` for multi-scale extraction (:func:`~kornia_sobelnet.ops.rescale_image`,
    each level from the next larger one);
    a scale whose resized image would be under ``min_image_size`` (16 px) on a side is left out, and when all are,
    the image is used at its own size (level 0), so every image the networks accept gets keypoints."""
    h, w = image.shape[-2:]
    made: dict[int, torch.Tensor] = {}
    src = image
    for i in sorted(range(len(scales)), key=lambda j: -scales[j]):  # largest first: each level is resized from
        size = scaled_size(h, w, scales[i])  # the previous one when that is at least as large (half the pixels read)
        if min(size) < min_image_size:
            continue
        if src.shape[-2] < size[0] or src.shape[-1] < size[1]:
            src = image
        made[i] = src = rescale_image(src, size)
    return [(i, made[i]) for i in sorted(made)] or [(0, image)]


def description_levels(image: torch.Tensor, levels: list[tuple[int, torch.Tensor]], scales: tuple[float, ...],
                       describe_scale: float) -> list[tuple[int, torch.Tensor]]:
    r"""The images the keypoints of each level of :func:`image_levels` are described on: the levels themselves for
    ``describe_scale=1``, else for level ``i`` the image resized by ``describe_scale * scales[i]``
    (:func:`~kornia_sobelnet.ops.rescale_image`, from the smallest level image at least as large), which is a
    level's own image where the sizes agree (``image_scales=(1.0, 0.7071), describe_scale=0.7071``: the second
    level's image describes the first level's keypoints, one resize for both networks). A size under
    ``min_image_size`` keeps the level's own image. The keypoints' positions are mapped to whichever image
    describes them (:func:`~kornia_sobelnet.ops.image_to_level_xy`), so this changes what the descriptor sees
    (a coarser image, a wider context per map cell, a cheaper DesNet), not where the keypoints are.

    Example:
        >>> img = torch.rand(1, 1, 96, 128)
        >>> levels = image_levels(img, (1.0, 0.75))
        >>> [tuple(im.shape[-2:]) for _, im in description_levels(img, levels, (1.0, 0.75), 0.75)]
        [(72, 96), (54, 72)]
        >>> description_levels(img, levels, (1.0, 0.75), 0.75)[0][1] is levels[1][1]
        True
    """
    if describe_scale == 1.0:
        return levels
    h, w = image.shape[-2:]
    made = {tuple(im.shape[-2:]): im for _, im in levels}
    out = []
    for i, im in levels:
        size = scaled_size(h, w, describe_scale * scales[i])
        if min(size) < min_image_size:
            out.append((i, im))
            continue
        if size not in made:
            src = min((m for m in [image, *made.values()] if m.shape[-2] >= size[0] and m.shape[-1] >= size[1]),
                      key=lambda m: m.shape[-2] * m.shape[-1])
            made[size] = rescale_image(src, size)
        out.append((i, made[size]))
    return out


def merge_levels(found: list[tuple[int, Keypoints]], sizes: list[tuple[int, int]], image_size: tuple[int, int],
                 k: int) -> tuple[Keypoints, torch.Tensor]:
    r"""One set of ``k`` slots from the keypoints of several image scales: coordinates mapped to the original image
    (:func:`~kornia_sobelnet.ops.level_to_image_xy`), the ``k`` best normalised scores of all levels kept (each
    level's map is normalised by its own maximum, so the scores compare), and the level index of each slot (B, N)
    (0 for empty slots). A point found at two scales keeps both keypoints: their descriptors come from different
    scales."""
    xy = torch.cat([level_to_image_xy(kp.xy, size, image_size) for (_, kp), size in zip(found, sizes)], dim=1)
    scores = torch.cat([kp.scores for _, kp in found], dim=1)
    mask = torch.cat([kp.mask for _, kp in found], dim=1)
    level = torch.cat([torch.full_like(kp.mask, i, dtype=torch.long) for i, kp in found], dim=1)
    scores = torch.where(mask, scores, scores.new_full((), -1.0))  # empty slots last
    top, order = scores.topk(min(k, scores.shape[1]), dim=1)
    keep = mask.gather(1, order)
    pick = order[..., None].expand(-1, -1, 2)
    return (Keypoints(xy.gather(1, pick) * keep[..., None], top.clamp_min(0.0) * keep, keep),
            level.gather(1, order) * keep)


def detect_levels(levels: list[tuple[int, torch.Tensor]], image_size: tuple[int, int],
                  detect: Callable[[torch.Tensor, torch.Tensor | None], Keypoints], k: int,
                  mask: torch.Tensor | None = None) -> tuple[Keypoints, torch.Tensor]:
    """Keypoints and each slot's level (B, N) from the levels of :func:`image_levels`: ``detect(image, mask)`` on
    each level's image (``mask`` resized to it, nearest), then :func:`merge_levels` (one level at the image's own
    size: its keypoints as they are). Shared by :class:`SobelNetDetector` and the onnxruntime path."""
    found, sizes = [], []
    for i, img in levels:
        m = None if mask is None else F.interpolate(mask[:, :1].float(), size=img.shape[-2:], mode="nearest")
        found.append((i, detect(img, m)))
        sizes.append(tuple(img.shape[-2:]))
    if len(found) == 1 and sizes[0] == tuple(image_size):
        i, kp = found[0]
        return kp, torch.full_like(kp.mask, i, dtype=torch.long) * kp.mask
    return merge_levels(found, sizes, image_size, k)


def keypoint_laf_scales(kp: Keypoints, level: torch.Tensor | None, conf: dict[str, Any]) -> torch.Tensor:
    """(B, N) LAF scale of each slot: ``laf_scale / image_scales[level]`` (``laf_scale`` for one scale). Shared by
    :class:`SobelNetDetector` and the onnxruntime path."""
    if level is None:
        return torch.full_like(kp.scores, conf["laf_scale"])
    return kp.scores.new_tensor([conf["laf_scale"] / s for s in conf["image_scales"]])[level]


def keypoint_orientations(image: torch.Tensor, kp: Keypoints, level: torch.Tensor | None, conf: dict[str, Any]
                          ) -> torch.Tensor | None:
    """(B, N) orientations in degrees of the slots of ``kp`` found on ``image`` (``level``: index into
    ``conf["image_scales"]`` per slot, None for one scale), 0 in empty slots; None when ``conf["upright"]``. The
    intensity centroid over each slot's LAF circle, radius ``laf_scale / image_scale``
    (:func:`~kornia_sobelnet.ops.centroid_orientation`). Shared by :class:`SobelNetDetector` and the onnxruntime
    path."""
    if conf["upright"]:
        return None
    factor = None if level is None else kp.scores.new_tensor([1.0 / s for s in conf["image_scales"]])[level]
    ori = centroid_orientation(image, kp.xy, conf["laf_scale"], factor)
    return ori * kp.mask.to(ori.dtype)


def keypoint_lafs(kp: Keypoints, scale: torch.Tensor, ori: torch.Tensor | None = None) -> torch.Tensor:
    """(B, N, 2, 3) LAFs of the slots of ``kp``: scales (B, N), orientations (B, N) in degrees (None: 0), all-zero
    for empty slots."""
    lafs = laf_from_center_scale_ori(kp.xy, scale[..., None, None], None if ori is None else ori[..., None])
    return lafs * kp.mask[..., None, None].to(lafs.dtype)


class SobelNetDetector(nn.Module):
    r"""SobelNet + :func:`detect_keypoints` as a kornia detector: ``image -> (lafs, responses)``.

    Empty slots hold an all-zero LAF and a zero response, so :func:`kornia.feature.laf_is_filled` finds them.

    Args:
        sobelnet: the score network (random SobelNet when None).
        **conf: overrides of :data:`detector_default_conf`.

    Shape:
        - Input: :math:`(B, 1, H, W)`
        - Output: lafs :math:`(B, N, 2, 3)`, responses :math:`(B, N)`

    Example:
        >>> det = SobelNetDetector(num_features=100, nms_size=5).eval()
        >>> lafs, resp = det(torch.rand(2, 1, 64, 64))
        >>> lafs.shape, resp.shape
        (torch.Size([2, 100, 2, 3]), torch.Size([2, 100]))
    """

    def __init__(self, sobelnet: SobelNet | None = None, **conf: Any) -> None:
        super().__init__()
        self.conf = check_detector_conf({**detector_default_conf, **conf})
        self.sobelnet = sobelnet if sobelnet is not None else SobelNet()

    @property
    def multiscale(self) -> bool:
        """True unless ``image_scales`` is ``(1.0,)`` (the image at its own size only)."""
        return self.conf["image_scales"] != (1.0,)

    def keypoints(self, image: torch.Tensor, mask: torch.Tensor | None = None) -> Keypoints:
        """Keypoint slots of ``image``; where ``mask`` (B,1,H,W) is zero nothing is detected."""
        return self.detect(image, mask)[0]

    def detect(self, image: torch.Tensor, mask: torch.Tensor | None = None) -> tuple[Keypoints, torch.Tensor | None]:
        """:meth:`keypoints` and each slot's level: its index into ``image_scales`` (B, N) (None for one scale)."""
        self.check_input(image, mask)
        return self._detect_checked(image, mask)

    def _detect_checked(self, image: torch.Tensor, mask: torch.Tensor | None = None
                        ) -> tuple[Keypoints, torch.Tensor | None]:
        """:meth:`detect` of an image and mask that passed :meth:`check_input`."""
        if not self.multiscale:
            return self._detect_level(image, mask), None
        return self.detect_levels(image_levels(image, self.conf["image_scales"]), tuple(image.shape[-2:]), mask)

    def levels(self, image: torch.Tensor, mask: torch.Tensor | None = None) -> list[tuple[int, torch.Tensor]]:
        """The levels (:func:`image_levels`) of ``image`` for ``image_scales``, after :meth:`check_input` (before
        resizing: a bad image is named as the user gave it)."""
        self.check_input(image, mask)
        return image_levels(image, self.conf["image_scales"])

    def check_input(self, image: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """The checks of an image where it enters (:func:`~kornia_sobelnet.ops.check_image`: one pass over the
        pixels; its dtype against SobelNet's) and of ``mask`` (None or (B, 1, H, W) like ``image``); the levels and
        the networks behind them are not checked again."""
        check_image(image)
        check_dtype(image, self.sobelnet)
        if mask is not None and (mask.dim() != 4 or mask.shape[0] != image.shape[0]
                                 or mask.shape[-2:] != image.shape[-2:]):
            raise ValueError(f"mask must have shape {(image.shape[0], 1, *image.shape[-2:])}, got {tuple(mask.shape)}")

    def detect_levels(self, levels: list[tuple[int, torch.Tensor]], image_size: tuple[int, int],
                      mask: torch.Tensor | None = None) -> tuple[Keypoints, torch.Tensor]:
        """:meth:`detect` from the levels of :func:`image_levels` of a checked image (shared with the
        descriptor): :func:`detect_levels`."""
        return detect_levels(levels, image_size, self._detect_level, self.conf["num_features"], mask)

    def _detect_level(self, image: torch.Tensor, mask: torch.Tensor | None) -> Keypoints:
        """Keypoint slots of one level's image (checked where it entered)."""
        # never under a caller's autocast: bf16 / fp16 scores tie on plateaus, and the strict NMS drops such peaks
        # detection on the map before SobelNet's softplus, activated at the NMS maxima only (detect_keypoints): the
        # same keypoints without the activated map (~3 ms at 1075x806 on 2 CPU threads)
        self.sobelnet.exact_border = int(self.conf["border"])  # pad once only where no keypoint is taken
        with torch.autocast(device_type=image.device.type, enabled=False):
            logits = self.sobelnet.logits_unchecked(image)
        if logits.dtype in (torch.float16, torch.bfloat16):  # a half-precision SobelNet: coordinates need float32
            logits = logits.float()
        if mask is not None:  # a masked-out score 0 is softplus of the lowest float
            logits = logits.masked_fill(~(mask[:, :1] > 0), torch.finfo(logits.dtype).min)
        return detect_with_conf(logits, self.conf, self.sobelnet.activate)

    def laf_scales(self, kp: Keypoints, level: torch.Tensor | None) -> torch.Tensor:
        """(B, N) LAF scale of each slot (:func:`keypoint_laf_scales`)."""
        return keypoint_laf_scales(kp, level, self.conf)

    def orientations(self, image: torch.Tensor, kp: Keypoints, level: torch.Tensor | None) -> torch.Tensor | None:
        """(B, N) orientation in degrees of each slot (kornia's LAF convention, 0 for empty slots): the intensity
        centroid over the slot's LAF circle (:func:`~kornia_sobelnet.ops.centroid_orientation`); None when
        ``upright``."""
        return keypoint_orientations(image, kp, level, self.conf)

    def lafs(self, kp: Keypoints, level: torch.Tensor | None, ori: torch.Tensor | None = None) -> torch.Tensor:
        """(B, N, 2, 3) LAFs of the slots: centre, ``laf_scales`` and the orientations ``ori`` (:meth:`orientations`;
        None: 0); all-zero for empty slots."""
        return keypoint_lafs(kp, self.laf_scales(kp, level), ori)

    def forward(self, image: torch.Tensor, mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        kp, level = self.detect(image, mask)
        return self.lafs(kp, level, self.orientations(image, kp, level)), kp.scores
