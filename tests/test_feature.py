import numpy as np
import pytest
import torch
from kornia.feature import DescriptorMatcher, LocalFeatureMatcher, get_laf_scale, laf_is_filled
from kornia.geometry.ransac import RANSAC

from kornia_sobelnet import DesNet, SobelNet, SobelNetDesNet, WeightsNotFoundError
from kornia_sobelnet.matching import fit_geometry, match_descriptors, scale_consistent_pairs
from kornia_sobelnet.weights import save_weights


@pytest.fixture(scope="module")
def feat():
    torch.manual_seed(0)
    return SobelNetDesNet(pretrained=False, num_features=256, nms_size=5).eval()


class TestSobelNetDesNet:
    def test_local_feature_shapes(self, feat):
        lafs, resp, descs = feat(torch.rand(2, 1, 96, 128))
        assert lafs.shape == (2, 256, 2, 3) and resp.shape == (2, 256) and descs.shape == (2, 256, 128)
        filled = laf_is_filled(lafs)
        assert bool(filled.any())
        torch.testing.assert_close(descs[filled].norm(dim=-1), torch.ones(int(filled.sum())))
        assert bool((descs[~filled] == 0).all()) and bool((resp[~filled] == 0).all())

    def test_rgb_input_equals_gray(self, feat):
        rgb = torch.rand(1, 3, 64, 64)
        from kornia.color import rgb_to_grayscale

        a, b = feat(rgb), feat(rgb_to_grayscale(rgb))
        for x, y in zip(a, b):
            torch.testing.assert_close(x, y)

    def test_bad_input(self, feat):
        with pytest.raises(ValueError, match="channel"):
            feat(torch.rand(1, 2, 64, 64))
        with pytest.raises(ValueError, match="NaN"):
            feat(torch.full((1, 1, 64, 64), float("nan")))

    def test_pretrained_true_without_weights_raises(self, monkeypatch):
        import kornia_sobelnet.weights as w

        monkeypatch.setattr(w, "packaged_weights", lambda name: None)
        with pytest.raises(WeightsNotFoundError, match="pretrained=False"):
            SobelNetDesNet(pretrained=True)

    def test_from_pretrained_folder(self, tmp_path, feat):
        save_weights(tmp_path / "sobelnet.pth", feat.sobelnet.state_dict(), feat.sobelnet.conf)
        save_weights(tmp_path / "desnet.pth", feat.desnet.state_dict(), feat.desnet.conf)
        f2 = SobelNetDesNet.from_pretrained(tmp_path, num_features=256, nms_size=5)
        img = torch.rand(1, 1, 64, 80)
        for x, y in zip(feat(img), f2(img)):
            torch.testing.assert_close(x, y)
        with pytest.raises(FileNotFoundError):
            SobelNetDesNet.from_pretrained(tmp_path / "missing")

    def test_from_pretrained_folder_with_a_broken_link_is_an_error(self, tmp_path, feat):
        # a folder whose desnet.pth links to a snapshot not written yet must not fall back to the packaged DesNet
        save_weights(tmp_path / "sobelnet.pth", feat.sobelnet.state_dict(), feat.sobelnet.conf)
        (tmp_path / "desnet.pth").symlink_to(tmp_path / "desnet_step4000.pth")
        with pytest.raises(FileNotFoundError, match="desnet_step4000.pth, which does not exist"):
            SobelNetDesNet.from_pretrained(tmp_path)

    def test_extract_gives_each_keypoints_laf_scale(self, graffiti):
        # laf_scale / s of the image scale that found it: the LAFs' scale, which scale-consistent matching reads
        torch.manual_seed(0)
        feat = SobelNetDesNet(pretrained=False, num_features=256, nms_size=5, image_scales=(0.75, 0.5)).eval()
        img = graffiti[0][0, 0, :200, :300]
        out = feat.extract(img)
        lafs = feat(img[None, None])[0]
        laf = feat.conf["laf_scale"]
        levels = torch.tensor([laf / 0.75, laf / 0.5])
        assert bool(torch.isclose(out["scales"][:, None], levels).any(dim=1).all())  # one of the two, each
        assert out["scales"].shape == out["scores"].shape
        filled = get_laf_scale(lafs)[0, : len(out["scales"]), 0, 0]
        torch.testing.assert_close(out["scales"], filled)

    def test_extract_layouts(self, feat, graffiti):
        img = (graffiti[0][0, 0, :200, :300] * 255).round().to(torch.uint8)
        ref = feat.extract(img.numpy())
        assert set(ref) == {"keypoints", "scores", "descriptors", "scales", "image_size"}
        n = ref["keypoints"].shape[0]
        assert 0 < n <= 256 and ref["descriptors"].shape == (n, 128) and ref["scores"].shape == (n,)
        assert ref["image_size"].tolist() == [300, 200]
        assert bool((ref["scores"][:-1] >= ref["scores"][1:]).all())
        rgb = np.repeat(img.numpy()[..., None], 3, axis=2)
        for other in (rgb, torch.from_numpy(rgb).permute(2, 0, 1).float() / 255, img.float() / 255):
            out = feat.extract(other)
            torch.testing.assert_close(out["keypoints"], ref["keypoints"], atol=1e-3, rtol=0)

    def test_extract_descriptors_are_the_bilinear_samples_of_desnets_map(self, feat, graffiti):
        """The float32 path samples the channels-last map's rows (sample_descriptor_rows): the same descriptors as
        grid_sample (sample_descriptors) at the returned keypoints, to float rounding."""
        from kornia_sobelnet.ops import sample_descriptors

        img = graffiti[0][..., :200, :300]
        one = SobelNetDesNet(pretrained=False, sobelnet=feat.sobelnet, desnet=feat.desnet, num_features=256,
                             image_scales=(1.0,)).eval()  # one scale: DesNet's map of the image itself
        out = one.extract(img)
        with torch.inference_mode():
            ref = sample_descriptors(feat.desnet(img), out["keypoints"][None], feat.desnet.stride)[0]
        assert out["descriptors"].shape[0] > 20
        torch.testing.assert_close(out["descriptors"], ref, atol=2e-5, rtol=0)

    def test_single_image_features_takes_the_filled_slots_wherever_they_are(self):
        from kornia_sobelnet.detector import Keypoints
        from kornia_sobelnet.feature import single_image_features

        xy = torch.arange(8.0).view(1, 4, 2)
        mask = torch.tensor([[True, False, True, False]])
        kp = Keypoints(xy, torch.tensor([[0.75, 0.0, 0.5, 0.0]]), mask)
        descs = torch.arange(12.0).view(1, 4, 3)
        out = single_image_features(kp, descs, torch.zeros(1, 1, 20, 30))
        assert out["keypoints"].tolist() == [[0.0, 1.0], [4.0, 5.0]] and out["scores"].tolist() == [0.75, 0.5]
        assert out["descriptors"].tolist() == [[0.0, 1.0, 2.0], [6.0, 7.0, 8.0]]
        prefix = single_image_features(Keypoints(xy, kp.scores, torch.tensor([[True, True, False, False]])), descs,
                                       torch.zeros(1, 1, 20, 30))
        assert prefix["keypoints"].tolist() == [[0.0, 1.0], [2.0, 3.0]] and prefix["descriptors"].shape == (2, 3)

    def test_extract_textureless_and_empty_matching(self, feat):
        out = feat.extract(np.full((80, 90), 128, np.uint8))
        assert out["keypoints"].shape == (0, 2) and out["descriptors"].shape == (0, 128)
        assert match_descriptors(out["descriptors"], out["descriptors"], "smnn").shape == (0, 2)
        assert fit_geometry(out["keypoints"], out["keypoints"]).model is None

    def test_scale_consistent_matching(self):
        from kornia_sobelnet.metrics import mutual_nn_pairs

        g = torch.Generator().manual_seed(0)
        d = torch.rand(6, 7, generator=g)
        # every scale ratio the same: exactly the plain mutual nearest neighbours
        same = scale_consistent_pairs(d, torch.full((6,), 16.0), torch.full((7,), 32.0))
        assert same.tolist() == mutual_nn_pairs(d).tolist()
        # four true pairs at twice the scale in image 1, one distractor at the same scale nearer to keypoint 0:
        # plain MNN takes the distractor, the scale-consistent matcher the true partner
        d = torch.full((4, 5), 0.9)
        for i in range(4):
            d[i, i] = 0.3
        d[0, 4] = 0.1
        s0, s1 = torch.ones(4), torch.tensor([2.0, 2.0, 2.0, 2.0, 1.0])
        assert [0, 4] in mutual_nn_pairs(d).tolist()
        assert scale_consistent_pairs(d, s0, s1).tolist() == [[0, 0], [1, 1], [2, 2], [3, 3]]
        # within the tolerance a ratio counts as the dominant one; beyond it the pair is never matched
        near = torch.tensor([2.0 * 2 ** 0.2, 2.0, 2.0, 2.0, 1.0])
        assert scale_consistent_pairs(d, s0, near).tolist() == [[0, 0], [1, 1], [2, 2], [3, 3]]
        assert scale_consistent_pairs(d, s0, near, tol=0.1).tolist() == [[1, 1], [2, 2], [3, 3]]
        assert scale_consistent_pairs(torch.zeros(0, 3), torch.ones(0), torch.ones(3)).shape == (0, 2)
        with pytest.raises(ValueError, match="must match"):
            scale_consistent_pairs(d, s0, torch.ones(4))
        with pytest.raises(ValueError, match="positive"):
            scale_consistent_pairs(d, torch.zeros(4), s1)

    def test_local_feature_matcher_pipeline(self, feat, graffiti):
        """kornia's LocalFeatureMatcher + DescriptorMatcher('smnn') + RANSAC on a crop and a shifted crop."""
        img = graffiti[0]
        a, b = img[..., 40:296, 40:360], img[..., 52:308, 60:380]  # b shows a's content moved by (-20, -12)
        matcher = LocalFeatureMatcher(feat, DescriptorMatcher("smnn", 0.95))
        with torch.inference_mode():
            out = matcher({"image0": a, "image1": b})
        k = out["keypoints0"].shape[0]
        assert k > 20
        assert out["keypoints1"].shape == (k, 2) and out["confidence"].shape == (k,)
        assert out["lafs0"].shape == (1, k, 2, 3) and out["batch_indexes"].shape == (k,)
        h, inl = RANSAC("homography", inl_th=2.0, seed=0)(out["keypoints0"].double(), out["keypoints1"].double())
        assert h.shape == (3, 3) and inl.sum() >= 8
        # the true motion is a pure translation: the inliers must agree with it
        err = (out["keypoints0"][inl] - torch.tensor([20.0, 12.0]) - out["keypoints1"][inl]).norm(dim=1)
        assert float(err.median()) < 2.0

    def test_zero_keypoints_match_zero(self, feat):
        matcher = LocalFeatureMatcher(feat, DescriptorMatcher("smnn", 0.95))
        flat = torch.full((1, 1, 64, 64), 0.3)
        out = matcher({"image0": flat, "image1": torch.rand(1, 1, 64, 64)})
        assert out["keypoints0"].shape[0] == 0

    def test_custom_networks(self):
        f = SobelNetDesNet(pretrained=False, sobelnet=SobelNet(kernel_size=3),
                           desnet=DesNet(layers=((16, 3, 2), (32, 3, 2), (64, 3, 2))), num_features=32)
        _, _, d = f(torch.rand(1, 1, 64, 64))
        assert d.shape == (1, 32, 64)


