"""The weights shipped in the package: they load offline and work on real photos."""

from pathlib import Path

import pytest
import torch
from kornia.geometry.transform import warp_perspective

from kornia_sobelnet import DesNet, SobelNet, SobelNetDesNet
from kornia_sobelnet.matching import fit_geometry, match_descriptors
from kornia_sobelnet.metrics import corner_error, warp_points

pytestmark = pytest.mark.skipif(not SobelNetDesNet.has_packaged_weights(), reason="no packaged weights yet")


@pytest.fixture(scope="module", params=["paper", "fast"])
def config(request):
    if not SobelNetDesNet.has_packaged_weights(request.param):
        pytest.skip(f"no packaged weights for the {request.param} configuration")
    return request.param


@pytest.fixture(scope="module", params=["fp32", "bf16"])
def feat(config, request):
    """Both DesNet precisions, whatever this CPU's ``auto`` picks (bf16 is emulated, slower, without AMX)."""
    return SobelNetDesNet(pretrained=True, config=config, num_features=2048, nms_size=5,
                          desnet_precision=request.param).eval()


def test_packaged_weights_load_without_download(config, monkeypatch):
    import torch.hub

    def no_download(*a, **k):
        raise AssertionError("tried to download")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", no_download)
    f = SobelNetDesNet(pretrained=True, config=config)
    assert f.sobelnet.head.weight.abs().sum() > 0
    assert f.sobelnet.conf == SobelNet(config=config).conf and f.desnet.conf == DesNet(config=config).conf


def test_photo_and_warped_copy(feat, graffiti):
    img = graffiti[0]
    h = torch.tensor([[0.9, 0.08, 30.0], [-0.06, 0.95, 20.0], [1e-4, 5e-5, 1.0]])
    warped = warp_perspective(img, h[None], img.shape[-2:], align_corners=True)
    f0, f1 = feat.extract(img), feat.extract(warped)
    assert f0["keypoints"].shape[0] > 1000 and f1["keypoints"].shape[0] > 800
    idx = match_descriptors(f0["descriptors"], f1["descriptors"], "smnn", 0.95)
    k0, k1 = f0["keypoints"][idx[:, 0]], f1["keypoints"][idx[:, 1]]
    correct = (warp_points(h, k0) - k1).norm(dim=1) < 3.0
    assert idx.shape[0] > 200 and correct.float().mean() > 0.6, (idx.shape[0], float(correct.float().mean()))
    fit = fit_geometry(k0, k1, "homography", inl_th=3.0, max_iter=50)
    assert fit.inliers.float().mean() > 0.5
    assert float(corner_error(fit.model, h, img.shape[-1], img.shape[-2])) < 3.0


def test_shipped_graffiti_pair(feat, graffiti):
    img0, img1, h = graffiti
    f0, f1 = feat.extract(img0), feat.extract(img1)
    idx = match_descriptors(f0["descriptors"], f1["descriptors"], "smnn", 0.95)
    fit = fit_geometry(f0["keypoints"][idx[:, 0]], f1["keypoints"][idx[:, 1]], "homography", 3.0, max_iter=50)
    assert int(fit.inliers.sum()) >= 30
    assert float(corner_error(fit.model, h, img0.shape[-1], img0.shape[-2])) < 10.0


