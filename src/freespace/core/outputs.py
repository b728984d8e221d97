"""Where a command's outputs go: one policy for every command that writes (docs/reliability.md, "Output policy").

* A folder output (a data set, a training run, a report, the demo's page) must be absent or empty; one that holds
  anything is refused (:func:`check_output_folder`) unless ``overwrite``, which replaces it whole: nothing of
  its old content survives. A file output (an ONNX file) likewise (:func:`check_output_file`).
* A data set or a report is written into a temporary sibling folder ``.<name>.partial-XXXX`` and renamed into
  place once complete (:func:`staged_folder`); on an error, Ctrl-C or SIGTERM the temporary folder is removed.
  A process killed outright (SIGKILL, power loss) leaves only that folder, marked :data:`UNFINISHED`, which
  every loader refuses (:func:`refuse_unfinished`) and the next run into the same place removes.
* A training run's folder appears whole at its first checkpoint (staged the same way) holding the
  :data:`UNFINISHED` marker beside its checkpoints, so that ``--resume`` continues it after a kill; the marker
  goes once the last step is saved, and until then the checkpoint loaders refuse the folder
  (:func:`mark_unfinished`, :func:`clear_unfinished`).
* Per-file outputs (``<stem>.cgm.npz`` and its picture, ...) in a folder that may hold other files: an existing
  output of an input's stem is refused (:func:`refuse_existing`) unless ``overwrite``, and with it the outputs of
  that stem this run does not write again are removed (:func:`remove_stale`), so that no old picture stays
  beside a new map. :func:`created_folder` removes the folders a command made when nothing landed in them.

No file of a command's inputs (:func:`freespace.core.atomic.is_input`) is ever removed: an output folder that
holds one is refused, ``overwrite`` or not.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from freespace.core.atomic import atomic_write, inputs_protected, is_input
from freespace.core.errors import FreespaceInputError

#: The marker file of an unfinished output: a temporary folder being written, or a training run not yet at the
#: end of its schedule. Its JSON says what it is (``"unfinished"``) and which process wrote it.
UNFINISHED = "unfinished.json"
#: What the temporary sibling of a folder output is called: ``.<name>.partial-XXXX``.
PARTIAL = ".partial-"
#: An output folder being replaced, between its two renames: ``.<name>.old-XXXX``.
OLD = ".old-"
#: The marker's text for a training run.
RUN_UNFINISHED = "a training run that has not reached the end of its schedule; --resume continues it"
#: The marker's text for a temporary folder.
PARTIAL_UNFINISHED = "the temporary folder of an output being written; it is renamed into place once complete"

PathLike = str | os.PathLike[str]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def holds_files(path: PathLike) -> bool:
    """Whether ``path`` is a folder with anything in it."""
    p = Path(path)
    try:
        with os.scandir(p) as entries:
            return any(True for _ in entries)
    except (FileNotFoundError, NotADirectoryError):
        return False


def is_partial_name(path: PathLike) -> bool:
    """Whether ``path`` is named as a temporary output folder (``.<name>.partial-XXXX``)."""
    name = Path(path).name
    return name.startswith(".") and PARTIAL in name


def unfinished_reason(folder: PathLike) -> str | None:
    """What the :data:`UNFINISHED` marker of ``folder`` says (None: a finished output, or no folder)."""
    p = Path(folder)
    marker = p / UNFINISHED
    if not marker.is_file():
        return PARTIAL_UNFINISHED if is_partial_name(p) and p.is_dir() else None
    try:
        with marker.open("rb") as f:
            doc = json.loads(f.read(4096))
        reason = doc.get("unfinished") if isinstance(doc, dict) else None
    except (OSError, ValueError):
        reason = None
    return reason if isinstance(reason, str) and reason else PARTIAL_UNFINISHED


def refuse_unfinished(folder: PathLike, what: str = "output") -> None:
    """Refuse an unfinished output as an input: a temporary ``.<name>.partial-XXXX`` folder or a folder with the
    :data:`UNFINISHED` marker (a training run stopped before the end of its schedule).

    Raises:
        FreespaceInputError: naming the folder and what to do.
    """
    p = Path(folder)
    reason = unfinished_reason(p)
    if reason is None:
        return
    if reason == RUN_UNFINISHED:
        raise FreespaceInputError(
            f"this {what} is unfinished: its training stopped before the end of its schedule; finish it with the "
            "same train command and --resume, then use it",
            p,
        )
    raise FreespaceInputError(
        f"not a {what}: an unfinished output (its command was stopped before it finished); run the command again",
        p,
    )


def mark_unfinished(folder: PathLike, reason: str = RUN_UNFINISHED) -> None:
    """Write the :data:`UNFINISHED` marker into ``folder`` (an existing folder), saying ``reason``."""
    doc = {"unfinished": reason, "pid": os.getpid(), "host": socket.gethostname()}
    with atomic_write(Path(folder) / UNFINISHED) as tmp:
        tmp.write_text(json.dumps(doc) + "\n", encoding="utf-8")


def clear_unfinished(folder: PathLike) -> None:
    """Remove ``folder``'s :data:`UNFINISHED` marker: the output is complete."""
    (Path(folder) / UNFINISHED).unlink(missing_ok=True)


