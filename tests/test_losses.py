import math

import pytest
import torch

from kornia_sobelnet.losses import (
    circle_loss,
    cross_level_pairs,
    masked_circle_loss,
    score_distillation_loss,
    corner_point_map,
    cross_view_gaussian_loss,
    edge_mask,
    gaussian_kernel,
    gaussian_loss,
    gaussian_loss_point,
    gaussian_score,
    multiscale_gaussian_loss,
    normalized_weights,
    warp_to,
)
from kornia_sobelnet.ops import sobel_magnitude


def _blob(h, w, cy, cx, sigma):
    y, x = torch.meshgrid(torch.arange(h).float(), torch.arange(w).float(), indexing="ij")
    return torch.exp(-((y - cy) ** 2 + (x - cx) ** 2) / (2 * sigma**2))[None, None]


def _square_image(h=64, w=64, y0=20, x0=20):
    img = torch.zeros(1, 1, h, w)
    img[..., y0:, x0:] = 1.0  # a corner at (y0, x0) with edges going right and down
    return img


class TestGaussianScore:
    def test_kernel_centre_is_one(self):
        k = gaussian_kernel(6)
        assert k.shape == (13, 13) and float(k[6, 6]) == 1.0 and float(k.max()) == 1.0
        assert math.isclose(float(k[6, 12]), math.exp(-2.0), rel_tol=1e-5)  # sigma = r / 2

    def test_sharp_peak_beats_mass_spread_along_edge(self):
        k = gaussian_kernel(4)
        peak = torch.zeros(1, 1, 32, 32)
        peak[..., 16, 16] = 9.0
        edge = torch.zeros(1, 1, 32, 32)
        edge[..., 16, 12:21] = 1.0  # the same mass (9) along a 9 px edge
        gs_peak, gs_edge = gaussian_score(peak, k), gaussian_score(edge, k)
        assert float(gs_peak[..., 16, 16]) > 5 * float(gs_edge[..., 16, 16])
        lp_peak, lp_edge = gaussian_loss_point(peak, k), gaussian_loss_point(edge, k)
        assert float(lp_peak[..., 16, 16]) < 1e-6 < 0.5 < float(lp_edge[..., 16, 16])

    def test_corner_scores_higher_than_edge_on_sobel_map(self):
        """Fig. 3c/d: with a score map equal to the Sobel edges of a square, the corner has the best score."""
        p = sobel_magnitude(_square_image())
        for r in (4, 6, 8):
            gs = gaussian_score(p, gaussian_kernel(r))
            corner = float(gs[..., 19:21, 19:21].max())
            mid_edge = float(gs[..., 19:21, 40:44].max())
            assert corner > mid_edge, f"r={r}: corner {corner} <= edge {mid_edge}"

    def test_zero_mass_no_nan(self):
        z = torch.zeros(2, 1, 32, 32, requires_grad=True)
        img = torch.rand(2, 1, 32, 32)
        h = torch.eye(3).expand(2, 3, 3).clone()
        loss = multiscale_gaussian_loss(z, z, h, img, img)
        assert torch.isfinite(loss)
        loss.backward()
        assert bool(torch.isfinite(z.grad).all())
        assert bool(torch.isfinite(gaussian_loss_point(torch.zeros(1, 1, 16, 16), gaussian_kernel(4))).all())


class TestCornerMapAndWeights:
    def test_flat_map_is_all_corners(self):
        flat = torch.ones(1, 1, 20, 20)
        assert bool((corner_point_map(flat, 5) == 1).all())

    def test_mask_before_nms_keeps_corner_inside_mask(self):
        gs = torch.zeros(1, 1, 20, 20)
        gs[..., 10, 10] = 1.0  # a strong maximum outside the mask
        gs[..., 10, 12] = 0.5  # a weaker one inside
        mask = torch.zeros_like(gs)
        mask[..., :, 12:] = 1
        assert corner_point_map(gs, 5)[..., 10, 12] == 0  # suppressed by the masked-out peak
        assert corner_point_map(gs, 5, mask)[..., 10, 12] == 1

    def test_edge_mask_threshold(self):
        img = _square_image()
        m = edge_mask(img, 0.5)
        assert m[..., 30, 19:21].sum() == 2 and m[..., 40, 40] == 0 and m[..., 5, 5] == 0

    def test_weights_normalised(self):
        gs = torch.rand(2, 1, 16, 16)
        corners = (torch.rand(2, 1, 16, 16) > 0.9).float()
        w = normalized_weights(gs, corners)
        torch.testing.assert_close(w.flatten(1).sum(1), torch.ones(2))
        assert bool((w[corners == 0] == 0).all())
        lp = torch.full_like(gs, 0.25)
        torch.testing.assert_close(gaussian_loss(lp, w), torch.full((2,), 0.25))


