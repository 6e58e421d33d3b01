import numpy as np
import pytest
import torch

import math

from kornia.filters import spatial_gradient
from kornia.geometry.subpix import nms2d
from kornia.geometry.transform import pyrdown

from kornia_sobelnet.ops import (check_image, image_pyramid, sample_descriptors, sobel_magnitude, strict_local_maxima,
                                 gray_size, to_gray_tensor)


class TestSobelMagnitude:
    def test_eq1_value(self):
        img = torch.zeros(1, 1, 8, 8)
        img[..., :, 4:] = 1.0  # vertical step edge between columns 3 and 4
        m = sobel_magnitude(img)
        # |filter_x| response next to a unit step is 1 + 2 + 1 = 4, filter_y is 0 (eq. 1)
        torch.testing.assert_close(m[0, 0, 2:6, 3], torch.full((4,), 4.0), atol=1e-3, rtol=0)
        assert m[0, 0, 4, 0] < 1e-2 and m[0, 0, 4, 7] < 1e-2

    def test_diagonal(self):
        img = torch.zeros(1, 1, 9, 9)
        img[..., 5:, :] = 1.0
        img[..., :, 5:] = 1.0
        m = sobel_magnitude(img)
        gx, gy = 1.0 + 2.0 + 0.0, 1.0 + 2.0 + 0.0  # corner pixel (4, 4): partial overlap of both kernels
        assert m[0, 0, 4, 4] == pytest.approx(float(np.hypot(gx, gy)), abs=1e-3)


    @pytest.mark.parametrize("shape", [(1, 1, 17, 23), (3, 1, 48, 64)])
    def test_same_as_kornia_spatial_gradient(self, shape):
        img = torch.rand(*shape, dtype=torch.float64)
        g = spatial_gradient(img, mode="sobel", order=1, normalized=False)
        ref = torch.sqrt(g.pow(2).sum(dim=2) + 1e-6)
        torch.testing.assert_close(sobel_magnitude(img), ref, atol=1e-12, rtol=1e-12)

    def test_gradcheck(self):
        img = torch.rand(1, 1, 6, 7, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(sobel_magnitude, (img,))


class TestImagePyramid:
    @pytest.mark.parametrize("hw", [(480, 640), (33, 47), (17, 16)])
    def test_levels_equal_kornia_pyrdown(self, hw):
        img = torch.rand(2, 1, *hw)
        scales = (1.0, 1.0 / math.sqrt(2.0), 0.5, 0.3)
        levels = image_pyramid(img, scales)
        assert levels[0] is img
        for s, lv in zip(scales[1:], levels[1:]):
            ref = pyrdown(img, border_type="reflect", align_corners=False, factor=1.0 / s)
            assert lv.shape == ref.shape
            torch.testing.assert_close(lv, ref, atol=1e-6, rtol=0)  # the separable blur rounds differently

    @pytest.mark.parametrize("hw", [(480, 640), (404, 538), (16, 18), (33, 47), (34, 47)])
    def test_the_half_level_alone_equals_kornia_pyrdown(self, hw):
        """``(1.0, 0.5)`` (the lite SobelNet): even sides take the 6-tap stride-2 filter at the output pixels only,
        odd ones the blur and the resize; both equal pyrdown by 2, and the autograd graph reaches the image."""
        img = torch.rand(2, 1, *hw, requires_grad=True)
        half = image_pyramid(img, (1.0, 0.5))[1]
        ref = pyrdown(img, border_type="reflect", align_corners=False, factor=2.0)
        assert half.shape == ref.shape
        torch.testing.assert_close(half, ref, atol=1e-6, rtol=0)
        (grad,) = torch.autograd.grad(half.sum(), img)
        (ref_grad,) = torch.autograd.grad(ref.sum(), img)
        torch.testing.assert_close(grad, ref_grad, atol=1e-5, rtol=0)


class TestStrictLocalMaxima:
    @pytest.mark.parametrize("k", [3, 5, 7, 9, 15])
    def test_same_mask_as_kornia_nms2d(self, k):
        torch.manual_seed(k)
        x = torch.rand(2, 1, 48, 61)
        x[0, 0, 10:20, 10:20] = 0.9  # a plateau: no strict maximum
        x[1, 0, 5, 5:9] = 2.0  # ties with a neighbour
        x = x.round(decimals=2)  # many ties
        ref = nms2d(x, (k, k), mask_only=True)
        out = strict_local_maxima(x, k)
        assert out.dtype == torch.bool and out.shape == x.shape
        assert torch.equal(out, ref)
        assert int(out.sum()) >= 2  # not vacuous: there are maxima to find

    def test_small_and_bad_inputs(self):
        assert not strict_local_maxima(torch.rand(1, 1, 4, 30), 5).any()
        with pytest.raises(ValueError, match="odd"):
            strict_local_maxima(torch.rand(1, 1, 8, 8), 4)


class TestCheckImage:
    @pytest.mark.parametrize(
        "x, err, msg",
        [
            (np.zeros((1, 1, 32, 32), np.float32), TypeError, "torch.Tensor"),
            (torch.zeros(32, 32), ValueError, "4 dims"),
            (torch.zeros(1, 3, 32, 32), ValueError, "channel"),
            (torch.zeros(1, 1, 32, 32, dtype=torch.uint8), TypeError, "floating point"),
            (torch.zeros(1, 1, 8, 64), ValueError, "at least 16x16"),
            (torch.full((1, 1, 32, 32), float("nan")), ValueError, "NaN"),
            (torch.full((1, 1, 32, 32), float("inf")), ValueError, "Inf"),
        ],
    )
    def test_errors(self, x, err, msg):
        with pytest.raises(err, match=msg):
            check_image(x)


class TestToGray:
    def test_layouts_agree(self):
        rgb = (torch.rand(40, 50, 3) * 255).to(torch.uint8)
        ref = to_gray_tensor(rgb.numpy())
        assert ref.shape == (1, 1, 40, 50) and ref.dtype == torch.float32
        torch.testing.assert_close(to_gray_tensor(rgb.permute(2, 0, 1).float() / 255), ref, atol=1e-6, rtol=0)
        torch.testing.assert_close(to_gray_tensor(rgb.numpy().astype(np.float32) / 255), ref, atol=1e-6, rtol=0)
        gray = to_gray_tensor(rgb[..., 0].numpy())
        torch.testing.assert_close(gray, rgb[None, None, :, :, 0].float() / 255)

    def test_read_only_arrays_convert_without_a_warning(self):
        """``np.asarray(PIL.Image.open(...))`` is read-only: every layout converts to the writable array's grey, and
        torch's "The given NumPy array is not writable" warning (once per process, so checked in a fresh one) never
        comes from the conversion."""
        import subprocess
        import sys

        code = (
            "import warnings, numpy as np\n"
            "warnings.simplefilter('error')\n"
            "from kornia_sobelnet.ops import to_gray_tensor\n"
            "rgb = (np.arange(40 * 50 * 3) % 251).astype(np.uint8).reshape(40, 50, 3)\n"
            "for a in (rgb, rgb[..., 0], rgb.astype(np.float32) / 255, rgb[..., :1]):\n"
            "    ro = a.copy(); ro.flags.writeable = False\n"
            "    for order in ('rgb', 'bgr'):\n"
            "        assert (to_gray_tensor(ro, order) == to_gray_tensor(a, order)).all()\n"
            "print('ok')\n")
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False)
        assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-2000:]

    def test_gray_size_is_the_conversions_size(self):
        """gray_size reads from the shape alone the (H, W) that to_gray_tensor gives, for every layout it takes."""
        rgb = (np.random.default_rng(0).random((40, 50, 3)) * 255).astype(np.uint8)
        t = torch.from_numpy(rgb)
        layouts = [rgb, rgb[..., :1], np.dstack([rgb, rgb[..., :1]]), rgb[..., 0], rgb.astype(np.float32) / 255,
                   rgb[..., 0] > 127, t[..., 0], t.permute(2, 0, 1), t.permute(2, 0, 1)[None], t[None, None, ..., 0],
                   t.permute(2, 0, 1)[:1].float() / 255]
        for x in layouts:
            assert gray_size(x) == tuple(to_gray_tensor(x).shape[-2:]) == (40, 50), getattr(x, "shape", x)
        for bad in ("image.png", np.zeros((2, 3, 4, 5)), torch.zeros(2, 1, 4, 5), torch.zeros(5)):
            assert gray_size(bad) is None
            with pytest.raises((TypeError, ValueError)):
                to_gray_tensor(bad)

    @pytest.mark.parametrize(
        "x, err, msg",
        [
            ("image.png", TypeError, "numpy array or a torch.Tensor"),
            (np.zeros((4, 5, 6, 7)), ValueError, "one image"),
            (np.zeros((10, 10, 2)), ValueError, "channels"),
            (np.full((20, 20), 200.0), ValueError, r"\[0, 1\]"),
            (np.zeros((20, 20), np.complex64), TypeError, "dtype"),
        ],
    )
    def test_errors(self, x, err, msg):
        with pytest.raises(err, match=msg):
            to_gray_tensor(x)


