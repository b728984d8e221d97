"""freespace.core.errors: OSErrors sorted into user mistakes (exit 2) and the machine's refusals (exit 1), each one
line naming the path; and the command line's mapping of them (freespace.cli.main)."""

from __future__ import annotations

import errno
import os

import pytest

from _helpers import every_command_runs
from freespace.core.errors import (
    ENVIRONMENT_ERRNOS,
    USER_ERRNOS,
    FreespaceEnvironmentError,
    FreespaceInputError,
    environment_cause,
    from_os_error,
    name_too_long,
    show_path,
)


@pytest.mark.parametrize("code", sorted(USER_ERRNOS))
def test_a_bad_path_is_a_user_mistake_naming_it(code):
    err = from_os_error(OSError(code, os.strerror(code), "in/a.ply"))
    assert isinstance(err, FreespaceInputError) and err.path == "in/a.ply"
    assert str(err).startswith("in/a.ply: ") and "\n" not in str(err)


@pytest.mark.parametrize("code", sorted(ENVIRONMENT_ERRNOS))
def test_the_machine_refusing_is_an_environment_failure(code):
    err = from_os_error(OSError(code, os.strerror(code)), "out/a.cgm.npz", "cannot write")
    assert isinstance(err, FreespaceEnvironmentError) and err.errno == code
    assert str(err) == f"out/a.cgm.npz: cannot write: {ENVIRONMENT_ERRNOS[code]} ({os.strerror(code)})"


def test_other_errnos_stay_errors_of_their_own():
    assert from_os_error(OSError(errno.EPIPE, "Broken pipe")) is None  # the command line's SIGPIPE path
    assert from_os_error(OSError(errno.EINVAL, "Invalid argument", "x")) is None
    assert from_os_error(OSError("no errno")) is None


def test_a_file_descriptor_is_not_named():
    err = from_os_error(OSError(errno.ENOSPC, "No space left on device", 7))
    assert str(err) == "the disk is full (No space left on device)"


def test_names_and_paths_over_the_file_systems_limits():
    assert name_too_long("a/b.ply") is None
    assert "a name of 300 bytes" in name_too_long("x/" + "a" * 300) and "NAME_MAX" in name_too_long("a" * 300)
    deep = "/".join(["d" * 200] * 25)
    assert "PATH_MAX" in name_too_long(deep) and "5,024 bytes" in name_too_long(deep)
    err = from_os_error(OSError(errno.ENAMETOOLONG, "File name too long", "a" * 300))
    assert "NAME_MAX" in str(err)


def test_long_paths_are_shown_by_head_and_tail():
    path = "/".join(["d" * 200] * 25) + "/scan.ply"
    shown = show_path(path)
    assert len(shown) < 260 and shown.endswith("/scan.ply") and "(5,033 characters)" in shown
    assert show_path("a/b.ply") == "a/b.ply"
    assert str(FreespaceInputError("bad", path)).endswith("scan.ply: bad")


def test_a_readers_refusal_caused_by_the_machine_is_found():
    try:
        try:
            raise PermissionError(errno.EACCES, "Permission denied", "cfg.toml")
        except OSError as exc:
            raise FreespaceInputError("cannot read the config (Permission denied)", "cfg.toml") from exc
    except FreespaceInputError as exc:
        assert isinstance(environment_cause(exc), PermissionError)
    assert environment_cause(FreespaceInputError("bad")) is None
    assert environment_cause(FileNotFoundError(errno.ENOENT, "x")) is None


# --------------------------------------------------------------------------------------------- the command line


def _raising(monkeypatch, exc: BaseException) -> None:
    """Every command of ``main`` raises ``exc`` when it runs."""

    def run(args):
        raise exc

    every_command_runs(monkeypatch, run)


