"""README.md and docs/results.md tables are generated from docs/results/*.json (kornia-sobelnet bench report)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from kornia_sobelnet.bench.report import REPORT_FILES, TABLES, import_result, update_files
from kornia_sobelnet.cli import main

REPO = Path(__file__).resolve().parents[1]


def test_readme_and_results_match_their_json():
    """Fails when a number in a generated table of README.md / docs/results.md differs from the committed JSON."""
    assert update_files(REPO, check=True) == []
    for rel in REPORT_FILES:
        assert "<!-- report:" in (REPO / rel).read_text(), rel
    assert "<!-- report:readme -->" in (REPO / "README.md").read_text()


def _copy_project(tmp_path: Path) -> Path:
    root = tmp_path / "proj"
    for rel in REPORT_FILES:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(REPO / rel, root / rel)
    shutil.copytree(REPO / "docs" / "results", root / "docs" / "results")
    return root


def test_a_changed_number_is_caught_and_regenerated(tmp_path, capsys):
    root = _copy_project(tmp_path)
    src = root / "docs" / "results" / "val_homography.json"
    data = json.loads(src.read_text())
    data["summary"]["sobelnet"]["all"]["mma3"] += 10.0
    src.write_text(json.dumps(data))
    assert main(["bench", "report", "--root", str(root), "--check"]) == 1
    assert "README.md:readme" in capsys.readouterr().out
    before = (root / "README.md").read_text()
    assert main(["bench", "report", "--root", str(root)]) == 0
    after = (root / "README.md").read_text()
    assert after != before and main(["bench", "report", "--root", str(root), "--check"]) == 0
    # the text outside the generated blocks is untouched, but for its generated inline values
    head, tail = "<!-- report:readme -->", "<!-- /report:readme -->"
    assert after.split(head)[0] == before.split(head)[0]
    assert _without_inline_values(after.split(tail)[1]) == _without_inline_values(before.split(tail)[1])
    assert after.split(tail)[1] != before.split(tail)[1]  # "Where we stand" quotes the changed number


def _without_inline_values(text: str) -> str:
    return re.sub(r"(<!-- n:.+? -->).*?(<!-- /n -->)", r"\1\2", text)


def test_inline_values_in_running_text_are_generated_and_checked(tmp_path, capsys):
    """A number in a sentence (``<!-- n:SPEC -->``) is rewritten from its JSON like a table, and --check names it."""
    root = _copy_project(tmp_path)
    src = root / "docs" / "results" / "val_homography.json"
    data = json.loads(src.read_text())
    ours = data["summary"]["sobelnet"]["all"]["mma1"]
    peers = json.loads((root / "docs" / "results" / "val_homography_peers.json").read_text())
    theirs = peers["summary"]["sift"]["all"]["mma1"]
    readme = root / "README.md"
    spec = "val_homography:sobelnet:all:mma1 / val_homography_peers:sift:all:mma1"
    readme.write_text(readme.read_text() + f"\nMMA@1 <!-- n:val_homography:sobelnet:all:mma1 -->0.0<!-- /n --> is"
                      f" <!-- n:{spec} -->9.99<!-- /n -->x RootSIFT's, <!-- n:val_homography_peers:sift:all:mma1 - "
                      f"val_homography:sobelnet:all:mma1|+.2f -->0<!-- /n --> behind.\n")
    assert main(["bench", "report", "--root", str(root), "--check"]) == 1
    out = capsys.readouterr().out
    assert f"README.md:n:{spec}" in out and "README.md:n:val_homography:sobelnet:all:mma1" in out
    assert main(["bench", "report", "--root", str(root)]) == 0
    tail = readme.read_text().rsplit("\nMMA@1 ", 1)[1]
    assert tail == (f"<!-- n:val_homography:sobelnet:all:mma1 -->{ours:.1f}<!-- /n --> is <!-- n:{spec} -->"
                    f"{ours / theirs:.2f}<!-- /n -->x RootSIFT's, <!-- n:val_homography_peers:sift:all:mma1 - "
                    f"val_homography:sobelnet:all:mma1|+.2f -->{theirs - ours:+.2f}<!-- /n --> behind.\n")
    assert main(["bench", "report", "--root", str(root), "--check"]) == 0
    data["summary"]["sobelnet"]["all"]["mma1"] = ours + 1.0  # the JSON changes: the sentence is out of date
    src.write_text(json.dumps(data))
    assert main(["bench", "report", "--root", str(root), "--check"]) == 1


@pytest.mark.parametrize("spec, match", [
    ("val_homography:sobelnet:all:nope", "has no number at sobelnet, all, nope"),
    ("val_homography:[sobelnet,sobelnet-ms]:all:mma1", "needs min, max, mean or range"),
    ("no_such_file:sobelnet:all:mma1", "no_such_file.json is missing"),
    ("val_homography:sobelnet:mma1", "expected SOURCE:METHOD:SPLIT:KEY"),
    ("val_homography:sobelnet:all:mma1|q", "bad format"),
    ("speed:sobelnet:-:median_ms", "has no number at sobelnet, -, median_ms"),
])
def test_a_bad_inline_value_names_its_line(tmp_path, spec, match):
    root = _copy_project(tmp_path)
    readme = root / "README.md"
    lines = readme.read_text().count("\n")
    readme.write_text(readme.read_text() + f"a <!-- n:{spec} -->1<!-- /n -->\n")
    with pytest.raises(ValueError, match=match) as err:
        update_files(root, check=True)
    assert f"README.md:{lines + 1}:" in str(err.value)


def test_import_keeps_meta_and_summary_without_pairs(tmp_path):
    bench = tmp_path / "homography.json"
    bench.write_text(json.dumps({"meta": {"command": "kornia-sobelnet bench homography X"},
                                 "summary": {"sift": {"all": {"mma3": 50.0, "mma_curve": [1, 2]}}},
                                 "pairs": [{"method": "sift"}] * 3, "skipped": {}}))
    out = import_result(bench, "x", tmp_path)
    data = json.loads(out.read_text())
    assert out == tmp_path / "docs" / "results" / "x.json"
    assert "pairs" not in data and data["summary"]["sift"]["all"] == {"mma3": 50.0}
    assert data["meta"]["command"].startswith("kornia-sobelnet bench homography")


def test_every_table_names_existing_sources_and_commands():
    from kornia_sobelnet.bench.report import _Ctx, render

    ctx = _Ctx(REPO)
    for name, table in TABLES.items():
        text = render(table, ctx)
        assert "kornia-sobelnet " in text and "(command not recorded)" not in text, name
        rows = [ln for ln in text.splitlines() if ln.startswith("| ") and not ln.startswith("| method")]
        expected = table.rows(REPO) if callable(table.rows) else table.rows
        assert len(rows) == len(expected), name
        for row in rows:  # every row holds numbers read from its JSON
            assert any(c.strip()[:1].isdigit() for c in row.split("|")[2:]), (name, row)


def test_unknown_block_is_an_error(tmp_path):
    root = _copy_project(tmp_path)
    readme = root / "README.md"
    readme.write_text(readme.read_text() + "\n<!-- report:nope -->\n<!-- /report:nope -->\n")
    with pytest.raises(ValueError, match="unknown report block 'nope'"):
        update_files(root, check=True)


def test_each_source_line_names_the_score_ratio_its_run_used():
    """A result file of ours records each method's detector threshold (bench's run_meta: the config's default, or
    --score-ratio); files of 0.6.3-0.6.6 record one number; files before that ran at 0.001 unless their command set
    --score-ratio; a file with no method of ours names none."""
    from types import SimpleNamespace

    from kornia_sobelnet import __version__
    from kornia_sobelnet.bench.cli import run_meta
    from kornia_sobelnet.bench.report import _score_ratio, _score_ratio_text
    from kornia_sobelnet.feature import default_score_ratio

    meta = run_meta(SimpleNamespace(command="kornia-sobelnet bench homography X", score_ratio=None),
                    ["sobelnet", "sobelnet-paper", "sobelnet-rot", "sift"])
    assert meta["score_ratio"] == {"sobelnet": default_score_ratio("lite"), "sobelnet-paper": default_score_ratio(
        "paper"), "sobelnet-rot": default_score_ratio("lite")} and meta["version"] == __version__
    assert run_meta(SimpleNamespace(score_ratio=0.05), ["sobelnet", "sobelnet-fast"])["score_ratio"] == {
        "sobelnet": 0.05, "sobelnet-fast": 0.05}
    ours = {"summary": {"sobelnet": {}, "sobelnet-paper": {}}}
    assert _score_ratio({**ours, "meta": meta}) == meta["score_ratio"]
    assert _score_ratio_text({"sobelnet": 0.005, "sobelnet-paper": 0.01}) == "0.005 (sobelnet-paper 0.01)"
    assert _score_ratio_text({"sobelnet-paper": 0.01}) == "0.01" and _score_ratio_text(0.01) == "0.01"
    assert _score_ratio({**ours, "meta": {"score_ratio": 0.01}}) == 0.01  # a file of 0.6.3-0.6.6
    assert _score_ratio({**ours, "meta": {"command": "kornia-sobelnet bench homography X --score-ratio 0.02"}}) == 0.02
    assert _score_ratio({**ours, "meta": {"command": "kornia-sobelnet bench homography X"}}) == 0.001
    assert _score_ratio({"rows": [{"method": "sobelnet"}], "meta": {"command": "bench speed"}}) == 0.001
    assert _score_ratio({"summary": {"sift": {}}, "meta": {"command": "kornia-sobelnet bench homography X"}}) is None


def test_each_source_line_names_the_defaults_image_scales():
    """A source line says at which image_scales its file's ``sobelnet`` (the default of its version) ran: the meta's
    record, else the command's --image-scales, else one scale (files before 0.6.4); none without that method."""
    from kornia_sobelnet.bench.report import _default_scales

    ours = {"summary": {"sobelnet": {}}}
    assert _default_scales({**ours, "meta": {"image_scales": {"sobelnet": "0.75,0.5"}}}) == "0.75,0.5"
    assert _default_scales({**ours, "meta": {"command": "bench homography X --image-scales 0.8,0.6"}}) == "0.8,0.6"
    assert _default_scales({**ours, "meta": {"command": "bench homography X"}}) == "1"
    assert _default_scales({"rows": [{"method": "sobelnet"}], "meta": {}}) == "1"
    assert _default_scales({"summary": {"sobelnet-paper": {}, "sift": {}}, "meta": {}}) is None


