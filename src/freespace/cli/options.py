"""Options several commands share: the grid spec, depth-image intrinsics and encoding."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from freespace.core.errors import FreespaceError, FreespaceInputError
from freespace.grid import GridSpec
from freespace.io.jsonfile import read_settings_as

if TYPE_CHECKING:
    from freespace.geometry import RoadCamera


def command_group(
    sub: argparse._SubParsersAction,
    name: str,
    help: str,
    metavar: str = "SUBCOMMAND",
    parts: Iterable[Callable[[argparse._SubParsersAction], None]] = (),
) -> argparse._SubParsersAction:
    """The subcommands of a new command ``name`` (one of them required; ``args.<name>_command`` names it), with
    those that each of ``parts`` adds to it, in order."""
    group = sub.add_parser(name, help=help).add_subparsers(dest=f"{name}_command", metavar=metavar)
    group.required = True
    for add in parts:
        add(group)
    return group


#: Path roles of a command's arguments (:func:`path_roles`): what ``freespace.cli.main`` protects and checks.
#: An input: a file, or a folder whose files are the inputs (a run folder of checkpoint files).
INPUT = "input"
#: Inputs of clouds and depth images: files, and folders of them (:func:`expand_inputs`).
INPUT_CLOUDS = "input clouds"
#: Inputs of road images: files, and folders of them (:data:`IMAGE_SUFFIXES`).
INPUT_IMAGES = "input images"
#: A data set folder: every file under it is an input.
INPUT_TREE = "input tree"
#: An output file.
OUTPUT = "output"
#: An output folder the command writes whole (a data set, a report): absent or empty, or ``--overwrite``.
OUTPUT_DIR = "output folder"
#: A training run's folder: :data:`RUN_FILES` land in it (with ``--resume`` they are read first).
OUTPUT_RUN = "run folder"
#: A folder of per-input outputs (``<stem>.cgm.npz``, ...) that may hold other files: the command refuses an
#: existing output of an input's name unless ``--overwrite`` (:func:`freespace.core.outputs.refuse_existing`).
OUTPUT_FILES = "output files"
PATH_ROLES: tuple[str, ...] = (
    INPUT, INPUT_CLOUDS, INPUT_IMAGES, INPUT_TREE, OUTPUT, OUTPUT_DIR, OUTPUT_RUN, OUTPUT_FILES
)  # fmt: skip
#: The files a training run writes into its folder.
RUN_FILES: tuple[str, ...] = ("model.json", "model.safetensors", "optimizer.json", "optimizer.safetensors", "rule.json")


def path_roles(parser: argparse.ArgumentParser | argparse._ArgumentGroup, **roles: str) -> None:
    """Mark arguments of ``parser`` (by destination) as inputs or outputs (:data:`PATH_ROLES`), e.g.
    ``path_roles(p, inputs=INPUT_CLOUDS, out=OUTPUT_DIR)``: no output may then replace an input
    (:func:`protect_inputs`)."""
    actions = {a.dest: a for a in parser._actions}
    for dest, role in roles.items():
        if role not in PATH_ROLES or dest not in actions:
            raise ValueError(f"path_roles: no argument {dest!r} or no role {role!r}")
        actions[dest].path_role = role  # type: ignore[attr-defined]


def chosen_parsers(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[argparse.ArgumentParser]:
    """The root parser and the sub-parsers of the command ``args`` was parsed for, root first."""
    chain = [parser]
    while True:
        subs = [a for a in chain[-1]._actions if isinstance(a, argparse._SubParsersAction)]
        name = getattr(args, subs[0].dest, None) if subs else None
        if name is None:
            return chain
        chain.append(subs[0].choices[name])


def _values(args: argparse.Namespace, dest: str) -> list[str]:
    value = getattr(args, dest, None)
    if value is None:
        return []
    return [str(v) for v in value] if isinstance(value, list | tuple) else [str(value)]


def _input_files(role: str, value: str) -> list[Path]:
    p = Path(value)
    if role in (INPUT_CLOUDS, INPUT_IMAGES):
        try:
            return expand_inputs([value], IMAGE_SUFFIXES if role == INPUT_IMAGES else None)
        except FreespaceError:
            return []  # the command reports the folder itself
    if p.is_dir():
        return sorted(q for q in p.iterdir() if q.is_file())
    return [p] if p.is_file() else []


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.samefile(b)
    except OSError:
        return False


def protect_inputs(parser: argparse.ArgumentParser, args: argparse.Namespace):
    """Check the command's outputs against its inputs (the arguments :func:`path_roles` marked) before it runs,
    and return the context (:func:`freespace.core.atomic.inputs_protected`) in which no file it writes may
    replace an input: a file given (or found in a folder given), the same file through a symlink or a hard link,
    or a file of a data set folder (outside the command's own output folders in there).

    The output policy is checked here too, before the command starts (:func:`check_output_policy`).

    Raises:
        FreespaceInputError: an output file is an input, an output folder is an input data set folder, or a run
            folder holds an input checkpoint it would overwrite; an output that exists without ``--overwrite``.
    """
    from freespace.core.atomic import inputs_protected, is_input

    marked = [
        (a, a.path_role) for p in chosen_parsers(parser, args) for a in p._actions if getattr(a, "path_role", None)
    ]
    files: list[tuple[str, Path]] = []  # (option, file)
    trees: list[tuple[str, Path]] = []
    outputs: list[tuple[str, str, Path]] = []  # (option, role, path)
    for action, role in marked:
        option = action.option_strings[0] if action.option_strings else action.metavar or action.dest
        for value in _values(args, action.dest):
            if role == INPUT_TREE:
                if Path(value).is_dir():
                    trees.append((option, Path(value)))
            elif role.startswith("input"):
                files += [(option, f) for f in _input_files(role, value)]
            else:
                outputs.append((option, role, Path(value)))
    for option, role, out in outputs:
        for tree_option, tree in trees:
            if role != OUTPUT and out.resolve() == tree.resolve():
                raise FreespaceInputError(
                    f"{option} is the data set folder of {tree_option}: its files would mix with (and could "
                    f"overwrite) the data set's; choose another {option}",
                    out,
                )
        targets = [out] if role == OUTPUT else [out / name for name in RUN_FILES] if role == OUTPUT_RUN else []
        for target in targets:
            for input_option, f in files:
                if _same_file(target, f):
                    raise FreespaceInputError(
                        f"{option} would overwrite this input of {input_option}; choose another {option}", f
                    )
    protected = ([f for _, f in files], [t for _, t in trees], [out for _, role, out in outputs if role != OUTPUT])
    with inputs_protected(*protected):
        for option, role, out in outputs:
            if role == OUTPUT and is_input(out):
                raise FreespaceInputError(f"{option} would overwrite a file of an input data set", out)
        check_output_policy(args, [(role, out) for _, role, out in outputs])
    return inputs_protected(*protected)


def check_output_policy(args: argparse.Namespace, outputs: list[tuple[str, Path]]) -> None:
    """The output policy (docs/reliability.md), before any work: an output file or a folder the command writes
    whole must not hold anything yet, unless ``--overwrite`` (and then no input may be in it). A run folder
    (:data:`OUTPUT_RUN`) is checked by its training command once it knows its data sources
    (:func:`freespace.train.engine.check_run_folder`, before the data loads), per-input files
    (:data:`OUTPUT_FILES`) by their command, which knows their names.

    Raises:
        FreespaceInputError: naming the output, and the option that allows it.
    """
    from freespace.core.outputs import check_output_file, check_output_folder

    overwrite = bool(getattr(args, "overwrite", False))
    for role, out in outputs:
        if role == OUTPUT:
            check_output_file(out, overwrite)
        elif role == OUTPUT_DIR:
            check_output_folder(out, overwrite)
        elif role in (OUTPUT_FILES, OUTPUT_RUN) and out.exists() and not out.is_dir():
            raise FreespaceInputError("not a folder (a file); name a folder for the output", out)


def staged_output(path: str | Path | None, overwrite: bool) -> contextlib.AbstractContextManager[Path | None]:
    """The folder to write a whole-folder output into (``--report DIR``, ``--out DIR``): a temporary sibling that
    is renamed onto ``path`` when the block ends well, removed on an error or Ctrl-C
    (:func:`freespace.core.outputs.staged_folder`); None without ``path``."""
    from freespace.core.outputs import staged_folder

    return contextlib.nullcontext() if path is None else staged_folder(path, overwrite=overwrite)


def add_overwrite_option(parser: argparse.ArgumentParser, what: str = "the output folder") -> None:
    """``--overwrite``: replace ``what`` (a folder, or a file when ``what`` says so) whole when it holds anything
    (default: refuse it)."""
    is_file = what.endswith("file")
    kept = "" if is_file else "whole: nothing of its old content is kept; "
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help=f"replace {what} if it exists, {kept}default: refuse an existing one"
        + ("" if is_file else " (an empty folder is fine)"),
    )


def add_grid_options(parser: argparse.ArgumentParser) -> None:
    d = GridSpec()
    g = parser.add_argument_group("grid (sensor frame: x right, y down, z forward, metres)")
    g.add_argument(
        "--grid",
        metavar="FILE",
        help="grid spec as a JSON file with GridSpec's fields (a missing cell_depth is the paper's mean; default: "
        "the paper's grid, the flags below on top)",
    )
    g.add_argument("--x-range", nargs=2, type=float, metavar=("MIN", "MAX"), help=f"default {d.x_min} {d.x_max}")
    g.add_argument("--y-range", nargs=2, type=float, metavar=("MIN", "MAX"), help=f"default {d.y_min} {d.y_max}")
    g.add_argument("--z-range", nargs=2, type=float, metavar=("MIN", "MAX"), help=f"default {d.z_min} {d.z_max}")
    g.add_argument("--resolution", type=float, metavar="METRES", help=f"cell size, default {d.resolution} m")
    add_cell_depth_option(g)
    path_roles(g, grid=INPUT)


#: Channel 1 of the CGMs the commands make when no ``--cell-depth`` is given: each cell's nearest z, as in the barn
#: data sets (``freespace.synth.barn_dataset.BARN_SPEC``) and the shipped collision model, so that a map made by
#: ``cgm build`` is the map that model reads. GridSpec's own default, and that of a grid file without the field,
#: stays the paper's mean (the CGM file contract).
DEFAULT_CELL_DEPTH = "nearest"


def add_cell_depth_option(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--cell-depth nearest|mean``: what channel 1 of a CGM holds (GridSpec.cell_depth); the parsed value is
    None when not given, and the command then uses :data:`DEFAULT_CELL_DEPTH` (named in the help)."""
    from freespace.grid.spec import CELL_DEPTHS

    parser.add_argument(
        "--cell-depth",
        choices=CELL_DEPTHS,
        default=None,
        help="channel 1 per cell: nearest, the nearest (smallest) z of its points, or mean, their mean z (the "
        f"paper's CGM); default {DEFAULT_CELL_DEPTH}, as in barn data sets and the shipped collision model",
    )


def grid_from_args(args: argparse.Namespace) -> GridSpec:
    """GridSpec from --grid JSON (its cell_depth, the paper's mean where it has none) or
    :data:`DEFAULT_CELL_DEPTH`, then the range flags on top."""
    fields: dict[str, float | str] = {"cell_depth": DEFAULT_CELL_DEPTH}
    if args.grid:
        fields = dataclasses.asdict(read_settings_as(args.grid, GridSpec.from_dict, "grid spec"))
    for axis in ("x", "y", "z"):
        pair = getattr(args, f"{axis}_range")
        if pair is not None:
            fields[f"{axis}_min"], fields[f"{axis}_max"] = pair
    if args.resolution is not None:
        fields["resolution"] = args.resolution
    if args.cell_depth is not None:
        fields["cell_depth"] = args.cell_depth
    return GridSpec(**fields)


#: Suffixes of the road images that `drive segment | measure` and `depth predict` take from a folder.
IMAGE_SUFFIXES: tuple[str, ...] = (".jpg", ".jpeg", ".png", ".bmp", ".ppm", ".tif", ".tiff", ".webp")


def add_image_inputs(parser: argparse.ArgumentParser, videos: str | None = None) -> None:
    """The arguments ``IMAGE ...`` of a command that takes road images (files, or folders of them: see
    :data:`IMAGE_SUFFIXES`), marked :data:`INPUT_IMAGES`; ``videos``: the command takes videos too, and this is
    what it makes of one (the end of the help)."""
    what = "road images (or folders of them)"
    if videos is not None:
        what += f", or videos (.mp4, .mkv, .avi, .mov...: {videos})"
    parser.add_argument("images", nargs="+", metavar="IMAGE", help=what)
    path_roles(parser, images=INPUT_IMAGES)


def expand_inputs(inputs: list[str], suffixes: Iterable[str] | None = None) -> list[Path]:
    """Files as given, folders expanded to the files inside them with one of ``suffixes`` (sorted).

    ``suffixes`` defaults to the supported clouds and depth images. Missing files stay in the list: their reader
    reports them, one line each.

    Raises:
        FreespaceInputError: naming a folder that holds no file of those kinds (a wrong folder is a mistake to
            report, not an empty result).
    """
    if suffixes is None:
        from freespace.io import CLOUD_READERS, DEPTH_SUFFIXES

        suffixes = {*CLOUD_READERS, *DEPTH_SUFFIXES}
    suffixes = {s.lower() for s in suffixes}
    paths: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in suffixes)
            if not found:
                raise FreespaceInputError(
                    f"no input files in this folder (looked for {', '.join(sorted(suffixes))})", p
                )
            paths.extend(found)
        else:
            paths.append(p)
    return paths


