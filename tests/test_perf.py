"""The CPU thread policy (real time on a busy machine) and the busy-load helper of the speed benchmark."""

import numpy as np
import pytest
import torch

from kornia_sobelnet import SobelNetDesNet
from kornia_sobelnet.bench.speed import busy_load
from kornia_sobelnet.perf import ThreadPolicy


def test_policy_follows_the_measured_times_both_ways():
    pol = ThreadPolicy(window=4, explore_every=5)
    assert pol.candidates(2) == [2, 1] and pol.candidates(8) == [8, 4, 1] and pol.candidates(1) == [1]
    # the user's count first (3 calls), then one call of the other count
    picks = []
    for _ in range(46):
        k = pol.choose(2)
        picks.append(k)
        pol.record(k, 10.0 if k == 2 else 20.0)  # idle: 2 threads are faster
    tries = [i for i, k in enumerate(picks) if k == 1]
    # 3 calls to time the user's count, one of the other; each confirmed try doubles the interval to the next one
    # (10, then 20 calls)
    assert picks[:4] == [2, 2, 2, 1] and tries[1] - tries[0] == 11 and tries[2] - tries[1] == 21, tries
    # the machine gets busy: 2 threads now stall (every parallel region waits for a parked thread); the chosen
    # count's own timings flip the choice at once, no try needed
    for _ in range(4):
        pol.record(2, 200.0)
    assert pol.choose(2) == 1
    # ... and idle again: a try of 2 threads is fast, and 2 wins back within a few tries
    seen = []
    for _ in range(200):
        k = pol.choose(2)
        seen.append(k)
        pol.record(k, 9.0 if k == 2 else 20.0)
    assert seen[-10:] == [2] * 10


def test_policy_tries_fewer_threads_at_once_when_its_count_stalls():
    """Another process takes a core: the chosen count's calls take 10x as long. Within 3 such calls the policy
    tries the other count (no waiting for ``explore_every``) and keeps it while the load lasts; idle jitter below
    twice the fastest call starts no try."""
    pol = ThreadPolicy(window=8, explore_every=24)
    picks = []
    for i in range(40):
        k = pol.choose(2)
        picks.append(k)
        jitter = 1.9 if i % 5 == 0 else 1.0  # every fifth call nearly twice as slow: no stall
        pol.record(k, (10.0 * jitter if i < 20 else 100.0) if k == 2 else 25.0)
    assert picks[:20] == [2, 2, 2, 1] + [2] * 16
    assert picks[20:23] == [2, 2, 2] and picks[23:26] == [1] * 3, picks
    # while the load lasts, the stalled count is looked at again at doubling intervals (after 3, then 6 calls)
    assert picks[26:] == [2] + [1] * 6 + [2] + [1] * 6, picks


def test_policy_returns_to_all_threads_soon_after_a_burst_of_load():
    """Four calls of load (another process for a moment): the policy leaves all threads, and a few calls later looks
    back at them and returns, instead of staying on one thread until its next regular try."""
    pol = ThreadPolicy(window=8, explore_every=24)
    picks = []
    for i in range(80):
        k = pol.choose(2)
        picks.append(k)
        busy = 30 <= i < 34
        pol.record(k, (40.0 if busy else 10.0) if k == 2 else (25.0 if busy else 16.0))
    assert picks[33:36] == [1, 1, 1] and picks[36:60] == [2] * 24, picks


def test_policy_loaded_from_the_start_switches_after_four_calls():
    """The machine is busy before the first call: after the user's 3 calls the one try of one thread is faster, and
    the policy stays there, looking back at all threads only at doubling intervals."""
    pol = ThreadPolicy(window=8, explore_every=24)
    picks = []
    for _ in range(60):
        k = pol.choose(2)
        picks.append(k)
        pol.record(k, 200.0 if k == 2 else 30.0)
    assert picks[:4] == [2, 2, 2, 1] and picks.count(2) <= 5, picks


def test_policy_restores_the_user_setting_and_ignores_nesting():
    pol = ThreadPolicy()
    user = torch.get_num_threads()
    seen = []
    for _ in range(6):
        with pol(640 * 480):
            seen.append(torch.get_num_threads())
            with pol(640 * 480):  # nested: runs as it is, records nothing
                assert torch.get_num_threads() == seen[-1]
        assert torch.get_num_threads() == user
    assert set(seen) <= set(pol.candidates(user))
    assert sum(len(v) for v in pol._times.values()) == 6


