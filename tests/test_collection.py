"""Photo collections: hloc's names, streaming and resumable extraction, SIGTERM, shards and merging, Ray,
matching pairs into hloc's matches.h5, and the one-command reconstruction."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from kornia_sobelnet.cli import main
from kornia_sobelnet.collection import find_images, npz_names, shard_arg, shard_jobs
from kornia_sobelnet.factory import sample_pair
from kornia_sobelnet.io import IMAGE_SUFFIXES, read_image_u8, write_rgb

h5py = pytest.importorskip("h5py", reason="the [sfm] extra is not installed")
from kornia_sobelnet.interop import feature_names_h5, read_features_h5, read_settings_h5  # noqa: E402

PHOTOS = sample_pair()[0].parent / "photos"
REPO = Path(__file__).resolve().parents[1]
FOUNTAIN = REPO.parent / "shared" / "data" / "multiview" / "fountain-P11"


def _crops(folder: Path, n: int, size: tuple[int, int] = (320, 240)) -> Path:
    """``n`` distinct ``size`` crops of the shipped photos, as JPEG files (same size, textured)."""
    photos = [read_image_u8(p) for p in sorted(PHOTOS.glob("*.jpg"))]
    w, h = size
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        im = photos[i % len(photos)]
        y = (i * 7) % (im.shape[0] - h)
        x = (i * 13) % (im.shape[1] - w)
        crop = torch.from_numpy(np.ascontiguousarray(im[y:y + h, x:x + w])).permute(2, 0, 1)
        write_rgb(folder / f"{i:04d}.jpg", crop)
    return folder


def _h5(path: Path) -> dict[str, dict[str, np.ndarray]]:
    with h5py.File(path, "r") as f:
        done, _ = feature_names_h5(f)
        return {n: {k: f[n][k][()] for k in f[n]} for n in done}


def _assert_same_features(a: Path, b: Path) -> None:
    fa, fb = _h5(a), _h5(b)
    assert sorted(fa) == sorted(fb) and fa
    for name in fa:
        assert sorted(fa[name]) == sorted(fb[name])
        for key in fa[name]:
            np.testing.assert_array_equal(fa[name][key], fb[name][key], err_msg=f"{name}/{key}")
    assert read_settings_h5(a) == read_settings_h5(b)


# --- names -------------------------------------------------------------------------------------------------------

def _hloc_names(image_dir: Path) -> list[str]:
    """hloc's rule (``extract_features.ImageDataset``): every image file under ``image_dir``, named by its path
    relative to ``image_dir``."""
    return sorted(p.relative_to(image_dir).as_posix() for p in image_dir.glob("**/*")
                  if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def test_names_are_relative_to_the_folder_given_as_in_hloc(tmp_path):
    root = tmp_path / "scene" / "images"
    _crops(root / "a", 2)
    _crops(root, 1)
    (root / "notes.txt").write_text("not an image")
    jobs, missing = find_images([root, tmp_path / "nope"])
    assert [j.name for j in jobs] == _hloc_names(root) == ["0000.jpg", "a/0000.jpg", "a/0001.jpg"]
    assert missing == [str(tmp_path / "nope")]
    assert main(["extract", str(root), "--out", str(tmp_path / "o"), "--format", "h5", "--max-keypoints", "50"]) == 0
    assert sorted(_h5(tmp_path / "o" / "features.h5")) == _hloc_names(root)
    # a file given on its own: its own name; the same name from two inputs: one clear error
    assert [j.name for j in find_images([root / "a" / "0001.jpg"])[0]] == ["0001.jpg"]
    with pytest.raises(ValueError, match="would both be named '0000.jpg'"):
        find_images([root, root / "a"])


def test_npz_names_follow_the_image_names():
    from kornia_sobelnet.collection import ImageJob

    jobs = [ImageJob(Path(n), n) for n in ("b/x.jpg", "a.png", "a.jpg")]
    assert npz_names(jobs) == {"a.jpg": "a.npz", "a.png": "a_2.npz", "b/x.jpg": "b/x.npz"}


# --- streaming, resuming ---------------------------------------------------------------------------------------

_MEMORY_SCRIPT = r"""
import json, os, sys
from pathlib import Path
from kornia_sobelnet.collection import extract_collection, extraction_settings, find_images, open_feature_writer
from kornia_sobelnet.factory import build_feature

