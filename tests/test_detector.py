import pytest
import torch

from kornia_sobelnet import SobelNet, SobelNetDetector, detect_keypoints


def _peaks(h=64, w=80, pts=((20, 30), (40, 50), (10, 60))):
    s = torch.zeros(1, 1, h, w)
    for i, (y, x) in enumerate(pts):
        s[0, 0, y, x] = 1.0 - 0.1 * i
    return s


class TestDetectKeypoints:
    def test_peaks_found_sorted_and_padded(self):
        kp = detect_keypoints(_peaks(), num_features=5, nms_size=3, border=4, subpixel=False)
        assert kp.xy.shape == (1, 5, 2) and kp.scores.shape == (1, 5) and kp.mask.shape == (1, 5)
        assert kp.mask[0].tolist() == [True, True, True, False, False]
        torch.testing.assert_close(kp.xy[0, :3], torch.tensor([[30.0, 20.0], [50.0, 40.0], [60.0, 10.0]]))
        torch.testing.assert_close(kp.scores[0, :3], torch.tensor([1.0, 0.9, 0.8]))
        assert bool((kp.xy[0, 3:] == 0).all()) and bool((kp.scores[0, 3:] == 0).all())

    def test_ratio_border_nms(self):
        s = _peaks()
        assert detect_keypoints(s, 5, 3, score_ratio=0.85, border=4).mask.sum() == 2  # 0.8 < 0.85 * max
        assert detect_keypoints(s, 5, 3, border=12).mask.sum() == 2  # (10, 60) is within 12 px of the top
        s2 = s.clone()
        s2[0, 0, 21, 31] = 0.95  # a weaker neighbour next to the strongest peak
        assert detect_keypoints(s2, 5, 1, border=4).mask.sum() == 4
        assert detect_keypoints(s2, 5, 3, border=4).mask.sum() == 3

    def test_subpixel_separable_peak(self):
        s = torch.zeros(1, 1, 32, 32)
        s[0, 0, 16, 15:18] = torch.tensor([0.5, 1.0, 0.75])  # parabola vertex at x = 16 + 0.125/0.75
        s[0, 0, 15:18, 16] = torch.tensor([0.5, 1.0, 0.5])
        kp = detect_keypoints(s, 1, 3, border=2, subpixel=True)
        torch.testing.assert_close(kp.xy[0, 0], torch.tensor([16.0 + 0.25 / 1.5, 16.0]))

    def test_subpixel_quadratic_recovers_a_tilted_peak(self):
        """A 2-D quadratic peak with a cross term: the Newton step finds its vertex exactly (central differences
        are exact for quadratics); a parabola per axis, which ignores the cross term, would miss it by 0.1 px."""
        y, x = torch.meshgrid(torch.arange(32.0), torch.arange(32.0), indexing="ij")
        x0, y0 = 16.3, 15.8
        s = (10.0 - (x - x0) ** 2 - 0.8 * (y - y0) ** 2 - 0.9 * (x - x0) * (y - y0)).clamp_min(0)[None, None]
        quad = detect_keypoints(s, 1, 3, border=2, subpixel="quadratic").xy[0, 0]
        torch.testing.assert_close(quad, torch.tensor([x0, y0]), atol=1e-4, rtol=0)
        assert torch.equal(detect_keypoints(s, 1, 3, border=2, subpixel=True).xy, quad[None, None])
        for removed in ("cubic", "parabola"):  # parabola: an ablation of 0.1.x, removed in 0.5.0
            with pytest.raises(ValueError, match="subpixel"):
                detect_keypoints(s, 1, 3, border=2, subpixel=removed)

    def test_edge_ratio_drops_ridges_keeps_blobs(self):
        """SIFT's principal-curvature test on the score map: a peak on a long ridge is edge-like, a round one not."""
        from kornia_sobelnet.detector import edge_like

        y, x = torch.meshgrid(torch.arange(40.0), torch.arange(40.0), indexing="ij")
        blob = torch.exp(-((x - 10) ** 2 + (y - 10) ** 2) / 8)
        ridge = torch.exp(-((y - 30) ** 2) / 8 - ((x - 25) ** 2) / 800)  # elongated along x
        s = (blob + ridge)[None, None]
        idx = torch.tensor([[10 * 40 + 10, 30 * 40 + 25]])
        assert edge_like(s, idx, 10.0).tolist() == [[False, True]]
        assert detect_keypoints(s, 5, 5, border=2).mask.sum() == 2
        kp = detect_keypoints(s, 5, 5, border=2, edge_ratio=10.0)
        assert kp.mask.sum() == 1 and kp.xy[0, 0].round().tolist() == [10.0, 10.0]

    def test_flat_map_gives_no_keypoints(self):
        kp = detect_keypoints(torch.zeros(2, 1, 40, 40), 10, 5)
        assert kp.mask.sum() == 0

    def test_tiny_image_more_slots_than_pixels(self):
        kp = detect_keypoints(torch.rand(1, 1, 16, 16), num_features=1000, nms_size=3, border=0)
        assert kp.xy.shape == (1, 1000, 2) and 0 < kp.mask.sum() < 256

    @pytest.mark.parametrize("kw, msg", [({"nms_size": 4}, "odd"), ({"score_ratio": 1.5}, "score_ratio"),
                                         ({"num_features": 0}, "num_features")])
    def test_bad_options(self, kw, msg):
        args = {"num_features": 10, "nms_size": 3, **kw}
        with pytest.raises(ValueError, match=msg):
            detect_keypoints(torch.rand(1, 1, 32, 32), **args)


