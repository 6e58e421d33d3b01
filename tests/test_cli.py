import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from kornia_sobelnet.cli import main
from kornia_sobelnet.factory import sample_pair


def test_demo_says_random_weights_first_and_writes_picture(tmp_path, capsys):
    from kornia_sobelnet import SobelNetDesNet

    out = tmp_path / "m.png"
    assert main(["demo", "--out", str(out), "--max-keypoints", "500"]) == 0
    lines = capsys.readouterr().out.splitlines()
    if not SobelNetDesNet.has_packaged_weights():
        assert "RANDOMLY INITIALISED" in lines[0]
    else:
        assert "packaged trained" in lines[0]
    assert any(line.startswith("keypoints:") for line in lines)
    assert any("corner error" in line for line in lines)
    assert out.is_file() and out.stat().st_size > 10_000


def test_match_and_picture(tmp_path, capsys):
    p0, p1, _ = sample_pair()
    out = tmp_path / "pic.jpg"
    assert main(["match", str(p0), str(p1), "--out", str(out), "--max-keypoints", "300", "--nms-size", "5"]) == 0
    text = capsys.readouterr().out
    assert "homography inliers" in text and "fundamental inliers" in text and "ms/image" in text
    from kornia_sobelnet.io import read_image

    pic = read_image(out)
    assert pic.shape == (3, 512, 1280)


def test_extract_writes_npz(tmp_path):
    p0, p1, _ = sample_pair()
    assert main(["extract", str(p0), str(p1.parent / "photos"), "--out", str(tmp_path), "--max-keypoints", "100"]) == 0
    files = sorted(tmp_path.rglob("*.npz"))
    assert len(files) == 6  # graffiti_1 + the five photos (named relative to the folder given, as hloc does)
    assert sorted(f.name for f in tmp_path.glob("*.npz")) == ["astronaut.npz", "brick.npz", "chelsea.npz",
                                                              "coffee.npz", "graffiti_1.npz", "rocket.npz"]
    d = np.load(tmp_path / "graffiti_1.npz")
    n = d["keypoints"].shape[0]
    assert 0 < n <= 100 and d["descriptors"].shape == (n, 128) and d["scores"].shape == (n,)
    assert d["image_size"].tolist() == [640, 512]


def test_extract_h5_is_hlocs_layout_and_equals_npz(tmp_path):
    pytest.importorskip("h5py", reason="the [sfm] extra is not installed")
    from kornia_sobelnet.interop import read_features_h5

    p0, p1, _ = sample_pair()
    args = [str(p0), str(p1.parent / "photos"), "--max-keypoints", "100"]
    assert main(["extract", *args, "--out", str(tmp_path / "n")]) == 0
    assert main(["extract", *args, "--out", str(tmp_path / "h"), "--format", "h5"]) == 0
    index = json.loads((tmp_path / "h" / "index.json").read_text())
    assert sorted(index.values()) == ["astronaut.jpg", "brick.jpg", "chelsea.jpg", "coffee.jpg", "graffiti_1.jpg",
                                      "rocket.jpg"]
    for src, name in index.items():
        h5 = read_features_h5(tmp_path / "h" / "features.h5", name)
        npz = np.load(tmp_path / "n" / Path(name).with_suffix(".npz"))
        for key in ("keypoints", "scores", "descriptors", "image_size"):
            np.testing.assert_array_equal(h5[key], npz[key])
    # never replaced without asking: the same settings resume (nothing left to do), other settings are refused
    assert main(["extract", *args, "--out", str(tmp_path / "h"), "--format", "h5"]) == 0
    assert main(["extract", *args[:-1], "99", "--out", str(tmp_path / "h"), "--format", "h5"]) == 2  # bad input
    assert main(["extract", *args[:-1], "99", "--out", str(tmp_path / "h"), "--format", "h5", "--overwrite"]) == 0
    assert read_features_h5(tmp_path / "h" / "features.h5", "brick.jpg")["keypoints"].shape[0] <= 99


@pytest.mark.parametrize("config", ["paper", "fast"])
def test_config_option_picks_the_architecture(tmp_path, capsys, config):
    from kornia_sobelnet import SobelNet, SobelNetDesNet

    p0, _, _ = sample_pair()
    assert main(["extract", str(p0), "--out", str(tmp_path), "--max-keypoints", "50", "--config", config]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    if SobelNetDesNet.has_packaged_weights(config):
        assert f"({config} configuration)" in first
    assert np.load(tmp_path / "graffiti_1.npz")["descriptors"].shape[1] == 128
    from kornia_sobelnet.factory import build_feature

    feat = build_feature(None, 50, 5, "cpu", say=lambda *_: None, config=config)
    assert feat.sobelnet.conf == SobelNet(config=config).conf
    with pytest.raises(SystemExit):
        main(["extract", str(p0), "--out", str(tmp_path), "--config", "tiny"])


def test_desnet_precision_option(tmp_path):
    from kornia_sobelnet.feature import resolve_precision

    p0, _, _ = sample_pair()
    out = {}
    for p in ("fp32", "bf16", "auto"):
        assert main(["extract", str(p0), "--out", str(tmp_path / p), "--max-keypoints", "50",
                     "--desnet-precision", p]) == 0
        out[p] = np.load(tmp_path / p / "graffiti_1.npz")
    assert np.array_equal(out["fp32"]["keypoints"], out["bf16"]["keypoints"])  # DesNet only
    assert not np.array_equal(out["fp32"]["descriptors"], out["bf16"]["descriptors"])
    picked = resolve_precision("auto", torch.device("cpu"))
    assert np.array_equal(out["auto"]["descriptors"], out[picked]["descriptors"])


def test_the_primitive_cache_cap_is_set_by_commands_but_not_by_the_speed_benchmark(tmp_path, monkeypatch, capsys):
    import os

    from kornia_sobelnet.cli import ONEDNN_CACHE_CAPACITY

    var = "ONEDNN_PRIMITIVE_CACHE_CAPACITY"
    monkeypatch.setenv(var, "1")  # recorded, so that the test leaves the variable as it found it
    monkeypatch.delenv(var)
    assert main(["bench", "speed", "--methods", "no-such-method", "--out", str(tmp_path)]) == 2
    assert "unknown method" in capsys.readouterr().err
    assert var not in os.environ  # bench speed times the library as a program that sets nothing runs it
    assert main(["match", str(tmp_path / "nope.png"), str(tmp_path / "nope2.png")]) == 2
    assert os.environ[var] == ONEDNN_CACHE_CAPACITY
    monkeypatch.setenv(var, "7")  # the user's setting wins
    assert main(["match", str(tmp_path / "nope.png"), str(tmp_path / "nope2.png")]) == 2
    assert os.environ[var] == "7"


def test_missing_and_corrupt_files(tmp_path, capsys):
    assert main(["match", str(tmp_path / "nope.png"), str(tmp_path / "nope2.png")]) == 2
    assert "not found" in capsys.readouterr().err
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"not an image")
    p0, _, _ = sample_pair()
    assert main(["match", str(bad), str(p0)]) == 2
    assert "cannot read image" in capsys.readouterr().err
    assert main(["extract", str(tmp_path / "missing_dir"), "--out", str(tmp_path / "o")]) == 2
    assert "no images found" in capsys.readouterr().err


def test_console_script_help():
    res = subprocess.run([sys.executable, "-m", "kornia_sobelnet.cli", "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "demo" in res.stdout and "extract" in res.stdout
