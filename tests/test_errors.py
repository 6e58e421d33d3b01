"""Every bad input gets one clear line and a documented exit code (2: usage / bad input, 1: runtime failure),
before any work is wasted; ``extract`` never loses or overwrites output."""

import json
import os
import runpy
import sys

import numpy as np
import pytest
import torch

from kornia_sobelnet import SobelNet, SobelNetDesNet
from kornia_sobelnet.cli import main
from kornia_sobelnet.errors import InvalidWeightsError
from kornia_sobelnet.factory import sample_pair
from kornia_sobelnet.weights import load_weights, packaged_weights


@pytest.fixture
def no_feature(monkeypatch):
    """Fail the test if a command gets as far as building the network (the check must come first)."""
    from kornia_sobelnet import cli

    def boom(*a, **k):
        raise AssertionError("the network was built before the bad input was reported")

    monkeypatch.setattr(cli, "build_feature", boom)


def _weights_dir(tmp_path, content: bytes, name="sobelnet.pth"):
    d = tmp_path / "w"
    d.mkdir(exist_ok=True)
    (d / name).write_bytes(content)
    return d


@pytest.mark.parametrize("kind", ["random", "truncated"])
def test_bad_weights_file_is_named(tmp_path, capsys, kind):
    good = packaged_weights("sobelnet").read_bytes()
    content = np.random.default_rng(0).bytes(4000) if kind == "random" else good[: len(good) // 3]
    d = _weights_dir(tmp_path, content)
    with pytest.raises(InvalidWeightsError, match="sobelnet.pth is not a valid weights file"):
        load_weights(d / "sobelnet.pth")
    p0, _, _ = sample_pair()
    assert main(["extract", str(p0), "--out", str(tmp_path / "o"), "--weights", str(d)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sobelnet.pth is not a valid weights file" in err and "Traceback" not in err


def test_weights_of_the_wrong_network_are_named(tmp_path):
    d = _weights_dir(tmp_path, packaged_weights("desnet").read_bytes())
    with pytest.raises(InvalidWeightsError, match="does not hold SobelNet weights"):
        SobelNet.from_pretrained(d / "sobelnet.pth")


def test_weights_dir_with_one_file_says_so(tmp_path, capsys):
    d = _weights_dir(tmp_path, packaged_weights("sobelnet_fast").read_bytes())
    p0, _, _ = sample_pair()
    assert main(["extract", str(p0), "--out", str(tmp_path / "o"), "--weights", str(d), "--max-keypoints", "50"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "desnet.pth is not there" in first and "packaged weights" in first


@pytest.mark.parametrize("device, message", [("foo", "unknown device 'foo'"), ("cuda", "--device cuda")])
def test_bad_device(tmp_path, capsys, device, message):
    if device == "cuda" and torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    p0, _, _ = sample_pair()
    assert main(["extract", str(p0), "--out", str(tmp_path), "--device", device]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("out, message", [("x.gif", "'.gif' is not a supported picture type"),
                                          ("noext", "no extension"), ("DIR", "is a folder"),
                                          ("FILE/pic.png", "is a file, not a folder")])
def test_bad_picture_path_fails_before_matching(tmp_path, capsys, no_feature, out, message):
    (tmp_path / "DIR").mkdir()
    (tmp_path / "FILE").write_text("x")
    p0, p1, _ = sample_pair()
    assert main(["match", str(p0), str(p1), "--out", str(tmp_path / out)]) == 2
    assert message in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path / out)]) == 2


def test_unwritable_out(tmp_path, capsys, no_feature, monkeypatch):
    monkeypatch.setattr(os, "access", lambda *a, **k: False)  # as root nothing is unwritable: fake the answer
    p0, p1, _ = sample_pair()
    assert main(["match", str(p0), str(p1), "--out", str(tmp_path / "a" / "m.png")]) == 2
    assert "is not writable" in capsys.readouterr().err


def test_missing_extras_name_the_extra(tmp_path, capsys, monkeypatch):
    from kornia_sobelnet import errors

    real = errors.importlib.util.find_spec
    monkeypatch.setattr(errors.importlib.util, "find_spec",
                        lambda name, *a: None if name in ("cv2", "onnx", "onnxscript", "matplotlib") else real(name))
    assert main(["bench", "homography", str(tmp_path)]) == 2
    assert "kornia-sobelnet[bench]" in capsys.readouterr().err
    assert main(["bench", "multiview", str(tmp_path)]) == 2
    assert "kornia-sobelnet[bench]" in capsys.readouterr().err
    assert main(["export", "onnx", "--out", str(tmp_path / "onnx")]) == 2
    assert "kornia-sobelnet[onnx]" in capsys.readouterr().err
    assert main(["plot-log", str(tmp_path / "m.csv")]) == 2
    assert "kornia-sobelnet[bench]" in capsys.readouterr().err


def test_train_without_hydra_names_the_extra(monkeypatch):
    from conftest import REPO

    monkeypatch.setitem(sys.modules, "hydra", None)  # import hydra -> ImportError
    monkeypatch.setattr(sys, "argv", ["train.py"])
    with pytest.raises(SystemExit) as e:
        runpy.run_path(str(REPO / "train.py"), run_name="__main__")
    assert "[train]" in str(e.value.code) and "hydra" in str(e.value.code)


def test_folder_as_image_and_16_bit_png(tmp_path, capsys):
    cv2 = pytest.importorskip("cv2")
    from kornia_sobelnet.io import read_image

    p0, _, _ = sample_pair()
    assert main(["match", str(tmp_path), str(p0)]) == 2
    assert "is a folder, not an image file" in capsys.readouterr().err
    rgb8 = (read_image(p0) * 255).round().to(torch.uint8)
    rgb16 = rgb8.to(torch.int32) * 257  # 8 -> 16 bit, exactly: 255 * 257 = 65535
    cv2.imwrite(str(tmp_path / "a16.png"), rgb16.permute(1, 2, 0).numpy()[..., ::-1].astype(np.uint16))
    cv2.imwrite(str(tmp_path / "g16.png"), rgb16[0].numpy().astype(np.uint16))
    x = read_image(tmp_path / "a16.png")
    assert x.shape == rgb8.shape and torch.allclose(x, rgb8.float() / 255, atol=1e-6)
    assert read_image(tmp_path / "g16.png").shape == rgb8.shape
    assert main(["extract", str(tmp_path / "a16.png"), "--out", str(tmp_path / "o"), "--max-keypoints", "50"]) == 0


def test_forward_and_extract_agree_on_the_value_range():
    feat = SobelNetDesNet(pretrained=False, num_features=50, warm_malloc=False).eval()
    x = torch.rand(1, 1, 64, 64) * 255
    with pytest.raises(ValueError, match=r"must be in \[0, 1\]"):
        feat(x)
    with pytest.raises(ValueError, match=r"must be in \[0, 1\]"):
        feat.extract(x[0, 0])
    with pytest.raises(ValueError, match="empty batch"):
        feat(torch.rand(0, 1, 64, 64))
    with pytest.raises(ValueError, match="NaN or Inf"):
        feat(torch.full((1, 1, 64, 64), float("nan")))


def _images(root, names):
    from kornia_sobelnet.io import read_image, write_rgb

    img = read_image(sample_pair()[0])[:, :96, :128]
    for n in names:
        write_rgb(root / n, img)


def test_extract_names_images_as_hloc_and_refuses_two_of_one_name(tmp_path, capsys):
    for top in ("x", "y", "z"):
        (tmp_path / top / "a").mkdir(parents=True)
        _images(tmp_path / top / "a", ["1.png"])
    out = tmp_path / "out"
    assert main(["extract", str(tmp_path / "x"), "--out", str(out), "--max-keypoints", "30"]) == 0
    assert "wrote 1 images" in capsys.readouterr().out
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*.npz")) == ["a/1.npz"]  # relative to the folder given
    assert json.loads((out / "index.json").read_text()) == {str(tmp_path / "x" / "a" / "1.png"): "a/1.npz"}
    # x/a/1.png and y/a/1.png would both be a/1.png: one clear error before any work, nothing written
    args = [str(tmp_path / t) for t in ("x", "y", "z")]
    assert main(["extract", *args, "--out", str(tmp_path / "o2"), "--max-keypoints", "30"]) == 2
    assert "would both be named 'a/1.png'" in capsys.readouterr().err and not (tmp_path / "o2").exists()
    assert main(["extract", str(tmp_path / "x/a/1.png"), str(tmp_path / "y/a/1.png"), "--out", str(tmp_path / "o3"),
                 "--max-keypoints", "30"]) == 2
    assert "would both be named '1.png'" in capsys.readouterr().err


def test_extract_goes_on_after_a_bad_image_and_lists_it(tmp_path, capsys):
    d = tmp_path / "imgs"
    d.mkdir()
    _images(d, ["a.png", "c.png"])
    (d / "b.png").write_bytes(b"not a png")
    out = tmp_path / "out"
    assert main(["extract", str(d), "--out", str(out), "--max-keypoints", "30"]) == 1
    captured = capsys.readouterr()
    assert "wrote 2 images" in captured.out and "1 input(s) failed" in captured.err and "b.png" in captured.err
    # no temporary left behind
    assert sorted(p.name for p in out.iterdir()) == ["a.npz", "c.npz", "index.json", "settings.json"]
    assert main(["extract", str(d), "--out", str(tmp_path / "ff"), "--max-keypoints", "30", "--fail-fast"]) == 2


def test_demo_writes_into_outputs_by_default(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["demo", "--max-keypoints", "200"]) == 0
    assert (tmp_path / "outputs" / "demo_matches.png").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["outputs"]


@pytest.mark.parametrize("dtype", [torch.float16, torch.float64])
def test_image_dtype_other_than_the_networks_is_a_clear_error(dtype):
    """Found by the property test: a float16 / float64 batch reached a float32 convolution ("Input type (Half) and
    bias type (float) should be the same"); now one TypeError that says what to convert."""
    from kornia_sobelnet import DesNet, SobelNet, SobelNetDesNet

    x = torch.rand(1, 1, 32, 32).to(dtype)
    for call in (SobelNet().eval(), DesNet().eval(), SobelNetDesNet(pretrained=False, num_features=8).eval(),
                 lambda t: DesNet().eval().describe(t, torch.zeros(1, 2, 2))):
        with pytest.raises(TypeError, match=f"{dtype} does not match the network's torch.float32"):
            call(x)
    with torch.autocast("cpu", dtype=torch.bfloat16):  # autocast converts by itself: no error
        assert SobelNet().eval()(torch.rand(1, 1, 32, 32)).shape == (1, 1, 32, 32)
    assert SobelNet().eval().to(dtype)(x).dtype == dtype  # a converted network takes its own dtype


def test_peer_weights_load_strictly(monkeypatch):
    """ALIKED loads with every packaged tensor in place (only kornia's derived buffer may be missing); a file that
    lacks a real parameter is one clear error, not a partly random peer or teacher."""
    import kornia_sobelnet.peers as peers
    from kornia_sobelnet.errors import MissingExtraError

    try:
        net = peers.load_peer("aliked-n16")
    except MissingExtraError:
        pytest.skip("the peers' weights are not installed")
    assert not net.training
    real = torch.load
    monkeypatch.setattr(torch, "load", lambda *a, **k: {kk: v for kk, v in real(*a, **k).items()
                                                         if not kk.startswith("score_head")})
    with pytest.raises(ValueError, match="aliked-n16: the packaged weights do not fit kornia's ALIKED .*score_head"):
        peers.load_peer("aliked-n16")
