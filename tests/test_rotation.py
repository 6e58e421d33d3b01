"""The rotation variant: ``SobelNetDesNet(upright=False)``, keypoint orientations in the LAFs, the rotation family
of ``bench make-val``."""

import json

import numpy as np
import pytest
import torch
from kornia.feature import get_laf_orientation

from kornia_sobelnet import DesNet, SobelNetDesNet
from kornia_sobelnet.cli import main
from kornia_sobelnet.matching import match_descriptors
from kornia_sobelnet.ops import centroid_orientation
from kornia_sobelnet.weights import load_weights, packaged_weights

#: MMA@3 (mutual NN) of the rotation variant between a shipped photo and the same photo turned by 90 degrees, at
#: 1024 keypoints, must stay above this (measured at the release: docs/results.md, "Rotation").
ROT90_MMA3_FLOOR = 0.7  # measured 0.84 (fast) and 0.93 (paper) on graffiti_1.jpg; the upright DesNets 0.00


def _rot90_ccw_xy(xy: torch.Tensor, width: int) -> torch.Tensor:
    """Where pixel (x, y) goes under ``torch.rot90(image, 1, (-2, -1))`` (counter-clockwise on screen)."""
    return torch.stack([xy[..., 1], width - 1 - xy[..., 0]], dim=-1)


@pytest.fixture(scope="module")
def photo():
    from kornia_sobelnet.factory import sample_pair
    from kornia_sobelnet.io import read_image

    rgb = read_image(sample_pair()[0])  # graffiti_1.jpg, 640x512
    return (0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2])[None, None]


def test_centroid_orientation_turns_with_the_image(photo):
    """Turning the image counter-clockwise by 90 degrees adds 90 degrees to every keypoint's orientation (kornia's
    convention: a positive orientation turns the patch x axis counter-clockwise on screen)."""
    h, w = photo.shape[-2:]
    g = torch.Generator().manual_seed(0)
    xy = torch.rand(1, 300, 2, generator=g) * torch.tensor([w - 80.0, h - 80.0]) + 40.0
    xy = xy.round()  # integer points: both images sample exactly the same pixels
    ori = centroid_orientation(photo, xy)
    turned = centroid_orientation(torch.rot90(photo, 1, (-2, -1)), _rot90_ccw_xy(xy, w))
    diff = (turned - ori - 90.0 + 180.0) % 360.0 - 180.0
    assert diff.abs().max() < 1e-3, diff.abs().max()
    # and it is not a constant: orientations spread over the circle on a real photo
    assert ori.std() > 60.0


def test_centroid_orientation_convention():
    img = torch.zeros(1, 1, 64, 64)
    img[..., :, 40:] = 1.0  # brighter to the right: the patch x axis points right, orientation 0
    xy = torch.tensor([[[32.0, 32.0]]])
    assert float(centroid_orientation(img, xy).abs()) < 1e-3
    up = torch.zeros(1, 1, 64, 64)
    up[..., :24, :] = 1.0  # brighter above: x axis up on screen = counter-clockwise 90
    assert float(centroid_orientation(up, xy)) == pytest.approx(90.0, abs=1e-3)
    # a larger disc per keypoint (a keypoint of a resized image) sees the same direction
    assert float(centroid_orientation(up, xy, scale=torch.tensor([[1.5]]))) == pytest.approx(90.0, abs=1e-3)


@pytest.mark.parametrize("image_scales", [(1.0,), (1.0, 0.7071)])
def test_lafs_carry_the_orientations_of_extract(image_scales):
    """The kornia path (LAFs -> DesNetDescriptor) and extract() give the same oriented features: the LAFs carry the
    orientations, and the descriptors (in each LAF's frame, 5 x 128) are the same."""
    feat = SobelNetDesNet(pretrained=False, upright=False, num_features=64, image_scales=image_scales).eval()
    img = torch.rand(1, 1, 96, 128, generator=torch.Generator().manual_seed(1))
    with torch.inference_mode():
        lafs, _, descs = feat(img)
        out = feat.extract(img)
    filled = lafs.abs().sum((-1, -2))[0] > 0
    torch.testing.assert_close(get_laf_orientation(lafs)[0, filled, 0], out["orientations"], atol=1e-3, rtol=0)
    assert descs.shape[-1] == out["descriptors"].shape[-1] == feat.descriptor.dim == 5 * feat.desnet.dim
    torch.testing.assert_close(descs[0, filled], out["descriptors"], atol=1e-5, rtol=0)
    assert out["orientations"].shape == out["scores"].shape
    assert out["orientations"].std() > 10.0
    upright = SobelNetDesNet(pretrained=False, num_features=64).eval()
    with torch.inference_mode():
        lafs_u, _, _ = upright(img)
        assert "orientations" not in upright.extract(img)
    assert float(get_laf_orientation(lafs_u).abs().max()) == 0.0


@pytest.mark.parametrize("bad", ["false", 0, None, "no"])
def test_bad_upright_is_one_clear_error(bad):
    with pytest.raises(ValueError, match="upright must be True .* or False .*, got"):
        SobelNetDesNet(pretrained=False, upright=bad)