def test_compile_networks_same_output():
    torch.manual_seed(0)
    ref = SobelNetDesNet(pretrained=False, num_features=64, nms_size=5).eval()
    comp = SobelNetDesNet(pretrained=False, sobelnet=ref.sobelnet, desnet=ref.desnet, num_features=64, nms_size=5)
    img = torch.rand(1, 1, 64, 80)
    expected = [t.clone() for t in ref(img)]
    graphs = []  # what the compiler was given: both networks' computation, none of the checks

    def backend(gm, example_inputs):
        graphs.append(sum(n.op == "call_function" and "conv" in str(n.target) for n in gm.graph.nodes))
        return gm.forward

    comp.compile_networks(backend=backend)
    for a, b in zip(comp(img), expected):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    convs = {sum(isinstance(m, torch.nn.Conv2d) for m in net.modules()) for net in (comp.sobelnet, comp.desnet)}
    assert set(graphs) == convs, (graphs, convs)  # each network's convolutions all ran in one compiled graph


def test_desnet_precision_auto(monkeypatch):
    """The default is fp32 on every CPU (the same descriptors whether or not it has native bf16); ``auto`` is bf16 on
    a CPU with native bf16, fp32 elsewhere (and on GPUs); descriptors are float32 either way."""
    from kornia_sobelnet import feature

    assert feature.resolve_precision("fp32", torch.device("cpu")) == "fp32"
    assert feature.resolve_precision("auto", torch.device("cuda")) == "fp32"
    ref = SobelNetDesNet(pretrained=False, num_features=64, nms_size=5).eval()
    assert ref.conf["desnet_precision"] == feature.default_conf["desnet_precision"] == "fp32"
    img = torch.rand(1, 1, 96, 128)
    xy = torch.rand(1, 20, 2) * 90
    with torch.inference_mode():
        default = {}
        for native in (True, False):  # the default does not follow the CPU
            monkeypatch.setattr(feature, "native_cpu_bf16", lambda native=native: native)
            default[native] = ref.descriptor.describe(img, xy)
        assert torch.equal(default[True], default[False])
        out = {}
        ref.descriptor.precision = "auto"
        for native in (True, False):
            monkeypatch.setattr(feature, "native_cpu_bf16", lambda native=native: native)
            assert feature.resolve_precision("auto", torch.device("cpu")) == ("bf16" if native else "fp32")
            out[native] = ref.descriptor.describe(img, xy)
        for p in ("bf16", "fp32"):
            ref.descriptor.precision = p
            out[p] = ref.descriptor.describe(img, xy)
    assert out[True].dtype == out[False].dtype == torch.float32
    torch.testing.assert_close(out[True], out["bf16"], atol=0, rtol=0)
    torch.testing.assert_close(out[False], out["fp32"], atol=0, rtol=0)
    assert not torch.equal(out["bf16"], out["fp32"])
    torch.testing.assert_close(default[True], out["fp32"], atol=0, rtol=0)
    for bad in ("int8", "fp16"):  # fp16: an ablation of 0.1.x, removed in 0.5.0
        with pytest.raises(ValueError, match="desnet_precision must be one of fp32, bf16, auto"):
            SobelNetDesNet(pretrained=False, desnet_precision=bad)