def refuse_repeated_folders(roots: list[Path]) -> None:
    """Refuse a ``--data`` list that names one folder twice (its frames would count double), naming it."""
    seen: set[Path] = set()
    for r in roots:
        key = r.resolve()
        if key in seen:
            raise FreespaceInputError("--data names this folder twice: its frames would count double", r)
        seen.add(key)


def folders_with_split(
    roots: list[Path], split: str, has_split: Callable[[Path], bool], log: Callable[[str], None] | None
) -> list[Path]:
    """The ``--data`` folders that hold ``split`` (the validation split), saying on ``log`` which do not.

    Args:
        roots: the training folders, in order.
        split: the split's name (for the messages).
        has_split: whether a folder holds the split.
        log: where the messages go, or None (other torchrun processes).
    """
    found = [r for r in roots if has_split(r)]
    if log is not None:
        if not found:
            where = ", ".join(str(r) for r in roots)
            log(f"no {split!r} split in {where}: the checkpoint records the training loss only")
        else:
            for r in roots:
                if r not in found:
                    log(f"no {split!r} split in {r}: the other folders' are scored")
    return found


def load_training_folders(
    args: argparse.Namespace,
    load: Callable[[Path, str], Any],
    concat: Callable[[list[Any]], Any],
    has_val_split: Callable[[Path], bool],
    log: Callable[[str], None] | None,
    **about: Any,
) -> tuple[Any, Any | None, dict[str, Any]]:
    """(train, val or None, metadata) of a training command's ``--data`` folders (:func:`add_training_data`, with
    :func:`add_split_options`): the ``--split`` of each folder, read by ``load(folder, split)`` and joined by
    ``concat``, and the ``--val-split`` of those that have it (``has_val_split(folder)``; none with ``--no-val``),
    saying on ``log`` which do not. ``metadata["data"]`` records the folders, ``about`` (the data set format...),
    the splits and their frame counts.

    Raises:
        FreespaceInputError: a folder given twice; what ``load`` raises.
    """
    roots = [Path(d) for d in args.data]
    refuse_repeated_folders(roots)
    train = concat([load(r, args.split) for r in roots])
    with_val = [] if args.no_val else folders_with_split(roots, args.val_split, has_val_split, log)
    val = concat([load(r, args.val_split) for r in with_val]) if with_val else None
    data = {
        "root": str(roots[0]) if len(roots) == 1 else [str(r) for r in roots],
        **about,
        "split": args.split,
        "frames": len(train),
        "val_split": None if val is None else args.val_split,
        "val_frames": 0 if val is None else len(val),
    }
    return train, val, {"data": data}


