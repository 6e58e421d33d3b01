"""Each benchmark metric pinned by a case small enough to work out by hand (the arithmetic is in the comments),
so that a refactor cannot silently change a definition (docs/benchmarks.md states them)."""

import math

import numpy as np
import pytest
import torch

from kornia_sobelnet.bench.extractors import Features
from kornia_sobelnet.bench.homography import PairResult, evaluate_pair, summarize, zoom_bin
from kornia_sobelnet.bench.multiview import (
    MultiviewResult,
    epipolar_distance,
    pose_auc,
    pose_error,
    select_pose,
    summarize_multiview,
)
from kornia_sobelnet.metrics import corner_error, homography_local_scale, homography_zoom, localisation, repeatability

SIZE = (200, 100)  # (W, H) of both images
H_SHIFT = torch.tensor([[1.0, 0.0, 5.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # x1 = x0 + 5

# image 0: four points inside the shared view and (198, 50), which lands at x = 203 > 199.5: outside image 1
KP0 = torch.tensor([[10.0, 10], [50, 50], [100, 20], [30, 80], [198, 50]])
# image 1: the first three at 0 / 2 / 4.5 px from the warped image-0 points, (2, 60) maps back to x = -3
# (outside image 0), (150, 90) is a keypoint with no partner
KP1 = torch.tensor([[15.0, 10], [57, 50], [105, 24.5], [2, 60], [150, 90]])


def test_repeatability_by_hand():
    # in the shared view: 4 points each (n = min(4, 4) = 4); mutual nearest warped pairs at 0, 2 and 4.5 px;
    # (35, 80) has (57, 50) as nearest (37.2 px) but (57, 50) prefers (55, 50): not mutual
    assert repeatability(KP0, KP1, H_SHIFT, SIZE, SIZE, 1.0) == (0.25, 4)  # only the 0 px pair
    assert repeatability(KP0, KP1, H_SHIFT, SIZE, SIZE, 3.0) == (0.5, 4)  # 0 and 2 px
    assert repeatability(KP0, KP1, H_SHIFT, SIZE, SIZE, 5.0) == (0.75, 4)  # 0, 2 and 4.5 px


def test_localisation_by_hand():
    # repeated within 3 px: the 0 px and the 2 px pairs; within 1 px of those: the 0 px one
    assert localisation(KP0, KP1, H_SHIFT, SIZE, SIZE) == 0.5
    assert localisation(KP0, KP1, H_SHIFT, SIZE, SIZE, fine=2.0) == 1.0
    assert localisation(KP0, KP1, H_SHIFT, SIZE, SIZE, coarse=5.0) == 1 / 3  # 0 of 0 / 2 / 4.5 px
    assert localisation(KP0[:0], KP1, H_SHIFT, SIZE, SIZE) == 0.0  # nothing repeats


def _one_hot(idx):
    return torch.nn.functional.one_hot(torch.tensor(idx), 10).float()


def test_matching_score_and_mma_by_hand():
    pytest.importorskip("cv2")  # evaluate_pair also fits a RANSAC homography
    # descriptors decide the matches: in view, 0<->0 (0 px), 1<->1 (2 px), 2<->2 (4.5 px), 3<->4 (115.4 px);
    # the two points outside the shared view share a descriptor (9) but are dropped before matching
    f0 = Features(KP0, _one_hot([0, 1, 2, 3, 9]), torch.ones(5))
    f1 = Features(KP1, _one_hot([0, 1, 2, 9, 3]), torch.ones(5))
    r = evaluate_pair(f0, f1, H_SHIFT, SIZE, SIZE)
    assert r["kpts"] == 4 and r["matches"] == 4
    # MMA@k = correct matches / all 4 matches: @1 1/4, @2..@4 2/4, @5..@10 3/4 (115.4 px is never correct)
    assert r["mma"] == [0.25, 0.5, 0.5, 0.5, 0.75, 0.75, 0.75, 0.75, 0.75, 0.75]
    # M.S = matches correct at 5 px / min(keypoints in the shared view) = 3 / 4
    assert r["ms"] == 0.75
    assert r["rep"] == 0.5


def test_homography_accuracy_by_hand():
    # a fit off by (3, 4) px everywhere: every corner is 5 px away
    h_est = torch.tensor([[1.0, 0, 3], [0, 1, 4], [0, 0, 1]])
    assert float(corner_error(h_est, torch.eye(3), 640, 480)) == pytest.approx(5.0)
    # H@k = share of pairs whose corner error is <= k px (a failed fit counts as inf)
    rs = [PairResult("m", "v_s", "v", f"1-{i}", 0.0, 0.0, [0.0] * 10, h_error=e)
          for i, e in enumerate([0.5, 2.0, 4.0, math.inf])]
    s = summarize(rs)["m"]["all"]
    assert (s["h1"], s["h3"], s["h5"]) == (25.0, 50.0, 75.0)


def test_summary_averages_pairs():
    # table numbers are per-pair means, in percent: MMA@3 of (1/2, 1) -> 75 %, Rep (0.2, 0.4) -> 30 %
    rs = [PairResult("m", "i_s", "i", "1-2", 0.2, 0.1, [0.0, 0.0, 0.5] + [1.0] * 7),
          PairResult("m", "v_s", "v", "1-2", 0.4, 0.3, [0.0, 0.0, 1.0] + [1.0] * 7)]
    s = summarize(rs)["m"]
    assert s["all"]["mma3"] == pytest.approx(75.0) and s["all"]["rep"] == pytest.approx(30.0)
    assert s["all"]["ms"] == pytest.approx(20.0) and s["i"]["mma3"] == pytest.approx(50.0)


def test_local_scale_of_a_homography_at_each_point():
    # an affine map has one scale everywhere; under perspective it changes across the image, and is the Jacobian's
    # by hand: for x1 = x0 / (1 + a x0) (y alike), d x1 / d x0 = 1 / (1 + a x0)^2 at y0 = 0
    pts = torch.tensor([[0.0, 0.0], [100.0, 0.0], [300.0, 0.0]])
    aff = torch.tensor([[1.2, 0.3, 5.0], [-0.3, 1.2, 2.0], [0.0, 0.0, 1.0]])
    torch.testing.assert_close(homography_local_scale(aff, pts), torch.full((3,), (1.2**2 + 0.3**2) ** 0.5,
                                                                             dtype=torch.float64))
    a = 1e-3
    persp = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [a, 0.0, 1.0]])
    # det J = (1 / (1 + a x)^2) * (1 / (1 + a x)) at y = 0
    expected = torch.tensor([(1 + a * x) ** -1.5 for x in (0.0, 100.0, 300.0)], dtype=torch.float64)
    torch.testing.assert_close(homography_local_scale(persp, pts), expected, rtol=1e-6, atol=1e-9)
    assert homography_local_scale(aff, torch.zeros(0, 2)).shape == (0,)


def test_zoom_is_the_scale_change_at_the_centre_either_way():
    # a 2x zoom in or out reads 2; a rotation or a shift changes no scale; a perspective homography is read at
    # the centre of image 0 (its local scale there), not at a corner
    assert homography_zoom(torch.diag(torch.tensor([2.0, 2.0, 1.0])), 640, 480) == pytest.approx(2.0)
    assert homography_zoom(torch.diag(torch.tensor([0.5, 0.5, 1.0])), 640, 480) == pytest.approx(2.0)
    c, s = math.cos(0.4), math.sin(0.4)
    turn = torch.tensor([[c, -s, 30.0], [s, c, -7.0], [0.0, 0.0, 1.0]])
    assert homography_zoom(turn, 640, 480) == pytest.approx(1.0)
    persp = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1e-3, 1.0]])  # w = 1 + y / 1000
    y = 239.5  # the centre row of a 640x480 image: x' = x / w, y' = y / w, so det J = 1 / w^3
    assert homography_zoom(persp, 640, 480) == pytest.approx((1 + y / 1000) ** 1.5, rel=1e-4)