def rss(pid="self"):
    return int(open(f"/proc/{pid}/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

jobs, _ = find_images([sys.argv[1]])
feat = build_feature(None, 2048, 5, "cpu", say=lambda *a: None)
log = {}
with open_feature_writer(sys.argv[2], extraction_settings(feat)) as w:
    child = w._proc.pid
    def on(n):
        if n in (100, 400):
            w.flush()  # a quiet point: nothing in flight between the two processes
            log[n] = [rss(), rss(child)]
    extract_collection(feat, jobs, w, workers=1, progress=False, on_image=on)
print(json.dumps(log))
"""


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="resident memory from /proc (Linux)")
@pytest.mark.slow
def test_memory_is_flat_in_the_number_of_images(tmp_path):
    """Resident memory of the extracting process from the 100th image to the 400th grows by less than 10 images'
    features, a thirtieth of what holding them would add (measured: 0.5-2 MB, the C heap's noise, also seen with a
    writer that writes nothing); the writer process only by HDF5's bookkeeping, under a fifth of an image's
    features per image, where holding them would add a whole image's (it levels off after several hundred images:
    docs/collections.md; measured, run to run, 37-43 KB per image with `fast` and 45-63 KB with `lite`, whose
    features are 574 KB per image here and whose file is 7 % larger). Before the 100th image both warm up (glibc's
    heap, oneDNN's primitives: 3-5 MB, also with a writer that writes nothing)."""
    folder = _crops(tmp_path / "photos", 400)
    out = tmp_path / "features.h5"
    res = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, str(folder), str(out)], capture_output=True,
                         text=True, timeout=900, env={**os.environ, "ONEDNN_PRIMITIVE_CACHE_CAPACITY": "16"})
    assert res.returncode == 0, res.stderr[-3000:]
    log = {int(k): v for k, v in json.loads(res.stdout.strip().splitlines()[-1]).items()}
    feats = _h5(out)
    assert len(feats) == 400
    one_image = np.mean([sum(a.nbytes for a in f.values()) for f in feats.values()])
    assert one_image > 200_000  # the crops are textured: a real image's worth of features
    assert log[400][0] - log[100][0] < 10 * one_image, (log, one_image)
    assert (log[400][1] - log[100][1]) / 300 < one_image / 5, (log, one_image)


def test_a_run_started_again_skips_what_is_complete(tmp_path, capsys):
    folder = _crops(tmp_path / "photos", 6)
    for fmt in ("h5", "npz"):
        out = tmp_path / fmt
        args = ["extract", str(folder), "--out", str(out), "--format", fmt, "--max-keypoints", "64"]
        assert main(args) == 0
        capsys.readouterr()
        first = out / ("features.h5" if fmt == "h5" else "0003.npz")
        stamp = first.stat().st_mtime_ns
        if fmt == "npz":
            (out / "0005.npz").unlink()  # as if the run had stopped before it
        assert main(args) == 0
        text = capsys.readouterr().out
        assert ("skipping 6 of 6" if fmt == "h5" else "skipping 5 of 6") in text
        assert ("wrote 0 images" if fmt == "h5" else "wrote 1 images") in text
        if fmt == "npz":
            assert first.stat().st_mtime_ns == stamp and (out / "0005.npz").is_file()
        assert main([*args, "--overwrite"]) == 0
        assert "wrote 6 images" in capsys.readouterr().out
        # other settings never mix into the same output
        assert main([*args[:-1], "32"]) == 2
        assert "other settings" in capsys.readouterr().err