def print_evaluation(args: argparse.Namespace, result: Any, doc: dict[str, Any] | None = None) -> None:
    """The end of an ``eval`` command: a note naming the report (with ``--report``), then ``result`` on stdout:
    one JSON object with ``--json`` (``doc``, by default ``result.to_dict()``), else ``result.to_text()``."""
    if args.report:
        note(f"report: {Path(args.report) / 'report.md'}")
    if args.json:
        print(json.dumps(result.to_dict() if doc is None else doc))
    else:
        print(result.to_text())


def add_depth_options(parser: argparse.ArgumentParser, default_note: str = "") -> None:
    """``--intrinsics``, ``--depth-encoding`` and ``--depth-scale``; ``default_note`` extends the intrinsics'
    default (e.g. what ``collision predict`` falls back to)."""
    from freespace.core.camera import PRESETS
    from freespace.io import DEPTH_ENCODINGS

    g = parser.add_argument_group("depth images (.png, .pgm)")
    g.add_argument(
        "--intrinsics",
        metavar="PRESET_OR_FILE",
        help=f"a preset ({', '.join(PRESETS)}) or a JSON file {{fx, fy, cx, cy[, width, height, depth_scale]}}; "
        f"default: <stem>.json or intrinsics.json beside the image{default_note}",
    )
    g.add_argument(
        "--depth-encoding",
        metavar="NAME",
        choices=sorted(DEPTH_ENCODINGS),
        help=f"how raw samples become metres: {', '.join(DEPTH_ENCODINGS)}; default z16 (mm) or the JSON's depth_scale",
    )
    g.add_argument(
        "--depth-scale",
        type=float,
        metavar="METRES",
        help="linear encoding: metres per unit (default: the encoding's own)",
    )
    path_roles(g, intrinsics=INPUT)