def check_output_file(path: PathLike, overwrite: bool) -> None:
    """A file output must not exist yet, unless ``overwrite``.

    Raises:
        FreespaceInputError: naming the file.
    """
    p = Path(path)
    if p.is_dir():
        raise FreespaceInputError("the output is a folder; name a file for it", p)
    if p.exists() and not overwrite:
        raise FreespaceInputError("the output file exists; use --overwrite to replace it, or choose another", p)


def check_output_folder(path: PathLike, overwrite: bool, *, resume: bool | None = None) -> None:
    """A folder output must be absent or empty, unless ``overwrite`` (which replaces it whole).

    Args:
        path: the folder.
        overwrite: it may hold anything; it is then replaced (:func:`check_replaceable` is checked).
        resume: None for a command that cannot resume; else whether it resumes a run in ``path`` (then the folder
            is not replaced, and the message names ``--resume`` as the other way out).

    Raises:
        FreespaceInputError: naming the folder: a file, or a folder with something in it.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise FreespaceInputError("not a folder (a file); name a folder for the output", p)
    if resume and overwrite:
        raise FreespaceInputError("--resume continues the run in this folder, --overwrite replaces it: give one", p)
    if resume or not holds_files(p):
        return
    if not overwrite:
        other = (
            "add --resume to continue its run or --overwrite to replace it"
            if resume is not None
            else ("use --overwrite to replace it whole, or choose another folder")
        )
        raise FreespaceInputError(f"the output folder is not empty; {other}", p)
    check_replaceable(p)


def check_replaceable(folder: PathLike) -> None:
    """Refuse to replace ``folder`` when a file in it is an input of the running command (one of its files, or a
    file of an input data set: :func:`~freespace.core.atomic.is_input`).

    Raises:
        FreespaceInputError: naming the input.
    """
    for base, _, names in os.walk(Path(folder)):
        for name in names:
            path = Path(base) / name
            if is_input(path):
                raise FreespaceInputError(f"--overwrite would remove this input of the command, in {folder}", path)


def _owner_gone(partial: Path) -> bool:
    """Whether the process that wrote the temporary folder ``partial`` is gone (its marker names another
    process of this host that no longer runs)."""
    try:
        doc = json.loads((partial / UNFINISHED).read_text(encoding="utf-8"))
        pid, host = int(doc["pid"]), str(doc["host"])
    except (OSError, ValueError, KeyError, TypeError):
        return False  # not ours to judge
    if host != socket.gethostname() or pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:
        return False  # alive, another user's
    return False


def sweep_stale(final: PathLike) -> list[Path]:
    """Remove what killed runs into ``final`` left beside it: temporary folders whose process is gone, and an
    old copy whose replacement had been renamed into place. Returns what was removed."""
    p = Path(final)
    removed = []
    try:
        siblings = list(p.parent.glob(f".{p.name}.*"))
    except OSError:
        return removed
    for s in siblings:
        rest = s.name[len(p.name) + 1 :]
        stale = (rest.startswith(PARTIAL) and _owner_gone(s)) or (rest.startswith(OLD) and p.is_dir())
        if stale and s.is_dir() and not s.is_symlink():
            shutil.rmtree(s, ignore_errors=True)
            removed.append(s)
    return removed


def _make_folders(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; returns those created, deepest first."""
    missing = []
    p = folder
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    folder.mkdir(parents=True, exist_ok=True)
    return missing


def _remove_empty(folders: Iterable[Path]) -> None:
    """Remove each of ``folders`` (deepest first) while it is empty."""
    for f in folders:
        try:
            f.rmdir()
        except OSError:
            return


@contextlib.contextmanager
def created_folder(folder: PathLike) -> Iterator[Path]:
    """Create ``folder`` (and its parents) for the block; on leaving it, however, remove those of them this made
    that are still empty (every input failed, Ctrl-C before the first output)."""
    p = Path(folder)
    if p.exists() and not p.is_dir():
        raise FreespaceInputError("not a folder (a file); name a folder for the output", p)
    made = _make_folders(p)
    try:
        yield p
    finally:
        _remove_empty(made)