def test_summary_has_the_geometric_pairs_by_zoom():
    # quarter-octave bins of every pair but the illumination ones: an illumination pair (zoom 1) is in no bin, a
    # pair of another split (a real set's 'other') is; a bin with no pair is absent; each bin is its pairs' mean
    rs = [PairResult("m", "i_s", "i", "1-2", 0.2, 0.1, [0.0, 0.0, 0.5] + [1.0] * 7, zoom=1.0),
          PairResult("m", "v_s", "v", "1-2", 0.4, 0.3, [0.0, 0.0, 1.0] + [1.0] * 7, zoom=1.1),
          PairResult("m", "v_s", "v", "1-3", 0.4, 0.3, [0.0, 0.0, 0.2] + [1.0] * 7, zoom=1.5),
          PairResult("m", "v_s", "v", "1-4", 0.4, 0.3, [0.0, 0.0, 0.4] + [1.0] * 7, zoom=1.6),
          PairResult("m", "homogr_t", "other", "1-2", 0.4, 0.3, [0.0, 0.0, 0.0] + [1.0] * 7, zoom=2.5)]
    s = summarize(rs)["m"]
    assert [k for k in s if k.startswith("zoom_")] == ["zoom_1-1.19", "zoom_1.41-1.68", "zoom_1.68+"]
    assert (s["zoom_1-1.19"]["pairs"], s["zoom_1-1.19"]["mma3"]) == (1, pytest.approx(100.0))
    assert (s["zoom_1.41-1.68"]["pairs"], s["zoom_1.41-1.68"]["mma3"]) == (2, pytest.approx(30.0))
    assert s["zoom_1.68+"]["mma3"] == pytest.approx(0.0)
    assert [zoom_bin(z) for z in (1.0, 2 ** 0.25, 1.5, 2 ** 0.75)] == ["zoom_1-1.19", "zoom_1.19-1.41",
                                                                       "zoom_1.41-1.68", "zoom_1.68+"]


