import pytest
import torch

from kornia_sobelnet import DesNet, SobelNet, SobelNetDesNet, WeightsNotFoundError
from kornia_sobelnet.desnet import desnet_configs
from kornia_sobelnet.sobelnet import sobelnet_configs
from kornia_sobelnet.weights import save_weights


class TestNamedConfigs:
    def test_paper_and_fast(self):
        assert set(sobelnet_configs) == set(desnet_configs) == {"paper", "fast", "lite"}
        paper, fast = SobelNet(config="paper"), SobelNet(config="fast")
        assert paper.conf == SobelNet().conf  # paper is the default architecture
        assert (fast.conf["kernel_size"], fast.conf["channels"], fast.conf["num_layers"]) == (3, 4, 2)
        assert fast.head.padding_mode == "reflect" and len(fast.levels) == len(fast.conf["scales"])
        assert fast.macs() < 0.15 * paper.macs()
        dp, df = DesNet(config="paper"), DesNet(config="fast")
        assert (df.stride, df.dim) == (dp.stride, dp.dim) == (8, 128)  # same descriptor interface
        assert df.macs() < 0.25 * dp.macs()
        x = torch.rand(1, 1, 48, 64)
        assert fast.eval()(x).shape == x.shape and df.eval()(x).shape == dp.eval()(x).shape

    def test_overrides_apply_after_the_config(self):
        assert SobelNet(config="fast", channels=8).conf["channels"] == 8
        assert SobelNet(config="fast", channels=8).conf["kernel_size"] == 3

    def test_errors(self):
        with pytest.raises(ValueError, match="unknown SobelNet config 'tiny'.*fast.*paper"):
            SobelNet(config="tiny")
        with pytest.raises(ValueError, match="unknown DesNet config"):
            DesNet(config="tiny")
        for removed in ({"padding": "zeros"}, {"share_weights": True}, {"activation": "sigmoid"}):
            with pytest.raises(ValueError, match=f"unknown SobelNet options \\['{next(iter(removed))}'\\]"):
                SobelNet(**removed)  # ablation options of 0.1.x, removed from the network in 0.5.0
        with pytest.raises(ValueError, match="unknown config 'tiny'"):
            SobelNetDesNet(pretrained=False, config="tiny")

    def test_weights_that_record_removed_ablation_options(self, tmp_path):
        """A weights file of an earlier version records share_weights / activation / padding: at the value the
        network still has it loads (the shipped paper file does); at another it was an ablation network and is refused."""
        from kornia_sobelnet.errors import InvalidWeightsError
        from kornia_sobelnet.weights import load_weights, save_weights

        net = SobelNet(config="fast")
        old = {**net.conf, "share_weights": False, "activation": "softplus", "padding": "reflect"}
        loaded = SobelNet.from_pretrained(save_weights(tmp_path / "old.pth", net.state_dict(), old))
        assert loaded.conf == net.conf
        assert "share_weights" in load_weights("sobelnet")["config"]  # the shipped paper file is such a file
        for key, value in (("share_weights", True), ("activation", "sigmoid"), ("padding", "zeros")):
            path = save_weights(tmp_path / f"{key}.pth", net.state_dict(), {**old, key: value})
            with pytest.raises(InvalidWeightsError, match=f"trained with {key}={value!r}.*removed"):
                SobelNet.from_pretrained(path)

    def test_local_feature_of_each_config(self):
        for config in ("paper", "fast"):
            feat = SobelNetDesNet(pretrained=False, config=config, num_features=32).eval()
            lafs, resp, descs = feat(torch.rand(1, 1, 64, 96))
            assert lafs.shape == (1, 32, 2, 3) and descs.shape == (1, 32, 128)
            assert feat.sobelnet.conf == SobelNet(config=config).conf