def test_a_group_cut_short_is_redone(tmp_path):
    from kornia_sobelnet.collection import extraction_settings
    from kornia_sobelnet.factory import build_feature
    from kornia_sobelnet.interop import H5FeatureWriter

    folder = _crops(tmp_path / "photos", 3)
    out = tmp_path / "o"
    assert main(["extract", str(folder), "--out", str(out), "--format", "h5", "--max-keypoints", "64"]) == 0
    ref = _h5(out / "features.h5")
    feat = build_feature(None, 64, 5, "cpu", say=lambda *a: None)
    with H5FeatureWriter(out / "features.h5", extraction_settings(feat)) as w:
        del w._f["0001.jpg/image_size"]  # what a run killed inside a write leaves
    with h5py.File(out / "features.h5", "r") as f:
        assert feature_names_h5(f) == (["0000.jpg", "0002.jpg"], ["0001.jpg"])
    assert main(["extract", str(folder), "--out", str(out), "--format", "h5", "--max-keypoints", "64"]) == 0
    again = _h5(out / "features.h5")
    assert sorted(again) == sorted(ref)
    np.testing.assert_array_equal(again["0001.jpg"]["descriptors"], ref["0001.jpg"]["descriptors"])


def test_sigterm_leaves_a_readable_file_with_every_completed_image(tmp_path):
    folder = _crops(tmp_path / "photos", 400, (160, 120))
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "kornia_sobelnet.cli", "extract", str(folder), "--out", str(out), "--format", "h5",
           "--max-keypoints", "64"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    shown, buf, t0 = 0, b"", time.time()
    while shown < 20 and time.time() - t0 < 300:  # the progress bar's count: images written
        chunk = os.read(proc.stderr.fileno(), 256)
        if not chunk:
            break
        buf += chunk
        counts = [int(m) for m in re.findall(rb"\| *(\d+)/400", buf)]
        shown = max(counts, default=0)
    assert shown >= 20, buf[-2000:]
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143 and b"terminated" in err, err[-2000:]
    feats = _h5(out / "features.h5")  # readable
    assert shown <= len(feats) < 400
    with h5py.File(out / "features.h5", "r") as f:
        assert feature_names_h5(f)[1] == []  # nothing cut short: the file was closed cleanly
    index = json.loads((out / "index.json").read_text())
    assert sorted(index.values()) == sorted(feats)
    # started again: only the rest
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert res.returncode == 0 and f"skipping {len(feats)} of 400" in res.stdout, res.stdout + res.stderr[-2000:]
    assert len(_h5(out / "features.h5")) == 400


# --- shards, merging, Ray --------------------------------------------------------------------------------------

def test_shards_cover_every_image_once_whatever_the_order():
    from kornia_sobelnet.collection import ImageJob

    jobs = [ImageJob(Path(f"{i}.jpg"), f"{i:03d}.jpg") for i in range(10)]
    shards = [shard_jobs(jobs, (k, 3)) for k in (1, 2, 3)]
    assert sorted(j.name for s in shards for j in s) == sorted(j.name for j in jobs)
    assert shard_jobs(list(reversed(jobs)), (2, 3)) == shards[1]
    assert shard_jobs(jobs, None) == jobs
    for bad in ("0/3", "4/3", "3", "a/b"):
        with pytest.raises(ValueError, match="--shard"):
            shard_arg(bad)


def test_shards_merged_equal_one_process(tmp_path, capsys):
    args = [str(PHOTOS), "--format", "h5", "--max-keypoints", "100"]
    assert main(["extract", *args, "--out", str(tmp_path / "one")]) == 0
    for k in (1, 2, 3):
        assert main(["extract", *args, "--out", str(tmp_path / "sh"), "--shard", f"{k}/3"]) == 0
    shards = sorted((tmp_path / "sh").glob("features.shard-*-of-3.h5"))
    assert len(shards) == 3 and sum(len(_h5(s)) for s in shards) == 5
    assert main(["merge-features", *map(str, shards), "--out", str(tmp_path / "merged.h5")]) == 0
    _assert_same_features(tmp_path / "merged.h5", tmp_path / "one" / "features.h5")
    # again: nothing added; a shard of other settings is refused
    assert main(["merge-features", *map(str, shards), "--out", str(tmp_path / "merged.h5")]) == 0
    assert "0 images added, 5 already there" in capsys.readouterr().out
    assert main(["extract", str(PHOTOS), "--format", "h5", "--max-keypoints", "50", "--out", str(tmp_path / "x")]) == 0
    assert main(["merge-features", str(tmp_path / "x" / "features.h5"), "--out", str(tmp_path / "merged.h5")]) == 2
    assert "other settings" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["extract", *args, "--out", str(tmp_path / "bad"), "--shard", "4/3"])