class TestSobelNetDetector:
    def test_batch_equals_one_by_one(self, graffiti):
        det = SobelNetDetector(SobelNet().eval(), num_features=300, nms_size=5)
        imgs = torch.cat([graffiti[0][..., :200, :240], graffiti[1][..., 100:300, 200:440]])
        lafs, resp = det(imgs)
        for b in range(2):
            lafs_b, resp_b = det(imgs[b : b + 1])
            torch.testing.assert_close(lafs[b : b + 1], lafs_b, atol=1e-4, rtol=0)
            torch.testing.assert_close(resp[b : b + 1], resp_b, atol=1e-5, rtol=0)

    def test_shift_equivariance(self, graffiti):
        """Shift the image by integer pixels: the keypoints away from the borders shift by the same amount."""
        torch.manual_seed(0)
        det = SobelNetDetector(SobelNet().eval(), num_features=200, nms_size=9, subpixel=False)
        img = graffiti[0]
        dy, dx = 6, 10
        a = img[..., 50:306, 50:370]
        b = img[..., 50 + dy : 306 + dy, 50 + dx : 370 + dx]  # content moves by (-dx, -dy)
        ka, kb = det.keypoints(a), det.keypoints(b)
        pa = ka.xy[0][ka.mask[0]]
        pb = kb.xy[0][kb.mask[0]] + torch.tensor([dx, dy])
        interior = (pa[:, 0] > 30) & (pa[:, 0] < 290) & (pa[:, 1] > 30) & (pa[:, 1] < 226)
        pa = pa[interior]
        d = torch.cdist(pa, pb).min(dim=1).values
        assert pa.shape[0] > 50
        assert (d < 0.5).float().mean() > 0.8, f"only {(d < 0.5).float().mean():.2f} of keypoints moved along"

    def test_mask_suppresses_detections(self):
        det = SobelNetDetector(num_features=100, nms_size=3).eval()
        img = torch.rand(1, 1, 64, 64)
        mask = torch.zeros(1, 1, 64, 64)
        mask[..., :, :32] = 1
        lafs, resp = det(img, mask)
        x = lafs[0, :, 0, 2][resp[0] > 0]
        assert x.numel() > 0 and bool((x < 32).all())
        with pytest.raises(ValueError, match="mask must have shape"):
            det(img, torch.ones(1, 1, 32, 32))

    def test_textureless_image(self):
        lafs, resp = SobelNetDetector(num_features=50).eval()(torch.full((2, 1, 48, 48), 0.5))
        assert lafs.shape == (2, 50, 2, 3)
        assert int((resp > 0).sum()) == 0 and bool((lafs == 0).all())


