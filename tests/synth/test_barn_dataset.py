"""Barn data set generation: counts and split, seeds, same bytes for the same seed and any number of workers,
clouds, and nothing half-written when interrupted."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec, encode_cgm, load_cgm
from freespace.grid.storage import npz_bytes
from freespace.io import read_ply
from freespace.synth import barn_dataset
from freespace.synth.barn_dataset import frame_seed, generate_barn_dataset, split_counts

FILES = ("card.json", "train.cgm.npz", "test.cgm.npz", "train.vox.npz", "test.vox.npz")


def contents(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 frames per class, one of each in test."""
    return generate_barn_dataset(
        tmp_path_factory.mktemp("barn") / "set", 3, 5, test_fraction=0.34, save_clouds=True, progress=False
    )


def test_split_counts() -> None:
    assert split_counts(2000, 0.1) == {"train": 1800, "test": 200}  # the paper's split
    assert split_counts(4, 0.1) == {"train": 3, "test": 1}  # at least one test frame
    assert split_counts(1, 0.1) == {"train": 1, "test": 0}
    assert split_counts(10, 0.0) == {"train": 10, "test": 0}
    assert split_counts(10, 0.99) == {"train": 1, "test": 9}


def test_frame_seeds_of_train_and_test_never_coincide() -> None:
    train = {frame_seed(7, "train", label, i) for label in (0, 1) for i in range(1800)}
    test = {frame_seed(7, "test", label, i) for label in (0, 1) for i in range(200)}
    assert len(train) == 3600 and len(test) == 400 and not train & test
    assert all(0 <= s < 2**53 for s in train | test)
    assert frame_seed(7, "train", 0, 0) != frame_seed(8, "train", 0, 0)


def test_files_card_and_counts(small: Path) -> None:
    assert {p.name for p in small.iterdir()} == {*FILES, "clouds"}
    card = json.loads((small / "card.json").read_text())
    assert card["format"] == "freespace-barn" and card["version"] == 1
    assert card["seed"] == 5 and card["per_class"] == 3 and card["test_fraction"] == 0.34
    assert card["counts"] == {"train": {"collision": 2, "no_collision": 2}, "test": {"collision": 1, "no_collision": 1}}
    assert card["classes"] == ["no_collision", "collision"] and card["voxel_size"] == 32
    assert card["spec"]["x_min"] == -0.75 and card["camera"]["resolution"] == "848x480"
    assert card["scene_config"]["threshold_m"] == 0.05 and "label_rule" in card and card["created_with"]
    assert set(card["files"]) == set(FILES[1:])
    for name, entry in card["files"].items():
        assert (small / name).stat().st_size == entry["bytes"]
    train = load_cgm(small / "train.cgm.npz")
    assert train.cgm.shape == (4, 2, 100, 150) and sorted(train.meta["labels"]) == [0, 0, 1, 1]
    frames = train.meta["frames"]
    assert [f["label"] for f in frames] == train.meta["labels"] and [f["index"] for f in frames] == [0, 1, 2, 3]
    assert {f["split"] for f in frames} == {"train"}
    with np.load(small / "train.vox.npz") as z:
        assert z["voxels"].shape == (4, 32, 32, 32) and z["voxels"].dtype == np.uint8
        assert z["labels"].tolist() == train.meta["labels"] and z["voxels"].max() == 1


def test_clouds_are_the_frames_points(small: Path) -> None:
    frames = load_cgm(small / "test.cgm.npz").meta["frames"]
    for f in frames:
        cloud = read_ply(small / f["cloud"])
        assert cloud.points.dtype == np.float32 and len(cloud.points) > 100_000
        assert np.all(cloud.points[:, 2] > 0)
    assert sorted(p.name for p in (small / "clouds").iterdir()) == sorted(
        [f"train_{i}.ply" for i in range(4)] + [f"test_{i}.ply" for i in range(2)]
    )