class TestSampleDescriptors:
    def test_pixel_centre_convention_hand_computed(self):
        # map of stride 8: cell (i, j) sits on image pixel (8j, 8i). Point (12, 4) is half way between
        # columns 1 and 2 and half way between rows 0 and 1.
        m = torch.tensor([[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]]])[None]
        out = sample_descriptors(m, torch.tensor([[[12.0, 4.0], [16.0, 0.0]]]), stride=8)
        # bilinear: 0.25 * (2 + 3 + 5 + 6) = 4 ; second channel 1 -> normalised (4, 1) / sqrt(17)
        torch.testing.assert_close(out[0, 0], torch.tensor([4.0, 1.0]) / 17**0.5)
        # exactly on cell (0, 2): value 3 and 1
        torch.testing.assert_close(out[0, 1], torch.tensor([3.0, 1.0]) / 10**0.5)
        assert out.shape == (1, 2, 2)

    def test_unit_norm(self):
        m = torch.randn(2, 16, 5, 6)
        out = sample_descriptors(m, torch.rand(2, 7, 2) * 40, stride=8)
        torch.testing.assert_close(out.norm(dim=-1), torch.ones(2, 7))


def test_uint8_rgb_fast_path_equals_the_generic_conversion():
    import numpy as np

    from kornia_sobelnet.ops import to_gray_tensor

    img = (np.random.default_rng(0).random((37, 53, 4)) * 255).astype(np.uint8)  # RGBA: alpha dropped
    fast = to_gray_tensor(img)
    generic = to_gray_tensor(torch.from_numpy(img[..., :3].copy()).permute(2, 0, 1))  # the tensor (C, H, W) path
    assert fast.shape == generic.shape == (1, 1, 37, 53)
    assert torch.allclose(fast, generic, atol=1e-6)


def test_uint8_fast_path_takes_flipped_views_and_orders():
    """A flipped view (``bgr[..., ::-1]``, negative strides torch cannot share) converts like its copy, and
    ``channel_order="bgr"`` of a BGR array gives the grey of the RGB one."""
    rgb = (np.random.default_rng(1).random((33, 41, 3)) * 255).astype(np.uint8)
    bgr = np.ascontiguousarray(rgb[..., ::-1])
    ref = to_gray_tensor(rgb)
    assert torch.equal(to_gray_tensor(bgr[..., ::-1]), ref)
    assert torch.equal(to_gray_tensor(bgr, "bgr"), ref)
    assert torch.equal(to_gray_tensor(rgb[::-1]), ref.flip(-2))
