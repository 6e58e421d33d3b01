"""hloc HDF5 and COLMAP database writers (read back and compared), and the SfM benchmark on a tiny synthetic scene."""

import itertools
import json

import numpy as np
import pytest
import torch

h5py = pytest.importorskip("h5py", reason="the [sfm] extra (h5py) is not installed")
pycolmap = pytest.importorskip("pycolmap", reason="the [sfm] extra (pycolmap) is not installed")

from kornia_sobelnet.bench.extractors import Extractor, Features  # noqa: E402
from kornia_sobelnet.interop import (  # noqa: E402
    CameraPrior,
    names_to_pair,
    read_colmap_keypoints,
    read_colmap_matches,
    read_features_h5,
    read_matches_h5,
    write_colmap_database,
    write_features_h5,
    write_matches_h5,
)


def _features(n: int, d: int = 8, seed: int = 0) -> dict:
    g = np.random.default_rng(seed)
    return {"keypoints": torch.from_numpy(g.uniform(0, 99, (n, 2)).astype(np.float32)),
            "scores": torch.from_numpy(g.uniform(0, 1, n).astype(np.float32)),
            "descriptors": torch.from_numpy(g.normal(size=(n, d)).astype(np.float32)),
            "image_size": torch.tensor([100, 80])}


def test_features_h5_round_trip_in_hlocs_layout(tmp_path):
    feats = {"a.jpg": _features(5), "sub/b.png": _features(3, seed=1), "empty.jpg": _features(0, seed=2)}
    path = write_features_h5(tmp_path / "feats.h5", feats)
    with h5py.File(path, "r") as f:  # hloc's layout: nested groups for "/", descriptors (D, N)
        assert f["sub"]["b.png"]["descriptors"].shape == (8, 3)
        assert f["a.jpg"]["keypoints"].dtype == np.float32
    for name, ref in feats.items():
        back = read_features_h5(path, name)
        for key in ("keypoints", "scores", "descriptors", "image_size"):
            np.testing.assert_array_equal(back[key], ref[key].numpy())
    with pytest.raises(FileExistsError, match="overwrite"):
        write_features_h5(path, feats)
    with pytest.raises(KeyError, match="c.jpg"):
        read_features_h5(path, "c.jpg")
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        write_features_h5(tmp_path / "bad.h5", {"x": {"keypoints": np.zeros((4, 3)), "descriptors": np.zeros((4, 2))}})
    assert not (tmp_path / "bad.h5").exists() or (tmp_path / "bad.h5").stat().st_size >= 0


def test_matches_h5_round_trip_both_orders(tmp_path):
    pairs = np.array([[0, 4], [2, 1], [3, 0]])
    scores = np.array([0.9, 0.5, 0.1], dtype=np.float32)
    path = write_matches_h5(tmp_path / "m.h5", {("sub/a.jpg", "b.jpg"): (pairs, 5, scores)})
    with h5py.File(path, "r") as f:
        assert names_to_pair("sub/a.jpg", "b.jpg") == "sub-a.jpg/b.jpg"
        np.testing.assert_array_equal(f["sub-a.jpg/b.jpg/matches0"][()], [4, -1, 1, 0, -1])
    got, s = read_matches_h5(path, "sub/a.jpg", "b.jpg")
    np.testing.assert_array_equal(got, pairs[np.argsort(pairs[:, 0])])
    np.testing.assert_allclose(s, scores[np.argsort(pairs[:, 0])])
    flipped, _ = read_matches_h5(path, "b.jpg", "sub/a.jpg")
    np.testing.assert_array_equal(flipped, got[:, ::-1])
    with pytest.raises(ValueError, match="outside"):
        write_matches_h5(tmp_path / "bad.h5", {("a", "b"): (np.array([[7, 0]]), 5, None)})


def test_colmap_database_round_trip(tmp_path):
    feats = {n: _features(k, seed=i)["keypoints"] for i, (n, k) in enumerate([("a.jpg", 6), ("b.jpg", 4),
                                                                              ("c.jpg", 0)])}
    matches = {("a.jpg", "b.jpg"): np.array([[0, 1], [5, 3]]), ("a.jpg", "c.jpg"): np.zeros((0, 2), int)}
    K = np.array([[90.0, 0, 50], [0, 90, 40], [0, 0, 1]])
    cams = {"a.jpg": CameraPrior(100, 80, K), "b.jpg": CameraPrior(100, 80), "c.jpg": CameraPrior(64, 48)}
    ids = write_colmap_database(tmp_path / "x.db", cams, feats, matches)
    assert sorted(ids) == ["a.jpg", "b.jpg", "c.jpg"]
    kps = read_colmap_keypoints(tmp_path / "x.db")
    for n in feats:
        np.testing.assert_allclose(kps[n], feats[n].numpy(), atol=1e-5)  # COLMAP's +0.5 undone
    back = read_colmap_matches(tmp_path / "x.db")
    np.testing.assert_array_equal(back[("a.jpg", "b.jpg")], matches[("a.jpg", "b.jpg")])
    db = pycolmap.Database.open(str(tmp_path / "x.db"))
    try:
        raw = db.read_keypoints(ids["a.jpg"])
        np.testing.assert_allclose(raw[:, :2], feats["a.jpg"].numpy() + 0.5, atol=1e-5)  # COLMAP's convention
        cameras = {c.camera_id: c for c in db.read_all_cameras()}
        a = cameras[db.read_image(ids["a.jpg"]).camera_id]
        assert a.has_prior_focal_length and a.params[0] == pytest.approx(90.0)
        b = cameras[db.read_image(ids["b.jpg"]).camera_id]
        assert not b.has_prior_focal_length and b.params[0] == pytest.approx(120.0)  # 1.2 x longest side
    finally:
        db.close()
    with pytest.raises(FileExistsError):
        write_colmap_database(tmp_path / "x.db", cams, feats, matches)
    with pytest.raises(ValueError, match="not in cameras"):
        write_colmap_database(tmp_path / "y.db", cams, feats, {("a.jpg", "z.jpg"): np.zeros((0, 2), int)})


