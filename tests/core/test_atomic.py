"""atomic_write: a temporary name, then a rename; and never over an input of the running command."""

from __future__ import annotations

import os
import threading

import pytest

from freespace.core.atomic import atomic_write, inputs_protected, is_input
from freespace.core.errors import FreespaceInputError


def _write(path, text: str) -> None:
    with atomic_write(path) as tmp:
        tmp.write_text(text)


def test_writes_and_replaces_outside_a_command(tmp_path):
    target = tmp_path / "sub" / "a.txt"
    _write(target, "one")
    _write(target, "two")
    assert target.read_text() == "two" and sorted(p.name for p in target.parent.iterdir()) == ["a.txt"]


def test_an_error_leaves_no_temporary_file(tmp_path):
    with pytest.raises(RuntimeError), atomic_write(tmp_path / "a.txt") as tmp:
        tmp.write_text("half")
        raise RuntimeError
    assert list(tmp_path.iterdir()) == []


def test_refuses_an_input_by_name_symlink_and_hard_link(tmp_path):
    data = tmp_path / "in" / "depth.png"
    data.parent.mkdir()
    data.write_bytes(b"input")
    (tmp_path / "link.png").symlink_to(data)
    os.link(data, tmp_path / "hard.png")
    (tmp_path / "alias").symlink_to(data.parent, target_is_directory=True)
    with inputs_protected([data, tmp_path / "missing.png"]):
        for name in (data, tmp_path / "link.png", tmp_path / "hard.png", tmp_path / "alias" / "depth.png"):
            assert is_input(name)
            with pytest.raises(FreespaceInputError, match="would overwrite this input") as info:
                _write(name, "output")
            assert info.value.path == str(name)
        _write(tmp_path / "in" / "other.png", "a new file")  # overwrites nothing
        assert not is_input(tmp_path / "missing.png")
    assert data.read_bytes() == b"input" and (tmp_path / "link.png").is_symlink()
    assert sorted(p.name for p in data.parent.iterdir()) == ["depth.png", "other.png"]  # no temporary left
    _write(data, "after the command")  # the protection ends with the block
    assert data.read_text() == "after the command"


def test_a_tree_protects_every_file_under_it_and_blocks_nest(tmp_path):
    tree, one = tmp_path / "dataset", tmp_path / "one.json"
    (tree / "images").mkdir(parents=True)
    (tree / "images" / "a.jpg").write_bytes(b"jpg")
    one.write_text("{}")
    with inputs_protected([], [tree]):
        with inputs_protected([one]):  # adds to the outer block's inputs
            assert is_input(one) and is_input(tree / "images" / "a.jpg")
        assert not is_input(one) and is_input(tree / "images" / "a.jpg")
        with pytest.raises(FreespaceInputError):
            _write(tree / "images" / "a.jpg", "overlay")
        _write(tree / "images" / "b.png", "new")
    assert (tree / "images" / "a.jpg").read_bytes() == b"jpg"


def test_worker_threads_see_the_protection(tmp_path):
    data = tmp_path / "a.txt"
    data.write_text("input")
    errors: list[BaseException] = []

    def work() -> None:
        try:
            _write(data, "output")
        except FreespaceInputError as exc:
            errors.append(exc)

    with inputs_protected([data]):
        thread = threading.Thread(target=work)
        thread.start()
        thread.join()
    assert len(errors) == 1 and data.read_text() == "input"


def test_output_folders_inside_a_tree_are_the_commands_own(tmp_path):
    tree = tmp_path / "barn"
    (tree / "runs" / "x").mkdir(parents=True)
    (tree / "card.json").write_text("{}")
    (tree / "runs" / "x" / "model.json").write_text("an earlier checkpoint of this run")
    with inputs_protected([], [tree], [tree / "runs" / "x"]):
        _write(tree / "runs" / "x" / "model.json", "the next checkpoint")
        assert is_input(tree / "card.json")
    with inputs_protected([], [tree], [tree]):  # the tree itself is no output folder of its own
        assert is_input(tree / "card.json")
