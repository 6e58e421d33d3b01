"""Multi-scale extraction (``image_scales``): levels, coordinates, merging, and the feature's two paths."""

import pytest
import torch
from kornia.feature import get_laf_center, get_laf_scale

from kornia_sobelnet import SobelNet, SobelNetDesNet
from kornia_sobelnet.detector import (
    Keypoints,
    check_image_scales,
    description_levels,
    detect_with_conf,
    detector_default_conf,
    image_levels,
    merge_levels,
)
from kornia_sobelnet.ops import image_to_level_xy, level_to_image_xy, sobel_magnitude


def _textured(h: int = 120, w: int = 160, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(1, 1, h // 8, w // 8, generator=g)
    return torch.nn.functional.interpolate(img, size=(h, w), mode="bicubic", align_corners=False).clamp(0, 1)


@pytest.fixture(scope="module")
def feat():
    torch.manual_seed(0)
    return SobelNetDesNet(pretrained=False, num_features=300, image_scales=(0.8, 0.5)).eval()


def test_coordinates_round_trip_and_pixel_centres():
    xy = torch.rand(5, 2) * 100
    back = level_to_image_xy(image_to_level_xy(xy, (60, 80), (120, 160)), (60, 80), (120, 160))
    torch.testing.assert_close(back, xy)
    # the centre of level pixel 0 of a 2x downscale is the corner shared by image pixels 0 and 1
    torch.testing.assert_close(level_to_image_xy(torch.tensor([[0.0, 0.0]]), (60, 80), (120, 160)),
                               torch.tensor([[0.5, 0.5]]))


@pytest.mark.parametrize("bad", [(), (0.0,), (-1.0, 0.5), (0.5, 0.5), (5.0,), ("a",), None])
def test_bad_image_scales_name_the_problem(bad):
    with pytest.raises(ValueError, match="image_scales"):
        check_image_scales(bad)
    with pytest.raises(ValueError, match="image_scales"):
        SobelNetDesNet(pretrained=False, image_scales=bad)


def test_image_levels_sizes_order_and_fallback():
    img = torch.rand(1, 1, 100, 200)
    levels = image_levels(img, (0.5, 1.0, 0.7071))
    assert [i for i, _ in levels] == [0, 1, 2]
    assert [tuple(im.shape[-2:]) for _, im in levels] == [(50, 100), (100, 200), (71, 141)]
    assert levels[1][1] is img  # scale 1 is the image itself
    # a level under 16 px is left out; when every level is, the image is used at its own size
    assert [i for i, _ in image_levels(torch.rand(1, 1, 24, 40), (0.7071, 0.5))] == [0]
    only = image_levels(torch.rand(1, 1, 16, 16), (0.7071, 0.5))
    assert len(only) == 1 and only[0][0] == 0 and only[0][1].shape[-2:] == (16, 16)


def test_merge_levels_keeps_the_best_scores_of_all_levels():
    a = Keypoints(torch.tensor([[[10.0, 10.0], [20.0, 20.0], [0.0, 0.0]]]), torch.tensor([[0.9, 0.3, 0.0]]),
                  torch.tensor([[True, True, False]]))
    b = Keypoints(torch.tensor([[[5.0, 5.0], [7.0, 3.0], [0.0, 0.0]]]), torch.tensor([[1.0, 0.5, 0.0]]),
                  torch.tensor([[True, True, False]]))
    kp, level = merge_levels([(0, a), (1, b)], [(100, 100), (50, 50)], (100, 100), 4)
    torch.testing.assert_close(kp.scores, torch.tensor([[1.0, 0.9, 0.5, 0.3]]))
    assert level.tolist() == [[1, 0, 1, 0]] and kp.mask.all()
    torch.testing.assert_close(kp.xy[0, 0], torch.tensor([10.5, 10.5]))  # (5 + 0.5) * 2 - 0.5
    torch.testing.assert_close(kp.xy[0, 1], torch.tensor([10.0, 10.0]))
    # more slots than keypoints: the empty ones come last, zeroed
    kp, level = merge_levels([(0, a), (1, b)], [(100, 100), (50, 50)], (100, 100), 6)
    assert kp.mask.tolist() == [[True] * 4 + [False] * 2]
    assert bool((kp.xy[0, 4:] == 0).all()) and bool((kp.scores[0, 4:] == 0).all()) and level[0, 4:].tolist() == [0, 0]


@torch.inference_mode()
def test_levels_are_detected_on_the_resized_images(feat):
    img = _textured()
    kp, level = feat.detector.detect(img)
    assert level is not None and set(level[kp.mask].tolist()) == {0, 1}
    for i, im in image_levels(img, (0.8, 0.5)):
        ref = detect_with_conf(feat.sobelnet(im), feat.detector.conf)
        own = ref.xy[ref.mask]
        mapped = image_to_level_xy(kp.xy[kp.mask & (level == i)], tuple(im.shape[-2:]), tuple(img.shape[-2:]))
        # every kept keypoint of level i is one of that level's own detections
        d = torch.cdist(mapped, own, compute_mode="donot_use_mm_for_euclid_dist").min(dim=1).values
        assert float(d.max()) < 1e-3, float(d.max())


def test_descriptors_come_from_the_keypoints_own_scale(feat):
    img = _textured()
    kp, descs = feat.detect_and_describe(img)
    _, level = feat.detector.detect(img)
    for i, im in image_levels(img, (0.8, 0.5)):
        sel = kp.mask[0] & (level[0] == i)
        pts = image_to_level_xy(kp.xy[:, sel], tuple(im.shape[-2:]), tuple(img.shape[-2:]))
        torch.testing.assert_close(descs[:, sel], feat.descriptor.describe(im, pts), atol=1e-5, rtol=1e-4)


def test_local_feature_path_equals_detect_and_describe_with_scales_in_the_lafs(feat):
    img = torch.cat([_textured(seed=0), _textured(seed=1)])
    lafs, responses, descs = feat(img)
    kp, descs2 = feat.detect_and_describe(img)
    _, level = feat.detector.detect(img)
    torch.testing.assert_close(get_laf_center(lafs) * kp.mask[..., None], kp.xy)
    torch.testing.assert_close(responses, kp.scores)
    torch.testing.assert_close(descs, descs2)
    expected = torch.tensor([16.0 / 0.8, 16.0 / 0.5])[level]
    torch.testing.assert_close(get_laf_scale(lafs)[..., 0, 0][kp.mask], expected[kp.mask])
    # a batch gives each image's own features (the batch path of describe_levels equals the one-image path): the
    # same keypoints, their sub-pixel positions equal up to float32 rounding (batched and single-image convolutions
    # sum in different orders on some CPUs: 1e-4 px seen on one without AVX512-BF16)
    for b in range(2):
        kb, db = feat.detect_and_describe(img[b : b + 1])
        assert torch.equal(kb.mask, kp.mask[b : b + 1])
        torch.testing.assert_close(kb.xy, kp.xy[b : b + 1], atol=1e-3, rtol=0)
        torch.testing.assert_close(db, descs2[b : b + 1], atol=1e-5, rtol=1e-4)


@torch.inference_mode()
def test_mask_applies_at_every_scale(feat):
    img = _textured()
    mask = torch.ones_like(img)
    mask[..., :, :80] = 0
    kp, _ = feat.detect_and_describe(img, mask)
    assert bool(kp.mask.any())
    assert float(kp.xy[kp.mask][:, 0].min()) >= 79.0  # nothing left of the mask edge (a level pixel of slack)


def test_one_scale_is_the_plain_detection():
    torch.manual_seed(0)
    f = SobelNetDesNet(pretrained=False, num_features=200, image_scales=(1.0,)).eval()
    img = _textured()
    kp, descs = f.detect_and_describe(img)
    ref = detect_with_conf(f.sobelnet(img), f.detector.conf)
    for a, b in zip(kp, ref):
        assert torch.equal(a, b)
    torch.testing.assert_close(descs, f.descriptor.describe(img, kp.xy) * kp.mask[..., None])


def test_small_images_still_get_features(feat):
    """48x48: the 0.5 level (24 px) and the 0.8 level both run; 24x40: the 0.5 level (12 px) is left out."""
    for h, w in [(48, 48), (24, 40)]:
        out = feat.extract(_textured(h, w)[0])
        assert out["keypoints"].shape[0] > 0 and out["descriptors"].shape == (out["keypoints"].shape[0], 128)


def test_default_scales_per_config_and_reported_in_conf():
    from kornia_sobelnet.feature import CONFIG_IMAGE_SCALES, DEFAULT_CONFIG

    f = SobelNetDesNet(pretrained=False)
    assert f.conf["image_scales"] == CONFIG_IMAGE_SCALES[DEFAULT_CONFIG]
    assert SobelNetDesNet(pretrained=False, config="paper").conf["image_scales"] == (1.0,)  # the paper: one scale
    assert detector_default_conf["image_scales"] == (1.0,)  # the detector alone: one scale
    f = SobelNetDesNet(pretrained=False, image_scales=(1.0, 0.7071))
    assert f.detector.multiscale and f.descriptor.image_scales == (1.0, 0.7071)
    macs = f.macs(480, 640)  # the (1.0, 0.7071) feature: both levels counted
    levels = [tuple(im.shape[-2:]) for _, im in image_levels(torch.empty(1, 1, 480, 640), f.conf["image_scales"])]
    assert macs["SobelNet"] == sum(f.sobelnet.macs(h, w) for h, w in levels)


@pytest.mark.parametrize("config", ["fast", "paper", "lite"])
def test_sobelnet_pads_once_same_as_per_layer_padding_inside(config):
    """The level stacks pad the Sobel magnitude once and run "valid" convolutions: equal to padding before every
    convolution (the modules' own padding) wherever the padding's reach does not touch."""
    from kornia_sobelnet.sobelnet import _SOBEL_FLOOR

    torch.manual_seed(0)
    net = SobelNet(config=config).eval()
    assert net.pads_once() == (config != "paper")  # the paper's reach (14 px) would touch keypoints
    img = torch.rand(1, 1, 96, 128)
    with torch.inference_mode():
        ours = net(img)
    for i, level in [(0, img)]:
        block = net.levels[i]
        mag = sobel_magnitude(level)
        if config == "lite":  # 2x2 cells of the magnitude above its flat floor
            mag = torch.nn.functional.pixel_unshuffle(mag - _SOBEL_FLOOR, 2)
        ref = block(mag.contiguous(memory_format=net._memory_format))
        got = net._features(i, level)
        reach = sum(m.padding[0] for m in block if isinstance(m, torch.nn.Conv2d))
        torch.testing.assert_close(got[..., reach:-reach, reach:-reach], ref[..., reach:-reach, reach:-reach],
                                   atol=1e-5, rtol=1e-5)
    flat = net(torch.full((1, 1, 64, 64), 0.5))
    assert float(flat.max() - flat.min()) < 1e-5  # a flat image still gives a flat map
    assert ours.shape == img.shape


def test_cli_rejects_bad_image_scales(capsys):
    from kornia_sobelnet.cli import main

    for arg, says in [("0.5,abc", "--image-scales: not a number: 'abc'"), ("0.5,0", "distinct numbers in (0, 4]")]:
        with pytest.raises(SystemExit) as e:
            main(["extract", "x.png", "--out", "o", "--image-scales", arg])
        assert e.value.code == 2 and says in capsys.readouterr().err
    for arg, says in [("half", "--describe-scale: not a number: 'half'"), ("1.5", "must be a number in (0, 1]")]:
        with pytest.raises(SystemExit) as e:
            main(["extract", "x.png", "--out", "o", "--describe-scale", arg])
        assert e.value.code == 2 and says in capsys.readouterr().err


@pytest.mark.parametrize("border", [0, 4, 8, 16])
def test_pad_once_follows_the_detectors_border(border):
    """The fast SobelNet pads once only where its reach stays inside the detector's configured border: with a
    smaller border the score map is the per-convolution one everywhere (the keypoints by the border too)."""
    from kornia_sobelnet import SobelNetDetector
    from kornia_sobelnet.detector import detect_with_conf

    torch.manual_seed(0)
    net = SobelNet(config="fast").eval()
    det = SobelNetDetector(net, num_features=400, nms_size=3, border=border).eval()
    img = torch.rand(1, 1, 96, 128)
    with torch.inference_mode():
        got = det._detect_level(img, None)
        net.exact_border = 0  # per-convolution padding: the maps as trained, at every pixel
        ref = detect_with_conf(net(img), det.conf)
    assert net.pads_once() is False
    det._detect_level(img, None)
    assert net.pads_once() is (border >= 8)  # the fast stack's reach is 8 px (7 + the upsampling's 1)
    torch.testing.assert_close(got.xy[got.mask], ref.xy[ref.mask], atol=1e-4, rtol=0)


def test_the_default_is_two_scales_and_the_rotation_variant_one():
    """The upright default detects and describes at (0.84, 0.5) of the image (chosen on validation); the rotation
    variant keeps one scale unless asked; an explicit ``image_scales`` wins over both."""
    from kornia_sobelnet.feature import ROTATION_IMAGE_SCALES, default_image_scales

    assert default_image_scales() == (0.84, 0.5) == SobelNetDesNet(pretrained=False).conf["image_scales"]
    assert SobelNetDesNet(pretrained=False).detector.multiscale
    rot = SobelNetDesNet(pretrained=False, upright=False)
    assert rot.conf["image_scales"] == ROTATION_IMAGE_SCALES == (1.0,) and not rot.detector.multiscale
    assert SobelNetDesNet(pretrained=False, upright=False, image_scales=(0.75, 0.5)).conf["image_scales"] == (0.75, 0.5)
    assert SobelNetDesNet(pretrained=False, image_scales=(1.0,)).conf["image_scales"] == (1.0,)
    out = SobelNetDesNet(pretrained=False, num_features=128).eval().extract(_textured(96, 128)[0])
    xy = out["keypoints"]  # keypoints of both levels, in the image's own pixels
    assert xy.shape[0] > 0 and float(xy[:, 0].max()) > 64 and float(xy[:, 1].max()) > 48


def test_from_pretrained_takes_the_scales_of_its_config(monkeypatch):
    """``from_pretrained(config=...)`` builds with that config's default ``image_scales``, as the constructor does."""
    from kornia_sobelnet import feature

    monkeypatch.setitem(feature.CONFIG_IMAGE_SCALES, "fast", (1.0, 0.5))
    assert SobelNetDesNet(pretrained=False, config="fast").conf["image_scales"] == (1.0, 0.5)
    assert SobelNetDesNet.from_pretrained(config="fast").conf["image_scales"] == (1.0, 0.5)
    assert SobelNetDesNet.from_pretrained(config="fast", image_scales=(1.0,)).conf["image_scales"] == (1.0,)
    assert SobelNetDesNet.from_pretrained().conf["image_scales"] == feature.CONFIG_IMAGE_SCALES[feature.DEFAULT_CONFIG]


def test_description_levels_share_a_levels_image_and_keep_tiny_ones():
    """``describe_scale`` c: level i is described on the image resized by c * scales[i], a level's own image where
    the sizes agree (no second resize), resized from the smallest image at least as large otherwise; a size under
    16 px keeps the level's own image; c = 1 is the levels themselves."""
    img = torch.rand(1, 1, 100, 200)
    levels = image_levels(img, (1.0, 0.7071))
    assert description_levels(img, levels, (1.0, 0.7071), 1.0) is levels
    out = description_levels(img, levels, (1.0, 0.7071), 0.7071)
    assert [i for i, _ in out] == [0, 1] and out[0][1] is levels[1][1]
    assert tuple(out[1][1].shape[-2:]) == (50, 100)  # 0.7071 * 0.7071 of 100 x 200
    torch.testing.assert_close(out[1][1], torch.nn.functional.interpolate(
        levels[1][1], size=(50, 100), mode="bilinear", antialias=True, align_corners=False))
    tiny = torch.rand(1, 1, 24, 40)
    small = image_levels(tiny, (1.0,))
    assert description_levels(tiny, small, (1.0,), 0.5)[0][1] is small[0][1]  # 12 x 20 would be under 16 px


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.5, float("nan"), "half", True])
def test_bad_describe_scale_names_the_problem(bad):
    with pytest.raises(ValueError, match="describe_scale"):
        SobelNetDesNet(pretrained=False, describe_scale=bad)


