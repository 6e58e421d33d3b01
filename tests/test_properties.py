"""Property-based tests (hypothesis): whatever array a user passes, ``extract()`` / ``forward()`` return
well-formed features or raise ValueError / TypeError with a message; random bytes as weights always raise the
project's own error."""

import numpy as np
import pytest
import torch

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from kornia_sobelnet import SobelNetDesNet
from kornia_sobelnet.errors import InvalidWeightsError
from kornia_sobelnet.weights import load_weights

FEAT = SobelNetDesNet(pretrained=False, num_features=32, warm_malloc=False).eval()
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

DTYPES = [np.uint8, np.uint16, np.int32, np.int64, np.float16, np.float32, np.float64, np.bool_, np.complex64]


@st.composite
def arrays(draw):
    h = draw(st.integers(0, 80))
    w = draw(st.integers(0, 80))
    layout = draw(st.sampled_from(["hw", "hwc", "chw", "bchw", "flat", "5d"]))
    c = draw(st.sampled_from([1, 2, 3, 4, 5]))
    shape = {"hw": (h, w), "hwc": (h, w, c), "chw": (c, h, w), "bchw": (draw(st.integers(0, 2)), c, h, w),
             "flat": (h * w,), "5d": (1, 1, 1, h, w)}[layout]
    dtype = draw(st.sampled_from(DTYPES))
    kind = draw(st.sampled_from(["unit", "byte", "big", "negative", "nan", "inf", "const"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    x = rng.random(shape)
    x = {"unit": x, "byte": x * 255, "big": x * 1e6, "negative": x - 0.5, "nan": np.where(x > 0.5, np.nan, x),
         "inf": np.where(x > 0.9, np.inf, x), "const": np.zeros(shape)}[kind]
    with np.errstate(invalid="ignore", over="ignore"):
        a = x.astype(dtype)
    return a if draw(st.booleans()) else torch.from_numpy(np.ascontiguousarray(a)) if dtype not in (
        np.uint16,) else a


def _well_formed(out: dict, d: int = 128) -> None:
    n = out["keypoints"].shape[0]
    assert out["keypoints"].shape == (n, 2) and out["scores"].shape == (n,)
    assert out["descriptors"].shape == (n, d) and n <= 32
    assert torch.isfinite(out["keypoints"]).all() and torch.isfinite(out["descriptors"]).all()


OK_IMAGE = (np.random.default_rng(0).random((70, 75, 3)) * 255).astype(np.uint8)


@SETTINGS
@given(arrays())
@example(OK_IMAGE)
def test_extract_returns_features_or_a_clear_error(image):
    try:
        out = FEAT.extract(image)
    except (ValueError, TypeError) as e:
        assert str(e)  # a message, never an empty error
        return
    _well_formed(out)


@SETTINGS
@given(arrays())
@example(torch.rand(2, 1, 67, 71))
def test_forward_returns_features_or_a_clear_error(image):
    x = image if isinstance(image, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(image)) \
        if image.dtype != np.uint16 else torch.from_numpy(image.astype(np.int32))
    try:
        lafs, responses, descs = FEAT(x)
    except (ValueError, TypeError) as e:
        assert str(e)
        return
    b = x.shape[0]
    assert lafs.shape == (b, 32, 2, 3) and responses.shape == (b, 32) and descs.shape == (b, 32, 128)


@settings(max_examples=60, deadline=None)
@given(st.binary(min_size=0, max_size=4096))
def test_random_bytes_never_load_as_weights(tmp_path_factory, blob):
    path = tmp_path_factory.mktemp("w") / "sobelnet.pth"
    path.write_bytes(blob)
    with pytest.raises(InvalidWeightsError):
        load_weights(path)


def test_the_examples_really_produce_features():
    """The strategies' well-formed corner is exercised: these two give keypoints, not errors."""
    assert FEAT.extract(OK_IMAGE)["keypoints"].shape[0] > 0
    assert FEAT(torch.rand(2, 1, 67, 71))[0].shape == (2, 32, 2, 3)