class CalibrationCameras:
    """The road camera of ``--calib`` for each image size: a camera preset, a calibration JSON or a KITTI .txt
    (:class:`~freespace.geometry.camera.CalibrationSource`), with a note on stderr naming the preset, and each time
    the calibration is fitted to another image size. ``drive measure`` and ``depth predict`` share it."""

    def __init__(self, calib: str) -> None:
        from freespace.geometry.camera import PRESETS, CalibrationSource

        self.source = CalibrationSource(calib)
        self.camera = self.source.camera
        if self.source.kind == "preset":
            note(f"note: --calib {calib}: {PRESETS[calib].summary}")

    def for_size(self, shape: tuple[int, int]) -> RoadCamera:
        """The camera for images of ``shape`` (H, W); FreespaceInputError naming the file when it cannot fit."""
        camera, fitted = self.source.fit(shape)
        if fitted is not None:
            note(f"note: {fitted}")
        return camera


def add_device_options(parser: argparse.ArgumentParser, threads_help: str = "torch CPU threads") -> None:
    """``--device`` (cpu, cuda, cuda:N) and ``--threads`` (read back by :func:`torch_device`)."""
    parser.add_argument("--device", metavar="DEVICE", help="cpu, cuda or cuda:N (default: cuda when there is one)")
    parser.add_argument("--threads", type=int, metavar="N", help=f"{threads_help} (default: torch's choice)")