@pytest.mark.parametrize("tile_pixels", [None, 1 << 17])  # the 640x512 image whole, and in three row strips
def test_speed_optimisations_keep_the_output(tile_pixels):
    """The optimised float32 path (one separable pyramid blur, separable Sobel, channels_last, row strips, fused
    conv + ReLU in DesNet, survivors-only top-k) gives what the first release gave.

    ``tests/data/reference_paper_graffiti1.npz`` was written by the code before those changes (commit 8ff3499) with
    the same packaged weights: 512 keypoints of graffiti_1.jpg, their scores and descriptors (float16).
    """
    import numpy as np

    from kornia_sobelnet.factory import sample_pair
    from kornia_sobelnet.io import read_image

    ref = np.load(Path(__file__).parent / "data" / "reference_paper_graffiti1.npz")
    feat = SobelNetDesNet(pretrained=True, config="paper", num_features=512, desnet_precision="fp32").eval()
    if tile_pixels is not None:
        feat.sobelnet.conf["tile_pixels"] = tile_pixels
    rgb = read_image(sample_pair()[0])
    out = feat.extract(rgb.permute(1, 2, 0).numpy())
    with torch.inference_mode():
        score = feat.sobelnet(feat._checked_gray(rgb[None]))
    assert float(score.double().sum()) == pytest.approx(float(ref["score_map_sum"]), rel=1e-5)
    torch.testing.assert_close(out["keypoints"], torch.from_numpy(ref["keypoints"]), atol=1e-3, rtol=0)
    torch.testing.assert_close(out["scores"], torch.from_numpy(ref["scores"]), atol=1e-5, rtol=0)
    torch.testing.assert_close(out["descriptors"], torch.from_numpy(ref["descriptors"]).float(), atol=2e-3, rtol=0)


RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
SHARED_TRAIN = Path(__file__).resolve().parents[2] / "shared" / "data" / "train"


def test_shipped_fast_desnet_is_the_recorded_snapshot():
    """docs/results/shipped.json names the snapshot that ships; the packaged file is that step of that run."""
    import json

    from kornia_sobelnet.weights import load_weights

    shipped = json.loads((RESULTS / "shipped.json").read_text())
    data = load_weights("desnet_fast")
    assert data["step"] == shipped["desnet_fast_step"]
    assert (RESULTS / f"val_snap_{shipped['desnet_fast_step']}.json").is_file()  # it was measured on validation


def test_shipped_lite_desnet_is_the_recorded_fine_tune_snapshot():
    """shipped.json names the fine-tune snapshot of the default's DesNet (``<run>_<step>``: since 0.6.11 ``ftH`` step
    12000, the circle loss at gamma 16 resumed past 0.6.10's step 6000, which continued 0.6.6's ``ftC`` step 6000);
    the packaged file is that step (since 0.6.15 a snapshot of a run started from that file: its own step), and that snapshot was measured on validation and compared pair by pair with
    0.6.10's default (bench paired); the file it started from passed its own rule in 0.6.6 (MMA@3 above its start)."""
    import json

    from kornia_sobelnet.weights import load_weights

    shipped = json.loads((RESULTS / "shipped.json").read_text())
    run, step = shipped["desnet_lite_long_runs"]["shipped"].rsplit("_", 1)
    later = shipped["desnet_lite_factored_0615"]["shipped"]
    if later:  # 0.6.15 ships a snapshot of a 0.6.14 run warm-started from this file: its steps count from there
        assert load_weights("desnet_lite")["step"] == int(later.rsplit("_", 1)[1])
        start = shipped["desnet_lite_factored_runs_0614"]["start_desnet"]
        assert start.split("sha256 ")[1][:64] == shipped["desnet_lite_long_runs"]["shipped_sha256"]
    else:
        assert load_weights("desnet_lite")["step"] == int(step)
    assert (RESULTS / f"val_long_{run}_{step}.json").is_file()
    paired = json.loads((RESULTS / "paired_lite_long_0611.json").read_text())["summary"]
    assert paired[f"{run}_{step}"]["all"]["mean3"]["lo"] > 0  # the shipping rule's test
    start = shipped["desnet_lite_ft_runs"]["shipped"]  # 0.6.6's file, the warm start of every 0.6.9-0.6.10 run
    assert json.loads((RESULTS / "paired_lite_ft.json").read_text())["summary"][start]["all"]["mma3"]["lo"] > 0