class TestCrossView:
    def test_warp_roundtrip(self):
        x = _blob(48, 64, 24, 30, 3.0)
        h = torch.tensor([[[0.95, 0.05, 3.0], [-0.04, 1.02, -2.0], [1e-4, 0.0, 1.0]]])
        back = warp_to(warp_to(x, h, (48, 64)), torch.linalg.inv(h), (48, 64))
        err = (back - x)[..., 10:-10, 10:-10].abs()
        assert float(err.max()) < 0.05 and float(err.mean()) < 0.005  # two bilinear resamplings of a 3 px blob

    def test_gradient_moves_blurred_peak_to_corner(self):
        """View 1 has a sharp peak at the corner; view 0's blurred peak, 3 px off, moves onto it."""
        img = _square_image(48, 48, 24, 24)
        target = torch.zeros(1, 1, 48, 48)
        target[..., 24, 24] = 1.0
        logits = torch.log(_blob(48, 48, 24, 27, 3.0) + 1e-3).requires_grad_(True)
        opt = torch.optim.Adam([logits], lr=0.05)
        h = torch.eye(3)[None]
        start = float(torch.exp(logits.detach())[..., 24, 24] / torch.exp(logits.detach())[..., 24, 27])
        for _ in range(60):
            opt.zero_grad()
            loss = cross_view_gaussian_loss(torch.exp(logits), target, h, img, img, radius=4, alpha=0.1)
            loss.backward()
            opt.step()
        p = torch.exp(logits.detach())
        assert start < 1.0 < float(p[..., 24, 24] / p[..., 24, 27])
        yx = divmod(int(p.flatten().argmax()), 48)
        assert yx == (24, 24)

    def test_literal_eq4_order_available(self):
        img = _square_image()
        s = torch.rand(1, 1, 64, 64)
        h = torch.eye(3)[None]
        a = cross_view_gaussian_loss(s, s, h, img, img, radius=4, mask_before_nms=False)
        b = cross_view_gaussian_loss(s, s, h, img, img, radius=4, mask_before_nms=True)
        assert torch.isfinite(a) and torch.isfinite(b)


def _circle_reference(sim, m, gamma):
    n = sim.shape[0]
    out = []
    for s in (sim, sim.t()):
        for i in range(n):
            sp = float(s[i, i])
            ap = max(0.0, 1 + m - sp)
            acc = 0.0
            for j in range(n):
                if j == i:
                    continue
                sn = float(s[i, j])
                an = max(0.0, sn + m)
                acc += math.exp(gamma * an * (sn - m))
            out.append(math.log(1 + acc * math.exp(-gamma * ap * (sp - (1 - m)))))
    return sum(out) / len(out)


class TestCircleLoss:
    def test_matches_loop_reference(self):
        for gamma, m in ((1.0, 0.1), (32.0, 0.25)):
            f0 = torch.nn.functional.normalize(torch.randn(40, 16), dim=1)
            f1 = torch.nn.functional.normalize(f0 + 0.5 * torch.randn(40, 16), dim=1)
            sim = (f0 @ f1.T).double()
            assert math.isclose(float(circle_loss(sim, m, gamma)), _circle_reference(sim, m, gamma), rel_tol=1e-9)

    def test_better_descriptors_lower_loss(self):
        f = torch.nn.functional.normalize(torch.randn(40, 32), dim=1)
        good = circle_loss(f @ f.T, 0.1, 16.0)
        bad = circle_loss(f @ torch.nn.functional.normalize(torch.randn(40, 32), dim=1).T, 0.1, 16.0)
        assert float(good) < float(bad)

    def test_gradient_and_small_n(self):
        sim = torch.rand(5, 5, requires_grad=True)
        circle_loss(sim).backward()
        assert bool(torch.isfinite(sim.grad).all())
        assert float(circle_loss(torch.ones(1, 1))) == 0.0


