from __future__ import annotations

from pathlib import Path

import pytest
import torch

from kornia_sobelnet.factory import sample_pair
from kornia_sobelnet.io import read_gray

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture(scope="session")
def graffiti() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The shipped pair: gray (1,1,512,640) images and the 3x3 ground-truth homography 1 -> 3."""
    import numpy as np

    p0, p1, h = sample_pair()
    return read_gray(p0), read_gray(p1), torch.from_numpy(np.loadtxt(h)).float()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not available (developer/CI data only)")
    return SHARED_DATA