def _loc_rule_pick(rule: dict, paired_file: str):
    """The snapshot a localisation fine-tune rule of the lite SobelNet picks from its committed paired file (every
    planned snapshot measured, each with its validation file): MMA@1 and MMA@3 above the start (range's lower end
    > 0), H@3 at most 1.0 below it, then the highest mean of the three; None when none passes."""
    import json

    paired = json.loads((RESULTS / f"{paired_file}.json").read_text())["summary"]
    steps = rule["steps"] if isinstance(rule["steps"], dict) else {r: rule["steps"] for r in rule["runs"]}
    assert sorted(paired) == sorted(f"{r}_{s}" for r in rule["runs"] for s in steps[r])  # every snapshot measured
    for name in paired:
        assert (RESULTS / f"val_lite_{name}.json").is_file()
    passing = {n: d["all"] for n, d in paired.items()
               if d["all"]["mma1"]["lo"] > 0 and d["all"]["mma3"]["lo"] > 0 and d["all"]["h3"]["mean"] >= -1.0}
    return max(passing, key=lambda n: passing[n]["mean3"]["mean"]) if passing else None


def test_shipped_lite_sobelnet_is_the_snapshot_its_rule_chose():
    """shipped.json names the localisation fine-tune snapshots of the default's SobelNet (0.6.7's rule, and 0.6.12's
    from that file); each is what its recorded rule picks from its paired results (:func:`_loc_rule_pick`), and the
    packaged file is the later rule's pick where it has one (that very file: sha256), else 0.6.7's (its step).
    0.6.13's rule (two more runs from 0.6.12's file) picks nothing, which is what shipped.json records."""
    import hashlib
    import importlib.resources
    import json

    from kornia_sobelnet.weights import load_weights

    shipped = json.loads((RESULTS / "shipped.json").read_text())
    first, later = shipped["sobelnet_lite_loc_runs"], shipped["sobelnet_lite_loc_runs_0612"]
    assert _loc_rule_pick(first, "paired_lite_loc") == first["shipped"]
    assert _loc_rule_pick(later, "paired_lite_loc_0612") == later["shipped"]
    third = shipped["sobelnet_lite_loc_runs_0613"]
    assert _loc_rule_pick(third, "paired_lite_loc_0613") is None and third["shipped"] is None
    record = later if later["shipped"] else first
    step = int(record["shipped"].rsplit("_", 1)[1])
    assert load_weights("sobelnet_lite")["step"] == step == shipped["sobelnet_lite_step"]
    if later["shipped"]:
        packaged = importlib.resources.files("kornia_sobelnet").joinpath("weights", "sobelnet_lite.pth")
        assert hashlib.sha256(packaged.read_bytes()).hexdigest() == later["shipped_sha256"]


def test_the_desnet_fine_tune_at_0_6_8s_ratio_ships_only_by_its_rule():
    """The fine-tunes of 0.6.9 (``ftD`` at 0.6.8's level ratio, ``ftE`` its control): every planned snapshot was
    measured and paired against 0.6.8's default, and what shipped.json records as shipped (nothing, or ``ftD`` step
    3000) is what its rule gives: the paired mean of MMA@1, MMA@3 and H@3 above 0 (range's lower end) and at least
    the control's at the same step; the packaged DesNet is a later rule's either way."""
    import json

    shipped = json.loads((RESULTS / "shipped.json").read_text())
    runs = shipped["desnet_lite_ft_068_runs"]
    paired = json.loads((RESULTS / "paired_lite_ft_068.json").read_text())["summary"]
    assert sorted(paired) == sorted(f"{r}_{s}" for r in runs["runs"] for s in runs["steps"])
    for name in paired:
        assert (RESULTS / f"val_lite_{name}.json").is_file()
    last = max(runs["steps"])
    cand, control = paired[f"ftD_{last}"]["all"]["mean3"], paired[f"ftE_{last}"]["all"]["mean3"]
    passes = cand["lo"] > 0 and cand["mean"] >= control["mean"]
    assert runs["shipped"] == (f"ftD_{last}" if passes else None)
    # nothing shipped in 0.6.9: the packaged DesNet is a later rule's (test_the_0_6_10_desnet_fine_tunes_...)
    assert runs["shipped"] is not None or shipped["desnet_lite_gamma_runs"]["continuation"]["shipped"] is not None