def test_each_source_line_names_the_cpu_kernels_when_recorded():
    """Speed ratios to peers move with the CPU's vector instructions (AVX2 against AVX-512 kernels), so a result
    file records the set torch dispatches to and its source line names it; files before 0.6.13 record none and
    their lines stay as they were."""
    from types import SimpleNamespace

    import torch

    from kornia_sobelnet.bench.cli import run_meta
    from kornia_sobelnet.bench.report import _source_lines

    meta = run_meta(SimpleNamespace(command="kornia-sobelnet bench speed X", score_ratio=None), ["sift"])
    assert meta["cpu_capability"] == torch.backends.cpu.get_cpu_capability() != ""
    line = _source_lines({"meta": meta, "rows": [{"method": "sift"}]}, "speed_x")
    assert line.endswith(f"thread(s), native bf16: {'yes' if meta['cpu_native_bf16'] else 'no'}, CPU kernels "
                         f"{meta['cpu_capability']} -> docs/results/speed_x.json\n")
    old = {k: v for k, v in meta.items() if k != "cpu_capability"}
    assert "CPU kernels" not in _source_lines({"meta": old, "rows": [{"method": "sift"}]}, "speed_x")


def _homography_json(path: Path, rows: list[tuple[str, float, float, float]], method: str = "sobelnet") -> Path:
    """A bench homography --out JSON with per-pair rows (sequence, mma@1, mma@3, corner error)."""
    pairs = [{"method": method, "sequence": seq, "pair": "1-2", "mma": [m1, 0.0, m3] + [1.0] * 7, "h_error": err}
             for seq, m1, m3, err in rows]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"meta": {}, "summary": {}, "pairs": pairs, "skipped": {}}))
    return path