def add_run_options(parser: argparse.ArgumentParser, init_help: str) -> None:
    """A training run's folder and how it starts: ``--out``, ``--init``, ``--resume``, ``--overwrite``,
    ``--stop-after``."""
    parser.add_argument(
        "--out",
        required=True,
        metavar="RUN_DIR",
        help="the checkpoint lands here: an absent or empty folder, made at the first checkpoint (required)",
    )
    parser.add_argument("--init", metavar="PATH", help=f"{init_help} (default: a fresh start)")
    parser.add_argument(
        "--resume", action="store_true", help="continue the run in RUN_DIR exactly (default: a fresh run)"
    )
    add_overwrite_option(parser, "RUN_DIR (an earlier run)")
    parser.add_argument(
        "--stop-after",
        type=int,
        metavar="N",
        help="stop with a checkpoint once N steps of the schedule are done (--resume goes on; for long runs in parts; "
        "default: the whole schedule)",
    )
    path_roles(parser, out=OUTPUT_RUN, init=INPUT)


def add_training_data(parser: argparse.ArgumentParser, help: str, required: bool = True) -> None:
    """``--data DIR [DIR ...]``: the data set folders a training command reads (all their files are inputs:
    :data:`INPUT_TREE`); ``help`` says what they hold."""
    parser.add_argument("--data", required=required, nargs="+", metavar="DIR", help=help)
    path_roles(parser, data=INPUT_TREE)