def test_the_0_6_10_desnet_fine_tunes_ship_only_by_their_rules():
    """The fine-tunes of 0.6.10 (``ftH`` / ``ftI``: the circle loss at gamma 16 / 64, ``ftJ`` / ``ftK``: its points 3 /
    5 px apart, ``ftH`` continued to step 6000; ``ftD`` of 0.6.9 the control): every planned snapshot was measured
    and paired against 0.6.8's default, and what each rule in shipped.json records as shipped is what the rule gives
    from the committed paired file: the candidate's paired mean of MMA@1, MMA@3 and H@3 above 0 (range's lower end)
    and at least the control's at step 3000, the higher mean if both qualify."""
    import hashlib
    import importlib.resources
    import json

    from kornia_sobelnet.weights import load_weights

    shipped = json.loads((RESULTS / "shipped.json").read_text())
    paired = json.loads((RESULTS / "paired_lite_ft_0610.json").read_text())["summary"]
    control = paired["ftD_3000"]["all"]["mean3"]["mean"]

    def pick(candidates: list[str]) -> str | None:
        ok = {c: paired[c]["all"]["mean3"] for c in candidates}
        ok = {c: m["mean"] for c, m in ok.items() if m["lo"] > 0 and m["mean"] >= control}
        return max(ok, key=ok.get) if ok else None

    rules = [shipped["desnet_lite_gamma_runs"], shipped["desnet_lite_close_negatives_runs"]]
    rules.append({**rules[0]["continuation"], "runs": [rules[0]["continuation"]["run"]]})
    winners = []
    for rule in rules:
        planned = [f"{r}_{s}" for r in rule["runs"] for s in rule["steps"]]
        assert set(planned) <= set(paired)
        for name in planned:
            assert (RESULTS / f"val_lite_{name}.json").is_file()
        last = max(rule["steps"])
        assert rule["shipped"] == pick([f"{r}_{last}" for r in rule["runs"]])
        winners += [rule["shipped"]] if rule["shipped"] else []
    assert len(winners) <= 1
    if shipped["desnet_lite_long_runs"]["shipped"]:  # a later rule replaced it (0.6.11: the same run, resumed)
        return
    step = load_weights("desnet_lite")["step"]
    if winners:
        assert step == int(winners[0].rsplit("_", 1)[1])
        packaged = importlib.resources.files("kornia_sobelnet").joinpath("weights", "desnet_lite.pth")
        assert hashlib.sha256(packaged.read_bytes()).hexdigest() == rules[2]["shipped_sha256"]  # that very file
    else:  # the DesNet of 0.6.6 stays: the step of its own run
        assert step == int(shipped["desnet_lite_ft_runs"]["shipped"].rsplit("_", 1)[1])