def test_bad_upright_on_the_command_line(capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["extract", str(tmp_path), "--upright", "maybe"])
    assert e.value.code == 2
    assert "--upright: expected true or false, got 'maybe'" in capsys.readouterr().err


needs_rot = pytest.mark.skipif(packaged_weights("desnet_fast_rot") is None, reason="no rotation weights packaged")


@needs_rot
@pytest.mark.parametrize("config", ["fast", "paper", "lite"])
def test_upright_false_loads_its_own_desnet(config):
    """``upright=False`` loads ``desnet[_fast]_rot.pth`` (``lite``: the ``fast`` one, ROTATION_DESNET_CONFIG);
    ``upright=True`` keeps the upright file; the SobelNet is the same for both."""
    rot = SobelNetDesNet(pretrained=True, config=config, upright=False)
    up = SobelNetDesNet(pretrained=True, config=config)
    name = "desnet" if config == "paper" else f"desnet_{config}"
    rot_name = "desnet_fast_rot" if config == "lite" else f"{name}_rot"
    assert SobelNetDesNet.has_packaged_weights(config, upright=False)
    if config == "lite":
        assert rot.desnet.conf["layers"] == DesNet(config="fast").conf["layers"] != up.desnet.conf["layers"]
        from_files = SobelNetDesNet.from_pretrained(config="lite", upright=False)
        assert all(torch.equal(a, b) for a, b in zip(from_files.desnet.state_dict().values(),
                                                     rot.desnet.state_dict().values()))
    for feat, file in ((rot, rot_name), (up, name)):
        want = load_weights(file)["state_dict"]
        got = feat.desnet.state_dict()
        assert all(torch.equal(got[k], want[k]) for k in want)
    assert not torch.equal(rot.desnet.net[0].weight, up.desnet.net[0].weight)
    sn_rot, sn_up = rot.sobelnet.state_dict(), up.sobelnet.state_dict()
    assert all(torch.equal(sn_rot[k], sn_up[k]) for k in sn_up)
    assert rot.upright is False and up.upright is True


def _mma3_rot90(feat, photo) -> float:
    w = photo.shape[-1]
    turned = torch.rot90(photo, 1, (-2, -1))
    f0, f1 = feat.extract(photo), feat.extract(turned)
    idx = match_descriptors(f0["descriptors"], f1["descriptors"], "mnn")
    err = (_rot90_ccw_xy(f0["keypoints"][idx[:, 0]], w) - f1["keypoints"][idx[:, 1]]).norm(dim=1)
    return float((err <= 3.0).float().mean())


@needs_rot
@pytest.mark.parametrize("config", ["fast", "paper", "lite"])
def test_rotation_variant_matches_a_photo_turned_by_90_degrees(photo, config):
    rot = SobelNetDesNet(pretrained=True, config=config, upright=False, num_features=1024,
                         desnet_precision="fp32").eval()
    upright = SobelNetDesNet(pretrained=True, config=config, num_features=1024, desnet_precision="fp32").eval()
    mma_rot, mma_up = _mma3_rot90(rot, photo), _mma3_rot90(upright, photo)
    assert mma_rot > ROT90_MMA3_FLOOR, (mma_rot, mma_up)
    assert mma_rot > mma_up + 0.2, (mma_rot, mma_up)  # what the variant is for: the upright DesNet fails here


def test_make_val_rotation_family(tmp_path, capsys):
    from kornia.geometry.transform import warp_perspective

    from kornia_sobelnet.bench.homography import read_sequences
    from kornia_sobelnet.data.dataset import sample_images_root
    from kornia_sobelnet.io import read_image

    photos = sample_images_root() / "photos"
    out = tmp_path / "val_rot"
    assert main(["bench", "make-val", str(photos), "--out", str(out), "--sequences", "2", "--val-fraction", "0.4",
                 "--longest", "240", "--families", "rotation", "--no-progress"]) == 0
    assert "2 sequences (2 rotation, 10 pairs)" in capsys.readouterr().out
    pairs = read_sequences(out)
    assert len(pairs) == 10 and {p.split for p in pairs} == {"r"}
    manifest = json.loads((out / "manifest.json").read_text())
    angles = [t["rotation_deg"] for s in manifest["sequences"] for t in s["targets"].values()]
    assert min(angles) >= 45.0 and max(angles) <= 315.0 and max(angles) - min(angles) > 200.0
    for p, deg in zip(pairs, angles):
        lin = p.H[:2, :2] / p.H[2, 2]
        assert np.allclose(lin @ lin.T, np.eye(2), atol=1e-6) and np.linalg.det(lin) > 0  # a pure rotation
        turn = np.degrees(np.arctan2(lin[1, 0], lin[0, 0]))  # H_1_k turns 1.png by -deg (y down)
        assert abs((turn + deg + 180.0) % 360.0 - 180.0) < 1e-3, (turn, deg)
        ref, tgt = read_image(p.image0), read_image(p.image1)
        assert ref.shape == tgt.shape and ref.shape[-1] == ref.shape[-2]  # a square window
        h = torch.from_numpy(p.H).float()
        warped = warp_perspective(ref[None], h[None], tgt.shape[-2:], align_corners=True)[0]
        valid = warp_perspective(torch.ones(1, 1, *ref.shape[-2:]), h[None], tgt.shape[-2:],
                                 align_corners=True)[0, 0] > 0.999
        assert (warped - tgt).abs().mean(0)[valid].mean() < 0.03  # H_1_k maps 1.png onto k.png
        assert (tgt.sum(0) == 0).float().mean() < 0.001  # no black corners: every pixel from the photo
    assert main(["bench", "make-val", str(photos), "--out", str(tmp_path / "x"), "--families", "spin"]) == 2
    assert "families must be viewpoint,illumination or rotation, got spin" in capsys.readouterr().err


