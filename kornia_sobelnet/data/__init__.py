"""Training data: homographic pairs made from any folder of photos."""

from .dataset import HomographicPairs, list_images, sample_images_root
from .homographic import PairConfig, make_pair, sample_homography

__all__ = ["HomographicPairs", "PairConfig", "list_images", "make_pair", "sample_homography", "sample_images_root"]