def test_the_0_6_11_longer_desnet_schedules_ship_only_by_their_rule():
    """The longer gamma-16 schedules of 0.6.11 (``ftH`` resumed to step 12000, ``ftL`` warm-started from 0.6.10's
    DesNet with a cosine-annealed learning rate): every planned snapshot was measured and paired against 0.6.10's
    default, and what shipped.json records as shipped is what the rule gives from the committed paired file: the
    candidate's paired mean of MMA@1, MMA@3 and H@3 above 0 (range's lower end), the higher mean if both qualify;
    the packaged DesNet is that very snapshot (sha256), or 0.6.10's file if none qualifies. The continuation of
    ``ftH`` past step 12000: its resumed run was lost after its curve point (step 13500, measured) and before its
    candidate, so it shipped nothing; the warm start that replaced it (``ftH2``, steps counted on from 12000) is
    decided by the same criterion against 0.6.11's default, its last snapshot the one candidate."""
    import hashlib
    import importlib.resources
    import json

    from kornia_sobelnet.weights import load_weights

    shipped = json.loads((RESULTS / "shipped.json").read_text())
    rule = shipped["desnet_lite_long_runs"]
    paired = json.loads((RESULTS / "paired_lite_long_0611.json").read_text())["summary"]
    planned = [f"{r}_{s}" for r in rule["runs"] for s in rule["steps"][r]]
    assert sorted(paired) == sorted(planned)  # every planned snapshot measured, nothing else
    for name in planned:
        assert (RESULTS / f"val_long_{name}.json").is_file()
    candidates = {f"{r}_{max(rule['steps'][r])}": paired[f"{r}_{max(rule['steps'][r])}"]["all"]["mean3"]
                  for r in rule["runs"]}
    ok = {c: m["mean"] for c, m in candidates.items() if m["lo"] > 0}
    assert rule["shipped"] == (max(ok, key=ok.get) if ok else None)
    # ftH's continuation past step 12000: the resumed run reached its curve point only, so nothing of it shipped
    cont = rule["continuation"]
    first, last = (f"{cont['run']}_{st}" for st in cont["steps"])
    assert (RESULTS / f"val_long_{first}.json").is_file() and not (RESULTS / f"val_long_{last}.json").exists()
    assert cont["shipped"] is None
    # ... and the warm start that replaced it: its own paired file against 0.6.11's default, one candidate
    repl = cont["replacement"]
    later = json.loads((RESULTS / "paired_lite_long_0611_continuation.json").read_text())["summary"]
    assert sorted(later) == sorted(f"{repl['run']}_{st}" for st in repl["steps"])
    for name in later:
        assert (RESULTS / f"val_long_{name}.json").is_file()
    cand = f"{repl['run']}_{max(repl['steps'])}"
    assert repl["shipped"] == (cand if later[cand]["all"]["mean3"]["lo"] > 0 else None)
    packaged = importlib.resources.files("kornia_sobelnet").joinpath("weights", "desnet_lite.pth")
    digest = hashlib.sha256(packaged.read_bytes()).hexdigest()
    if shipped["desnet_lite_factored_runs_0614"]["shipped"] or shipped["desnet_lite_factored_0615"]["shipped"]:
        return  # a later rule replaced the file (0.6.14, 0.6.15)
    if repl["shipped"]:  # its own run's step: counted from its warm start, the snapshot the rule shipped
        start = int(rule["shipped"].rsplit("_", 1)[1])
        assert load_weights("desnet_lite")["step"] == int(repl["shipped"].rsplit("_", 1)[1]) - start
        assert digest == repl["shipped_sha256"]
    elif rule["shipped"]:
        assert load_weights("desnet_lite")["step"] == int(rule["shipped"].rsplit("_", 1)[1])
        assert digest == rule["shipped_sha256"]
    else:
        assert digest == shipped["desnet_lite_gamma_runs"]["continuation"]["shipped_sha256"]


@pytest.mark.skipif(not SHARED_TRAIN.is_dir(), reason="../shared/data/train is not here")
def test_shipped_weights_never_trained_on_a_validation_photo():
    """The committed training-file lists of the shipped runs (the `fast` DesNet's, the default's DesNet fine-tunes
    ``ftC``, ``ftH`` and 0.6.14's ``f46``: one file, as shipped.json records, and the list it names for the SobelNet's localisation
    fine-tune: the same file) against the collection's held-out split: each is the whole training split, disjoint
    from the held-out photos."""
    import json

    from kornia_sobelnet.data.dataset import list_images
    from kornia_sobelnet.data.split import read_file_list, split_files

    shipped = json.loads((RESULTS / "shipped.json").read_text())
    sobelnet_list = shipped["sobelnet_lite_run"]["train_files"].split()[0]
    for record in (shipped["desnet_lite_gamma_runs"]["continuation"], shipped["desnet_lite_long_runs"],
                   shipped["desnet_lite_factored_runs_0614"]):  # the last: the runs of the DesNet 0.6.15 ships
        assert record["train_files"].split()[0] == "docs/results/desnet_lite_ftC_train_files.txt"
    lists = {RESULTS / "desnet_fast_train_files.txt", RESULTS / "desnet_lite_ftC_train_files.txt",
             RESULTS.parents[1] / sobelnet_list}
    train, held = split_files(list_images(SHARED_TRAIN), SHARED_TRAIN, 0.05)
    for path in sorted(lists):
        trained = set(read_file_list(path, SHARED_TRAIN))
        assert trained == set(train) and not trained & set(held), path