def test_same_seed_same_bytes_other_seed_other_bytes(small: Path, tmp_path: Path) -> None:
    again = generate_barn_dataset(tmp_path / "again", 3, 5, test_fraction=0.34, save_clouds=True, progress=False)
    assert contents(again) == contents(small)
    other = generate_barn_dataset(tmp_path / "other", 3, 6, test_fraction=0.34, progress=False)
    assert (other / "train.cgm.npz").read_bytes() != (small / "train.cgm.npz").read_bytes()


def test_two_workers_give_the_same_bytes(tmp_path: Path) -> None:
    one = generate_barn_dataset(tmp_path / "one", 2, 9, progress=False)
    two = generate_barn_dataset(tmp_path / "two", 2, 9, workers=2, progress=False)
    assert contents(one) == contents(two)


def test_an_interrupted_overwrite_leaves_the_earlier_set_whole(
    small: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "set"
    out.mkdir()
    (out / "card.json").write_bytes((small / "card.json").read_bytes())  # an earlier, finished set
    before = contents(out)
    calls = []

    def flaky(settings: object, job: tuple) -> object:
        calls.append(job)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(settings, job)

    real = barn_dataset._make_frame
    monkeypatch.setattr(barn_dataset, "_make_frame", flaky)
    with pytest.raises(KeyboardInterrupt):
        generate_barn_dataset(out, 3, 5, progress=False, overwrite=True)
    assert contents(out) == before  # the new set was written beside it, and is gone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]  # no temporary folder left


def test_a_set_is_not_written_over_another_without_overwrite(small: Path, tmp_path: Path) -> None:
    out = tmp_path / "set"
    generate_barn_dataset(out, 2, 1, save_clouds=True, progress=False)
    with pytest.raises(FreespaceInputError, match="--overwrite") as info:
        generate_barn_dataset(out, 2, 2, progress=False)
    assert info.value.path == str(out)
    generate_barn_dataset(out, 2, 2, progress=False, overwrite=True)  # replaced whole: no clouds of seed 1
    assert (
        sorted(p.name for p in out.iterdir()) == sorted(FILES)
        and json.loads((out / "card.json").read_text())["seed"] == 2
    )
    (tmp_path / "empty").mkdir()
    generate_barn_dataset(tmp_path / "empty", 1, 1, progress=False)  # an empty folder is fine


def test_npz_bytes_are_stable_and_loadable() -> None:
    arrays = {"a": np.arange(6, dtype=np.uint8).reshape(2, 3), "b": np.array([1.5])}
    data = npz_bytes(arrays)
    assert data == npz_bytes({k: v.copy() for k, v in arrays.items()})
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        assert z.files == ["a", "b"] and z["a"].tolist() == [[0, 1, 2], [3, 4, 5]]


def test_cgm_files_do_not_depend_on_the_clock(monkeypatch) -> None:
    spec = GridSpec()
    cgm = np.random.default_rng(0).random((3, *spec.shape)).astype(np.float32)
    meta = {"labels": [0, 1, 0], "frames": [{"seed": 1}, {"seed": 2}, {"seed": 3}]}
    first = encode_cgm(cgm, spec, meta=meta)
    monkeypatch.setattr("time.time", lambda: 2_000_000_000.0)  # another day
    assert encode_cgm(cgm.copy(), spec, meta=meta) == first


@pytest.mark.parametrize(
    "kwargs",
    [
        {"per_class": 0},
        {"per_class": 2.5},
        {"seed": -1},
        {"test_fraction": 1.0},
        {"test_fraction": -0.1},
        {"voxel_size": 0},
        {"workers": 0},
        {"spec": None},
        {"config": None},
    ],
)
def test_bad_arguments_are_refused(tmp_path: Path, kwargs: dict) -> None:
    args = {"per_class": 2, "seed": 0, **kwargs}
    with pytest.raises(FreespaceInputError):
        generate_barn_dataset(tmp_path / "x", args.pop("per_class"), args.pop("seed"), progress=False, **args)
    assert not (tmp_path / "x" / "card.json").exists()


def test_output_must_be_a_folder(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    with pytest.raises(FreespaceInputError, match="not a folder"):
        generate_barn_dataset(tmp_path / "file", 1, 0, progress=False)
