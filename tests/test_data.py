import warnings

import pytest
import torch

from kornia_sobelnet.data import HomographicPairs, PairConfig, list_images, make_pair, sample_homography
from kornia_sobelnet.data.sampling import greedy_min_distance, sample_positions
from kornia_sobelnet.io import read_image, write_rgb
from kornia_sobelnet.metrics import warp_points

NO_PHOTO = dict(brightness=0.0, contrast=(1.0, 1.0), hue=0.0)


class TestPairs:
    def test_homography_ranges(self):
        g = torch.Generator().manual_seed(0)
        cfg = PairConfig(perspective=0.0, rotation=0.0, scale=(1.0, 1.0))
        torch.testing.assert_close(sample_homography(100, 200, cfg, g), torch.eye(3), atol=1e-5, rtol=0)
        cfg = PairConfig(perspective=0.15, rotation=0.0, scale=(1.0, 1.0))
        corners = torch.tensor([[0.0, 0.0], [199.0, 0.0], [199.0, 99.0], [0.0, 99.0]])
        for _ in range(20):
            moved = warp_points(sample_homography(100, 200, cfg, g), corners) - corners
            assert bool((moved[:, 0].abs() <= 0.15 * 200 + 1e-3).all()) and bool((moved[:, 1].abs() <= 15 + 1e-3).all())

    def test_pair_is_consistent_with_h(self, graffiti):
        rgb = graffiti[0][0].expand(3, -1, -1)[:, 100:260, 100:300]
        g = torch.Generator().manual_seed(1)
        s = make_pair(rgb.contiguous(), PairConfig(**NO_PHOTO), g)
        assert s["image0"].shape == s["image1"].shape == (1, 160, 200)
        # sample image 0 at points inside valid0 and image 1 at their warped positions
        ys, xs = torch.nonzero(s["valid0"][0] > 0, as_tuple=True)
        sel = torch.randperm(ys.numel(), generator=g)[:200]
        p0 = torch.stack([xs[sel], ys[sel]], 1).float()
        p1 = warp_points(s["H"], p0)
        assert bool(((p1[:, 0] >= -0.5) & (p1[:, 0] < 199.5) & (p1[:, 1] >= -0.5) & (p1[:, 1] < 159.5)).all())
        v0 = s["image0"][0][p0[:, 1].long(), p0[:, 0].long()]
        v1 = s["image1"][0][p1[:, 1].round().long().clamp(0, 159), p1[:, 0].round().long().clamp(0, 199)]
        assert float((v0 - v1).abs().median()) < 0.05

    def test_folder_skips_corrupt_and_small_files(self, tmp_path, graffiti):
        from kornia_sobelnet.factory import sample_pair

        rgb = read_image(sample_pair()[0])
        sub = tmp_path / "a" / "b"
        sub.mkdir(parents=True)
        write_rgb(sub / "good.png", rgb[:, :200, :260])
        write_rgb(tmp_path / "small.png", rgb[:, :50, :50])
        (tmp_path / "corrupt.jpg").write_bytes(b"\xff\xd8 definitely not a jpeg")
        files = list_images(tmp_path)
        assert len(files) == 3
        ds = HomographicPairs(files, crop=(96, 128), min_size=100, length=6)
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            items = [ds[i] for i in range(6)]
        msgs = " ".join(str(x.message) for x in w)
        assert "unreadable" in msgs and "below min_size" in msgs
        assert all(it["image0"].shape == (1, 96, 128) for it in items)

    def test_nothing_usable_is_a_clear_error(self, tmp_path):
        (tmp_path / "corrupt.png").write_bytes(b"nope")
        ds = HomographicPairs(list_images(tmp_path), crop=(32, 32))
        with pytest.warns(UserWarning), pytest.raises(RuntimeError, match="none of the 1 images"):
            ds[0]
        with pytest.raises(FileNotFoundError, match="not a folder"):
            list_images(tmp_path / "missing")
        (tmp_path / "empty").mkdir()
        with pytest.raises(FileNotFoundError, match="no images"):
            list_images(tmp_path / "empty")

    def test_validation_pairs_are_fixed(self):
        from kornia_sobelnet.data import sample_images_root

        files = list_images(sample_images_root())
        ds = HomographicPairs(files, crop=(64, 64), seed=3, length=4)
        torch.testing.assert_close(ds[2]["H"], ds[2]["H"])
        torch.testing.assert_close(ds[2]["image1"], ds[2]["image1"])
        assert not torch.allclose(ds[1]["H"], ds[2]["H"])