def test_a_callers_autocast_changes_nothing():
    """SobelNet always runs float32 (bf16 scores tie on plateaus and the strict NMS drops such peaks) and DesNet in
    the precision asked for, whatever autocast the caller has on."""
    from kornia_sobelnet import SobelNetDesNet

    feat = SobelNetDesNet(num_features=300, desnet_precision="fp32").eval()
    img = torch.rand(120, 160, generator=torch.Generator().manual_seed(0))
    want = feat.extract(img)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        got = feat.extract(img)
    assert torch.equal(got["keypoints"], want["keypoints"]) and torch.equal(got["scores"], want["scores"])
    assert torch.equal(got["descriptors"], want["descriptors"])


def test_bgr_images_as_cv2_reads_them():
    from kornia_sobelnet import SobelNetDesNet
    from kornia_sobelnet.factory import sample_pair
    from kornia_sobelnet.io import read_image_u8

    rgb = read_image_u8(sample_pair()[0].parent / "photos" / "astronaut.jpg")
    bgr = np.ascontiguousarray(rgb[..., ::-1])
    feat = SobelNetDesNet(num_features=300).eval()
    want = feat.extract(rgb)
    got = feat.extract(bgr, channel_order="bgr")
    assert torch.equal(got["keypoints"], want["keypoints"])
    assert not torch.equal(feat.extract(bgr)["keypoints"], want["keypoints"])  # read as RGB: another image
    with pytest.raises(ValueError, match="channel_order"):
        feat.extract(rgb, channel_order="BGRA")