def test_feature_uses_the_policy_only_when_asked():
    feat = SobelNetDesNet(pretrained=False, num_features=20, realtime=True, warm_malloc=False).eval()
    assert feat.conf["threads"] == "auto" and feat.conf["realtime"] is True
    feat.extract(torch.rand(64, 64))
    feat(torch.rand(1, 1, 64, 64))
    assert sum(len(v) for v in feat._thread_policy._times.values()) == 2
    off = SobelNetDesNet(pretrained=False, num_features=20).eval()  # the default: nothing process-wide
    assert off.conf["threads"] is None and off.conf["warm_malloc"] is False and off.conf["realtime"] is False
    assert off._thread_policy is None and off.extract(torch.rand(64, 64))["keypoints"].shape[1] == 2
    with pytest.raises(ValueError, match="realtime must be True or False"):
        SobelNetDesNet(pretrained=False, realtime="yes")


def test_the_policy_holds_the_conversion_and_checks_too(monkeypatch):
    """Under load each parallel region at torch's thread count can wait for a parked thread, so ``extract`` and
    ``forward`` run the image's conversion and pixel checks at the policy's count too, not only the networks."""
    from kornia_sobelnet import feature as feature_module

    class OneThread(ThreadPolicy):
        def choose(self, n, pixels=0):
            return 1

    seen = []
    real_gray, real_check = feature_module.to_gray_tensor, feature_module.SobelNetDesNet._checked_gray
    monkeypatch.setattr(feature_module, "to_gray_tensor",
                        lambda *a, **k: seen.append(("gray", torch.get_num_threads())) or real_gray(*a, **k))
    monkeypatch.setattr(feature_module.SobelNetDesNet, "_checked_gray",
                        lambda self, *a, **k: seen.append(("check", torch.get_num_threads())) or real_check(self, *a, **k))
    feat = SobelNetDesNet(pretrained=False, num_features=20, realtime=True, warm_malloc=False).eval()
    feat._thread_policy = OneThread()
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        feat.extract(np.zeros((64, 64, 3), np.uint8))
        feat(torch.rand(1, 1, 64, 64))
        assert torch.get_num_threads() == 2  # the caller's count is back after each call
    finally:
        torch.set_num_threads(before)
    assert seen == [("gray", 1), ("check", 1), ("check", 1)]
    with pytest.raises(TypeError, match="numpy array or a torch.Tensor"):  # no size known: the check still names it
        feat.extract("image.png")


_FRESH_PROCESS = r"""
import torch
torch.set_num_threads(1)
from kornia_sobelnet import SobelNetDesNet, perf
feat = SobelNetDesNet()
out = feat.extract(torch.rand(240, 320))
print(torch.get_num_threads(), perf._warmed, out["keypoints"].shape[0] > 0)
"""


def test_the_default_leaves_threads_and_allocator_as_it_found_them():
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", _FRESH_PROCESS], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == ["1", "False", "True"]  # the caller's 1 thread; glibc's malloc never touched


@pytest.mark.parametrize("realtime", [False, True])
def test_one_instance_called_from_a_thread_pool_gives_the_sequential_features(realtime):
    from concurrent.futures import ThreadPoolExecutor

    feat = SobelNetDesNet(num_features=200, realtime=realtime, warm_malloc=False).eval()
    g = torch.Generator().manual_seed(0)
    images = [torch.rand(96 + 8 * i, 128, generator=g) for i in range(8)]
    want = [feat.extract(im) for im in images]
    user = torch.get_num_threads()
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(feat.extract, images * 2))
    assert torch.get_num_threads() == user
    for w, o in zip(want * 2, got):
        assert torch.equal(w["keypoints"], o["keypoints"])
        assert torch.allclose(w["descriptors"], o["descriptors"], atol=1e-5)


def test_forked_dataloader_workers_give_the_same_features():
    import multiprocessing as mp

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork here")
    feat = SobelNetDesNet(num_features=200).eval()
    g = torch.Generator().manual_seed(1)
    images = [torch.rand(96, 128, generator=g) for _ in range(4)]
    want = [feat.extract(im)["keypoints"] for im in images]
    feat.extract(images[0])  # the parent has run the networks before forking (oneDNN, thread pools)

    class Extract(torch.utils.data.Dataset):
        def __len__(self):
            return len(images)

        def __getitem__(self, i):
            return feat.extract(images[i])["keypoints"]

    loader = torch.utils.data.DataLoader(Extract(), batch_size=None, num_workers=2,
                                         multiprocessing_context="fork")
    got = list(loader)
    for w, o in zip(want, got):
        assert torch.equal(w, o)


def test_busy_load_starts_and_stops_its_processes():
    with busy_load(2, max_seconds=30) as procs:
        assert len(procs) == 2 and all(p.poll() is None for p in procs)
    assert all(p.poll() is not None for p in procs)
    with busy_load(0) as procs:
        assert procs == []