def test_lite_score_ratio_is_what_its_rule_picks():
    """The lite default threshold is the rule's pick from the committed re-check (docs/results.md, "The detector's
    threshold"): the highest mean of MMA@1, MMA@3 and H@3 among the ratios keeping >= 75 % of 0.001's keypoints."""
    import json

    from kornia_sobelnet.feature import CONFIG_SCORE_RATIO

    names = {"0.001": "val_sr068_0.001", "0.005": "val_scales068_0.84_0.5", "0.01": "val_sr068_0.01",
             "0.02": "val_sr068_0.02"}  # the re-check of 0.6.8 at the default's image scales (0.84, 0.5)
    runs = {r: json.loads((RESULTS / f"{name}.json").read_text())["summary"]["sobelnet"]["all"]
            for r, name in names.items()}
    for name in names.values():
        assert json.loads((RESULTS / f"{name}.json").read_text())["meta"]["image_scales"]["sobelnet"] == "0.84,0.5"
    floor = 0.75 * runs["0.001"]["kpts"]
    passing = {r: (s["mma1"] + s["mma3"] + s["h3"]) / 3 for r, s in runs.items() if s["kpts"] >= floor}
    assert float(max(passing, key=passing.get)) == CONFIG_SCORE_RATIO["lite"]
    shipped = json.loads((RESULTS / "val_homography.json").read_text())["meta"]["score_ratio"]
    assert shipped["sobelnet"] == CONFIG_SCORE_RATIO["lite"]  # the default's result files ran at it


def _budget_ratios(speed: dict, method: str = "sobelnet") -> list:
    """``method``'s p50 and p90 ratios to SIFT at 640x480 and 1280x960 in one ``bench speed`` result (None where
    absent): what the speed budget's rules compare with 0.5."""
    from kornia_sobelnet.bench.report import _lookup

    return [_lookup(speed, method, "all", f"{size}:extract:{k}")
            for size in ("640x480", "1280x960") for k in ("ratio_to_sift", "p90_ratio_to_sift")]


def _two_runs_hold(prefix: str) -> tuple[list[str], bool]:
    """The commands of the two speed runs ``<prefix>_a`` and ``<prefix>_b`` (docs/results/), and whether every p50 /
    p90 ratio to SIFT of ours in them (both sizes) is at most 0.5: the budget rules' test of one network."""
    import json

    runs = [json.loads((RESULTS / f"{prefix}_{run}.json").read_text()) for run in ("a", "b")]
    ratios = [r for speed in runs for r in _budget_ratios(speed)]
    assert None not in ratios and len(ratios) == 8, prefix
    return [speed["meta"]["command"] for speed in runs], max(ratios) <= 0.5


def _val_mean3(source: str) -> float:
    """The mean of MMA@1, MMA@3 and H@3 of ours in a committed validation result: what the shipping rules rank."""
    import json

    s = json.loads((RESULTS / f"{source}.json").read_text())["summary"]["sobelnet"]["all"]
    return (s["mma1"] + s["mma3"] + s["h3"]) / 3


