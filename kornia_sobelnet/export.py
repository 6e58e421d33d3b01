r"""Deployment: ONNX export of SobelNet and DesNet, and an onnxruntime extraction path.

The two networks are exported with dynamic height and width (``torch.onnx.export(..., dynamo=True)``); the
keypoint selection and descriptor sampling stay in torch (:func:`~kornia_sobelnet.detector.detect_keypoints`,
:func:`~kornia_sobelnet.ops.sample_descriptor_rows`), so the onnxruntime path returns the same keypoints and descriptors
as :meth:`SobelNetDesNet.extract` (tested). Needs the ``onnx`` extra: onnx, onnxruntime, onnxscript.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import torch
from torch import nn

from .detector import (
    Keypoints,
    check_image_scales,
    description_levels,
    detect_levels,
    detect_with_conf,
    detector_default_conf,
    image_levels,
    keypoint_laf_scales,
    keypoint_lafs,
    keypoint_orientations,
)
from .errors import require_extra
from .feature import SobelNetDesNet, describe_in_frames, describe_levels, single_image_features
from .ops import ArrayLike, check_image, min_image_size, sample_descriptor_rows, to_gray_tensor

__all__ = ["export_onnx", "OnnxSobelNetDesNet"]


class _Unchecked(nn.Module):
    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = copy.deepcopy(net).set_channels_last(False)  # a layout-free graph (dynamic batch)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net.forward_unchecked(image)


#: what ``export_onnx`` writes beside the graphs: the feature's detection options, read back by OnnxSobelNetDesNet
CONF_FILE = "extraction.json"


def export_onnx(feat: SobelNetDesNet, out_dir: str | Path, opset: int = 18) -> tuple[Path, Path]:
    """Write ``sobelnet.onnx`` (image -> score map), ``desnet.onnx`` (image -> dense descriptors) and
    ``extraction.json`` (the feature's detection options, ``image_scales`` included, so that
    :class:`OnnxSobelNetDesNet` extracts as ``feat`` does)."""
    for module in ("onnx", "onnxscript"):
        require_extra(module, "onnx", "ONNX export")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    example = torch.rand(1, 1, 96, 128)
    h, w = (torch.export.Dim(n, min=min_image_size, max=8192) for n in ("height", "width"))  # what check_image accepts
    paths = []
    for name, net in (("sobelnet", feat.sobelnet), ("desnet", feat.desnet)):
        path = out / f"{name}.onnx"
        torch.onnx.export(_Unchecked(net).eval(), (example,), str(path), dynamo=True, input_names=["image"],
                          output_names=["scores" if name == "sobelnet" else "descriptors"],
                          dynamic_shapes={"image": {0: torch.export.Dim("batch", max=64), 2: h, 3: w}},
                          opset_version=opset, verbose=False)
        paths.append(path)
    conf = {k: (list(v) if isinstance(v, tuple) else v) for k, v in feat.conf.items() if k in detector_default_conf}
    (out / CONF_FILE).write_text(json.dumps(conf, indent=1) + "\n")
    return paths[0], paths[1]


class OnnxSobelNetDesNet:
    r"""Extraction with onnxruntime: ``OnnxSobelNetDesNet(folder).extract(image)`` as :meth:`SobelNetDesNet.extract`.

    Args:
        folder: holds ``sobelnet.onnx`` and ``desnet.onnx`` (from ``kornia-sobelnet export onnx``).
        providers: onnxruntime execution providers (default CPU).
        **conf: detector options (num_features, nms_size, score_ratio, border, subpixel, image_scales, upright); the
            defaults are those the feature was exported with (``extraction.json``), else
            :data:`~kornia_sobelnet.detector.detector_default_conf`.
    """

    def __init__(self, folder: str | Path, providers: list[str] | None = None, **conf) -> None:
        try:
            import onnxruntime as ort
        except ImportError as e:
            raise ImportError("the onnxruntime path needs: pip install 'kornia-sobelnet[onnx]'") from e
        folder = Path(folder)
        providers = providers or ["CPUExecutionProvider"]
        self.sobelnet = ort.InferenceSession(str(folder / "sobelnet.onnx"), providers=providers)
        self.desnet = ort.InferenceSession(str(folder / "desnet.onnx"), providers=providers)
        saved = json.loads((folder / CONF_FILE).read_text()) if (folder / CONF_FILE).is_file() else {}
        self.conf = {**detector_default_conf, **{k: v for k, v in saved.items() if k in detector_default_conf}, **conf}
        self.conf["image_scales"] = check_image_scales(self.conf["image_scales"])
        self.stride = 8
        self.dim = int(self.desnet.get_outputs()[0].shape[1])  # the descriptor size (static in the exported graph)

    def _run(self, sess, image: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(sess.run(None, {"image": image.numpy()})[0])

    def detect_and_describe(self, img: torch.Tensor):
        kp, descs, _, _ = self._detect_describe(img)
        return kp, descs

    def _detect_describe(self, img: torch.Tensor):
        check_image(img)
        scales = self.conf["image_scales"]
        size = tuple(img.shape[-2:])
        c = float(self.conf.get("describe_scale", 1.0))
        if scales == (1.0,) and c == 1.0:
            kp, level = detect_with_conf(self._run(self.sobelnet, img), self.conf), None
            dmap = self._run(self.desnet, img)

            def describe(xy, lv):
                return self._sample(dmap, xy)
        else:  # the multi-scale path of SobelNetDesNet (image_levels / merge_levels), with the exported networks
            levels = [(i, im.contiguous()) for i, im in image_levels(img, scales)]
            kp, level = detect_levels(levels, size, self._detect, self.conf["num_features"])
            described = [(i, im.contiguous()) for i, im in description_levels(img, levels, scales, c)]

            def describe(xy, lv):
                return describe_levels(described, xy, lv, size, self._describe, self.dim)
        ori = keypoint_orientations(img, kp, level, self.conf)
        if ori is None:
            descs = describe(kp.xy, level)
        else:  # the rotation variant: in each keypoint's frame (SobelNetDesNet(upright=False))
            lafs = keypoint_lafs(kp, keypoint_laf_scales(kp, level, self.conf), ori)
            descs = describe_in_frames(describe, lafs, level)
        return kp, descs * kp.mask[..., None], ori, level

    def _detect(self, image: torch.Tensor, mask: torch.Tensor | None) -> Keypoints:
        return detect_with_conf(self._run(self.sobelnet, image), self.conf)

    def _describe(self, image: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        return self._sample(self._run(self.desnet, image), xy)

    def _sample(self, dmap: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """Descriptors at ``xy`` from a dense map, with the sampler :class:`SobelNetDesNet` uses in float32."""
        return sample_descriptor_rows(dmap, xy, self.stride)

    def extract(self, image: ArrayLike) -> dict[str, torch.Tensor]:
        img = to_gray_tensor(image).float().contiguous()
        kp, descs, ori, level = self._detect_describe(img)
        return single_image_features(kp, descs, img, ori, keypoint_laf_scales(kp, level, self.conf))