@needs_rot
def test_extract_upright_false_writes_orientations(tmp_path, capsys):
    from kornia_sobelnet.factory import sample_pair

    p0, _, _ = sample_pair()
    assert main(["extract", str(p0), "--out", str(tmp_path / "u"), "--max-keypoints", "100",
                 "--image-scales", "1"]) == 0  # the rotation variant's one scale (the upright default has two)
    assert main(["extract", str(p0), "--out", str(tmp_path / "r"), "--max-keypoints", "100", "--upright", "false"]) == 0
    assert "rotation-trained DesNet" in capsys.readouterr().out.splitlines()[-2]
    up, rot = np.load(tmp_path / "u" / "graffiti_1.npz"), np.load(tmp_path / "r" / "graffiti_1.npz")
    assert "orientations" not in up and rot["orientations"].shape == rot["scores"].shape
    np.testing.assert_array_equal(up["keypoints"], rot["keypoints"])  # the same SobelNet
    assert up["descriptors"].shape == (100, 128) and rot["descriptors"].shape == (100, 640)  # in the frame
    feat = SobelNetDesNet(pretrained=True, upright=False, num_features=100)
    from kornia_sobelnet.io import read_image

    ref = feat.extract(read_image(p0).permute(1, 2, 0).numpy())
    np.testing.assert_allclose(rot["orientations"], ref["orientations"].numpy(), atol=1e-4)
    pytest.importorskip("h5py", reason="the [sfm] extra is not installed")
    from kornia_sobelnet.interop import read_features_h5

    assert main(["extract", str(p0), "--out", str(tmp_path / "h"), "--max-keypoints", "100", "--upright", "false",
                 "--format", "h5"]) == 0
    h5 = read_features_h5(tmp_path / "h" / "features.h5", "graffiti_1.jpg")
    np.testing.assert_array_equal(h5["orientations"], rot["orientations"])


@needs_rot
@pytest.mark.parametrize(("weights", "run"), [("desnet_fast_rot", "fast_rot"), ("desnet_rot", "paper_rot")])
def test_shipped_rotation_desnet_is_the_recorded_snapshot(weights, run):
    """docs/results/shipped.json names the step of each rotation run that ships; the packaged file is that step,
    measured on both validation sets, and the run trained on the committed training list (no held-out photo)."""
    from pathlib import Path

    results = Path(__file__).resolve().parents[1] / "docs" / "results"
    shipped = json.loads((results / "shipped.json").read_text())
    step = shipped[f"desnet_{run}_step"]
    assert load_weights(weights)["step"] == step
    assert (results / f"rot_snap_{run}_{step}.json").is_file() and (results / f"rot_snap_up_{run}_{step}.json").is_file()
    assert shipped[f"{run}_train_files"] == "docs/results/desnet_fast_train_files.txt"


@pytest.mark.parametrize("size", [(1, 64, 7, 9), (2, 128, 2, 2), (1, 16, 60, 80)])
def test_row_sampler_equals_grid_sample(size):
    """sample_descriptor_rows (the rotation variant's sampler) gives sample_descriptors' descriptors: points inside,
    on the border, outside (clamped), channels-last or not (to 2e-5: grid_sample's own round trip through normalised
    coordinates moves a point by ~1e-5 cells)."""
    from kornia_sobelnet.ops import sample_descriptor_rows, sample_descriptors

    g = torch.Generator().manual_seed(0)
    b, _, hf, wf = size
    dmap = torch.nn.functional.normalize(torch.randn(*size, generator=g), dim=1)
    xy = torch.rand(b, 300, 2, generator=g) * torch.tensor([8.0 * wf + 40, 8.0 * hf + 40]) - 20.0
    xy[:, :4] = torch.tensor([[0.0, 0.0], [8.0 * (wf - 1), 8.0 * (hf - 1)], [8.0 * (wf - 1), 0.0], [3.0, 8.0 * (hf - 1)]])
    ref = sample_descriptors(dmap, xy, 8)
    for m in (dmap, dmap.contiguous(memory_format=torch.channels_last)):
        torch.testing.assert_close(sample_descriptor_rows(m, xy, 8), ref, atol=2e-5, rtol=0)
