"""The output policy's pieces: folders written whole (staged beside, renamed into place), refused when they hold
anything unless overwritten, markers of unfinished outputs, leftovers of killed runs, per-file outputs."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from freespace.core.atomic import inputs_protected
from freespace.core.errors import FreespaceInputError
from freespace.core.outputs import (
    RUN_UNFINISHED,
    UNFINISHED,
    check_output_file,
    check_output_folder,
    created_folder,
    recover_replaced,
    refuse_existing,
    refuse_unfinished,
    remove_stale,
    staged_folder,
    sweep_stale,
)


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_a_staged_folder_appears_whole_and_only_when_the_block_ends_well(tmp_path):
    final = tmp_path / "a" / "b" / "set"
    with staged_folder(final) as tmp:
        assert tmp.parent == final.parent and tmp.name.startswith(".set.partial-")
        (tmp / "x.txt").write_text("x")
        assert not final.exists() and (tmp / UNFINISHED).is_file()
        with pytest.raises(FreespaceInputError, match="unfinished output"):
            refuse_unfinished(tmp, "data set")  # what a loader says of the temporary folder
    assert _names(final) == ["x.txt"] and _names(final.parent) == ["set"]
    refuse_unfinished(final)  # finished: no marker
    assert oct(final.stat().st_mode & 0o777) == oct(0o777 & ~_umask())  # not mkdtemp's 0700


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@pytest.mark.parametrize("error", [KeyboardInterrupt, RuntimeError, SystemExit])
def test_a_failed_block_leaves_nothing_not_even_the_folders_it_made(tmp_path, error):
    final = tmp_path / "new" / "deep" / "set"
    with pytest.raises(error), staged_folder(final) as tmp:
        (tmp / "half.bin").write_bytes(b"x")
        raise error
    assert _names(tmp_path) == []  # no partial folder, no empty new/deep/


def test_a_folder_that_holds_anything_is_refused_unless_overwrite_which_replaces_it_whole(tmp_path):
    final = tmp_path / "set"
    (final / "clouds").mkdir(parents=True)
    (final / "clouds" / "old.ply").write_text("old")
    (final / "card.json").write_text("{}")
    with pytest.raises(FreespaceInputError, match="--overwrite") as info, staged_folder(final):
        pass
    assert info.value.path == str(final) and _names(final) == ["card.json", "clouds"]
    with staged_folder(final, overwrite=True) as tmp:
        (tmp / "card.json").write_text('{"new": 1}')
    assert _names(final) == ["card.json"] and json.loads((final / "card.json").read_text()) == {"new": 1}
    assert _names(tmp_path) == ["set"]  # the old copy is gone too
    (tmp_path / "empty").mkdir()
    with staged_folder(tmp_path / "empty") as tmp:  # an empty folder is fine
        (tmp / "a").write_text("a")
    assert _names(tmp_path / "empty") == ["a"]


def test_an_interrupted_overwrite_keeps_the_earlier_output(tmp_path):
    final = tmp_path / "set"
    final.mkdir()
    (final / "card.json").write_text("old")
    with pytest.raises(KeyboardInterrupt), staged_folder(final, overwrite=True) as tmp:
        (tmp / "card.json").write_text("new")
        raise KeyboardInterrupt
    assert (final / "card.json").read_text() == "old" and _names(tmp_path) == ["set"]


def test_overwrite_never_removes_an_input(tmp_path):
    final = tmp_path / "run"
    final.mkdir()
    (final / "model.json").write_text("{}")
    with inputs_protected([final / "model.json"]):
        with pytest.raises(FreespaceInputError, match="input") as info:
            check_output_folder(final, overwrite=True)
        assert info.value.path == str(final / "model.json")
    with inputs_protected([], [tmp_path / "run"]):  # a data set is no output to replace
        with pytest.raises(FreespaceInputError, match="input"), staged_folder(final, overwrite=True):
            pass
    assert _names(final) == ["model.json"]


def test_a_run_folder_is_refused_naming_resume_and_overwrite(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(FreespaceInputError, match="not a folder"):
        check_output_folder(tmp_path / "f", False)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "model.json").write_text("{}")
    with pytest.raises(FreespaceInputError, match="--resume to continue its run or --overwrite"):
        check_output_folder(tmp_path / "run", False, resume=False)
    check_output_folder(tmp_path / "run", False, resume=True)
    with pytest.raises(FreespaceInputError, match="give one"):
        check_output_folder(tmp_path / "run", True, resume=True)


def test_an_output_file(tmp_path):
    check_output_file(tmp_path / "new.onnx", False)
    (tmp_path / "m.onnx").write_bytes(b"x")
    with pytest.raises(FreespaceInputError, match="--overwrite"):
        check_output_file(tmp_path / "m.onnx", False)
    check_output_file(tmp_path / "m.onnx", True)
    with pytest.raises(FreespaceInputError, match="a folder"):
        check_output_file(tmp_path, True)


def test_an_unfinished_run_keeps_its_marker_and_is_refused_until_cleared(tmp_path):
    run = tmp_path / "run"
    with staged_folder(run, keep_unfinished=True, reason=RUN_UNFINISHED) as tmp:
        (tmp / "model.json").write_text("{}")
    with pytest.raises(FreespaceInputError, match="--resume"):
        refuse_unfinished(run, "checkpoint")
    (run / "extra.txt").write_text("kept")
    with staged_folder(run, overwrite=True, keep_unfinished=False, carry=True) as tmp:  # the next checkpoint
        (tmp / "model.json").write_text('{"step": 2}')
    assert _names(run) == ["extra.txt", "model.json"]  # what it held beside the checkpoint stays; no marker
    assert (run / "model.json").read_text() == '{"step": 2}'
    refuse_unfinished(run, "checkpoint")


def test_a_kill_between_the_two_renames_is_recovered(tmp_path):
    """The replaced folder moved aside, the new one not yet in place: the old one is put back."""
    old = tmp_path / ".run.old-abcd"
    old.mkdir()
    (old / "model.json").write_text("{}")
    assert recover_replaced(tmp_path / "run") == tmp_path / "run"
    assert _names(tmp_path) == ["run"] and _names(tmp_path / "run") == ["model.json"]
    assert recover_replaced(tmp_path / "run") is None  # in place: nothing to do


def test_the_leftovers_of_killed_runs_are_swept_and_live_ones_kept(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    host = socket.gethostname()
    for name, pid in ((".set.partial-dead", int(dead.stdout)), (".set.partial-live", os.getppid())):
        (tmp_path / name).mkdir()
        (tmp_path / name / UNFINISHED).write_text(json.dumps({"unfinished": "x", "pid": pid, "host": host}))
    (tmp_path / ".set.partial-foreign").mkdir()  # no marker: not ours to judge
    (tmp_path / ".other.partial-dead").mkdir()
    assert sweep_stale(tmp_path / "set") == [tmp_path / ".set.partial-dead"]
    assert _names(tmp_path) == [".other.partial-dead", ".set.partial-foreign", ".set.partial-live"]


def test_created_folder_removes_what_it_made_when_nothing_landed(tmp_path):
    with pytest.raises(KeyboardInterrupt), created_folder(tmp_path / "a" / "b"):
        raise KeyboardInterrupt
    assert _names(tmp_path) == []
    with created_folder(tmp_path / "a" / "b") as out:
        (out / "x").write_text("x")
    assert _names(tmp_path / "a" / "b") == ["x"]
    (tmp_path / "kept").mkdir()
    with created_folder(tmp_path / "kept"):
        pass
    assert (tmp_path / "kept").is_dir()  # it was there before


def test_per_file_outputs(tmp_path):
    refuse_existing([tmp_path / "a.cgm.npz"], False)
    (tmp_path / "a.png").write_bytes(b"old picture")
    with pytest.raises(FreespaceInputError, match="--overwrite") as info:
        refuse_existing([tmp_path / "a.cgm.npz", tmp_path / "a.png"], False)
    assert info.value.path == str(tmp_path / "a.png")
    refuse_existing([tmp_path / "a.png"], True)
    with inputs_protected([tmp_path / "a.png"]):
        remove_stale([tmp_path / "a.png"])  # an input is never stale
    assert (tmp_path / "a.png").exists()
    remove_stale([tmp_path / "a.png", tmp_path / "missing.png"])
    assert not (tmp_path / "a.png").exists()