@pytest.mark.parametrize(
    ("exc", "code", "line"),
    [
        (OSError(errno.ENOSPC, "No space left on device", "out/a.npz"), 1, "out/a.npz: the disk is full"),
        (OSError(errno.EFBIG, "File too large", "o/b"), 1, "o/b: over the largest file size allowed"),
        (OSError(errno.EDQUOT, "Disk quota exceeded", "o/c"), 1, "o/c: over the disk quota"),
        (OSError(errno.EROFS, "Read-only file system", "o/d"), 1, "o/d: the file system is read-only"),
        (OSError(errno.EIO, "Input/output error", "o/e"), 1, "o/e: the disk or network file system failed"),
        (PermissionError(errno.EACCES, "Permission denied", "o/f"), 1, "o/f: not allowed by the permissions"),
        (PermissionError(errno.EPERM, "Operation not permitted", "o/g"), 1, "o/g: not allowed by the permissions"),
        (FileNotFoundError(errno.ENOENT, "No such file or directory", "i/a"), 2, "i/a: no such file or folder"),
        (NotADirectoryError(errno.ENOTDIR, "Not a directory", "f/x"), 2, "f/x: a part of the path is a file"),
        (IsADirectoryError(errno.EISDIR, "Is a directory", "d"), 2, "d: is a folder, expected a file"),
        (OSError(errno.ENAMETOOLONG, "File name too long", "n" * 300), 2, "(NAME_MAX)"),
        (FreespaceEnvironmentError("the disk is full (No space left on device)", "o"), 1, "o: the disk is full"),
        (MemoryError(), 1, "out of memory; lower FREESPACE_MAX_POINTS (now 100,000,000)"),
        (RecursionError("maximum recursion depth exceeded"), 2, "nested too deeply to read (RecursionError)"),
    ],
    ids=lambda v: type(v).__name__ if isinstance(v, BaseException) else None,
)
def test_the_command_line_maps_each_failure_to_one_line_and_its_exit_code(monkeypatch, capsys, exc, code, line):
    from freespace.cli import main

    _raising(monkeypatch, exc)
    assert main(["cgm", "info", "x.cgm.npz"]) == code
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("freespace: error: ") and line in err[0], err


def test_a_readers_refusal_over_a_permission_exits_1(monkeypatch, capsys):
    from freespace.cli import main

    try:
        raise PermissionError(errno.EACCES, "Permission denied", "cfg.toml")
    except OSError as cause:
        refusal = FreespaceInputError("cannot read the config (Permission denied)", "cfg.toml")
        refusal.__cause__ = cause
    _raising(monkeypatch, refusal)
    assert main(["cgm", "info", "x.cgm.npz"]) == 1
    assert capsys.readouterr().err == "freespace: error: cfg.toml: cannot read the config (Permission denied)\n"


def test_a_surprise_keeps_its_traceback(monkeypatch):
    from freespace.cli import main

    _raising(monkeypatch, OSError(errno.EINVAL, "Invalid argument", "x"))
    with pytest.raises(OSError, match="Invalid argument"):
        main(["cgm", "info", "x.cgm.npz"])
    _raising(monkeypatch, KeyError("bug"))
    with pytest.raises(KeyError):
        main(["cgm", "info", "x.cgm.npz"])


def test_running_out_of_memory_reading_a_file_names_the_limit_to_lower(monkeypatch):
    from freespace.core.inputs import input_errors

    monkeypatch.setenv("FREESPACE_MAX_POINTS", "5_000_000")
    with pytest.raises(FreespaceEnvironmentError) as info, input_errors("scan.ply"):
        raise MemoryError
    assert str(info.value).startswith("scan.ply: cannot read: not enough memory")
    assert "lower FREESPACE_MAX_POINTS (now 5,000,000)" in str(info.value)
    with pytest.raises(FreespaceEnvironmentError, match="FREESPACE_MAX_CGM_CELLS"), input_errors("a.cgm.npz"):
        raise MemoryError


def test_an_unreadable_input_is_the_machines_refusal_a_missing_one_a_mistake(tmp_path):
    from freespace.core.inputs import input_errors

    with pytest.raises(FreespaceEnvironmentError, match=r"a.ply: cannot read: not allowed .*\(Permission denied\)"):
        with input_errors(tmp_path / "a.ply"):
            raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path / "a.ply"))
    with pytest.raises(FreespaceInputError, match="no such file"), input_errors(tmp_path / "b.ply"):
        raise FileNotFoundError(errno.ENOENT, "No such file or directory", str(tmp_path / "b.ply"))
    with pytest.raises(FreespaceInputError, match="nested too deeply"), input_errors(tmp_path / "c.json"):
        raise RecursionError


def test_atomic_write_names_the_final_file_not_its_temporary_name(tmp_path):
    from freespace.core.atomic import atomic_write

    with pytest.raises(FreespaceEnvironmentError) as info, atomic_write(tmp_path / "a.cgm.npz") as tmp:
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp))
    assert str(info.value) == f"{tmp_path / 'a.cgm.npz'}: cannot write: the disk is full (No space left on device)"
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "file").write_text("x")
    with pytest.raises(FreespaceInputError, match=r"file: exists, and is not a folder$"):
        with atomic_write(tmp_path / "file" / "a.txt"):
            pass
    with pytest.raises(FreespaceInputError, match=r"file/a: a part of the path is a file, not a folder$"):
        with atomic_write(tmp_path / "file" / "a" / "b.txt"):
            pass