def test_paired_differences_and_their_intervals(tmp_path):
    from kornia_sobelnet.bench.paired import paired_differences, read_pairs

    base_rows = [(f"s{i}", 0.5, 0.7, 2.0 if i % 2 else 4.0) for i in range(8)]
    base = read_pairs(_homography_json(tmp_path / "base.json", base_rows), "sobelnet")
    same = paired_differences(base, base)
    assert all(v == {"mean": 0.0, "lo": 0.0, "hi": 0.0} for v in same.values())
    # every pair 10 points better at 1 px, H@3 gained on one of the four pairs that missed it: the MMA@1 difference
    # is exact (no spread), H@3's interval holds its mean and spans the resampling of one winning pair in eight
    better = [(s, m1 + 0.1, m3, 2.5 if s == "s0" else e) for s, m1, m3, e in base_rows]
    diff = paired_differences(base, read_pairs(_homography_json(tmp_path / "b.json", better), "sobelnet"))
    assert diff["mma1"]["mean"] == pytest.approx(10.0) and diff["mma1"]["lo"] == pytest.approx(10.0)
    assert diff["mma3"] == {"mean": 0.0, "lo": 0.0, "hi": 0.0}
    assert diff["h3"]["mean"] == pytest.approx(12.5) and diff["h3"]["lo"] == 0.0 < diff["h3"]["hi"]
    assert diff["mean3"]["mean"] == pytest.approx((10.0 + 12.5) / 3)
    # pairs must be the same ones, and the rows must be there
    with pytest.raises(ValueError, match="same pairs: 1 only in the base"):
        paired_differences(base, read_pairs(_homography_json(tmp_path / "c.json", base_rows[1:]), "sobelnet"))
    with pytest.raises(ValueError, match="no rows of method 'sift'"):
        read_pairs(tmp_path / "base.json", "sift")
    (tmp_path / "summary.json").write_text(json.dumps({"meta": {}, "summary": {}}))
    with pytest.raises(ValueError, match="no per-pair rows"):
        read_pairs(tmp_path / "summary.json", "sobelnet")


