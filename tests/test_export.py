import pytest
import torch

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

from kornia_sobelnet import SobelNetDesNet  # noqa: E402
from kornia_sobelnet.cli import main  # noqa: E402
from kornia_sobelnet.export import OnnxSobelNetDesNet, export_onnx  # noqa: E402


@pytest.mark.parametrize(("config", "image_scales", "upright", "describe_scale"),
                         [("fast", (1.0,), True, 1.0), ("paper", (1.0,), True, 1.0), ("fast", (1.0, 0.7071), True, 1.0),
                          ("fast", (1.0, 0.7071), False, 1.0), ("fast", (1.0, 0.7071), True, 0.7071),
                          ("fast", (1.0,), False, 0.5)])
def test_onnx_matches_pytorch(tmp_path, graffiti, config, image_scales, upright, describe_scale):
    torch.manual_seed(0)
    # integer peaks: with random weights the maps are nearly flat and the sub-pixel parabola amplifies the 1e-6
    # differences between the runtimes (score maps agree to ~1e-6, asserted below)
    feat = SobelNetDesNet(pretrained=False, config=config, num_features=500, nms_size=5, subpixel=False,
                          desnet_precision="fp32", image_scales=image_scales, describe_scale=describe_scale,
                          upright=upright).eval()  # the ONNX graphs are float32
    export_onnx(feat, tmp_path)
    ort_feat = OnnxSobelNetDesNet(tmp_path, num_features=500, nms_size=5, subpixel=False)
    assert ort_feat.conf["image_scales"] == feat.conf["image_scales"]  # read from extraction.json
    assert ort_feat.conf["upright"] is upright and ort_feat.conf["describe_scale"] == describe_scale
    for img in (graffiti[0][..., :240, :320], graffiti[1][..., 13:300, 7:450]):  # two sizes: dynamic H, W
        with torch.no_grad():
            torch.testing.assert_close(ort_feat._run(ort_feat.sobelnet, img), feat.sobelnet(img), atol=1e-5, rtol=0)
        ref, out = feat.extract(img), ort_feat.extract(img)
        assert ref["keypoints"].shape[0] > 100
        # float round-off between the runtimes may swap near-equal scores in the ranking: compare as sets
        d = torch.cdist(out["keypoints"], ref["keypoints"], compute_mode="donot_use_mm_for_euclid_dist")
        dist, j = d.min(dim=1)
        same = dist < 1e-3
        assert same.float().mean() > 0.97, f"{same.float().mean():.3f} of the keypoints agree"
        torch.testing.assert_close(out["descriptors"][same], ref["descriptors"][j[same]], atol=1e-4, rtol=0)
        torch.testing.assert_close(out["scores"][same], ref["scores"][j[same]], atol=1e-5, rtol=1e-4)
        assert ("orientations" in out) is (not upright) and ("orientations" in ref) is (not upright)
        if not upright:
            torch.testing.assert_close(out["orientations"][same], ref["orientations"][j[same]], atol=1e-3, rtol=0)
    # the smallest images torch accepts (16 px a side, the graphs' declared minimum too) run through the graphs
    tiny = graffiti[0][..., 100:120, 200:224]
    with torch.no_grad():
        torch.testing.assert_close(ort_feat._run(ort_feat.sobelnet, tiny), feat.sobelnet(tiny), atol=1e-5, rtol=0)
    assert ort_feat.extract(tiny)["keypoints"].shape == feat.extract(tiny)["keypoints"].shape


def test_export_cli(tmp_path, capsys):
    assert main(["export", "onnx", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "sobelnet.onnx").stat().st_size > 10_000 and (tmp_path / "desnet.onnx").is_file()