def add_split_options(parser: argparse.ArgumentParser, val_help: str) -> None:
    """``--split`` (the training split, default train), ``--val-split`` (the split scored at the end, default val;
    ``val_help`` says when it is) and ``--no-val``: the splits of :func:`add_training_data`'s folders."""
    parser.add_argument("--split", metavar="NAME", default="train", help="training split (default train)")
    parser.add_argument("--val-split", metavar="NAME", default="val", help=val_help)
    parser.add_argument("--no-val", action="store_true", help="do not score a validation split")


def add_seed_option(parser: argparse.ArgumentParser, help: str, **kwargs: Any) -> None:
    """``--seed SEED``, an integer (the command refuses one below 0: :func:`check_at_least`); ``help`` says what it
    seeds and its default, ``kwargs`` (``default``, ``required``) go to ``add_argument``."""
    parser.add_argument("--seed", type=int, metavar="SEED", help=help, **kwargs)


def run_options(args: argparse.Namespace) -> dict[str, Any]:
    """What :func:`add_run_options` gives (``--init``, ``--resume``, ``--overwrite``, ``--stop-after``), as the
    keyword arguments of a training function (``freespace.train.depth.train_depth``, ...)."""
    return {"init": args.init, "resume": args.resume, "overwrite": args.overwrite, "stop_after": args.stop_after}


def check_at_least(option: str, value: float | None, lo: float = 1) -> None:
    """Refuse an option's value below ``lo`` (None: not given, fine)."""
    if value is not None and value < lo:
        raise FreespaceInputError(f"{option} must be >= {lo}, got {value}")


def given(args: argparse.Namespace, *names: str) -> dict[str, Any]:
    """``{name: value}`` of the options ``names`` (argparse destinations) given on the command line (not None)."""
    return {name: getattr(args, name) for name in names if getattr(args, name) is not None}


def trained_line(architecture: str, result: Any, score: str, run_dir: str | Path) -> str:
    """The line a training command ends with: ``"<architecture>: i/n iterations, loss L<score>, checkpoint in
    <run_dir>/"`` of a run's result (``iteration``, ``max_iterations``, ``metrics["train_loss"]``)."""
    loss = result.metrics.get("train_loss")
    loss_text = "" if loss is None else f", loss {loss:.4f}"
    done = f"{result.iteration}/{result.max_iterations} iterations"
    return f"{architecture}: {done}{loss_text}{score}, checkpoint in {run_dir}/"