def test_default_image_scales_are_what_their_rules_pick():
    """The default's image scales are the rules' pick from the committed re-checks (docs/results.md, "The default's
    image scales"). 0.6.8's: the highest mean of MMA@1, MMA@3 and H@3 among the sets whose p50 and p90 are at most
    0.5x SIFT's at 640x480 and 1280x960 in both speed runs. 0.6.11's, with its DesNet: exactly the sets that held the
    budget in 0.6.8's runs, each measured on validation at the set it names, and the highest mean among them."""
    import json

    from kornia_sobelnet.bench.report import _SCALE_SETS_068, _SCALE_SETS_0611
    from kornia_sobelnet.feature import default_image_scales

    def load(name):
        return json.loads((RESULTS / f"{name}.json").read_text())

    def mean3(source, method):
        s = load(source)["summary"][method]["all"]
        return (s["mma1"] + s["mma3"] + s["h3"]) / 3

    held, means = {}, {}
    for _, source, method, tag in _SCALE_SETS_068:
        scales = tuple(float(s) for s in tag.split("_"))
        means[scales] = mean3(source, method)
        ratios = []
        for run in ("a", "b"):
            speed = load(f"speed_scales068_{tag}_{run}")
            assert speed["meta"]["image_scales"]["sobelnet"] == tag.replace("_", ",")  # it timed the set it names
            ratios += _budget_ratios(speed)
        assert None not in ratios and len(ratios) == 8, tag
        held[scales] = max(ratios) <= 0.5
    assert len(means) == 12 and any(held.values()) and not all(held.values())  # the rule had something to choose
    passing = {s: m for s, m in means.items() if held[s]}
    assert max(passing, key=passing.get) == default_image_scales()

    rechecked = {}
    for _, source, method, tag in _SCALE_SETS_0611:
        assert load(source)["meta"]["image_scales"][method] == tag.replace("_", ",")
        rechecked[tuple(float(s) for s in tag.split("_"))] = mean3(source, method)
    assert sorted(rechecked) == sorted(s for s, ok in held.items() if ok)  # the candidates the rule named
    chosen = json.loads((RESULTS / "shipped.json").read_text())["image_scales_0611"]["chosen"]
    assert max(rechecked, key=rechecked.get) == default_image_scales() == tuple(float(s) for s in chosen.split(","))


def test_the_0_6_14_factored_desnets_ship_only_by_their_rule():
    """The two DesNets with more factored layers of 0.6.14 (``f46``: layers 4 and 6, ``f4``: layer 4): every
    evaluated snapshot measured on validation and paired against 0.6.12's default; each network timed in two speed
    runs with SIFT (the snapshot's folder in the command); and what shipped.json records as shipped is what the rule
    gives from the committed files: among the default and the snapshots whose p50 and p90 are at most 0.5x SIFT's at
    both sizes in both runs (a snapshot also within 1.0 point of the default's paired mean of MMA@1, MMA@3 and H@3),
    the highest validation mean of the three; the packaged DesNet is that snapshot (sha256), else 0.6.11's file."""
    import hashlib
    import importlib.resources
    import json

    def load(name):
        return json.loads((RESULTS / f"{name}.json").read_text())

    rule = json.loads((RESULTS / "shipped.json").read_text())["desnet_lite_factored_runs_0614"]
    steps = rule.get("evaluated") or rule["steps"]
    paired = load("paired_desnet_factored_0614")["summary"]
    planned = [f"{r}_{s}" for r in rule["runs"] for s in steps[r]]
    assert sorted(paired) == sorted(planned)  # every evaluated snapshot paired, nothing else
    commands, ok = _two_runs_hold("speed_factored0614_default")
    assert all("--weights" not in c for c in commands)
    means = {None: _val_mean3("val_homography_0612")} if ok else {}  # 0.6.12's default, frozen when 0.6.15 shipped
    for run in rule["runs"]:
        commands, ok = _two_runs_hold(f"speed_factored0614_{run}")
        assert all(f"--weights runs/w_{run}_{max(steps[run])}" in c for c in commands)  # the run's last snapshot
        for st in steps[run]:
            name = f"{run}_{st}"
            if ok and paired[name]["all"]["mean3"]["mean"] >= -1.0:
                means[name] = _val_mean3(f"val_desnet_{name}")
    assert rule["shipped"] == (max(means, key=means.get) if means else None)
    if json.loads((RESULTS / "shipped.json").read_text())["desnet_lite_factored_0615"]["shipped"]:
        return  # a later rule replaced the file (0.6.15)
    packaged = importlib.resources.files("kornia_sobelnet").joinpath("weights", "desnet_lite.pth")
    digest = hashlib.sha256(packaged.read_bytes()).hexdigest()
    assert digest == (rule["shipped_sha256"] if rule["shipped"] else rule["start_desnet"].split("sha256 ")[1][:64])