def recover_replaced(final: PathLike) -> Path | None:
    """Put back the copy of ``final`` a replacement moved aside, when the process was killed between its two
    renames (``final`` missing, one ``.<name>.old-XXXX`` beside it). Returns the folder put back, or None."""
    p = Path(final)
    if os.path.lexists(p):
        return None
    olds = [s for s in p.parent.glob(f".{p.name}{OLD}*") if s.is_dir() and not s.is_symlink()]
    if len(olds) != 1:
        return None
    os.replace(olds[0], p)
    return p


def _carry(final: Path, tmp: Path) -> None:
    """Hard-link into ``tmp`` what ``final`` holds and ``tmp`` does not (but for the marker): files a run folder
    holds beside its checkpoint stay through the swap."""
    for entry in final.iterdir():
        dest = tmp / entry.name
        if entry.name == UNFINISHED or os.path.lexists(dest):
            continue
        if entry.is_symlink():
            os.symlink(os.readlink(entry), dest)
        elif entry.is_dir():
            shutil.copytree(entry, dest, symlinks=True, copy_function=_link_or_copy)
        else:
            _link_or_copy(entry, dest)


def _link_or_copy(src: PathLike, dst: PathLike) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _replace(tmp: Path, final: Path) -> None:
    """Rename the finished folder ``tmp`` onto ``final``: directly when ``final`` is absent or empty, else by
    moving ``final`` aside first (``.<name>.old-XXXX``, removed after)."""
    try:
        os.replace(tmp, final)  # POSIX: an empty folder is replaced too
        return
    except OSError:
        if not holds_files(final):
            raise
    old = Path(tempfile.mkdtemp(prefix=f".{final.name}{OLD}", dir=final.parent))
    os.replace(final, old)
    try:
        os.replace(tmp, final)
    except BaseException:
        os.replace(old, final)
        raise
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def staged_folder(
    final: PathLike,
    *,
    overwrite: bool = False,
    keep_unfinished: bool = False,
    reason: str = PARTIAL_UNFINISHED,
    carry: bool = False,
) -> Iterator[Path]:
    """Yield a new temporary folder beside ``final`` to write a whole output into; when the block ends well it is
    renamed onto ``final`` (replacing what was there: :func:`check_output_folder` first), else removed.

    Args:
        final: the output folder.
        overwrite: ``final`` may hold an earlier output, which is then replaced whole.
        keep_unfinished: the :data:`UNFINISHED` marker (written first, saying ``reason``) stays in the renamed
            folder (a training run's first checkpoint); else it goes just before the rename.
        reason: the marker's text.
        carry: what ``final`` holds beside what the block wrote stays (hard links): a run folder's next
            checkpoint replaces its checkpoint files together, as one rename, and keeps the rest.

    Raises:
        FreespaceInputError: ``final`` is a file, holds something without ``overwrite``, or holds an input.
    """
    final = Path(final)
    recover_replaced(final)
    check_output_folder(final, overwrite)
    target = final.resolve() if final.is_symlink() else final  # a link to a folder: the folder is replaced
    made = _make_folders(target.parent)
    sweep_stale(target)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}{PARTIAL}", dir=target.parent))
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; outputs get the usual permissions
        with inputs_protected([], [], [tmp]):  # a report inside its data set's folder: its files are outputs
            mark_unfinished(tmp, reason)
            yield tmp
        if not keep_unfinished:
            clear_unfinished(tmp)
        if carry and target.is_dir():
            _carry(target, tmp)
        _replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_empty(made)
        raise


def refuse_existing(paths: Iterable[PathLike], overwrite: bool) -> None:
    """Refuse the first of ``paths`` (a command's per-file outputs) that exists, unless ``overwrite``.

    Raises:
        FreespaceInputError: naming the file.
    """
    if overwrite:
        return
    for p in paths:
        if os.path.lexists(p):
            raise FreespaceInputError(
                "an output of this command exists already; use --overwrite to replace it (and the other outputs "
                "of its name), or choose another --out",
                p,
            )


def remove_stale(paths: Iterable[PathLike]) -> None:
    """Remove those of ``paths`` that exist and are not inputs of the command: the outputs of an input's name
    that an earlier run wrote and this one does not write again (a picture without ``--plot`` now)."""
    for p in map(Path, paths):
        if p.is_file() and not is_input(p):
            p.unlink()


__all__ = [
    "OLD",
    "PARTIAL",
    "RUN_UNFINISHED",
    "UNFINISHED",
    "check_output_file",
    "check_output_folder",
    "check_replaceable",
    "clear_unfinished",
    "created_folder",
    "holds_files",
    "is_partial_name",
    "mark_unfinished",
    "recover_replaced",
    "refuse_existing",
    "refuse_unfinished",
    "remove_stale",
    "staged_folder",
    "sweep_stale",
    "unfinished_reason",
]