class TestMaskedCircleLoss:
    def test_the_diagonal_with_nothing_ignored_is_circle_loss(self):
        f0 = torch.nn.functional.normalize(torch.randn(30, 16), dim=1)
        f1 = torch.nn.functional.normalize(f0 + 0.5 * torch.randn(30, 16), dim=1)
        sim = (f0 @ f1.T).double()
        eye = torch.eye(30, dtype=torch.bool)
        assert math.isclose(float(masked_circle_loss(sim, eye)), _circle_reference(sim, 0.1, 1.0), rel_tol=1e-9)

    def test_positives_off_the_diagonal_and_rectangular(self):
        # the same pairs with the columns permuted: the square case's loss
        f0 = torch.nn.functional.normalize(torch.randn(6, 8), dim=1)
        f1 = torch.nn.functional.normalize(f0 + 0.3 * torch.randn(6, 8), dim=1)
        perm = torch.tensor([3, 0, 5, 1, 4, 2])
        sim = f0 @ f1[perm].T
        pos = torch.zeros(6, 6, dtype=torch.bool)
        pos[perm, torch.arange(6)] = True
        torch.testing.assert_close(masked_circle_loss(sim, pos), circle_loss(f0 @ f1.T))
        # two more columns without a positive: negatives of every row, anchors of nothing (the formula by hand)
        extra = torch.cat([sim, torch.rand(6, 2)], 1).double()
        mask = torch.cat([pos, torch.zeros(6, 2, dtype=torch.bool)], 1)
        m, out = 0.1, []
        for s_, p_ in ((extra, mask), (extra.T, mask.T)):
            for row, prow in zip(s_.tolist(), p_.tolist()):
                if not any(prow):
                    continue
                sp = row[prow.index(True)]
                acc = sum(math.exp(max(v + m, 0) * (v - m)) for v, q in zip(row, prow) if not q)
                out.append(math.log(1 + acc * math.exp(-max(1 + m - sp, 0) * (sp - (1 - m)))))
        assert len(out) == 12
        assert math.isclose(float(masked_circle_loss(extra, mask)), sum(out) / len(out), rel_tol=1e-9)

    def test_an_ignored_pair_is_no_negative(self):
        sim = torch.tensor([[0.9, 0.2, 0.85], [0.1, 0.9, 0.0]])
        pos = torch.tensor([[True, False, False], [False, True, False]])
        ign = torch.zeros_like(pos)
        ign[0, 2] = True  # the near-positive (0, 2) would be a hard negative
        assert float(masked_circle_loss(sim, pos, ign)) < float(masked_circle_loss(sim, pos))
        # ignoring every entry of column 2 (which holds no positive, so it is no anchor) equals dropping it
        ign[1, 2] = True
        torch.testing.assert_close(masked_circle_loss(sim, pos, ign), masked_circle_loss(sim[:, :2], pos[:, :2]))

    def test_gradient_no_anchor_and_errors(self):
        sim = torch.rand(4, 6, requires_grad=True)
        pos = torch.zeros(4, 6, dtype=torch.bool)
        pos[0, 1] = pos[2, 5] = True
        masked_circle_loss(sim, pos).backward()
        assert bool(torch.isfinite(sim.grad).all()) and float(sim.grad.abs().sum()) > 0
        assert float(masked_circle_loss(torch.rand(3, 3), torch.zeros(3, 3, dtype=torch.bool))) == 0.0
        only = torch.ones(1, 1, dtype=torch.bool)  # a positive with no negative: no loss, no NaN
        assert float(masked_circle_loss(torch.rand(1, 1), only)) == 0.0
        with pytest.raises(ValueError, match="at most one positive"):
            masked_circle_loss(torch.rand(2, 2), torch.ones(2, 2, dtype=torch.bool))
        with pytest.raises(ValueError, match="same shape"):
            masked_circle_loss(torch.rand(2, 3), torch.zeros(2, 2, dtype=torch.bool))


