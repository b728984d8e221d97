"""The command line's error path under random argument vectors and random file contents: every run ends with exit
0 or 2, a refusal is ``freespace: error:`` lines only (one per input that failed; one for a single input), and
nothing ever escapes as a traceback (docs/reliability.md, "Errors and exit codes").

Commands: ``cgm build``, ``cgm info``, ``collision predict`` (quick ones: an example takes tens of milliseconds).
Argument vectors are drawn from each command's own options and a pool of hostile values (NaN, 10^400, negative
counts, missing, empty, nested and too-long paths, a path under a file, a folder for a file); files from damaged
versions of valid clouds, depth images, CGM files, grid specs and intrinsics (tests/_fuzzing.py: the fast profile
in every run, the long one with ``-m fuzz`` or ``FREESPACE_FUZZ=long``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import strategies as st
from PIL import Image

from _fuzzing import damaged_bytes, damaged_text, fuzz
from freespace.cli import build_parser, main
from freespace.grid import GridSpec, collision_grid_map, save_cgm

pytestmark = pytest.mark.usefixtures("one_torch_thread")

#: Lines a command may write to stderr beside its refusals.
NOTES = ("note:", "freespace: note:")


def _cloud_ply(path: Path, n: int = 300) -> Path:
    pts = np.random.default_rng(1).uniform([-0.7, -0.4, 0.2], [0.7, 0.4, 1.9], (n, 3)).astype("<f4")
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n"
    path.write_bytes((header + "property float z\nend_header\n").encode() + pts.tobytes())
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """Valid inputs of each kind (the seeds of the damage), a checkpoint, and hostile paths."""
    root = tmp_path_factory.mktemp("cli-fuzz")
    cloud = _cloud_ply(root / "cloud.ply")
    pts = np.random.default_rng(2).uniform([-0.5, -0.3, 0.3], [0.5, 0.3, 1.5], (200, 3))
    ascii_ply = root / "ascii.ply"
    ascii_ply.write_text(
        "ply\nformat ascii 1.0\nelement vertex 200\nproperty float x\nproperty float y\nproperty float z\n"
        "end_header\n" + "".join(f"{x:.4f} {y:.4f} {z:.4f}\n" for x, y, z in pts)
    )
    pcd = root / "cloud.pcd"
    pcd.write_text(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 200\nHEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 200\nDATA ascii\n" + "".join(f"{x:.4f} {y:.4f} {z:.4f}\n" for x, y, z in pts)
    )
    npy = root / "cloud.npy"
    np.save(npy, pts.astype(np.float32))
    npz = root / "cloud.npz"
    np.savez_compressed(npz, points=pts.astype(np.float32))
    spec = GridSpec()
    cgm = save_cgm(root / "frame.cgm.npz", collision_grid_map(pts, spec), spec)
    depth = root / "depth.png"
    Image.fromarray(np.full((48, 64), 1200, np.uint16)).save(depth)
    grid = root / "grid.json"
    grid.write_text(json.dumps(GridSpec(resolution=0.02).to_dict()))
    intrinsics = root / "intrinsics.json"
    intrinsics.write_text(json.dumps({"fx": 60.0, "fy": 60.0, "cx": 31.5, "cy": 23.5, "width": 64, "height": 48}))
    (root / "empty.ply").write_bytes(b"")
    (root / "folder").mkdir()
    (root / "regular.txt").write_text("a file")
    (root / "deep.json").write_text("[" * 5000 + "]" * 5000)
    barn = root / "barn"
    assert main(["barn", "generate", "--per-class", "2", "--seed", "1", "--out", str(barn)]) == 0
    run = root / "run"
    argv = ["collision", "train", "--model", "cgmnet", "--epochs", "1", "--hidden", "8", "--data", str(barn)]
    assert main([*argv, "--out", str(run)]) == 0
    return {
        "root": root, "cloud.ply": cloud, "ascii.ply": ascii_ply, "cloud.pcd": pcd, "cloud.npy": npy,
        "cloud.npz": npz, "frame.cgm.npz": cgm, "depth.png": depth, "grid.json": grid, "intrinsics.json": intrinsics,
        "run": run,
    }  # fmt: skip


def _values(files: dict[str, Path]) -> list[str]:
    root = files["root"]
    return [
        "", "-1", "0", "1", "0.02", "2.5", "-3", "nan", "inf", "-inf", "1e400", "9" * 30, "abc", "x,y", "--",
        "mean", "nearest", "z16", "tum", "primesense", "torch", "native", "native-int8", "gpu",
        str(root / "empty.ply"), str(root / "folder"), str(root / "regular.txt" / "sub"), str(root / "missing.ply"),
        str(root / "deep.json"), str(root / ("n" * 300)), str(root / "/".join(["d" * 200] * 22)),
        *(str(p) for k, p in files.items() if k not in ("root",)),
    ]  # fmt: skip


#: The commands fuzzed, with what each always gets (an output folder is added fresh per example for cgm build).
COMMANDS = {
    "cgm build": ["cgm", "build"],
    "cgm info": ["cgm", "info"],
    "collision predict": ["collision", "predict", "--checkpoint", "RUN"],
}


def _options(names: list[str]) -> list[str]:
    """The option strings of the subcommand ``names`` ("cgm", "build")."""
    parser = build_parser()
    for name in names:
        parser = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
    return sorted({s for a in parser._actions for s in a.option_strings if s not in ("-h", "--help", "--realsense")})


def _run(argv: list[str], capsys) -> tuple[int, str]:
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: a bad option (2) or --help (0)
        code = exc.code if isinstance(exc.code, int) else 2
    return code, capsys.readouterr().err


def _check(code: int, err: str, inputs: int) -> None:
    assert "Traceback" not in err, err
    assert code in (0, 2), (code, err)
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(NOTES)]
    assert all(ln.startswith("freespace: error: ") for ln in lines), err
    if code == 2:
        assert 1 <= len(lines) <= max(1, inputs), err
    else:
        assert lines == [], err


@fuzz("files", "capsys", data=st.data(), which=st.sampled_from(sorted(COMMANDS)))
def _random_arguments(files, capsys, data, which) -> None:
    command = [str(files["run"]) if a == "RUN" else a for a in COMMANDS[which]]
    tokens = st.sampled_from(_options(COMMANDS[which][:2]) + _values(files))
    argv = [*command, *data.draw(st.lists(tokens, max_size=8), label="argv")]
    out = Path(tempfile.mkdtemp(dir=files["root"]))
    try:
        if which == "cgm build" and data.draw(st.booleans(), label="with --out"):
            argv += ["--out", str(out / "o")]
        code, err = _run(argv, capsys)
        _check(code, err, inputs=len(argv))
    finally:
        shutil.rmtree(out, ignore_errors=True)


test_random_arguments, test_random_arguments_long = _random_arguments

#: (seed file, how a damaged copy named <name> is used: argv)
CONTENTS = {
    "cloud.ply": lambda f, o, run: ["cgm", "build", str(f), "--out", str(o)],
    "ascii.ply": lambda f, o, run: ["collision", "predict", "--checkpoint", str(run), str(f)],
    "cloud.pcd": lambda f, o, run: ["cgm", "build", str(f), "--out", str(o)],
    "cloud.npy": lambda f, o, run: ["cgm", "build", str(f), "--out", str(o)],
    "cloud.npz": lambda f, o, run: ["collision", "predict", "--checkpoint", str(run), str(f)],
    "frame.cgm.npz": lambda f, o, run: ["cgm", "info", str(f)],
    "depth.png": lambda f, o, run: ["cgm", "build", str(f), "--intrinsics", "primesense", "--out", str(o)],
    "grid.json": lambda f, o, run: ["cgm", "build", str(f.parent / "seed.ply"), "--grid", str(f), "--out", str(o)],
    "intrinsics.json": lambda f, o, run: ["cgm", "build", str(f.parent / "seed.png"), "--intrinsics", str(f),
        "--out", str(o)],
}  # fmt: skip


@fuzz("files", "capsys", data=st.data(), seed=st.sampled_from(sorted(CONTENTS)))
def _random_file_contents(files, capsys, data, seed) -> None:
    source = files[seed]
    folder = Path(tempfile.mkdtemp(dir=files["root"]))
    try:
        target = folder / source.name
        if source.suffix == ".json" and data.draw(st.booleans(), label="as JSON"):
            target.write_text(damaged_text(data, json.loads(source.read_text())))
        elif data.draw(st.integers(0, 9), label="random bytes") == 0:
            target.write_bytes(data.draw(st.binary(max_size=512), label="bytes"))
        else:
            target.write_bytes(damaged_bytes(data, source.read_bytes()))
        shutil.copy(files["cloud.ply"], folder / "seed.ply")
        shutil.copy(files["depth.png"], folder / "seed.png")
        code, err = _run(CONTENTS[seed](target, folder / "out", files["run"]), capsys)
        _check(code, err, inputs=1)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


test_random_file_contents, test_random_file_contents_long = _random_file_contents