def test_pose_auc_by_hand():
    # recall steps: (0, 0) (1, .25) (4, .5) (8, .75) (30, 1); the curve is held flat to the threshold
    # @5:  [.125 + 1.125 + .5] / 5 = .35
    # @10: [.125 + 1.125 + (.5 + .75) / 2 * 4 + .75 * 2] / 10 = .525
    # @20: [.125 + 1.125 + 2.5 + .75 * 12] / 20 = .6375
    assert pose_auc([8.0, 1.0, 30.0, 4.0]) == pytest.approx([0.35, 0.525, 0.6375])


def test_pose_error_by_hand():
    r_gt, t_gt = np.eye(3), np.array([1.0, 0, 0])
    a = math.radians(3.0)
    r = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    # rotation off by 3 deg, translation direction off by 4 deg: the error is the larger, 4 deg
    t = np.array([math.cos(math.radians(4.0)), math.sin(math.radians(4.0)), 0])
    assert pose_error(r, t, r_gt, t_gt) == pytest.approx(4.0)
    # the translation's sign is not observable from E: -t is the same direction (error 4, not 176)
    assert pose_error(r, -t, r_gt, t_gt) == pytest.approx(4.0)


def test_f_recall_by_hand():
    # F-recall = share of pairs with NSGD < 0.05 (strict): 0.01 and 0.049 pass, 0.05 and inf do not -> 50 %
    rs = [MultiviewResult("m", "s", f"p{i}", 10, 5, 0.5, 0.5, 1.0, v, 100.0)
          for i, v in enumerate([0.01, 0.049, 0.05, math.inf])]
    assert summarize_multiview(rs)["m"]["all"]["f_recall"] == 50.0


def test_epipolar_distance_by_hand():
    # a sideways camera motion: epipolar lines are the image rows, F = [t]_x with t = (1, 0, 0)
    f = np.array([[0.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    p0 = np.array([[10.0, 20.0], [5.0, 7.0]])
    p1 = np.array([[40.0, 23.0], [9.0, 7.0]])  # 3 px and 0 px off the row, in both directions
    assert epipolar_distance(f, p0, p1) == pytest.approx([3.0, 0.0])


@pytest.mark.parametrize("counts, chosen", [([10, 50, 30], 1), ([50, 10, 30], 0), ([5, 6, 70], 2)])
def test_pose_is_chosen_by_cheirality_inliers(monkeypatch, counts, chosen):
    """Of the stacked essential-matrix candidates, select_pose keeps the one whose recoverPose puts the most
    points in front of both cameras (SuperGlue's rule); the ground truth is not even an argument."""
    cv2 = pytest.importorskip("cv2")
    stack = np.vstack([np.full((3, 3), float(i)) for i in range(3)])

    def fake_recover(e, n0, n1, k, mask=None):
        i = int(e[0, 0])
        return counts[i], np.eye(3) * (i + 1), np.full((3, 1), float(i)), mask

    monkeypatch.setattr(cv2, "recoverPose", fake_recover)
    r, t = select_pose(stack, np.zeros((8, 2)), np.zeros((8, 2)), np.ones((8, 1), np.uint8))
    assert r[0, 0] == chosen + 1 and t.tolist() == [float(chosen)] * 3
    assert select_pose(None, np.zeros((8, 2)), np.zeros((8, 2)), None) is None


def test_orientation_agreement_is_measured_against_the_homography():
    """A hand-made case: image 1 is image 0 turned counter-clockwise by 90 degrees on screen (x1 = y0,
    y1 = W - 1 - x0); orientations that turn with it agree, unturned ones do not, and half-turned half agree."""
    from kornia_sobelnet.metrics import orientation_agreement

    w = h = 100
    h01 = torch.tensor([[0.0, 1.0, 0.0], [-1.0, 0.0, w - 1.0], [0.0, 0.0, 1.0]])
    k0 = torch.tensor([[10.0, 20.0], [50.0, 50.0], [80.0, 30.0], [30.0, 70.0]])
    k1 = torch.stack([k0[:, 1], w - 1 - k0[:, 0]], dim=1)
    o0 = torch.tensor([0.0, 45.0, -170.0, 100.0])
    size = (w, h)
    assert orientation_agreement(k0, k1, o0, o0 + 90.0, h01, size, size) == 1.0
    assert orientation_agreement(k0, k1, o0, o0 + 90.0 + 360.0, h01, size, size) == 1.0  # angles wrap
    assert orientation_agreement(k0, k1, o0, o0, h01, size, size) == 0.0
    assert orientation_agreement(k0, k1, o0, o0 + torch.tensor([90.0, 100.0, 110.0, 60.0]), h01, size, size) == 0.5
    assert orientation_agreement(k0, k1 + 10.0, o0, o0 + 90.0, h01, size, size) == 0.0  # nothing repeats