class TestCrossLevelPairs:
    def test_each_point_is_positive_at_its_nearest_level_pair(self):
        r = 2 / 3
        scale = torch.tensor([1.0, 1.6, 1 / 1.6, 1.2, 2.3])
        pos, ign = cross_level_pairs(scale, r)
        n = 5
        # rows [view 0 at 1; view 0 at r], columns [view 1 at 1; view 1 at r]
        assert pos[0, 0] and pos[n, n] and pos[0].sum() == 1 and pos[n].sum() == 1  # no scale change: same levels
        assert pos[1, n + 1] and pos[1].sum() == 1 and not pos[n + 1].any()  # 1.6x larger in view 1: its level r
        assert pos[n + 2, 2] and not pos[2].any()  # 1.6x smaller: view 0's level r with view 1's full level
        assert pos[3, 3] and pos[n + 3, n + 3]  # 1.2x: |log 1.2| < |log 0.8|, the same levels
        assert pos[4, n + 4]  # 2.3x: the coarser level is nearest (2.3 * 2/3 = 1.53)
        # ignored: exactly the same point's other level pairs; every pair of two points is a negative
        for i in range(n):
            cells = [(a * n + i, b * n + i) for a in (0, 1) for b in (0, 1)]
            assert all(bool(pos[c]) != bool(ign[c]) for c in cells)
        other = ~torch.eye(n, dtype=torch.bool).repeat(2, 2)
        assert not (pos | ign)[other].any()
        # usable by the loss: at most one positive per row and column
        assert pos.sum(0).max() <= 1 and pos.sum(1).max() <= 1
        sim = torch.nn.functional.normalize(torch.randn(2 * n, 8), dim=1) @ torch.nn.functional.normalize(
            torch.randn(2 * n, 8), dim=1).T
        assert torch.isfinite(masked_circle_loss(sim, pos, ign))

    def test_errors_name_the_problem(self):
        with pytest.raises(ValueError, match="ratio must be in"):
            cross_level_pairs(torch.ones(3), 1.5)
        with pytest.raises(ValueError, match="positive"):
            cross_level_pairs(torch.tensor([1.0, 0.0]), 0.5)


class TestScoreDistillation:
    def test_zero_for_the_teacher_and_scale_aware(self):
        xt = 4 * torch.randn(2, 1, 16, 16)
        assert float(score_distillation_loss(xt, xt)) == 0.0
        assert float(score_distillation_loss(xt + 3.0, xt)) > 1.0  # a student 3 logits above is not the teacher

    def test_degenerate_students_cost_a_lot(self):
        """Zero everywhere, or one huge peak: the traps of distilling normalised / raw maps."""
        xt = 4 * torch.randn(1, 1, 32, 32)
        zero = torch.full_like(xt, -60.0)
        peak = zero.clone()
        peak[..., 5, 5] = 1e3
        close = xt + 0.1 * torch.randn_like(xt)
        good = float(score_distillation_loss(close, xt))
        assert good < 0.2
        assert float(score_distillation_loss(zero, xt)) > 10 * good
        assert float(score_distillation_loss(peak, xt)) > 10 * good

    def test_gradient_reaches_a_saturated_student(self):
        xs = torch.full((1, 1, 8, 8), -60.0, requires_grad=True)  # softplus(-60) ~ 1e-26: no gradient through it
        xt = torch.randn(1, 1, 8, 8)
        score_distillation_loss(xs, xt).backward()
        assert float(xs.grad.abs().sum()) > 0.1

    def test_valid_mask(self):
        xt, xs = torch.randn(1, 1, 8, 8), torch.randn(1, 1, 8, 8, requires_grad=True)
        valid = torch.zeros(1, 1, 8, 8)
        valid[..., :4, :] = 1.0
        score_distillation_loss(xs, xt, valid=valid).backward()
        assert bool(torch.isfinite(xs.grad).all()) and float(xs.grad[..., 4:, :].abs().sum()) == 0.0


