r"""Frozen teachers for the optional distillations (not in the paper): descriptor teachers for DesNet and keypoint
teachers (:class:`KeypointTeacher`, a peer's score map) for SobelNet.

``aliked-n16`` (kornia ``ALIKED``'s backbone feature map, 128-D, dense at full resolution), ``aliked-n16-sddh``
(ALIKED's own descriptors: its sparse deformable descriptor head run at the given positions, 128-D), ``disk``
(kornia ``DISK``, 128-D, full resolution: DISK's descriptors are that map's samples) and ``xfeat`` (kornia
``XFeat``, 64-D, stride 8), with the weights of the peers' PyPI packages
(:func:`kornia_sobelnet.peers.load_peer`, ``torch.load(weights_only=True)``): no network, ever. A teacher maps a
grey batch (B, 1, H, W) in [0, 1] to L2-normalised descriptors at given pixel positions; the distillation loss
(:func:`kornia_sobelnet.losses.similarity_distillation_loss`) compares *similarity matrices*, so the teacher's
dimension need not be DesNet's. Training-only: nothing at run time depends on a teacher.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..ops import sample_descriptors
from ..peers import load_peer

__all__ = ["TEACHERS", "DescriptorTeacher", "build_teacher", "KEYPOINT_TEACHERS", "KeypointTeacher",
           "build_keypoint_teacher"]

#: teacher name -> (stride of its dense map, image x of map cell 0's centre)
TEACHERS: dict[str, tuple[int, float]] = {
    "aliked-n16": (1, 0.0),
    "aliked-n16-sddh": (1, 0.0),  # the head samples the full-resolution map around each position itself
    "disk": (1, 0.0),
    "xfeat": (8, 3.5),  # 8x8 cells
}


class DescriptorTeacher(nn.Module):
    """A frozen peer network seen as a dense descriptor map: ``describe(grey, xy) -> (B, N, D)`` unit vectors."""

    def __init__(self, name: str, net: nn.Module, stride: int, centre: float = 0.0) -> None:
        super().__init__()
        self.name, self.net, self.stride = name, net.eval().requires_grad_(False), stride
        self.centre = centre  # image x of map cell 0's centre (XFeat's 8x8 cells: 3.5; stride-1 maps: 0)

    def train(self, mode: bool = True):  # always frozen, always in eval mode
        return super().train(False)

    @torch.no_grad()
    def dense(self, grey: torch.Tensor) -> torch.Tensor:
        """(B, D, H / stride, W / stride) descriptor map of a grey batch in [0, 1]."""
        rgb = grey.expand(-1, 3, -1, -1)
        if self.name.startswith("aliked"):
            return self.net.extract_dense_map(rgb)[0]
        if self.name == "disk":
            h, w = grey.shape[-2:]
            ph, pw = (-h) % 16, (-w) % 16  # DISK's U-Net needs sides divisible by 16
            x = F.pad(rgb, (0, pw, 0, ph), mode="replicate") if ph or pw else rgb
            return self.net.heatmap_and_dense_descriptors(x)[1][..., :h, :w]
        return self.net.net(rgb * 255.0)[0]  # XFeat: (B, 64, H/8, W/8); its own instance norm handles the scale

    @torch.no_grad()
    def describe(self, grey: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """Unit descriptors (B, N, D) at pixel positions ``xy`` (B, N, 2)."""
        if self.name == "aliked-n16-sddh":
            return self._sddh(grey, xy)
        return F.normalize(sample_descriptors(self.dense(grey), xy - self.centre, self.stride), dim=-1)

    def _sddh(self, grey: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """ALIKED's descriptors at ``xy``: its SDDH head on its feature map, as ``ALIKED.forward`` runs it on its
        own keypoints (normalised positions ``2 xy / (size - 1) - 1``, the head's ``align_corners`` convention)."""
        fmap = self.dense(grey)
        h, w = grey.shape[-2:]
        wh = xy.new_tensor([w - 1, h - 1])
        desc, _ = self.net.desc_head(fmap, list(2.0 * xy / wh - 1.0))  # its window is kept inside the map
        return torch.stack(desc)


def build_teacher(name: str) -> DescriptorTeacher:
    """A :class:`DescriptorTeacher` from the peers' installed packages (raises naming the ``pip install``)."""
    if name not in TEACHERS:
        raise ValueError(f"unknown teacher {name!r}; known: {', '.join(TEACHERS)}")
    stride, centre = TEACHERS[name]
    return DescriptorTeacher(name, load_peer(name.removesuffix("-sddh")), stride, centre)


class KeypointTeacher(nn.Module):
    """A frozen peer's keypoint score map seen as SobelNet logits, for :func:`~kornia_sobelnet.losses.
    score_distillation_loss` (``teacher_weights=aliked-n16``): the distilled SobelNet learns where the peer puts its
    keypoints (XFeat distils its keypoints from ALIKED). The peer's score ``p`` in [0, 1] becomes the logit whose
    softplus is ``p`` (``log(expm1(p))``, ``p`` floored at 1e-6), so SobelNet's softplus reproduces the map itself."""

    def __init__(self, name: str, net: nn.Module) -> None:
        super().__init__()
        self.name, self.net = name, net.eval().requires_grad_(False)

    def train(self, mode: bool = True):  # always frozen, always in eval mode
        return super().train(False)

    @torch.no_grad()
    def logits(self, grey: torch.Tensor) -> torch.Tensor:
        """(B, 1, H, W) logits of a grey batch in [0, 1]."""
        score = self.net.extract_dense_map(grey.expand(-1, 3, -1, -1))[1].clamp(1e-6, 1.0)
        return torch.log(torch.expm1(score))


#: peers whose score maps can teach SobelNet where to put keypoints
KEYPOINT_TEACHERS: tuple[str, ...] = ("aliked-n16", "aliked-t16")


def build_keypoint_teacher(name: str) -> KeypointTeacher:
    """A :class:`KeypointTeacher` from the peers' installed packages (raises naming the ``pip install``)."""
    if name not in KEYPOINT_TEACHERS:
        raise ValueError(f"unknown keypoint teacher {name!r}; known: {', '.join(KEYPOINT_TEACHERS)}")
    return KeypointTeacher(name, load_peer(name))