def note(line: str) -> None:
    """A line for the user on stderr (stdout stays for results and ``--json``), flushed at once."""
    print(line, file=sys.stderr, flush=True)


def checkpoint_or_shipped(checkpoint: str | None, shipped: str) -> str:
    """``checkpoint``, or the folder of the shipped model ``shipped`` (``drive/default``, ...) with a note on
    stderr saying so."""
    if checkpoint is not None:
        return checkpoint
    from freespace.models.variants import pretrained_path

    path = pretrained_path(shipped)
    note(f"note: no --checkpoint: the shipped model {shipped} ({path})")
    return str(path)


def torch_device(args: argparse.Namespace) -> Any:
    """The torch device of ``--device`` (cpu, cuda, cuda:N; default CUDA when there is one), after ``--threads``
    (torch's CPU threads) is applied.

    Raises:
        FreespaceInputError: ``--threads`` below 1, an unknown device, CUDA asked for where there is none.
    """
    import torch

    from freespace.train.engine import resolve_device

    check_at_least("--threads", args.threads)
    if args.threads:
        torch.set_num_threads(args.threads)
    return resolve_device(args.device)


def input_failed(path: Path, exc: Exception) -> None:
    """Report one input of many that could not be processed (the command goes on with the others): one
    ``freespace: error:`` line naming the file. A refusal of the machine (disk full, permission denied: a
    :class:`~freespace.core.errors.FreespaceEnvironmentError`) is raised again instead: the other inputs would
    fail the same way, and the command ends with exit 1."""
    from freespace.cli import error
    from freespace.core.errors import FreespaceEnvironmentError, environment_cause

    if isinstance(exc, FreespaceEnvironmentError) or environment_cause(exc):
        raise exc
    message = str(exc)
    error(message if str(path) in message else f"{path}: {message}")