class TestSampler:
    def test_min_distance_alpha_and_bounds(self):
        g = torch.Generator().manual_seed(0)
        score = torch.rand(120, 160, generator=g) ** 8  # sparse high scores
        valid = torch.zeros(120, 160)
        valid[10:110, 20:150] = 1
        xy = sample_positions(score, valid, n=40, min_distance=7.0, alpha=0.1, generator=g)
        assert xy.shape == (40, 2)
        d = torch.cdist(xy, xy) + torch.eye(40) * 1e3
        assert float(d.min()) >= 7.0
        assert bool(((xy[:, 0] >= 20) & (xy[:, 0] < 150) & (xy[:, 1] >= 10) & (xy[:, 1] < 110)).all())
        assert bool((score[xy[:, 1].long(), xy[:, 0].long()] > 0.1).all())

    def test_fallback_fills_with_random_valid_positions(self):
        score = torch.zeros(64, 64)
        score[10, 10] = score[40, 40] = 1.0  # only two candidates
        valid = torch.ones(64, 64)
        xy = sample_positions(score, valid, n=40, min_distance=7.0, alpha=0.5, generator=torch.Generator().manual_seed(0))
        assert xy.shape[0] == 40
        assert xy[:2].tolist() == [[10.0, 10.0], [40.0, 40.0]] or xy[:2].tolist() == [[40.0, 40.0], [10.0, 10.0]]
        d = torch.cdist(xy, xy) + torch.eye(40) * 1e3
        assert float(d.min()) >= 7.0

    def test_tiny_valid_area_gives_fewer(self):
        valid = torch.zeros(64, 64)
        valid[5:8, 5:30] = 1  # a 3 x 25 strip: at most 4 positions 7 px apart
        xy = sample_positions(torch.rand(64, 64), valid, n=40, min_distance=7.0, alpha=0.0)
        assert 1 <= xy.shape[0] <= 4

    def test_random_mode_and_errors(self):
        xy = sample_positions(torch.zeros(50, 50), torch.ones(50, 50), n=10, mode="random")
        assert xy.shape == (10, 2)
        with pytest.raises(ValueError, match="sampling mode"):
            sample_positions(torch.zeros(5, 5), torch.ones(5, 5), mode="grid")
        assert greedy_min_distance(torch.zeros(0, 2), 5, 7.0).numel() == 0

    def test_greedy_spacing_equals_the_full_distance_matrix_rule(self):
        """The O(n K) greedy spacing takes the indices of the K x K distance-matrix rule it replaced."""
        import numpy as np

        def full_matrix(xy, n, md):
            d = torch.cdist(xy.double(), xy.double()).numpy() < md
            blocked, keep = np.zeros(xy.shape[0], dtype=bool), []
            for i in range(xy.shape[0]):
                if not blocked[i]:
                    keep.append(i)
                    if len(keep) == n:
                        break
                    blocked |= d[i]
            return keep

        g = torch.Generator().manual_seed(0)
        for k, n, md in ((4096, 40, 7.0), (500, 40, 7.0), (300, 1000, 12.0), (50, 40, 0.5)):
            xy = torch.randint(0, 200, (k, 2), generator=g).float()  # pixel positions: exact distances
            assert greedy_min_distance(xy, n, md).tolist() == full_matrix(xy, n, md)