@torch.inference_mode()
@pytest.mark.parametrize(("scales", "c"), [((1.0, 0.7071), 0.7071), ((1.0,), 0.5), ((0.8, 0.5), 0.75)])
def test_describe_scale_moves_the_descriptor_not_the_keypoints(scales, c):
    """With ``describe_scale`` the keypoints, scores and LAFs are those of the same feature without it, and each
    keypoint's descriptor is DesNet's on the image resized by c times its own level's scale, at its position
    there; extract(), forward() and the kornia descriptor's own call agree; the DesNet's MACs are those of the
    images it runs on."""
    img = _textured()
    torch.manual_seed(0)
    plain = SobelNetDesNet(pretrained=False, num_features=300, image_scales=scales).eval()
    coarse = SobelNetDesNet(pretrained=False, num_features=300, image_scales=scales, describe_scale=c,
                            sobelnet=plain.sobelnet, desnet=plain.desnet).eval()
    assert coarse.conf["describe_scale"] == c and coarse.descriptor.describe_scale == c
    a, b = plain.extract(img[0]), coarse.extract(img[0])
    for k in ("keypoints", "scores", "scales"):
        torch.testing.assert_close(b[k], a[k], atol=0, rtol=0)
    kp, level = coarse.detector.detect(img)
    level = torch.zeros_like(kp.mask, dtype=torch.long) if level is None else level
    n, size = len(b["keypoints"]), tuple(img.shape[-2:])
    for i, im in description_levels(img, image_levels(img, scales), scales, c):  # its own test above
        sel = (level[0] == i) & kp.mask[0]
        assert bool(sel.any())
        h, w = round(size[0] * c * scales[i]), round(size[1] * c * scales[i])
        assert tuple(im.shape[-2:]) == (h, w)
        pts = image_to_level_xy(kp.xy[:, sel], (h, w), size)
        torch.testing.assert_close(b["descriptors"][sel[:n]], coarse.descriptor.describe(im, pts)[0],
                                   atol=1e-4, rtol=1e-4)
    assert not torch.allclose(b["descriptors"], a["descriptors"], atol=1e-3)
    lafs, _, descs = coarse(img)
    torch.testing.assert_close(descs[0, :n], b["descriptors"], atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(coarse.descriptor(img, lafs), descs, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(lafs, plain(img)[0], atol=0, rtol=0)
    sizes = {(round(120 * c * s), round(160 * c * s)) for s in scales}
    assert coarse.macs(120, 160)["DesNet"] == sum(coarse.desnet.macs(h, w) for h, w in sizes)
    assert coarse.macs(120, 160)["SobelNet"] == plain.macs(120, 160)["SobelNet"]


def test_cli_and_bench_pass_the_describe_scale(tmp_path):
    """``--describe-scale`` reaches the feature the commands build; the bench method ``sobelnet-ms-coarse-desc``
    runs ``(1.0, 0.7071)`` described at 0.7071 and its result files record it."""
    from types import SimpleNamespace

    from kornia_sobelnet.bench.cli import run_meta
    from kornia_sobelnet.bench.extractors import build_extractor, method_describe_scale, method_image_scales
    from kornia_sobelnet.factory import build_feature

    feat = build_feature(None, 64, 5, "cpu", say=lambda *_: None, describe_scale=0.5)
    assert feat.descriptor.describe_scale == 0.5 and feat.conf["describe_scale"] == 0.5
    ex = build_extractor("sobelnet-ms-coarse-desc", 64, nms_size=5)
    assert ex.fn.feature.descriptor.describe_scale == 0.7071 == method_describe_scale("sobelnet-ms-coarse-desc")
    assert ex.fn.feature.detector.conf["image_scales"] == (1.0, 0.7071) == method_image_scales(
        "sobelnet-ms-coarse-desc")
    meta = run_meta(SimpleNamespace(score_ratio=None), ["sobelnet", "sobelnet-ms-coarse-desc", "sift"])
    assert meta["describe_scale"] == {"sobelnet-ms-coarse-desc": 0.7071}
    assert "describe_scale" not in run_meta(SimpleNamespace(score_ratio=None), ["sobelnet", "sift"])
