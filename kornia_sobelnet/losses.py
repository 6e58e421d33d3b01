r"""Training losses: the Gaussian loss of SobelNet (Sec. III.C, eqs. 2-10) and the circle loss of DesNet (Sec. III.D).

One equation, one function; each docstring cites it. Choices where the paper is silent (also in docs/training.md):

* **Kernel sigma.** The paper gives only the radius r in {4, 6, 8}. We use a (2r+1)x(2r+1) Gaussian with
  ``sigma = sigma_ratio * r`` (default 0.5, so the kernel's rim weight is exp(-2) ~ 0.14): wide enough that a point
  on an edge "sees" the edge inside its window, narrow enough that the centre dominates.
* **Border padding** of the window sums: ``reflect`` by default, so a border point is not favoured by the zeros
  outside the image (``zeros`` is available).
* **Eq. (6) weights** are detached by default (``detach_weights``): they decide *which* corners matter, and
  letting gradient flow through them lets the network lower the loss by shrinking the weights of bad corners
  instead of improving them.
* **Corner NMS** window for the corner map: ``2r+1`` so that two corners never compete inside one window.
* **alpha** of eq. (3): relative Sobel threshold, default 0.1.
* **Mask before NMS.** Eq. (4) masks the corner map *after* NMS. Trained that way, SobelNet collapsed within 25
  steps on our data (loss -> 0, no keypoints, val/rep 0): maxima placed outside the edge mask suppress every
  corner inside it, and with no corner there is no loss. We therefore run the (non-strict) NMS on the masked
  Gaussian score (``mask_before_nms=True``, default), then apply eq. (4) as written; ``False`` is the literal order.
* **Floor and uniform weights.** Even so, eq. (6) weights each corner by its Gaussian score: a handful of perfect
  peaks take all the weight and the rest of the map is free to sink to exactly zero (softplus underflow), where it
  yields no corner and no loss -- the map collapsed again. ``floor`` (added to the scores inside the loss, default
  1e-3 in the configs) keeps empty regions finite, so a flat patch of an edge region is a plateau of corners whose
  loss is ~1, and ``uniform_weight`` (default 0.5 in the configs) mixes equal weights into eq. (6) so every corner
  counts. Both at 0 give the paper's formulas exactly.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import torch
import torch.nn.functional as F
from kornia.geometry.transform import warp_perspective

from .detector import _subpixel_offsets, detect_keypoints
from .ops import _running_max, sobel_magnitude

__all__ = [
    "gaussian_kernel",
    "gaussian_ratio",
    "gaussian_score",
    "corner_point_map",
    "edge_mask",
    "masked_corner_map",
    "gaussian_loss_point",
    "normalized_weights",
    "gaussian_loss",
    "warp_to",
    "cross_view_gaussian_loss",
    "multiscale_gaussian_loss",
    "score_distillation_loss",
    "circle_loss",
    "masked_circle_loss",
    "cross_level_pairs",
    "similarity_distillation_loss",
    "localisation_loss",
]


def gaussian_kernel(radius: int, sigma_ratio: float = 0.5, device=None, dtype=torch.float32) -> torch.Tensor:
    r"""(2r+1, 2r+1) Gaussian whose centre value is normalised to 1 (Fig. 3b, eq. 2)."""
    if radius < 1:
        raise ValueError(f"radius must be >= 1, got {radius}")
    x = torch.arange(-radius, radius + 1, device=device, dtype=dtype)
    sigma = sigma_ratio * radius
    g = torch.exp(-(x**2) / (2 * sigma**2))
    return g[:, None] * g[None, :]


def _window_sum(p: torch.Tensor, kernel: torch.Tensor, padding: str) -> torch.Tensor:
    """``sum_i w_i p_i`` over the ``kernel`` window around every point (stride 1, ``padding`` at the border).

    The Gaussian kernel is an outer product ``g g^T``, so the sum is two 1-D passes of ``2r + 1`` taps on shifted
    views (``4r + 2`` multiply-adds per point instead of ``(2r + 1)^2``, and no one-channel oneDNN convolution): the
    same numbers to float rounding (tested). Any other kernel: one 2-D convolution."""
    r = kernel.shape[-1] // 2
    mode = "constant" if padding == "zeros" else padding
    padded = F.pad(p, (r, r, r, r), mode=mode)
    kernel = kernel.to(p)
    g = kernel[r] / kernel[r, r].sqrt()
    if kernel.shape[0] != kernel.shape[1] or not torch.allclose(g[:, None] * g[None, :], kernel, rtol=1e-5, atol=1e-7):
        return F.conv2d(padded, kernel[None, None])
    h, w = p.shape[-2:]
    rows = padded[..., :, 0:w] * g[0]
    for i in range(1, 2 * r + 1):
        rows = rows + padded[..., :, i : i + w] * g[i]
    out = rows[..., 0:h, :] * g[0]
    for i in range(1, 2 * r + 1):
        out = out + rows[..., i : i + h, :] * g[i]
    return out


def gaussian_ratio(score: torch.Tensor, kernel: torch.Tensor, eps: float = 1e-8, padding: str = "reflect"
                   ) -> torch.Tensor:
    r"""The fraction shared by eqs. (2) and (5): :math:`\frac{w_c p_c}{\sum_{i\in R} w_i p_i + \varepsilon}`.

    The window R is the Gaussian kernel centred on each point (stride 1); :math:`w_c = 1`. For non-negative
    scores it lies in [0, 1] and equals 1 only for an isolated peak.

    Shape:
        - score: :math:`(B, 1, H, W)`, non-negative; kernel: :math:`(2r+1, 2r+1)`
        - Output: :math:`(B, 1, H, W)`
    """
    wc = kernel[kernel.shape[0] // 2, kernel.shape[1] // 2]
    return wc * score / (_window_sum(score, kernel, padding) + eps)


def gaussian_score(score: torch.Tensor, kernel: torch.Tensor, eps: float = 1e-8, padding: str = "reflect",
                   ratio: torch.Tensor | None = None) -> torch.Tensor:
    r"""Gaussian score, eq. (2): the fraction of :func:`gaussian_ratio` multiplied by :math:`p_{center}`
    (``ratio``: that fraction when already computed)."""
    return (gaussian_ratio(score, kernel, eps, padding) if ratio is None else ratio) * score


def corner_point_map(gauss_score: torch.Tensor, nms_size: int, mask: torch.Tensor | None = None) -> torch.Tensor:
    r"""Binary corner point map (Sec. III.C): local maxima of the Gaussian score after NMS, set to 1 if > 0.

    The NMS is non-strict (a point equal to its window's maximum survives), so a flat map is all "corners" and gets
    the highest loss instead of none. With ``mask`` (eq. 3) the NMS runs on the masked scores: a maximum outside
    the mask cannot suppress a corner inside it (see the module docstring).
    """
    gs = gauss_score if mask is None else gauss_score * mask
    return ((gs == _window_max(gs, nms_size)) & (gs > 0)).to(gauss_score.dtype)


def _window_max(x: torch.Tensor, size: int) -> torch.Tensor:
    """The maximum over the ``size x size`` window around every point (stride 1, the border not counted): exactly
    ``F.max_pool2d(x, size, 1, size // 2)`` (tested), as a row pass and a column pass of
    :func:`~kornia_sobelnet.ops._running_max` (``2 ceil(log2 size)`` elementwise maxima per point instead of
    ``size^2`` comparisons: the corner NMS windows are 9-17 px, 31 ms per 4 x 240 x 320 map with max_pool2d)."""
    r = size // 2
    x = F.pad(x, (r, r, r, r), value=float("-inf"))
    return _running_max(_running_max(x, size, -1), size, -2)


def edge_mask(image: torch.Tensor, alpha: float) -> torch.Tensor:
    r"""Mask of eq. (3): 1 where the Sobel edge of the image exceeds ``alpha * max`` (per image), else 0."""
    edge = sobel_magnitude(image)
    m = edge.flatten(1).amax(dim=1).view(-1, 1, 1, 1)
    return (edge > alpha * m).to(image.dtype)


def masked_corner_map(corners: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    r"""Eq. (4): ``corner_point_map * mask``."""
    return corners * mask


def gaussian_loss_point(score: torch.Tensor, kernel: torch.Tensor, eps: float = 1e-8, padding: str = "reflect",
                        ratio: torch.Tensor | None = None) -> torch.Tensor:
    r"""Gaussian loss of every point, eq. (5): :math:`1 - \frac{w_c p_c}{\sum_{i\in R} w_i p_i}` (``ratio``: the
    fraction of :func:`gaussian_ratio` when already computed)."""
    return 1.0 - (gaussian_ratio(score, kernel, eps, padding) if ratio is None else ratio)


def normalized_weights(gauss_score: torch.Tensor, corners: torch.Tensor, eps: float = 1e-8, detach: bool = True,
                       uniform: float = 0.0) -> torch.Tensor:
    r"""Eq. (6): Gaussian scores of the corner points normalised to sum to 1 per image (0 elsewhere).

    ``uniform`` in [0, 1] mixes in equal weights for every corner (0 = the paper's eq. 6 alone; see the module
    docstring for why the default training config uses 0.5).
    """
    gs = gauss_score.detach() if detach else gauss_score
    gs = gs * corners
    w = gs / (gs.flatten(1).sum(dim=1).view(-1, 1, 1, 1) + eps)
    if uniform > 0:
        w = (1 - uniform) * w + uniform * corners / (corners.flatten(1).sum(dim=1).view(-1, 1, 1, 1) + eps)
    return w


def gaussian_loss(loss_point: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    r"""Eq. (7): :math:`\sum_{i\in R} GLP_i \cdot weight_i` per image, shape (B,). Weights are 0 outside R."""
    return (loss_point * weights).flatten(1).sum(dim=1)


def warp_to(x: torch.Tensor, h: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    r"""Warp maps ``x`` (B, C, H, W) by homographies ``h`` (B, 3, 3) into a ``size`` = (H, W) frame (bilinear)."""
    return warp_perspective(x, h, size, mode="bilinear", padding_mode="zeros", align_corners=True)


def cross_view_gaussian_loss(
    score0: torch.Tensor,
    score1: torch.Tensor,
    h_01: torch.Tensor,
    image0: torch.Tensor,
    image1: torch.Tensor,
    radius: int,
    alpha: float = 0.1,
    sigma_ratio: float = 0.5,
    nms_size: int | None = None,
    padding: str = "reflect",
    detach_weights: bool = True,
    mask_before_nms: bool = True,
    uniform_weight: float = 0.0,
    floor: float = 0.0,
    valid0: torch.Tensor | None = None,
    valid1: torch.Tensor | None = None,
    eps: float = 1e-8,
) -> torch.Tensor:
    r"""GL_OSP + GL_TSP of eqs. (8)-(9) for one radius: each view's loss at the corners of the *other* view.

    OSP = ``score0`` (original), TSP = ``score1`` (transformed), ``h_01`` maps view 0 to view 1. TSP-T (TSP warped
    into view 0) gives the corner set R1 at which OSP's point losses (eq. 5) are weighted (eq. 6) and summed (eq. 8);
    OSP-T gives R2 for TSP (eq. 9). Corner maps are masked by the Sobel edges (eq. 3-4) of the image they are
    evaluated in and by the valid (shared-view) masks. Returns the mean over the batch.
    """
    k = gaussian_kernel(radius, sigma_ratio, score0.device, score0.dtype)
    score0, score1 = score0 + floor, score1 + floor
    nms = nms_size or 2 * radius + 1
    size0, size1 = score0.shape[-2:], score1.shape[-2:]
    tsp_t = warp_to(score1, torch.linalg.inv(h_01), size0)
    osp_t = warp_to(score0, h_01, size1)
    total = score0.new_zeros(())
    for score, other_t, image, valid in ((score0, tsp_t, image0, valid0), (score1, osp_t, image1, valid1)):
        with torch.no_grad():
            mask = edge_mask(image, alpha)
            if valid is not None:
                mask = mask * valid
            gs_other = gaussian_score(other_t.detach(), k, eps, padding)
            corners = corner_point_map(gs_other, nms, mask if mask_before_nms else None)
            corners = masked_corner_map(corners, mask)
        ratio = gaussian_ratio(score, k, eps, padding)  # shared by eqs. (2) and (5): one window sum, not two
        weights = normalized_weights(gaussian_score(score, k, ratio=ratio), corners, eps, detach_weights,
                                     uniform_weight)
        total = total + gaussian_loss(gaussian_loss_point(score, k, ratio=ratio), weights).mean()
    return total


def multiscale_gaussian_loss(score0: torch.Tensor, score1: torch.Tensor, h_01: torch.Tensor, image0: torch.Tensor,
                             image1: torch.Tensor, radii: Sequence[int] = (4, 6, 8), **kwargs) -> torch.Tensor:
    r"""Eq. (10): :math:`GL\_final = \sum_{r \in \{4,6,8\}} GL\_OSP_r + GL\_TSP_r`."""
    return sum(cross_view_gaussian_loss(score0, score1, h_01, image0, image1, r, **kwargs) for r in radii)


def score_distillation_loss(student_logits: torch.Tensor, teacher_logits: torch.Tensor,
                            activate: Callable[[torch.Tensor], torch.Tensor] = F.softplus,
                            valid: torch.Tensor | None = None, eps: float = 1e-3) -> torch.Tensor:
    r"""Teach a light SobelNet the score map of a trained one (not in the paper; the ``fast`` configuration).

    With :math:`t = act(x_t)`, :math:`s = act(x_s)` and the floor :math:`e = \epsilon \max t` per image (``eps`` =
    1e-3, the detector's ``score_ratio`` below which detection discarded a response when the shipped SobelNets were
    trained), the loss is

    .. math:: \mathrm{mean}_{t > e} |x_s - x_t| + \mathrm{mean}_{t \le e} \max(0, \log s - \log e)

    where the teacher responds, the student copies its logits (no saturated softplus in the way of the gradient);
    elsewhere it only has to stay below the floor. The two means are balanced, so the few responding pixels count
    as much as the large background. Earlier variants on normalised or raw maps let the student win by growing one
    peak or by predicting zero everywhere (docs/training.md).

    Args:
        student_logits: :meth:`SobelNet.logits` of the network being trained.
        teacher_logits: the frozen teacher's logits for the same images (no gradient flows into them).
        activate: the final activation of both networks (:meth:`SobelNet.activate`).
        valid: where the images hold content (warped views have empty corners); None = everywhere.
        eps: floor relative to the teacher's per-image maximum.

    Shape:
        - student_logits, teacher_logits, valid: :math:`(B, 1, H, W)`
        - Output: scalar
    """
    xt = teacher_logits.detach()
    t = activate(xt)
    e = eps * t.flatten(1).amax(dim=1).clamp_min(1e-12).view(-1, 1, 1, 1)
    valid = torch.ones_like(t) if valid is None else (valid > 0).to(t.dtype)
    fg = (t > e).to(t.dtype) * valid
    bg = valid - fg
    d_fg = (student_logits - xt).abs()
    d_bg = F.relu(torch.log(activate(student_logits).clamp_min(1e-30)) - torch.log(e))
    return (d_fg * fg).sum() / fg.sum().clamp_min(1.0) + (d_bg * bg).sum() / bg.sum().clamp_min(1.0)


def circle_loss(sim: torch.Tensor, m: float = 0.1, gamma: float = 1.0) -> torch.Tensor:
    r"""Circle loss (Sun et al. 2020, eq. 6 there) on an (N, N) similarity matrix whose diagonal holds the positives.

    For each anchor (row, and column: both directions), with its positive :math:`s_p` and negatives :math:`s_n`:
    :math:`\log\big(1 + \sum_n e^{\gamma \alpha_n (s_n - \Delta_n)} \, e^{-\gamma \alpha_p (s_p - \Delta_p)}\big)`,
    :math:`\alpha_p = [1 + m - s_p]_+`, :math:`\alpha_n = [s_n + m]_+` (treated as constants, as in the authors'
    code), :math:`\Delta_p = 1 - m`, :math:`\Delta_n = m`. Returns the mean over the 2N anchors.
    The paper uses ``m = 0.1``, ``gamma = 1`` (Sec. III.D). The formula itself: :func:`masked_circle_loss`.
    """
    if sim.dim() != 2 or sim.shape[0] != sim.shape[1]:
        raise ValueError(f"circle_loss needs a square (N, N) similarity matrix, got {tuple(sim.shape)}")
    return masked_circle_loss(sim, torch.eye(sim.shape[0], dtype=torch.bool, device=sim.device), m=m, gamma=gamma)


def masked_circle_loss(sim: torch.Tensor, positive: torch.Tensor, ignore: torch.Tensor | None = None,
                       m: float = 0.1, gamma: float = 1.0) -> torch.Tensor:
    r"""The circle loss of :func:`circle_loss` (Sec. III.D) on an (R, C) similarity matrix with the positives where
    ``positive`` (R, C) is true, at most one per row and per column. Every row and every column that holds a
    positive is an anchor; its negatives are the entries of its row / column that are neither positive nor in
    ``ignore`` (R, C) (pairs that are neither: e.g. one point described at two scales). Returns the mean over the
    anchors (0 when there is none). :func:`circle_loss` is the square case with the diagonal as positives.

    Shape:
        - sim, positive, ignore: :math:`(R, C)`
        - Output: scalar

    Example:
        >>> sim = torch.tensor([[0.9, 0.1, 0.8], [0.2, 0.95, 0.0]])
        >>> pos = torch.tensor([[True, False, False], [False, True, False]])
        >>> ign = torch.tensor([[False, False, True], [False, False, False]])  # (0, 2): the same point elsewhere
        >>> bool(masked_circle_loss(sim, pos, ign) < masked_circle_loss(sim, pos))
        True
    """
    if sim.dim() != 2 or positive.shape != sim.shape or (ignore is not None and ignore.shape != sim.shape):
        raise ValueError(f"masked_circle_loss needs (R, C) similarities and masks of the same shape, got "
                         f"{tuple(sim.shape)}, {tuple(positive.shape)}"
                         + ("" if ignore is None else f", {tuple(ignore.shape)}"))
    positive = positive.bool()
    if bool((positive.sum(0) > 1).any()) or bool((positive.sum(1) > 1).any()):
        raise ValueError("masked_circle_loss: at most one positive per row and per column")
    excluded = positive if ignore is None else positive | ignore.bool()
    losses = []
    for s, pos, exc in ((sim, positive, excluded), (sim.t(), positive.t(), excluded.t())):
        anchor = pos.any(1)
        if not bool(anchor.any()):
            continue
        s, pos, exc = s[anchor], pos[anchor], exc[anchor]
        sp = (s * pos).sum(1)
        ap = (1 + m - sp.detach()).clamp_min(0)
        an = (s.detach() + m).clamp_min(0)
        logit_p = -gamma * ap * (sp - (1 - m))
        logit_n = (gamma * an * (s - m)).masked_fill(exc, float("-inf"))
        has_neg = ~exc.all(1)  # an anchor without negatives has no loss (logsumexp of nothing)
        lse = torch.where(has_neg[:, None], logit_n, torch.zeros_like(logit_n)).logsumexp(1)
        losses.append(torch.where(has_neg, F.softplus(lse + logit_p), torch.zeros_like(sp)))
    if not losses:
        return sim.sum() * 0.0
    return torch.cat(losses).mean()


def cross_level_pairs(local_scale: torch.Tensor, ratio: float) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Positives and ignored pairs of :func:`masked_circle_loss` for N points seen in two views at two image scales
    each (not in the paper: the multi-scale feature's levels, 1 and ``ratio`` < 1), rows ``[view 0 at 1; view 0 at
    ratio]``, columns ``[view 1 at 1; view 1 at ratio]``, point ``i`` at row / column ``i`` and ``N + i``.

    Point ``i`` appears ``local_scale[i]`` times as large in view 1 (:func:`~kornia_sobelnet.metrics.
    homography_local_scale`); the level pair ``(a, b)`` sees it at the size ratio ``s * ratio^b / ratio^a``. The
    pairs of levels whose ratio is nearest to 1 (in log) are its positives, as mutual nearest neighbours should
    pair it at inference; its other level pairs are ignored (the same point, at a scale the feature would not
    match it at), and every pair of two different points is a negative, the other level's included.

    Shape:
        - local_scale: :math:`(N,)`
        - Output: ``positive``, ``ignore``: :math:`(2N, 2N)` bool

    Example:
        >>> pos, ign = cross_level_pairs(torch.tensor([1.0, 1.6]), 2 / 3)
        >>> pos.nonzero().tolist()  # point 0: same levels; point 1 (1.6x larger in view 1): view 1's coarser level
        [[0, 0], [1, 3], [2, 2]]
    """
    if not 0.0 < ratio < 1.0:
        raise ValueError(f"cross_level_pairs: ratio must be in (0, 1), got {ratio}")
    if local_scale.dim() != 1 or not bool((local_scale > 0).all()):
        raise ValueError(f"cross_level_pairs: local_scale must be (N,) positive, got shape {tuple(local_scale.shape)}")
    n = local_scale.shape[0]
    log_s, log_r = local_scale.double().log(), math.log(ratio)
    combos = [(a, b) for a in (0, 1) for b in (0, 1)]
    cost = torch.stack([(log_s + (b - a) * log_r).abs() for a, b in combos], 1)  # (N, 4)
    best = cost <= cost.min(1, keepdim=True).values + 1e-9
    positive = torch.zeros(2 * n, 2 * n, dtype=torch.bool, device=local_scale.device)
    same = torch.zeros_like(positive)
    idx = torch.arange(n, device=local_scale.device)
    for k, (a, b) in enumerate(combos):
        positive[a * n + idx, b * n + idx] = best[:, k]
        same[a * n + idx, b * n + idx] = True
    return positive, same & ~positive


def similarity_distillation_loss(student: torch.Tensor, teacher: torch.Tensor, temperature: float = 0.1
                                 ) -> torch.Tensor:
    r"""Relational distillation of descriptors (not in the paper; the ``model.teacher`` option).

    With the student's similarity matrix :math:`S = f_0 f_1^T` and the teacher's :math:`T = t_0 t_1^T` over the
    same N sampled point pairs (both (N, N), rows = view 0), each row and each column of :math:`T / \tau` and
    :math:`S / \tau` is a distribution over candidate partners; the loss is the mean KL divergence
    :math:`\mathrm{KL}(\mathrm{softmax}(T/\tau) \| \mathrm{softmax}(S/\tau))` over the 2N rows and columns.
    The student learns *which points the teacher finds alike*, so the teacher's dimension (ALIKED / DISK 128,
    XFeat 64) need not be DesNet's, and the loss is 0 exactly when the two matrices agree up to a per-row shift.

    Shape:
        - student, teacher: :math:`(N, N)` similarities (teacher: no gradient)
        - Output: scalar
    """
    if student.shape != teacher.shape or student.dim() != 2:
        raise ValueError(f"similarity matrices must have one 2-D shape, got {tuple(student.shape)} and "
                         f"{tuple(teacher.shape)}")
    t = teacher.detach() / temperature
    s = student / temperature
    rows = F.kl_div(F.log_softmax(s, dim=1), F.log_softmax(t, dim=1), log_target=True, reduction="batchmean")
    cols = F.kl_div(F.log_softmax(s, dim=0).t(), F.log_softmax(t, dim=0).t(), log_target=True, reduction="batchmean")
    return 0.5 * (rows + cols)


def localisation_loss(score0: torch.Tensor, score1: torch.Tensor, h_01: torch.Tensor,
                      valid1: torch.Tensor | None = None, num_features: int = 256, nms_size: int = 5,
                      radius: float = 2.0, border: int = 8) -> torch.Tensor:
    r"""Sub-pixel consistency of the detections across a pair (not in the paper): the Gaussian loss asks for peaks,
    never for peaks that land on the same sub-pixel point in both views, which is what MMA@1 measures.

    The ``num_features`` best peaks of each view are found as at inference (:func:`~kornia_sobelnet.detector.
    detect_keypoints`: threshold-free strict NMS, border) and refined by the detector's own 2-D Newton step, with
    gradients through the refinement only. Each refined peak ``x0`` of view 0 is mapped by ``h_01``; where a peak
    ``q`` of view 1 lies within ``radius`` px of it (inside ``valid1``), the loss is the mean distance between
    ``h_01(x0)`` and ``q``'s refined position, in pixels.

    Shape:
        - score0, score1: :math:`(B, 1, H, W)`, non-negative; h_01: :math:`(B, 3, 3)`; valid1: :math:`(B, 1, H, W)`
        - Output: scalar (0 with a zero gradient when no pair is found)
    """
    from kornia.geometry.linalg import transform_points

    b, _, h, w = score0.shape

    def refined(score: torch.Tensor):
        with torch.no_grad():
            kp = detect_keypoints(score.detach(), num_features, nms_size, 0.0, border, subpixel=False)
            idx = (kp.xy[..., 1] * w + kp.xy[..., 0]).round().long()
            scale = score.detach().flatten(1).amax(dim=1).clamp_min(1e-12)
        return kp.xy + _subpixel_offsets(score, idx, w, scale).to(score.dtype), kp.mask

    x0, m0 = refined(score0)
    x1, m1 = refined(score1)
    y = transform_points(h_01, x0)
    with torch.no_grad():
        d = torch.cdist(y.detach(), x1.detach()) + (~m1[:, None, :]) * 1e6  # (B, K0, K1)
        dist, j = d.min(dim=2)
        ok = m0 & (dist <= radius)
        if valid1 is not None:
            yi = y.detach().round().long()
            inside = (yi[..., 0] >= 0) & (yi[..., 0] < w) & (yi[..., 1] >= 0) & (yi[..., 1] < h)
            flat = (yi[..., 1].clamp(0, h - 1) * w + yi[..., 0].clamp(0, w - 1))
            ok &= inside & (valid1.flatten(1).gather(1, flat) > 0.5)
    if not bool(ok.any()):
        return (score0.sum() + score1.sum()) * 0.0
    partner = x1.gather(1, j[..., None].expand(-1, -1, 2))
    return (y - partner).norm(dim=-1)[ok].mean()