class EachImage:
    """The images of a command that takes them one by one (``drive segment | measure``, ``depth predict``).

    Iterating over ``each(make)`` runs ``make(path)`` on every input (files, folders of images, as
    :func:`expand_inputs` gives them), writes the encoded outputs it returns to ``out/<stem><suffix>`` for the
    ``suffixes`` (nothing without ``out``) and yields ``(path, output paths, what make returned beside them)``.
    An input that fails (a :class:`~freespace.core.errors.FreespaceError`, or outputs that would collide with an
    earlier input's or overwrite the input itself) is reported in one line (:func:`input_failed`) and skipped.

    The output policy of per-input files: when it is made (before the command loads its model), an existing
    output of any input's name (of ``family``) refuses the command unless ``overwrite``; with it, an input's
    outputs of ``family`` that this run does not write are removed before its own are written. The folder ``out``
    is made if missing, and removed again if nothing landed in it.

    Args:
        inputs: the command's image arguments.
        out: the output folder, or None.
        suffixes: the outputs' names after the input's stem, e.g. ``(".png", "_overlay.png")``.
        overwrite: ``--overwrite``.
        family: every output name after a stem the command can write (its video outputs too); default
            ``suffixes``.

    Raises:
        FreespaceInputError: a folder of inputs holds no image; an output of an input's name exists and not
            ``overwrite``.
    """

    def __init__(
        self,
        inputs: list[str],
        out: Path | None,
        suffixes: tuple[str, ...],
        overwrite: bool = False,
        family: tuple[str, ...] = (),
    ) -> None:
        self.inputs, self.out, self.suffixes = inputs, out, suffixes
        self.overwrite, self.family = overwrite, tuple(dict.fromkeys((*suffixes, *family)))
        self.failed = 0
        self.done = 0
        self.paths = expand_inputs(inputs, IMAGE_SUFFIXES)
        if out is not None:
            refuse_existing_outputs(self.paths, out, self.family, overwrite)

    def _targets(self, path: Path, stems: set[str]) -> tuple[Path, ...]:
        if self.out is None:
            return ()
        if path.stem in stems:
            raise FreespaceInputError(f"another input is also named {path.stem!r}; its outputs would collide", path)
        from freespace.core.atomic import is_input

        targets = tuple(self.out / f"{path.stem}{suffix}" for suffix in self.suffixes)
        for t in targets:
            if is_input(t) or _same_file(t, path):
                raise FreespaceInputError(
                    f"an output of {path.name} would overwrite this input; choose another --out", t
                )
        return targets

    def each(
        self, make: Callable[[Path], tuple[tuple[bytes, ...], Any]]
    ) -> Iterator[tuple[Path, tuple[Path, ...], Any]]:
        """``(path, output paths, result)`` of each input that ``make`` (path -> (encoded outputs, result))
        processed, its outputs written."""
        from tqdm import tqdm

        from freespace.core.outputs import created_folder, remove_stale

        stems: set[str] = set()
        # a progress bar on stderr for several images (on a terminal only: disable=None)
        paths = tqdm(self.paths, unit="image", disable=None if len(self.paths) > 1 else True, leave=False)
        with created_folder(self.out) if self.out is not None else contextlib.nullcontext():
            for path in paths:
                try:
                    targets = self._targets(path, stems)
                    blobs, result = make(path)
                except FreespaceError as exc:
                    input_failed(path, exc)
                    self.failed += 1
                    continue
                stems.add(path.stem)
                if self.out is not None:
                    remove_stale(self.out / f"{path.stem}{s}" for s in self.family if s not in self.suffixes)
                write_outputs(targets, blobs)
                self.done += 1
                yield path, targets, result

    def exit_code(self) -> int:
        """The command's exit status once every input was taken: 2 when one failed, else 0.

        Raises:
            FreespaceInputError: there was no image at all.
        """
        from freespace.cli import EXIT_OK, EXIT_USAGE

        if self.done == 0 and self.failed == 0:
            raise FreespaceInputError("no images found", " ".join(self.inputs))
        return EXIT_USAGE if self.failed else EXIT_OK


def write_outputs(targets: Iterable[Path], blobs: Iterable[bytes]) -> None:
    """Write each encoded output to its file, each under a temporary name and then renamed; all or none: when one
    fails (or Ctrl-C comes between them), those written are removed again."""
    from freespace.core.atomic import atomic_write

    written: list[Path] = []
    try:
        for target, blob in zip(targets, blobs, strict=True):
            with atomic_write(target) as tmp:
                tmp.write_bytes(blob)
            written.append(target)
    except BaseException:
        for w in written:
            w.unlink(missing_ok=True)
        raise


def refuse_existing_outputs(
    paths: Iterable[Path],
    out: Path,
    family: Iterable[str],
    overwrite: bool,
    stem: Callable[[Path], str] = lambda p: p.stem,
) -> None:
    """Refuse, before anything is written, an existing output ``out/<stem><suffix>`` of one of the inputs
    ``paths`` for any suffix of ``family`` (unless ``overwrite``); an input itself is no output (a depth image
    ``x.png`` beside its ``x.cgm.npz``).

    Raises:
        FreespaceInputError: naming the file and ``--overwrite``.
    """
    from freespace.core.atomic import is_input
    from freespace.core.outputs import refuse_existing

    suffixes = tuple(family)
    outputs = (out / f"{stem(p)}{s}" for p in paths for s in suffixes)
    refuse_existing((t for t in outputs if os.path.lexists(t) and not is_input(t)), overwrite)  # inputs: marked


def add_overwrite_files_option(parser: argparse.ArgumentParser) -> None:
    """``--overwrite`` of a command writing per-input files: replace an input's outputs, and remove those of its
    name this run does not write (default: refuse existing ones)."""
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace existing outputs of an input's name, and remove the outputs of its name this run does not "
        "write (a picture without --plot now); default: refuse to write over any",
    )