def _topk_over_all_pixels(score, k, nms_size, score_ratio, border):
    """The selection before survivors-only ranking: where(keep, norm, 0).topk over every pixel."""
    from kornia.geometry.subpix import nms2d

    from kornia_sobelnet.detector import normalize_scores

    norm = normalize_scores(score)
    keep = (norm >= score_ratio) & nms2d(norm, (nms_size, nms_size), mask_only=True)
    keep[..., :border, :] = keep[..., -border:, :] = keep[..., :, :border] = keep[..., :, -border:] = False
    vals, idx = torch.where(keep, norm, torch.zeros(())).flatten(1).topk(k, dim=1)
    return vals, idx


@pytest.mark.parametrize("k", [1, 50, 5000])  # fewer, and more slots than survivors
def test_survivor_ranking_equals_topk_over_all_pixels(k):
    torch.manual_seed(1)
    score = torch.rand(3, 1, 60, 70) ** 4  # distinct values: no ties to order
    kp = detect_keypoints(score, num_features=k, nms_size=5, score_ratio=0.01, border=4, subpixel=False)
    vals, idx = _topk_over_all_pixels(score, min(k, 60 * 70), 5, 0.01, 4)
    n = int((vals > 0).sum(1).max())
    assert 0 < n < 60 * 70 and kp.mask.sum(1).tolist() == (vals > 0).sum(1).tolist()
    torch.testing.assert_close(kp.scores[:, :n], vals[:, :n])
    xy = torch.stack([idx % 70, idx // 70], -1).float() * (vals > 0)[..., None]
    torch.testing.assert_close(kp.xy[:, :n], xy[:, :n])


@pytest.mark.parametrize("nms_size", [1, 3, 5, 15])
def test_detection_in_strips_is_bit_identical(monkeypatch, nms_size):
    """Score maps above DETECT_STRIP_PIXELS are thresholded and NMS-ed in row strips: the same keypoints, bit for
    bit, for every strip height (a flat image keeps none)."""
    from kornia_sobelnet import detector

    torch.manual_seed(0)
    score = torch.rand(3, 1, 97, 131) ** 4
    score[1] = 0.3  # flat: no peaks
    score[2, :, 40:60] = 0.0  # a band below the threshold across strip edges
    ref = detect_keypoints(score, 500, nms_size, 0.01, 8)
    assert int(ref.mask[0].sum()) > 20 and int(ref.mask[1].sum()) == 0
    for strip_pixels in (1, 131 * 4, 1000, 5000):
        monkeypatch.setattr(detector, "DETECT_STRIP_PIXELS", strip_pixels)
        out = detect_keypoints(score, 500, nms_size, 0.01, 8)
        for a, b in zip(out, ref):
            assert torch.equal(a, b)


def test_rendered_polygons_have_their_corners_where_drawn():
    from kornia_sobelnet.bench.corners import render_polygons

    img, corners = render_polygons(0, polygons=1)
    assert img.shape == (1, 1, 240, 320) and 3 <= len(corners) <= 5
    assert img.min() >= 0 and img.max() <= 1
    x, y = corners[:, 0].mean().round().long(), corners[:, 1].mean().round().long()
    assert abs(float(img[0, 0, y, x]) - 0.5) > 0.02  # the polygon's inside differs from the background


def test_gaussian_loss_training_taught_the_paper_sobelnet_corners():
    """A check on images with known corners: the shipped `paper` SobelNet (trained with the Gaussian loss)
    puts many of its keypoints on polygon vertices, untrained ones (two seeds) almost none. (The shipped `fast`
    SobelNet, distilled from it, does not beat its untrained versions here: `bench homography`'s %Loc@1 column.)"""
    from kornia_sobelnet.bench.corners import corner_scores

    trained = corner_scores(SobelNet(pretrained=True, config="paper").eval(), images=6)
    assert trained.precision > 0.25
    for seed in (0, 1):
        torch.manual_seed(seed)
        untrained = corner_scores(SobelNet(config="paper").eval(), images=6)
        assert trained.precision > 5 * untrained.precision + 0.05


@pytest.mark.parametrize("key, bad", [("num_features", 0), ("num_features", 2.5), ("nms_size", 4), ("nms_size", 0),
                                      ("score_ratio", -0.1), ("score_ratio", float("nan")), ("border", -1),
                                      ("subpixel", "cubic"), ("edge_ratio", -1.0), ("laf_scale", 0.0),
                                      ("upright", "false"), ("image_scales", ())])
def test_every_option_is_checked_once_where_it_is_given(key, bad):
    """One ValueError naming the option at construction (before: some only at the first call, some never)."""
    from kornia_sobelnet import SobelNetDesNet

    with pytest.raises(ValueError, match=key):
        SobelNetDesNet(pretrained=False, **{key: bad})


def test_numpy_values_are_options_too():
    import numpy as np

    from kornia_sobelnet import SobelNetDetector

    det = SobelNetDetector(num_features=np.int64(100), nms_size=np.int32(3), score_ratio=np.float32(0.01))
    assert det.conf["num_features"] == 100


@pytest.mark.parametrize("nms_size, edge_ratio, strip_pixels", [(5, 0.0, None), (3, 10.0, None), (1, 0.0, None),
                                                                (5, 0.0, 1000)])
def test_detection_before_the_activation_finds_the_activated_maps_keypoints(monkeypatch, nms_size, edge_ratio,
                                                                             strip_pixels):
    """``activation=``: detection on the map before a non-decreasing activation (threshold, NMS, edge test and
    sub-pixel step from the activated values at the maxima only) gives the activated map's keypoints, with a band
    masked to the lowest float (activated: 0), a flat map (none) and in row strips."""
    import torch.nn.functional as F

    from kornia_sobelnet import detector

    if strip_pixels is not None:
        monkeypatch.setattr(detector, "DETECT_STRIP_PIXELS", strip_pixels)
    torch.manual_seed(3)
    logits = torch.randn(3, 1, 90, 120) * 3 - 2
    logits[1] = 0.7  # flat
    logits[2, :, 30:50] = torch.finfo(logits.dtype).min  # masked out (activated: 0)
    ref = detect_keypoints(F.softplus(logits), 700, nms_size, 0.005, 8, edge_ratio=edge_ratio)
    out = detect_keypoints(logits, 700, nms_size, 0.005, 8, edge_ratio=edge_ratio, activation=F.softplus)
    assert int(ref.mask[0].sum()) > 100 and int(ref.mask[1].sum()) == 0
    assert torch.equal(out.mask, ref.mask)
    torch.testing.assert_close(out.xy, ref.xy, atol=1e-5, rtol=0)
    torch.testing.assert_close(out.scores, ref.scores, atol=1e-6, rtol=1e-6)


def test_the_detector_keeps_the_keypoints_of_the_activated_score_map(graffiti):
    """SobelNetDetector detects on the packaged lite SobelNet's logits (softplus at the maxima only): the keypoints
    of its score map, on a real photo and under a mask."""
    from kornia_sobelnet.detector import detect_with_conf

    det = SobelNetDetector(SobelNet(pretrained=True, config="lite").eval(), num_features=1024, nms_size=5,
                           score_ratio=0.005).eval()
    img = graffiti[0][..., :320, :400]
    mask = torch.ones_like(img)
    mask[..., :, 200:] = 0
    for m in (None, mask):
        with torch.inference_mode():
            kp = det.keypoints(img, m)
            score = det.sobelnet(img) * (1.0 if m is None else m)
            ref = detect_with_conf(score, det.conf)
        assert int(ref.mask.sum()) > 200
        assert torch.equal(kp.mask, ref.mask)
        torch.testing.assert_close(kp.xy, ref.xy, atol=1e-5, rtol=0)
        torch.testing.assert_close(kp.scores, ref.scores, atol=1e-6, rtol=1e-6)