class TestSobelNet:
    def test_smoke_cardinality(self):
        net = SobelNet().eval()
        for shape in [(1, 1, 64, 80), (3, 1, 33, 47)]:
            out = net(torch.rand(shape))
            assert out.shape == shape
            assert bool((out >= 0).all())

    def test_macs_match_table_iv(self, capsys):
        macs = SobelNet().macs(480, 640)
        print(f"SobelNet MACs at 640x480: {macs / 1e9:.3f} G (paper Table IV: 1.889 G)")
        # floor() of the 1/sqrt(2) level size makes it 0.05% smaller than the paper's 1 + 1/2 + 1/4 count
        assert macs == pytest.approx(1.889e9, rel=2e-3)
        assert SobelNet(kernel_size=3).macs(480, 640) < 0.4 * macs

    def test_exceptions(self):
        net = SobelNet()
        with pytest.raises(ValueError, match="channel"):
            net(torch.rand(1, 3, 32, 32))
        with pytest.raises(ValueError, match="at least"):
            net(torch.rand(1, 1, 10, 32))
        with pytest.raises(ValueError, match="NaN"):
            net(torch.full((1, 1, 32, 32), float("nan")))
        with pytest.raises(TypeError, match="floating"):
            net(torch.zeros(1, 1, 32, 32, dtype=torch.uint8))
        with pytest.raises(ValueError, match="unknown SobelNet options"):
            SobelNet(channel=8)

    def test_gradcheck(self):
        net = SobelNet(channels=2).double()
        x = torch.rand(1, 1, 16, 16, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(net, (x,), eps=1e-6, atol=1e-4, fast_mode=True)

    def test_pretrained_without_packaged_weights_raises(self, monkeypatch):
        import kornia_sobelnet.weights as w

        monkeypatch.setattr(w, "packaged_weights", lambda name: None)
        with pytest.raises(WeightsNotFoundError, match="train.py"):
            SobelNet(pretrained=True)

    def test_from_pretrained_roundtrip(self, tmp_path):
        net = SobelNet(kernel_size=3).eval()
        path = save_weights(tmp_path / "s.pth", net.state_dict(), net.conf)
        net2 = SobelNet.from_pretrained(path)
        assert net2.conf["kernel_size"] == 3
        x = torch.rand(1, 1, 32, 40)
        torch.testing.assert_close(net(x), net2(x))

    def test_weights_file_must_hold_tensors_only(self, tmp_path):
        import argparse

        torch.save({"state_dict": {}, "obj": argparse.Namespace(code="not a tensor")}, tmp_path / "bad.pth")
        with pytest.raises(Exception, match="(?i)weights_only|unpickl|global"):
            SobelNet.from_pretrained(tmp_path / "bad.pth")


class TestDesNet:
    def test_smoke_cardinality_and_norm(self):
        net = DesNet().eval()
        out = net(torch.rand(2, 1, 64, 81))
        assert out.shape == (2, 128, 8, 11)
        torch.testing.assert_close(out.norm(dim=1), torch.ones(2, 8, 11))

    def test_macs_and_receptive_field(self):
        net = DesNet()
        macs = net.macs(480, 640)
        print(f"DesNet MACs at 640x480: {macs / 1e9:.3f} G (paper Table IV: 4.819 G), receptive field "
              f"{net.receptive_field()} px")
        assert macs == pytest.approx(4.819e9, rel=1e-3)
        assert net.receptive_field() == 75
        assert net.stride == 8 and net.dim == 128

    def test_describe(self):
        net = DesNet().eval()
        img = torch.rand(1, 1, 64, 64)
        kp = torch.tensor([[[16.0, 24.0], [0.0, 0.0]]])
        d = net.describe(img, kp)
        assert d.shape == (1, 2, 128)
        torch.testing.assert_close(d[0, 0], net(img)[0, :, 3, 2])  # (16, 24) is exactly cell (row 3, col 2)

    def test_exceptions(self):
        with pytest.raises(ValueError, match="channel"):
            DesNet()(torch.rand(1, 3, 64, 64))
        with pytest.raises(ValueError, match="4 dims"):
            DesNet()(torch.rand(64, 64))

    def test_gradcheck(self):
        net = DesNet(layers=((4, 3, 2), (4, 3, 1), (4, 5, 1))).double()
        x = torch.rand(1, 1, 16, 16, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(net, (x,), eps=1e-6, atol=1e-4, fast_mode=True)


def test_channels_last_is_the_same_computation():
    """The speed-up keeps the result: the same weights in the default (contiguous) layout give the same output."""
    torch.manual_seed(0)
    for net in (SobelNet().eval(), DesNet().eval()):
        x = torch.rand(2, 1, 64, 96)
        out = net(x)
        ref_net = type(net)()
        ref_net.load_state_dict(net.state_dict())
        ref_net.set_channels_last(False)
        assert next(ref_net.parameters()).is_contiguous()
        with torch.no_grad():
            torch.testing.assert_close(out, ref_net(x), atol=1e-5, rtol=1e-4)


class TestRowStrips:
    """Large images run SobelNet's full-resolution level and head in row strips (``tile_pixels``): same output."""

    @pytest.mark.parametrize("config, conf", [("fast", {}), ("paper", {}), ("fast", {"scales": (0.5, 1.0)}),
                                              ("lite", {}), ("lite", {"scales": (1.0, 0.7071, 0.5)})])
    @pytest.mark.parametrize("shape", [(2, 1, 97, 131), (1, 1, 240, 320)])
    def test_strips_equal_the_whole_image(self, config, conf, shape):
        torch.manual_seed(0)
        whole = SobelNet(config=config, tile_pixels=0, **conf).eval()
        x = torch.rand(shape)
        with torch.inference_mode():
            ref = whole(x)
            for tile in (2000, 9000, shape[-1] * shape[-2] - 1):  # many thin strips ... two strips
                net = SobelNet(config=config, tile_pixels=tile, **conf).eval()
                net.load_state_dict(whole.state_dict())
                torch.testing.assert_close(net(x), ref, atol=1e-6 * float(ref.abs().max()), rtol=1e-5)

    def test_strips_are_used_and_differentiable(self, monkeypatch):
        net = SobelNet(config="fast", tile_pixels=500)
        calls = []
        orig = SobelNet._strip_logits
        monkeypatch.setattr(SobelNet, "_strip_logits", lambda self, *a: calls.append(a[-1]) or orig(self, *a))
        x = torch.rand(1, 1, 40, 48, requires_grad=True)
        net(x).sum().backward()
        whole = SobelNet(config="fast", tile_pixels=0)
        whole.load_state_dict(net.state_dict())
        x2 = x.detach().clone().requires_grad_(True)
        whole(x2).sum().backward()
        assert calls == [500]
        torch.testing.assert_close(x.grad, x2.grad, atol=1e-5, rtol=1e-4)
        assert net.levels[0][0].weight.grad is not None

    def test_graph_capture_uses_the_whole_image(self, monkeypatch):
        """torch.compile / torch.export / ONNX trace one shape-independent graph: no strip loop in it."""
        net = SobelNet(config="fast", tile_pixels=500).eval()
        monkeypatch.setattr(SobelNet, "_strip_logits", lambda *a: pytest.fail("strips while tracing"))
        monkeypatch.setattr(torch.compiler, "is_compiling", lambda: True)
        assert net(torch.rand(1, 1, 40, 48)).shape == (1, 1, 40, 48)

    def test_row_strips_cover_the_rows(self):
        from kornia_sobelnet.ops import row_strips

        for h, w, tile in [(960, 1280, 1 << 18), (17, 16, 1), (480, 640, 10**9), (100, 7, 50)]:
            strips = row_strips(h, w, tile)
            assert strips[0][0] == 0 and strips[-1][1] == h
            assert all(a < e and e == a2 for (a, e), (a2, _) in zip(strips, strips[1:]))
            rows = max(e - a for a, e in strips)
            assert rows * w <= max(tile, w) or len(strips) == h  # no strip above the budget (one row at least)
            assert min(e - a for a, e in strips) >= rows / 2  # balanced: no sliver at the end


class TestStreaming:
    """Above ``stream_pixels`` every SobelNet level, the pyramid included, runs in row strips (bounded memory)."""

    @pytest.mark.parametrize("config, conf", [("fast", {}), ("paper", {}), ("fast", {"scales": (0.5, 1.0)}),
                                              ("lite", {}), ("lite", {"scales": (1.0, 0.7071, 0.5)})])
    @pytest.mark.parametrize("shape", [(2, 1, 97, 131), (1, 1, 203, 64)])
    def test_streamed_equals_the_whole_image(self, config, conf, shape):
        torch.manual_seed(0)
        whole = SobelNet(config=config, tile_pixels=0, stream_pixels=0, **conf).eval()
        x = torch.rand(shape)
        with torch.inference_mode():
            ref = whole(x)
            for tile in (700, 4000, shape[-1] * shape[-2] - 1):  # many thin strips ... two strips
                net = SobelNet(config=config, tile_pixels=tile, stream_pixels=100, **conf).eval()
                net.load_state_dict(whole.state_dict())
                torch.testing.assert_close(net(x), ref, atol=2e-6 * float(ref.abs().max()), rtol=1e-5)

    def test_streaming_is_used_above_stream_pixels_only(self, monkeypatch):
        calls = []
        orig = SobelNet._streamed_logits
        monkeypatch.setattr(SobelNet, "_streamed_logits", lambda self, x, t: calls.append(t) or orig(self, x, t))
        net = SobelNet(config="fast", tile_pixels=900, stream_pixels=40 * 48 - 1).eval()
        net(torch.rand(1, 1, 40, 48))
        net(torch.rand(1, 1, 39, 48))  # not above: the whole-image levels
        assert calls == [900]
        monkeypatch.setattr(torch.compiler, "is_compiling", lambda: True)  # traced graphs: never streamed
        net(torch.rand(1, 1, 40, 48))
        assert calls == [900]

    def test_pyramid_rows_equal_the_pyramid(self):
        import math

        from kornia_sobelnet.ops import image_pyramid, pyramid_level_rows, pyramid_level_size

        torch.manual_seed(0)
        for h, w in [(97, 131), (333, 45), (16, 16)]:
            x = torch.rand(2, 1, h, w)
            for s in (1 / math.sqrt(2), 0.5, 0.3):
                level = image_pyramid(x, [s])[0]
                hl = pyramid_level_size(h, s)
                assert level.shape[-2:] == (hl, pyramid_level_size(w, s))
                for a, e in [(0, hl), (0, 1), (2, min(5, hl)), (hl - 1, hl), (hl // 2, hl)]:
                    torch.testing.assert_close(pyramid_level_rows(x, s, a, e), level[..., a:e, :],
                                               atol=1e-5, rtol=1e-5)

    def test_resize_rows_equal_interpolate(self):
        import torch.nn.functional as F

        from kornia_sobelnet.ops import bilinear_source_rows, resize_rows

        torch.manual_seed(0)
        src = torch.rand(1, 3, 48, 40)
        for h, w in [(97, 131), (48, 90), (200, 41)]:
            ref = F.interpolate(src, size=(h, w), mode="bilinear", align_corners=False)
            for a, e in [(0, h), (0, 1), (7, 20), (h - 3, h)]:
                y0, y1, _ = bilinear_source_rows(48, h, a, e)
                first, last = int(y0.min()), int(y1.max()) + 1
                out = resize_rows(src[..., first:last, :], first, h, w, a, e, 48)
                torch.testing.assert_close(out, ref[..., a:e, :], atol=1e-5, rtol=1e-5)


def test_fused_desnet_is_the_same_computation():
    """At CPU float32 inference DesNet fuses each ReLU into its convolution; training, autocast and export do not."""
    from kornia_sobelnet.ops import can_fuse

    torch.manual_seed(0)
    for config in ("fast", "paper", "lite"):
        net = DesNet(config=config).eval()
        x = torch.rand(2, 1, 72, 88)
        with torch.inference_mode():
            assert can_fuse(x.contiguous(memory_format=torch.channels_last), net.net, zero_padding=True)
            fused = net(x)
        eager = torch.nn.functional.normalize(net.net(x.contiguous(memory_format=torch.channels_last)), dim=1)
        torch.testing.assert_close(fused, eager, atol=1e-6, rtol=1e-5)
        assert not can_fuse(x, net.net, zero_padding=True)  # grad enabled, parameters require grad
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
            assert not can_fuse(x, net.net, zero_padding=True)
            assert net(x).dtype == torch.bfloat16  # autocast still reaches the convolutions


@pytest.mark.parametrize("config", ["paper", "fast", "lite"])
def test_desnet_strips_give_the_whole_image_descriptors(config):
    """describe() of a large image runs in row strips; the descriptors equal the whole-image ones, keypoints on
    strip edges and image borders included."""
    from kornia_sobelnet import DesNet

    torch.manual_seed(0)
    net = DesNet(pretrained=False, config=config).eval()
    img = torch.rand(2, 1, 203, 157)
    ys = torch.cat([torch.arange(0.0, 203.0, 3.7), torch.tensor([0.0, 202.0, 31.9, 32.0, 32.1, 63.5, 64.0])])
    xy = torch.stack([torch.rand(ys.numel()) * 156, ys], dim=-1)[None].repeat(2, 1, 1)
    with torch.inference_mode():
        whole = net.describe(img, xy)
        net.conf["tile_pixels"] = 157 * 32  # 4-map-row strips: many strip edges
        strips = net.describe(img, xy)
    assert torch.allclose(whole, strips, atol=1e-5), (whole - strips).abs().max()
    assert net.strip_halo() >= 1 + net.receptive_field() // 2 // net.stride


def test_desnet_strips_are_the_documented_size():
    """A strip's own rows hold about ``tile_pixels`` image pixels (they held an eighth of it: s^2 for s, which made
    the halo's share of the work up to 3x at 100 MP)."""
    from kornia_sobelnet import DesNet

    net = DesNet(pretrained=False, config="fast").eval()
    net.conf["tile_pixels"] = 400 * 8 * 10  # ten map rows of a 400-pixel-wide image
    heights = []
    orig = net.forward_unchecked
    net.forward_unchecked = lambda x: heights.append(x.shape[-2]) or orig(x)
    img = torch.rand(1, 1, 400, 400)
    xy = torch.stack([torch.full((50,), 200.0), torch.linspace(0, 399, 50)], -1)[None]
    with torch.inference_mode():
        net.describe(img, xy)
    halo = net.strip_halo() * net.stride
    assert len(heights) == 5  # 50 map rows in strips of 10
    assert heights[1] == 10 * net.stride + 2 * halo  # an inner strip: its own 80 image rows and a halo each side


class TestSpaceToDepth:
    """``space_to_depth=2`` (the ``lite`` SobelNet): the full-resolution level on 2x2 cells, the head's 4 outputs per
    cell pixel-shuffled back: a full-resolution map without multi-channel full-resolution tensors."""

    def test_the_full_level_runs_on_cells_and_the_map_has_the_image_size(self):
        torch.manual_seed(0)
        net = SobelNet(config="lite").eval()
        assert net.levels[0][0].in_channels == 4 and net.levels[1][0].in_channels == 1
        assert net.head.out_channels == 4
        for shape in [(1, 1, 48, 64), (2, 1, 33, 47), (1, 1, 16, 17)]:  # odd sides: padded for the cells, cropped
            x = torch.rand(shape)
            y = net(x)
            assert y.shape == x.shape and bool((y >= 0).all())

    def test_a_flat_image_gives_a_flat_map_and_no_keypoints(self):
        """Each of a cell's 4 pixels has its own head output; without biases, from the Sobel magnitude above its
        flat floor, a flat image still gives one value (no 2x2 pattern whose maxima a 3x3 NMS would keep), and a flat
        block in a photo gets no keypoint beyond the reach of its edges."""
        from kornia_sobelnet import SobelNetDetector

        torch.manual_seed(0)
        net = SobelNet(config="lite").eval()
        flat = torch.full((1, 1, 64, 64), 0.5)
        with torch.no_grad():
            score = net(flat)
        assert torch.equal(score, torch.full_like(score, float(score[0, 0, 0, 0])))
        for nms in (3, 5):
            kp, _ = SobelNetDetector(net, num_features=100, nms_size=nms).eval().detect(flat)
            assert int(kp.mask.sum()) == 0
        img = torch.rand(1, 1, 128, 128)
        img[..., 20:108, 20:108] = 0.7  # a flat (saturated) block in a textured image
        kp, _ = SobelNetDetector(net, num_features=2000, nms_size=3, score_ratio=0.0).eval().detect(img)
        xy = kp.xy[kp.mask]
        assert len(xy) > 50  # the texture has keypoints ...
        deep = ((xy > 36) & (xy < 92)).all(dim=1)  # ... the block, beyond the reach of its edges (16 px), has none
        assert int(deep.sum()) == 0

    def test_the_head_writes_each_pixel_of_its_cell(self):
        """Output pixel (2i + a, 2j + b) is head channel 2a + b at cell (i, j) (pixel shuffle), not a blurred or
        shifted copy: a head whose channel 1 sums the features and whose others subtract them lights up the odd
        columns of the even rows only."""
        torch.manual_seed(0)
        net = SobelNet(config="lite", scales=(1.0,)).eval()
        with torch.no_grad():
            net.head.weight.fill_(-1.0)
            net.head.weight[1] = 1.0
            logits = net.logits(torch.rand(1, 1, 32, 32))
        lit = logits[0, 0, 0::2, 1::2]
        assert float(lit.min()) >= 0 and float(lit.mean()) > 0
        others = torch.cat([logits[0, 0, 1::2, :].flatten(), logits[0, 0, 0::2, 0::2].flatten()])
        assert float(others.max()) <= 0

    def test_macs_count_the_cells(self):
        net = SobelNet(config="lite")
        c = net.conf["channels"]
        cells = 240 * 320
        full = cells * (4 * c * 9 + c * c * 9)  # the full level: 4 -> c, c -> c on 2x2 cells
        half = cells * (1 * c * 9 + c * c * 9)  # the 1/2 level on its own pixels (as many as the cells)
        assert net.macs(480, 640) == full + half + cells * c * 4 * 9

    def test_gradients_reach_every_level(self):
        net = SobelNet(config="lite")
        x = torch.rand(2, 1, 40, 56, requires_grad=True)
        net(x).sum().backward()
        assert all(lvl[0].weight.grad is not None and float(lvl[0].weight.grad.abs().sum()) > 0 for lvl in net.levels)
        assert x.grad is not None and bool(torch.isfinite(x.grad).all())

    def test_bad_values(self):
        with pytest.raises(ValueError, match="space_to_depth must be 1 or 2, got 3"):
            SobelNet(space_to_depth=3)
        with pytest.raises(ValueError, match="every scale must be >= 1/2"):
            SobelNet(config="lite", scales=(1.0, 0.25))


class TestFactoredDesNetLayers:
    """A DesNet layer ``(channels, k, stride, 1)`` is a k x k depthwise convolution and a 1x1 one (the ``lite``
    DesNet): the receptive field and the stride of the k x k layer at a fraction of its multiply-accumulates."""

    def test_structure_receptive_field_and_cost(self):
        lite, fast = DesNet(config="lite"), DesNet(config="fast")
        assert [len(layer) for layer in lite.conf["layers"]] == [3, 4, 3, 4, 3, 4, 4]  # 2, 4, 6, 7 factored (0.6.15)
        convs = [m for m in lite.net if isinstance(m, torch.nn.Conv2d)]
        assert len(convs) == 11  # three plain layers, four factored ones (two convolutions each)
        dw = convs[1]
        assert (dw.groups, dw.in_channels, dw.out_channels, dw.kernel_size, dw.bias) == (16, 16, 16, (3, 3), None)
        assert convs[2].kernel_size == (1, 1)
        layers = list(lite.net)
        assert isinstance(layers[layers.index(dw) + 1], torch.nn.Conv2d)  # no ReLU between the two halves
        assert (lite.stride, lite.dim, lite.receptive_field()) == (fast.stride, fast.dim, fast.receptive_field())
        assert lite.macs() < 0.3 * fast.macs()
        x = torch.rand(1, 1, 48, 64)
        assert lite.eval()(x).shape == fast.eval()(x).shape

    def test_a_factored_layer_equals_its_rank_one_convolution(self):
        """Depthwise kernel d_c and 1x1 weights p_oc give the k x k convolution with weights p_oc * d_c."""
        torch.manual_seed(0)
        net = DesNet(layers=((8, 3, 1, 1),)).eval()
        dw, pw = [m for m in net.net if isinstance(m, torch.nn.Conv2d)]
        plain = DesNet(layers=((8, 3, 1),)).eval()
        conv = plain.net[0]
        with torch.no_grad():
            conv.weight.copy_(pw.weight[:, :, 0, 0, None, None] * dw.weight[:, 0][None])
            conv.bias.copy_(pw.bias)
        x = torch.rand(2, 1, 20, 24)
        torch.testing.assert_close(net(x), plain(x), atol=1e-5, rtol=1e-5)

    @pytest.mark.parametrize("layer", [(16, 3), (16, 3, 2, 2), (0, 3, 1), (16, 3, 1, 1, 1)])
    def test_bad_layers_are_named(self, layer):
        says = "a DesNet layer is \\(channels, kernel, stride\\[, factored 0 \\| 1\\]\\)"
        with pytest.raises(ValueError, match=says):
            DesNet(layers=(layer,))

    def test_the_factored_start_keeps_the_plain_layers_and_the_rank_one_part(self):
        from kornia_sobelnet.training.factor import factored_start, rank1_factors

        torch.manual_seed(0)
        fast, lite = DesNet(config="fast"), DesNet(config="lite")
        factored_start(fast, lite)
        f = [m for m in fast.net if isinstance(m, torch.nn.Conv2d)]
        lc = [m for m in lite.net if isinstance(m, torch.nn.Conv2d)]
        assert torch.equal(lc[0].weight, f[0].weight) and torch.equal(lc[3].weight, f[2].weight)  # plain: copied
        w = f[1].weight  # the first factored layer: its rank-1 part per input channel
        approx = lc[2].weight[:, :, 0, 0, None, None] * lc[1].weight[:, 0][None]
        resid = (w - approx).flatten(2).norm(dim=2) ** 2 / w.flatten(2).norm(dim=2).pow(2).sum(0, keepdim=True)
        _, _, energy = rank1_factors(w)
        torch.testing.assert_close(resid.sum(0), 1 - energy, atol=1e-4, rtol=1e-4)  # Eckart-Young: what is left
        rank1 = torch.randn(8, 1, 1, 1) * torch.randn(1, 3, 3, 3)  # an exactly rank-1 kernel comes back exactly
        d, p, e = rank1_factors(rank1)
        torch.testing.assert_close(p[:, :, 0, 0, None, None] * d[:, 0][None], rank1, atol=1e-5, rtol=1e-5)
        assert bool((e > 0.999).all())
        with pytest.raises(ValueError, match="differ in channels"):
            factored_start(DesNet(config="paper"), DesNet(config="lite"))
        with pytest.raises(ValueError, match="cannot be unfactored"):
            factored_start(DesNet(config="lite"), DesNet(config="fast"))

    def test_more_layers_factored_from_a_factored_desnet(self, tmp_path):
        from kornia_sobelnet.training.factor import factored_layers, factored_start, main, rank1_factors
        from kornia_sobelnet.weights import save_weights

        torch.manual_seed(0)
        # the lite DesNet's layers (0.6.0-): 2 and 7 factored
        lite = DesNet(layers=((16, 3, 2), (16, 3, 1, 1), (32, 3, 2), (32, 3, 1), (64, 3, 2), (64, 3, 1), (128, 3, 1, 1)))
        layers = factored_layers(lite.conf["layers"], [4, 6])
        assert [len(layer) == 4 and layer[3] == 1 for layer in layers] == [False, True, False, True, False, True, True]
        more = factored_start(lite, DesNet(layers=layers))
        src = [m for m in lite.net if isinstance(m, torch.nn.Conv2d)]
        dst = [m for m in more.net if isinstance(m, torch.nn.Conv2d)]
        # lite: c0 | dw1 pw1 | c2 | c3 | c4 | c5 | dw6 pw6; more: c0 | dw1 pw1 | c2 | dw3 pw3 | c4 | dw5 pw5 | dw6 pw6
        for i, j in [(0, 0), (1, 1), (2, 2), (3, 3), (5, 6), (7, 9), (8, 10)]:  # plain and factored layers: copied
            assert torch.equal(dst[j].weight, src[i].weight)
        d, p, _ = rank1_factors(src[4].weight)  # layer 4 (32 -> 32): its rank-1 part, and its bias
        assert torch.equal(dst[4].weight, d) and torch.equal(dst[5].weight, p) and torch.equal(dst[5].bias, src[4].bias)
        with pytest.raises(ValueError, match="layer numbers 1..7"):
            factored_layers(lite.conf["layers"], [8])
        save_weights(tmp_path / "lite.pth", lite.state_dict(), lite.conf)
        args = [str(tmp_path / "lite.pth"), str(tmp_path / "more.pth"), "--config", "fast", "--factor", "2,4,6,7"]
        assert main(args) == 0  # fast's layers with 2, 4, 6 and 7 factored: the same network
        again = DesNet.from_pretrained(tmp_path / "more.pth")
        assert again.conf["layers"] == layers and again.macs() < lite.macs() / 1.9
        with pytest.raises(SystemExit):
            main([str(tmp_path / "lite.pth"), str(tmp_path / "x.pth"), "--factor", "9"])