def test_the_options_table_in_the_docs_is_default_conf():
    from pathlib import Path

    from kornia_sobelnet import default_conf

    text = (Path(__file__).resolve().parents[1] / "docs" / "modules.md").read_text().split("## Options", 1)[1]
    rows = [line.split("|")[1:3] for line in text.splitlines() if line.startswith("| `")]
    table = {k.strip().strip("`"): v.strip().strip("`") for k, v in rows}
    assert list(table) == list(default_conf)
    assert table == {k: repr(v) for k, v in default_conf.items()}


@pytest.mark.parametrize("conf", [{}, {"image_scales": (1.0, 0.7071)}, {"upright": False}])
def test_the_image_is_checked_once(monkeypatch, conf):
    """``extract()``, ``forward()`` and ``detect_and_describe()`` check the image's pixels once, where it enters
    (each check is a pass over the pixels; 0.4.0 made three to five on the way through the detector, SobelNet,
    the descriptor and DesNet), and a bad image is still named as the user gave it."""
    import numpy as np

    from kornia_sobelnet import desnet, detector, feature, ops, sobelnet

    seen = []
    real = ops.check_image

    def counting(image, name="image", *args, **kwargs):
        seen.append((name, tuple(image.shape)))
        return real(image, name, *args, **kwargs)

    for module in (ops, sobelnet, desnet, detector, feature):
        monkeypatch.setattr(module, "check_image", counting)
    feat = SobelNetDesNet(pretrained=False, num_features=64, **conf).eval()
    img = torch.rand(1, 1, 96, 128)
    u8 = (img[0, 0].numpy() * 255).astype(np.uint8)
    with torch.inference_mode():
        for run in (lambda: feat.extract(u8), lambda: feat(img), lambda: feat.detect_and_describe(img)):
            seen.clear()
            run()
            assert [s for s in seen if s[0] == "image"] == [("image", (1, 1, 96, 128))]
        with pytest.raises(ValueError, match="NaN"):
            feat(torch.full((1, 1, 96, 128), float("nan")))
        with pytest.raises(ValueError, match="mask must have shape"):
            feat(img, torch.ones(1, 1, 10, 10))


def test_score_ratio_default_is_the_configs_own():
    """Each config's detector threshold when none is given (lite: 0.005 since 0.6.7, fast / paper 0.01); a given one
    wins; the detector runs with it, and a higher threshold keeps fewer keypoints."""
    from kornia_sobelnet.feature import CONFIG_SCORE_RATIO, CONFIGS, default_conf, default_score_ratio

    assert SobelNetDesNet(pretrained=False).conf["score_ratio"] == default_conf["score_ratio"] == CONFIG_SCORE_RATIO[
        "lite"]
    for config in CONFIGS:
        feat = SobelNetDesNet(pretrained=False, config=config)
        assert feat.conf["score_ratio"] == feat.detector.conf["score_ratio"] == default_score_ratio(config)
    given = SobelNetDesNet(pretrained=False, config="fast", score_ratio=0.2)
    assert given.detector.conf["score_ratio"] == 0.2
    img = torch.rand(1, 1, 96, 128, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        loose = SobelNetDesNet(pretrained=False, config="fast", score_ratio=0.0).detector.detect(img)[0].mask.sum()
        strict = given.detector.detect(img)[0].mask.sum()
    assert strict < loose