def test_ray_extraction_equals_one_process(tmp_path):
    pytest.importorskip("ray", reason="the [distributed] extra is not installed")
    args = [str(PHOTOS), "--format", "h5", "--max-keypoints", "100", "--no-progress"]
    assert main(["extract", *args, "--out", str(tmp_path / "one")]) == 0
    assert main(["extract", *args, "--out", str(tmp_path / "ray"), "--engine", "ray", "--workers", "2",
                 "--ray-batch", "2"]) == 0
    _assert_same_features(tmp_path / "ray" / "features.h5", tmp_path / "one" / "features.h5")
    assert not (tmp_path / "ray" / ".ray_shards").exists()  # every shard merged and removed


def test_ray_needs_h5_and_no_shard(tmp_path, capsys):
    pytest.importorskip("ray", reason="the [distributed] extra is not installed")
    assert main(["extract", str(PHOTOS), "--out", str(tmp_path), "--engine", "ray"]) == 2
    assert "--format h5" in capsys.readouterr().err


# --- matching, reconstruction ----------------------------------------------------------------------------------

def test_match_pairs_writes_hlocs_matches_and_resumes(tmp_path, capsys):
    from kornia_sobelnet.interop import read_matches_h5
    from kornia_sobelnet.sfm import mutual_ratio_matches

    assert main(["extract", str(PHOTOS), "--format", "h5", "--max-keypoints", "200", "--out", str(tmp_path)]) == 0
    (tmp_path / "pairs.txt").write_text("# retrieval\nastronaut.jpg brick.jpg\nbrick.jpg astronaut.jpg\n"
                                        "coffee.jpg rocket.jpg\n\n")
    out = tmp_path / "matches.h5"
    assert main(["match-pairs", str(tmp_path / "features.h5"), str(tmp_path / "pairs.txt"), "--out", str(out)]) == 0
    assert "2 pairs matched" in capsys.readouterr().out
    for a, b in (("astronaut.jpg", "brick.jpg"), ("coffee.jpg", "rocket.jpg")):
        d0 = torch.from_numpy(read_features_h5(tmp_path / "features.h5", a)["descriptors"])
        d1 = torch.from_numpy(read_features_h5(tmp_path / "features.h5", b)["descriptors"])
        want = mutual_ratio_matches(torch.cdist(d0, d1), 0.9).numpy()
        got, _ = read_matches_h5(out, a, b)
        np.testing.assert_array_equal(got, want)
    assert main(["match-pairs", str(tmp_path / "features.h5"), str(tmp_path / "pairs.txt"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "0 pairs matched" in text and "2 already there" in text
    (tmp_path / "bad.txt").write_text("astronaut.jpg nope.jpg\n")
    assert main(["match-pairs", str(tmp_path / "features.h5"), str(tmp_path / "bad.txt"), "--out", str(out)]) == 2
    assert "nope.jpg" in capsys.readouterr().err


def test_reconstruct_refuses_what_it_cannot_do(tmp_path, capsys):
    pytest.importorskip("pycolmap", reason="the [sfm] extra is not installed")
    folder = _crops(tmp_path / "photos", 4)
    assert main(["reconstruct", str(folder), "--out", str(tmp_path / "r"), "--max-exhaustive", "3"]) == 2
    assert "--pairs" in capsys.readouterr().err
    assert main(["reconstruct", str(tmp_path / "nope"), "--out", str(tmp_path / "r")]) == 2
    (tmp_path / "p.txt").write_text("0000.jpg 9999.jpg\n")
    assert main(["reconstruct", str(folder), "--out", str(tmp_path / "r"), "--pairs", str(tmp_path / "p.txt")]) == 2
    assert "9999.jpg" in capsys.readouterr().err


@pytest.mark.skipif(not FOUNTAIN.is_dir(), reason="../shared/data/multiview is not here")
def test_reconstruct_fountain_from_its_photos_alone(tmp_path, capsys):
    pytest.importorskip("pycolmap", reason="the [sfm] extra is not installed")
    import pycolmap

    out = tmp_path / "fountain"
    assert main(["reconstruct", str(FOUNTAIN / "images"), "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["images"] == 11 and summary["registered"] == 11 and summary["points"] > 1000
    assert summary["camera"] == "single" and 0 < summary["reproj_error"] < 2
    model = pycolmap.Reconstruction(str(out / summary["model"]))
    assert model.num_reg_images() == 11
    assert {im.name for im in model.images.values()} == {p.name for p in (FOUNTAIN / "images").glob("*.jpg")}
    assert "| registered images | 11 |" in (out / "summary.md").read_text()
    pic = read_image_u8(out / "model.png")
    assert pic.shape == (800, 800, 3) and (pic < 128).any()  # points and cameras drawn
    # hloc's files beside it: the same names as the photos' folder
    assert sorted(_h5(out / "features.h5")) == _hloc_names(FOUNTAIN / "images")


# --- benchmarks, pictures ----------------------------------------------------------------------------------------

def test_bench_throughput_measures_every_mode(tmp_path, capsys):
    pytest.importorskip("cv2", reason="SIFT needs the [bench] extra")
    assert main(["bench", "throughput", "--folder", str(PHOTOS), "--rounds", "1", "--workers", "1",
                 "--methods", "sobelnet,sift", "--max-keypoints", "256", "--out", str(tmp_path), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "| sobelnet | workers 1 | 5 |" in text and "| sift | plain loop | 5 |" in text
    rows = json.loads((tmp_path / "throughput.json").read_text())["rows"]
    assert {(r["method"], r["mode"]) for r in rows} == {(m, k) for m in ("sobelnet", "sift")
                                                        for k in ("plain loop", "workers 1")}
    for r in rows:
        assert r["images"] == 5 and r["images_per_second"] > 0 and len(r["rounds"]) == 1
        if r["mode"] == "plain loop":
            assert r["x_plain_loop"] == 1.0
        if (r["method"], r["mode"]) == ("sift", "plain loop"):
            assert r["time_vs_reference"] == 1.0


def test_sparse_model_picture_puts_cameras_and_points_in_view():
    from kornia_sobelnet.viz import draw_sparse_model

    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-2, 2, 500), rng.uniform(-1, 1, 500), rng.uniform(4, 6, 500)]  # a wall ahead
    poses = {f"{i}": (np.eye(3), np.array([i - 2.0, 0.0, 0.0])) for i in range(5)}  # a row of cameras looking +z
    pic = draw_sparse_model(pts, poses, size=200)
    assert pic.shape == (3, 200, 200)
    red = (pic[0] > 0.8) & (pic[1] < 0.2)
    grey = (pic - 0.35).abs().amax(0) < 1e-3
    ys, _ = np.nonzero(red.numpy())
    yp, _ = np.nonzero(grey.numpy())
    assert red.sum() > 5 * 20 and grey.sum() > 100
    assert yp.mean() < ys.mean()  # the wall the cameras look at is drawn above them ("away" is up)


def test_interop_docstring_examples_run():
    import doctest

    import kornia_sobelnet.interop as interop

    result = doctest.testmod(interop, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_the_core_never_imports_the_benchmarks():
    """The benchmark code is the subpackage ``kornia_sobelnet.bench`` (so ``kornia-sobelnet bench`` works from a pip
    install); the library's modules never import it, nor the training code or the command line."""
    code = ("import sys, kornia_sobelnet\n"
            "from kornia_sobelnet import collection, sfm, interop, export, feature, factory, matching, viz, io, ops\n"
            "from kornia_sobelnet import detector, distributed, errors, perf, weights\n"
            "print(sorted(m for m in sys.modules if m.startswith(('kornia_sobelnet.bench', 'kornia_sobelnet.cli',"
            " 'kornia_sobelnet.training'))))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "[]"