def test_similarity_distillation_loss():
    from kornia_sobelnet.losses import similarity_distillation_loss

    torch.manual_seed(0)
    t = torch.nn.functional.normalize(torch.randn(12, 64), dim=1)
    t_sim = t @ t.T
    assert float(similarity_distillation_loss(t_sim, t_sim)) == pytest.approx(0.0, abs=1e-6)
    assert float(similarity_distillation_loss(t_sim + 0.3, t_sim)) == pytest.approx(0.0, abs=1e-5)  # shift-free
    s0 = torch.nn.functional.normalize(torch.randn(12, 128), dim=1).requires_grad_(True)
    s1 = torch.nn.functional.normalize(torch.randn(12, 128), dim=1)
    loss = similarity_distillation_loss(s0 @ s1.T, t_sim)  # unrelated points: the teacher's partners are not found
    assert float(loss) > 1.0
    loss.backward()
    assert s0.grad is not None and torch.isfinite(s0.grad).all()
    with pytest.raises(ValueError, match="one"):
        similarity_distillation_loss(torch.zeros(3, 3), torch.zeros(4, 4))


@pytest.mark.parametrize("padding", ["reflect", "zeros"])
@pytest.mark.parametrize("radius", [4, 8])
def test_separable_window_sums_equal_the_2d_convolution(padding, radius):
    """The Gaussian window sums run as two 1-D passes: the numbers (and gradients) of the 2-D convolution."""
    import torch.nn.functional as F

    from kornia_sobelnet.losses import _window_sum, gaussian_kernel

    torch.manual_seed(0)
    k = gaussian_kernel(radius)
    p = torch.rand(2, 1, 40, 56, requires_grad=True)
    mode = "constant" if padding == "zeros" else padding
    ref = F.conv2d(F.pad(p, (radius,) * 4, mode=mode), k[None, None])
    got = _window_sum(p, k, padding)
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)
    w = torch.rand_like(ref)
    (g_ref,) = torch.autograd.grad((ref * w).sum(), p)
    (g_got,) = torch.autograd.grad((got * w).sum(), p)
    torch.testing.assert_close(g_got, g_ref, atol=1e-5, rtol=1e-5)
    box = torch.ones(5, 5)
    box[0, 0] = 0.0  # not an outer product: the 2-D convolution
    torch.testing.assert_close(_window_sum(p, box, padding), F.conv2d(F.pad(p, (2,) * 4, mode=mode), box[None, None]))


@pytest.mark.parametrize("size", [1, 3, 5, 9, 13, 17, 33])
def test_separable_window_max_is_max_pool(size):
    import torch.nn.functional as F

    from kornia_sobelnet.losses import _window_max

    x = torch.rand(2, 1, 37, 50)
    x[0, 0, 5:9, 5:9] = 2.0  # plateaus: ties
    assert torch.equal(_window_max(x, size), F.max_pool2d(x, size, stride=1, padding=size // 2))


def test_localisation_loss_measures_sub_pixel_disagreement_across_the_pair():
    """Peaks that land on the same sub-pixel point in both views cost (almost) nothing; a 0.5 px disagreement costs
    about 0.5 px; gradients reach both score maps through the refinement."""
    from kornia_sobelnet.losses import localisation_loss

    yy, xx = torch.meshgrid(torch.arange(64.0), torch.arange(80.0), indexing="ij")
    centres = [(20.3, 15.6), (50.2, 40.1), (35.7, 30.4), (60.4, 20.2)]

    def blobs(dx, dy):
        return sum(torch.exp(-((xx - cx - dx) ** 2 + (yy - cy - dy) ** 2) / (2 * 1.5**2)) for cx, cy in centres)

    h = torch.tensor([[[1.0, 0.0, 2.3], [0.0, 1.0, -1.7], [0.0, 0.0, 1.0]]])
    s0 = blobs(0.0, 0.0)[None, None].requires_grad_(True)
    s1 = blobs(2.3, -1.7)[None, None].requires_grad_(True)
    good = localisation_loss(s0, s1, h, num_features=10, border=4)
    bad = localisation_loss(s0, blobs(2.8, -1.7)[None, None], h, num_features=10, border=4)
    assert float(good) < 0.15 and 0.35 < float(bad) < 0.65
    good.backward()
    assert float(s0.grad.abs().sum()) > 0 and float(s1.grad.abs().sum()) > 0
    far = torch.tensor([[[1.0, 0.0, 30.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])  # nothing within 2 px: zero, no error
    assert float(localisation_loss(s0, s1, far, num_features=10, border=4)) == 0.0