def test_the_0_6_15_desnet_ships_by_its_rule():
    """0.6.15's rule re-timed the default and the two last 0.6.14 snapshots with the pipeline that makes fewer
    passes: each in two speed runs with SIFT (the snapshot's committed file in its folder's command); what
    shipped.json records as shipped is what the rule gives from the committed files (among those whose p50 and p90
    are at most 0.5x SIFT's at both sizes in both runs, the highest validation mean of MMA@1, MMA@3 and H@3 of
    their 0.6.14 results, a snapshot within 1.0 point of the default's paired mean); the packaged DesNet is that
    snapshot's committed file, its step recorded, and the `lite` architecture its layers."""
    import hashlib
    import importlib.resources
    import json

    from kornia_sobelnet.desnet import desnet_configs
    from kornia_sobelnet.weights import load_weights

    def load(name):
        return json.loads((RESULTS / f"{name}.json").read_text())

    rule = load("shipped")["desnet_lite_factored_0615"]
    paired = load("paired_desnet_factored_0614")["summary"]
    sources = {"default": "val_homography_0612", "f4_6000": "val_desnet_f4_6000", "f46_6750": "val_desnet_f46_6750"}
    assert rule["candidates"] == list(sources)
    means = {}
    for tag, source in sources.items():
        commands, ok = _two_runs_hold(f"speed_0615_{tag}")
        for command in commands:
            assert ("--weights" in command) == (tag != "default"), tag
            assert tag == "default" or f"--weights runs/w_{tag} " in command + " "
        if ok and (tag == "default" or paired[tag]["all"]["mean3"]["mean"] >= -1.0):
            means[tag] = _val_mean3(source)
    assert rule["shipped"] == (max(means, key=means.get) if means else None)
    packaged = importlib.resources.files("kornia_sobelnet").joinpath("weights", "desnet_lite.pth")
    digest = hashlib.sha256(packaged.read_bytes()).hexdigest()
    if rule["shipped"] is None:
        return
    snapshot = RESULTS / f"desnet_lite_{rule['shipped']}.pth"
    assert digest == hashlib.sha256(snapshot.read_bytes()).hexdigest() == rule["shipped_sha256"]
    assert load_weights("desnet_lite")["step"] == int(rule["shipped"].rsplit("_", 1)[1])
    assert tuple(load_weights("desnet_lite")["config"]["layers"]) == desnet_configs["lite"]["layers"]


def test_the_resumed_f46_ships_only_by_its_rule():
    """0.6.14's f46 run resumed to its planned step 8000 (0.6.15): that snapshot alone measured and paired against
    0.6.15's default; shipped.json records it as shipped exactly when the paired mean of MMA@1, MMA@3 and H@3 has
    its range above 0, and the packaged DesNet is then that snapshot's committed file, else 0.6.15's."""
    import hashlib
    import importlib.resources
    import json

    shipped = json.loads((RESULTS / "shipped.json").read_text())
    rule = shipped["desnet_lite_f46_resumed_0615"]
    paired = json.loads((RESULTS / "paired_desnet_f46_resumed_0615.json").read_text())["summary"]
    planned = [f"{rule['run']}_{st}" for st in rule["steps"]]
    assert sorted(paired) == planned and all((RESULTS / f"val_desnet_{n}.json").is_file() for n in planned)
    name = planned[-1]
    assert rule["shipped"] == (name if paired[name]["all"]["mean3"]["lo"] > 0 else None)
    packaged = importlib.resources.files("kornia_sobelnet").joinpath("weights", "desnet_lite.pth")
    digest = hashlib.sha256(packaged.read_bytes()).hexdigest()
    snapshot = RESULTS / f"desnet_lite_{name}.pth"
    if rule["shipped"]:
        assert digest == hashlib.sha256(snapshot.read_bytes()).hexdigest()
    else:
        assert digest == shipped["desnet_lite_factored_0615"]["shipped_sha256"]
        assert snapshot.is_file()  # committed for a longer schedule's warm start
