"""The data-set writers' shared pieces: argument checks, the output folder, recorded files and the card."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid.spec import GridSpec
from freespace.synth.dataset_files import (
    CARD,
    SET_WRITING,
    check_fraction,
    check_int,
    check_type,
    dataset_folder,
    write_card,
    write_recorded,
    writer_keywords,
)
from freespace.synth.road_dataset import generate_road_dataset


def test_check_int_takes_python_and_numpy_integers_in_range() -> None:
    assert check_int(3, "n", 1) == 3 and type(check_int(np.int64(3), "n", 1)) is int
    assert check_int(32, "voxel_size", 1, 32) == 32


@pytest.mark.parametrize(
    ("value", "high", "match"),
    [(0, None, "n must be an integer >= 1, got 0"), (True, None, ">= 1"), (2.0, None, "2.0"), (5, 4, r"in \[1, 4\]")],
)
def test_check_int_refuses(value: object, high: int | None, match: str) -> None:
    with pytest.raises(FreespaceInputError, match=match):
        check_int(value, "n", 1, high)


def test_check_fraction() -> None:
    assert check_fraction(0, "val_fraction") == 0.0 and isinstance(check_fraction(0, "val_fraction"), float)
    for bad in (1.0, -0.1, True, "0.5"):
        with pytest.raises(FreespaceInputError, match=r"val_fraction must be a number in \[0, 1\)"):
            check_fraction(bad, "val_fraction")


def test_check_type_names_the_class_wanted_and_given() -> None:
    check_type(GridSpec(), GridSpec, "spec")
    with pytest.raises(FreespaceInputError, match="spec must be a GridSpec, got dict"):
        check_type({}, GridSpec, "spec")


def test_dataset_folder_appears_whole_and_replaces_only_with_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b"
    with dataset_folder(out) as tmp:
        assert not out.exists() and tmp.parent == out.parent
        write_card(tmp, {"n": 1})
    assert sorted(p.name for p in out.iterdir()) == [CARD]
    with pytest.raises(FreespaceInputError, match="--overwrite"), dataset_folder(out):
        pass
    with dataset_folder(out, overwrite=True) as tmp:
        (tmp / "keep.npz").write_bytes(b"x")
    assert sorted(p.name for p in out.iterdir()) == ["keep.npz"]  # the earlier card went with the earlier set
    (tmp_path / "file").write_text("")
    with pytest.raises(FreespaceInputError, match="not a folder"), dataset_folder(tmp_path / "file"):
        pass


def test_write_recorded_and_write_card(tmp_path: Path) -> None:
    record = write_recorded(tmp_path / "sub" / "x.bin", b"abc")
    assert record == {"bytes": 3, "sha256": hashlib.sha256(b"abc").hexdigest()}
    assert (tmp_path / "sub" / "x.bin").read_bytes() == b"abc"
    write_card(tmp_path, {"b": 1, "a": [1, 2]})
    text = (tmp_path / CARD).read_text()
    assert text.endswith("\n") and text.index('"a"') < text.index('"b"')  # sorted keys
    assert json.loads(text) == {"a": [1, 2], "b": 1}


def test_writer_keywords_fill_the_defaults_and_refuse_an_unknown_keyword(tmp_path: Path) -> None:
    assert writer_keywords({}, "w") == SET_WRITING == {"workers": 1, "progress": True, "overwrite": False}
    assert writer_keywords({"workers": 2}, "w", {"spec": None}) == {**SET_WRITING, "workers": 2, "spec": None}
    with pytest.raises(TypeError, match=r"w\(\) got an unexpected keyword argument 'spec'"):
        writer_keywords({"spec": None}, "w")
    with pytest.raises(TypeError, match=r"generate_road_dataset.*'worker'"):  # a typo is caught before any work
        generate_road_dataset(tmp_path / "set", 1, 0, worker=2)  # type: ignore[call-arg]
    assert not (tmp_path / "set").exists()
