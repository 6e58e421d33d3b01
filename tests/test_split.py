"""The collection's held-out split (kornia_sobelnet.data.split): no seed, whole video sequences, stable."""

from __future__ import annotations

from pathlib import Path, PurePosixPath

import pytest

from kornia_sobelnet.data.split import (
    check_disjoint,
    group_key,
    held_out_score,
    read_file_list,
    split_files,
    write_file_list,
)
from kornia_sobelnet.errors import DataError

SHARED_TRAIN = Path(__file__).resolve().parents[2] / "shared" / "data" / "train"


def _collection(root: Path) -> list[Path]:
    """Photos, CamVid-style frames of four sequences over three split prefixes, a TUM folder, a marked folder."""
    names = [f"photos/img_{i:03d}.jpg" for i in range(120)]
    names += [f"camvid/{split}_{seq}_{i:05d}.jpg" for seq in ("0001TP", "0006R0", "0016E5", "Seq05VD")
              for split in ("train", "val", "test") for i in range(0, 40, 7)]
    names += [f"tum_fr3/{1341847980 + i}.{i:06d}.jpg" for i in range(10)]
    names += [f"drone/flight{k}/frame_{i:04d}.png" for k in range(6) for i in range(5)]
    for n in names:
        (root / n).parent.mkdir(parents=True, exist_ok=True)
        (root / n).write_bytes(b"")
    for k in range(6):
        (root / f"drone/flight{k}/.sequence").write_text("")
    return sorted(root / n for n in names)


def test_group_keys():
    assert group_key(PurePosixPath("camvid/train_0016E5_05550.jpg")) == \
        group_key(PurePosixPath("camvid/val_0016E5_08139.jpg")) == "seq:camvid/0016E5"
    assert group_key(PurePosixPath("camvid/test_Seq05VD_f00960.jpg")) == "seq:camvid/Seq05VD"
    assert group_key(PurePosixPath("tum_fr3/1341847994.866828.jpg")) == "seq:tum_fr3"
    assert group_key(PurePosixPath("a/b/c.jpg"), {PurePosixPath("a/b")}) == "seq:a/b"
    assert group_key(PurePosixPath("coco/000001.jpg")) == "file:coco/000001.jpg"
    assert 0.0 <= held_out_score("file:x.jpg") < 1.0 and held_out_score("a") == held_out_score("a")


@pytest.mark.parametrize("fraction", [0.05, 0.2, 0.5])
def test_no_sequence_straddles_the_split(tmp_path, fraction):
    files = _collection(tmp_path)
    train, held = split_files(files, tmp_path, fraction)
    assert sorted(train + held) == files and not set(train) & set(held) and held
    rel = lambda f: PurePosixPath(f.relative_to(tmp_path).as_posix())  # noqa: E731
    marked = {PurePosixPath(f"drone/flight{k}") for k in range(6)}
    train_groups = {group_key(rel(f), marked) for f in train}
    held_groups = {group_key(rel(f), marked) for f in held}
    assert not train_groups & held_groups
    assert any(g.startswith("seq:") for g in train_groups | held_groups)


def test_split_grows_with_the_fraction_and_ignores_order(tmp_path):
    files = _collection(tmp_path)
    held3 = set(split_files(files, tmp_path, 0.03)[1])
    held20 = set(split_files(files, tmp_path, 0.2)[1])
    assert held3 <= held20 and len(held20) > len(held3)
    assert set(split_files(list(reversed(files)), tmp_path, 0.2)[1]) == held20


def test_split_does_not_change_with_seed(tmp_path):
    """The data module's seed draws pairs and the training stream; the held-out files stay the same."""
    pytest.importorskip("pytorch_lightning")
    from kornia_sobelnet.data.dataset import sample_images_root
    from kornia_sobelnet.data.datamodule import PairDataModule

    splits = []
    for seed in (0, 7, 123):
        dm = PairDataModule(root=str(sample_images_root()), val_fraction=0.2, seed=seed, crop=(64, 64),
                            output_dir=str(tmp_path / f"run{seed}"))
        dm.setup("fit")
        splits.append((dm.train_files, dm.val_files, (tmp_path / f"run{seed}" / "train_files.txt").read_text()))
    assert splits[0] == splits[1] == splits[2]
    assert splits[0][1] and not set(splits[0][0]) & set(splits[0][1])


def test_file_lists_round_trip_and_refusal(tmp_path):
    files = _collection(tmp_path)
    train, held = split_files(files, tmp_path, 0.2)
    lst = write_file_list(tmp_path / "held_out.txt", held, tmp_path, header="held out\nsecond line")
    assert sorted(read_file_list(lst, tmp_path)) == sorted(held)
    check_disjoint(train, read_file_list(lst, tmp_path), lst)  # disjoint: no error
    with pytest.raises(DataError, match=rf"held-out photo .*{held[0].name} \(and 1 more\), listed in .*held_out.txt"):
        check_disjoint(train + held[:2], read_file_list(lst, tmp_path), lst)
    with pytest.raises(DataError, match="held-out list not found"):
        read_file_list(tmp_path / "missing.txt", tmp_path)
    with pytest.raises(DataError, match="val_fraction"):
        split_files(files, tmp_path, 0.0)


def test_a_held_out_list_in_the_photo_root_is_applied(tmp_path):
    pytest.importorskip("pytorch_lightning")
    import shutil

    from kornia_sobelnet.data.dataset import list_images, sample_images_root
    from kornia_sobelnet.data.datamodule import PairDataModule

    photos = tmp_path / "photos"
    shutil.copytree(sample_images_root(), photos)
    train, _ = split_files(list_images(photos), photos, 0.2)
    (photos / "held_out.txt").write_text(train[-1].relative_to(photos).as_posix() + "\n")
    with pytest.raises(DataError, match=train[-1].name):
        PairDataModule(root=str(photos), val_fraction=0.2, crop=(64, 64)).setup("fit")


@pytest.mark.skipif(not SHARED_TRAIN.is_dir(), reason="../shared/data/train is not here")
def test_shared_collection_keeps_video_sequences_whole():
    from kornia_sobelnet.data.dataset import list_images

    files = list_images(SHARED_TRAIN)
    train, held = split_files(files, SHARED_TRAIN, 0.05)
    assert len(train) + len(held) == len(files) and 0.02 * len(files) < len(held) < 0.1 * len(files)
    for seq in ("0001TP", "0006R0", "0016E5", "Seq05VD"):
        sides = {f in set(held) for f in files if f"_{seq}_" in f.name}
        assert len(sides) == 1, seq
    assert len({f in set(held) for f in files if f.parent.name == "tum_fr3"}) == 1
