"""Write files under a temporary name in the same folder, then rename: never a half-written output, and never
one written over an input of the running command (:func:`inputs_protected`)."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from freespace.core.errors import FreespaceEnvironmentError, FreespaceInputError, from_os_error


@dataclasses.dataclass(frozen=True)
class ProtectedInputs:
    """What :func:`atomic_write` must not replace.

    Attributes:
        files: ``(st_dev, st_ino)`` of the input files: the same file under another name (a symlink, a hard
            link) is the same input.
        trees: resolved input folders (data sets) no file of which may be replaced...
        outputs: ...but for the files under these resolved output folders of the command inside them (a run
            folder kept in its data set's folder: its checkpoint is rewritten as the run goes on).
    """

    files: frozenset[tuple[int, int]] = frozenset()
    trees: tuple[Path, ...] = ()
    outputs: tuple[Path, ...] = ()


#: The inputs of the command running now (None: nothing protected). A module variable, not a context variable,
#: so that writers in worker threads see it too; :func:`inputs_protected` rebinds it, never mutates it.
_protected: ProtectedInputs | None = None


def _file_id(path: Path) -> tuple[int, int] | None:
    try:
        st = path.stat()  # follows symlinks: a link to an input is that input
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


@contextlib.contextmanager
def inputs_protected(
    files: Iterable[str | os.PathLike[str]],
    trees: Iterable[str | os.PathLike[str]] = (),
    outputs: Iterable[str | os.PathLike[str]] = (),
) -> Iterator[ProtectedInputs]:
    """Within the block, :func:`atomic_write` refuses to replace any of ``files`` or a file under ``trees`` (but
    for those under ``outputs`` inside a tree), as well as what an enclosing block protects.

    Args:
        files: input files (missing ones are skipped: there is nothing to lose), protected wherever they are.
        trees: input folders, every file under them an input (a data set).
        outputs: the command's output folders.
    """
    global _protected
    previous = _protected
    outer = previous or ProtectedInputs()
    ids = {i for i in (_file_id(Path(f)) for f in files) if i is not None}
    roots = tuple(Path(t).resolve() for t in trees)
    _protected = ProtectedInputs(
        outer.files | ids, outer.trees + roots, outer.outputs + tuple(Path(o).resolve() for o in outputs)
    )
    try:
        yield _protected
    finally:
        _protected = previous


def is_input(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is an existing input of the running command (:func:`inputs_protected`): one of its
    files, that file under another name (same device and inode), or a file under one of its data set folders
    outside the command's own output folders in there."""
    guard = _protected
    if guard is None:
        return False
    p = Path(path)
    file_id = _file_id(p)
    if file_id is None:
        return False  # a new file overwrites nothing
    if file_id in guard.files:
        return True
    resolved = p.resolve()
    for tree in guard.trees:
        if resolved.is_relative_to(tree):
            owned = (o for o in guard.outputs if o != tree and o.is_relative_to(tree))
            if not any(resolved.is_relative_to(o) for o in owned):
                return True
    return False


def check_not_input(path: str | os.PathLike[str]) -> None:
    """Refuse ``path`` as an output when it is an input of the running command (:func:`is_input`).

    Raises:
        FreespaceInputError: naming the file.
    """
    if is_input(path):
        raise FreespaceInputError("the output would overwrite this input; choose another output folder or name", path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``, on error removed.

    Args:
        path: the final file name.
        suffix: suffix of the temporary name (some writers choose the format from it, e.g. ``.png``);
            default: the final name's own suffix.

    Raises:
        FreespaceInputError: ``path`` is an input of the running command (:func:`check_not_input`), or its folder
            cannot be made (a part of it is a file).
        FreespaceEnvironmentError: the write failed: disk full, file too large, permission denied, ... (an
            OSError of the block as :func:`write_error` names it).
    """
    final = Path(path)
    check_not_input(final)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(
            prefix=f".{final.name}.", suffix=final.suffix if suffix is None else suffix, dir=final.parent
        )
    except OSError as exc:  # the folder cannot be made or written in
        mapped = write_error(exc, final)
        if mapped is None:
            raise
        raise mapped from exc
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual permissions
        yield tmp
        os.replace(tmp, final)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        mapped = write_error(exc, final, tmp) if isinstance(exc, OSError) else None
        if mapped is None:
            raise
        raise mapped from exc


def write_error(
    exc: OSError, final: Path, tmp: Path | None = None
) -> FreespaceInputError | FreespaceEnvironmentError | None:
    """The freespace error for an OSError while writing ``final`` (through its temporary file ``tmp``): one line
    naming ``final`` (disk full, file too large, permission denied: exit 1 or 2), or naming the other path the
    error is about (a parent that is a file, an input read inside the block); None for an errno that stays an
    OSError (:func:`~freespace.core.errors.from_os_error`)."""
    named = exc.filename
    if named is None or isinstance(named, int):
        return from_os_error(exc, final, "cannot write")
    text = os.fsdecode(named)
    temporary = os.path.dirname(text) == str(final.parent) and os.path.basename(text).startswith(f".{final.name}.")
    if text in (str(final), str(tmp)) or temporary:
        return from_os_error(exc, final, "cannot write")
    return from_os_error(exc)