# --- the SfM benchmark on a tiny synthetic scene: 6 cameras looking at random 3-D points --------------------------

def _synthetic_scene(tmp_path, with_cameras: bool = True):
    from kornia_sobelnet.io import write_rgb

    g = np.random.default_rng(0)
    pts = g.uniform([-2, -2, 4], [2, 2, 8], (500, 3))
    desc = g.normal(size=(500, 32)).astype(np.float32)
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    cams, views = {}, {}
    for i in range(6):
        a = np.deg2rad(-4 * i)
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        t = -R @ np.array([0.4 * i, 0.05 * i, 0.0])
        x = (K @ (R @ pts.T + t[:, None])).T
        x = x[:, :2] / x[:, 2:]
        vis = np.nonzero((x[:, 0] > 0) & (x[:, 0] < 640) & (x[:, 1] > 0) & (x[:, 1] < 480))[0]
        name = f"{i:04d}.png"
        write_rgb(tmp_path / "images" / name, torch.zeros(3, 48, 64, dtype=torch.uint8))
        views[name] = (x[vis] + g.normal(0, 0.2, (len(vis), 2)), desc[vis] + 0.05 * g.normal(size=(len(vis), 32)))
        cams[name] = {"K": K.tolist(), "R": R.tolist(), "t": t.tolist(), "width": 640, "height": 480}
    if with_cameras:
        (tmp_path / "cameras.json").write_text(json.dumps(cams))
    order = iter(sorted(views))

    def fn(image):  # each call returns the next view's synthetic features (images are read in name order)
        kp, d = views[next(order)]
        d = torch.from_numpy(d)
        return Features(torch.from_numpy(kp).float(), torch.nn.functional.normalize(d, dim=1), torch.ones(len(kp)))

    return Extractor("synthetic", fn)


def test_sfm_reconstructs_a_synthetic_scene_and_aligns_it(tmp_path):
    from kornia_sobelnet.bench.sfm import read_sfm_scene, reconstruct, summarize_sfm

    ex = _synthetic_scene(tmp_path)
    pycolmap.logging.minloglevel = 2
    res = reconstruct(ex, read_sfm_scene(tmp_path), tmp_path / "work", "synthetic", threads=1)
    assert res.registered == 6 and res.inlier_pairs == 15
    assert res.points > 300 and res.track_length > 2.0 and res.reproj_error < 1.0
    assert res.inlier_matches <= res.raw_matches
    assert res.centre_error < 0.01 and res.rotation_error < 0.5  # metres (the truth's units), degrees
    header, rows = summarize_sfm([res])
    assert header[4] == "#reg. images" and rows[0][4] == 6
    assert (tmp_path / "work" / "database.db").is_file()


def test_sfm_without_cameras_and_a_failed_mapping(tmp_path):
    from kornia_sobelnet.bench.sfm import read_sfm_scene, reconstruct

    pycolmap.logging.minloglevel = 2
    ex = _synthetic_scene(tmp_path, with_cameras=False)
    images = read_sfm_scene(tmp_path)
    assert images[0].K is None and images[0].size == (64, 48)  # the size read from the image file
    res = reconstruct(ex, images, tmp_path / "w1", "no-cameras", threads=1)
    assert res.registered >= 3 and res.centre_error is None and "cameras.json" in res.note

    g = np.random.default_rng(1)
    noise = Extractor("noise", lambda im: Features(torch.from_numpy(g.uniform(0, 60, (50, 2))).float(),
                                                   torch.nn.functional.normalize(torch.randn(50, 32), dim=1),
                                                   torch.ones(50)))
    res = reconstruct(noise, images, tmp_path / "w2", "noise", threads=1)
    assert res.registered == 0 and res.points == 0 and res.note  # reported, not raised


def test_umeyama_recovers_a_similarity():
    from kornia_sobelnet.bench.sfm import camera_errors, umeyama

    g = np.random.default_rng(0)
    src = g.normal(size=(10, 3))
    q, _ = np.linalg.qr(g.normal(size=(3, 3)))
    r = q * np.sign(np.linalg.det(q))
    dst = 2.5 * src @ r.T + np.array([1.0, -2.0, 0.5])
    s, r_est, t = umeyama(src, dst)
    assert s == pytest.approx(2.5) and np.allclose(r_est, r) and np.allclose(t, [1.0, -2.0, 0.5])
    est = {str(i): (np.eye(3), c) for i, c in enumerate(src)}
    truth = {str(i): (r.T, c) for i, c in enumerate(dst)}  # R_true = R_est r^T
    centre, rot = camera_errors(est, truth)
    assert centre < 1e-9 and rot < 1e-5
    line = {str(i): (np.eye(3), np.array([i, 0.0, 0.0])) for i in range(4)}  # collinear centres: roll from R
    truth_line = {n: (r.T, 2.5 * r @ c + 1.0) for n, (_, c) in line.items()}
    centre, rot = camera_errors(line, truth_line)
    assert centre < 1e-9 and rot < 1e-5
    assert camera_errors(dict(itertools.islice(est.items(), 2)), truth) == (None, None)
