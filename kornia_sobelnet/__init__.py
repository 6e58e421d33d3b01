"""kornia-sobelnet: the SobelNet keypoint detector and DesNet dense descriptor as kornia modules.

>>> import torch
>>> from kornia_sobelnet import SobelNetDesNet
>>> feat = SobelNetDesNet(pretrained=False, num_features=128).eval()
>>> out = feat.extract(torch.rand(120, 160))
>>> sorted(out)
['descriptors', 'image_size', 'keypoints', 'scales', 'scores']
"""

from .desnet import DesNet
from .detector import Keypoints, SobelNetDetector, detect_keypoints
from .feature import DesNetDescriptor, SobelNetDesNet, default_conf
from .sobelnet import SobelNet
from .weights import WeightsNotFoundError

__version__ = "0.6.15"

__all__ = [
    "SobelNet",
    "DesNet",
    "SobelNetDetector",
    "DesNetDescriptor",
    "SobelNetDesNet",
    "Keypoints",
    "detect_keypoints",
    "default_conf",
    "WeightsNotFoundError",
]