def test_bench_paired_writes_a_table_the_report_reads(tmp_path, capsys):
    from kornia_sobelnet.bench.report import Col, Row, Table, _Ctx, render

    rows = [(f"s{i}", 0.5, 0.7, 2.0) for i in range(6)]
    base = _homography_json(tmp_path / "start" / "homography.json", rows)
    other = _homography_json(tmp_path / "snap_100" / "homography.json", [(s, a + 0.02, b, e) for s, a, b, e in rows])
    out = tmp_path / "docs" / "results" / "paired.json"
    assert main(["bench", "paired", str(base), str(other), f"named={other}", "--out", str(out)]) in (None, 0)
    printed = capsys.readouterr().out
    assert "| snap_100 | +2.00 [+2.00, +2.00] |" in printed and "| named |" in printed
    data = json.loads(out.read_text())
    assert list(data["summary"]) == ["snap_100", "named"] and data["summary"]["named"]["all"]["pairs"] == 6
    assert data["meta"]["command"].startswith("kornia-sobelnet bench paired")
    table = Table((Row("a snapshot", "paired", "snap_100"),), (Col("MMA@1 diff", "mma1"), Col("pairs", "pairs")),
                  precision_col=False)
    assert "| a snapshot | +2.00 [+2.00, +2.00] | 6 |" in render(table, _Ctx(tmp_path))


def test_paired_multiview_differences_recompute_the_auc_per_resample(tmp_path):
    from kornia_sobelnet.bench.multiview import pose_auc
    from kornia_sobelnet.bench.paired import paired_differences, read_pairs

    def write(name, errors, nsgds):
        rows = [{"method": "sobelnet", "scene": "s", "pair": f"{i}-{i + 1}", "pose_error": e, "nsgd": g}
                for i, (e, g) in enumerate(zip(errors, nsgds))]
        path = tmp_path / name / "multiview.json"
        path.parent.mkdir()
        path.write_text(json.dumps({"meta": {}, "summary": {}, "pairs": rows, "skipped": {}}))
        return read_pairs(path, "sobelnet")

    base = write("base", [10.0, 10.0, 2.0, 4.0], [0.1, 0.01, 0.01, 0.01])
    assert all(v == {"mean": 0.0, "lo": 0.0, "hi": 0.0} for v in paired_differences(base, base).values())
    better = write("better", [0.0, 0.0, 2.0, 4.0], [0.01] * 4)
    diff = paired_differences(base, better)
    assert set(diff) == {"auc5", "auc10", "auc20", "f_recall"}
    # the AUC of the set, not a mean of per-pair numbers: the whole set's difference, and an interval around it
    whole = 100 * (pose_auc([0.0, 0.0, 2.0, 4.0], (5.0,))[0] - pose_auc([10.0, 10.0, 2.0, 4.0], (5.0,))[0])
    assert diff["auc5"]["mean"] == pytest.approx(whole) and diff["auc5"]["lo"] <= whole <= diff["auc5"]["hi"]
    assert diff["f_recall"]["mean"] == pytest.approx(25.0)
