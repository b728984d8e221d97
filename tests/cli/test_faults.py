"""Fault injection through the command line: every refusal is one line naming the file, exit 2 for a user mistake,
1 for the machine's refusal, no traceback, no partial output (docs/reliability.md, "Errors and exit codes").

Faults: names over NAME_MAX and paths over PATH_MAX (inputs, --out, --checkpoint, settings files); --out under a
regular file; settings files nested 5,000 deep through every option that reads one; a file size limit (EFBIG,
``ulimit -f``) for a writer of each kind; permissions (root held to them by dropping its bypass capability); a
full and a read-only file system (a small tmpfs, where mounting is allowed); symbolic link loops, corrupt CGM
files.
"""

from __future__ import annotations

import errno
import os
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from _faults import leftovers, mounted_tmpfs, permission_bits_hold, run_cli, temporary_files
from _helpers import TINY_DEEPLAB_TOML
from freespace.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")

LONG_NAME = "n" * 300  # over NAME_MAX (255 on every file system here)
LONG_PATH = "/".join(["d" * 200] * 25)  # 5,024 bytes: over PATH_MAX (4,096)


def _ply(path: Path, n: int = 2000, seed: int = 0) -> Path:
    """A binary PLY of ``n`` points in front of the sensor (inside the default grid)."""
    pts = np.random.default_rng(seed).uniform([-0.7, -0.4, 0.2], [0.7, 0.4, 1.9], (n, 3)).astype("<f4")
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n"
    header += "property float x\nproperty float y\nproperty float z\nend_header\n"
    path.write_bytes(header.encode() + pts.tobytes())
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, road_sim) -> dict[str, Path]:
    """A cloud, a depth image, a road image and its calibration, a barn data set, a rule run, and settings
    files nested 5,000 deep (a JSON array, a JSON object, a TOML array)."""
    root = tmp_path_factory.mktemp("inputs")
    depth = root / "depth.png"
    Image.fromarray(np.full((48, 64), 1500, np.uint16)).save(depth)
    barn = root / "barn"
    assert main(["barn", "generate", "--per-class", "3", "--seed", "1", "--out", str(barn)]) == 0
    rule = root / "rule_run"
    assert main(["collision", "train", "--model", "rule", "--data", str(barn), "--out", str(rule)]) == 0
    seg = root / "seg_run"
    config = root / "tiny.toml"
    config.write_text("iterations = 1\nbatch_size = 2\nworkers = 0\n" + TINY_DEEPLAB_TOML)
    argv = ["drive", "train", "--config", str(config), "--data", str(road_sim), "--no-val", "--out", str(seg)]
    assert main(argv) == 0
    cgmnet = root / "cgmnet_run"
    argv = ["collision", "train", "--model", "cgmnet", "--epochs", "1", "--hidden", "8", "--data", str(barn)]
    assert main([*argv, "--out", str(cgmnet)]) == 0
    (root / "deep.json").write_text("[" * 5000 + "]" * 5000)
    (root / "deepobj.json").write_text('{"a":' * 5000 + "1" + "}" * 5000)
    (root / "deep.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    image = next((road_sim / "images" / "100k" / "train").glob("*.jpg"))
    return {
        "root": root,
        "cloud": _ply(root / "a.ply"),
        "depth": depth,
        "image": image,
        "calib": road_sim / "calib" / "train" / f"{image.stem}.json",
        "barn": barn,
        "rule": rule,
        "cgmnet": cgmnet,
        "seg": seg,
        "roads": road_sim,
    }


def _one_error(capsys, code_got: int, code: int, *words: str) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("freespace: error:")]
    others = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("freespace: ", "note:"))]
    assert code_got == code, err
    assert len(lines) == 1 and not others, err
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


# ------------------------------------------------------------------------------------ names and paths too long

#: (id, argv with X for the bad path and O for a fresh output folder)
PATH_ARGS = [
    ("cgm build input", ["cgm", "build", "X", "--out", "O"]),
    ("cgm info input", ["cgm", "info", "X"]),
    ("collision predict input", ["collision", "predict", "X"]),
    ("drive measure input", ["drive", "measure", "X", "--calib", "sim"]),
    ("drive segment input", ["drive", "segment", "X", "--out", "O"]),
    ("cgm build --out", ["cgm", "build", "{cloud}", "--out", "X"]),
    ("barn generate --out", ["barn", "generate", "--per-class", "1", "--seed", "1", "--out", "X"]),
    ("drive generate --out", ["drive", "generate", "--n", "1", "--out", "X"]),
    ("collision train --out", ["collision", "train", "--model", "rule", "--data", "{barn}", "--out", "X"]),
    ("drive measure --out", ["drive", "measure", "{image}", "--calib", "{calib}", "--out", "X"]),
    ("collision eval --report", ["collision", "eval", "--data", "{barn}", "--report", "X"]),
    ("export --out", ["export", "onnx", "--checkpoint", "{rule}", "--out", "X"]),
    ("collision eval --checkpoint", ["collision", "eval", "--checkpoint", "X", "--data", "{barn}"]),
    ("collision predict --checkpoint", ["collision", "predict", "--checkpoint", "X", "{cloud}"]),
    ("drive measure --checkpoint", ["drive", "measure", "{image}", "--calib", "{calib}", "--checkpoint", "X"]),
    ("drive eval --checkpoint", ["drive", "eval", "--checkpoint", "X", "--data", "{roads}"]),
    ("export --checkpoint", ["export", "onnx", "--checkpoint", "X", "--out", "O/m.onnx"]),
    ("--grid", ["cgm", "build", "{cloud}", "--grid", "X", "--out", "O"]),
    ("--intrinsics", ["cgm", "build", "{depth}", "--intrinsics", "X", "--out", "O"]),
    ("--calib", ["drive", "measure", "{image}", "--calib", "X"]),
    ("--config", ["collision", "train", "--model", "cgmnet", "--data", "{barn}", "--config", "X", "--out", "O"]),
    ("--data", ["collision", "eval", "--data", "X"]),
]


def _argv(template: list[str], inputs: dict[str, Path], bad: str, out: Path) -> list[str]:
    names = {k: str(v) for k, v in inputs.items()}
    return [bad if a == "X" else a.replace("O", str(out)) if a.startswith("O") else a.format(**names) for a in template]


@pytest.mark.parametrize("kind", ["name", "path"])
@pytest.mark.parametrize("template", [t for _, t in PATH_ARGS], ids=[i for i, _ in PATH_ARGS])
def test_a_name_or_path_too_long_is_one_line_exit_2(inputs, tmp_path, capsys, template, kind):
    bad = str(tmp_path / (LONG_NAME + ".json")) if kind == "name" else str(tmp_path / LONG_PATH / "x.json")
    line = _one_error(capsys, main(_argv(template, inputs, bad, tmp_path / "out")), 2)
    assert ("NAME_MAX" if kind == "name" else "PATH_MAX") in line and bad[:60] in line
    assert len(line) < 400  # the path is shown by its head and tail
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------- --out under a file

OUT_UNDER_FILE = [
    ("cgm build", ["cgm", "build", "{cloud}", "--out", "X"]),
    ("barn generate", ["barn", "generate", "--per-class", "1", "--seed", "1", "--out", "X"]),
    ("drive generate", ["drive", "generate", "--n", "1", "--out", "X"]),
    ("collision train", ["collision", "train", "--model", "rule", "--data", "{barn}", "--out", "X"]),
    ("drive measure", ["drive", "measure", "{image}", "--calib", "{calib}", "--out", "X"]),
    ("collision eval --report", ["collision", "eval", "--checkpoint", "{rule}", "--data", "{barn}", "--report", "X"]),
    ("export", ["export", "onnx", "--checkpoint", "{cgmnet}", "--out", "X"]),
]


@pytest.mark.parametrize("template", [t for _, t in OUT_UNDER_FILE], ids=[i for i, _ in OUT_UNDER_FILE])
def test_an_output_under_a_regular_file_is_one_line_exit_2(inputs, tmp_path, capsys, template):
    regular = tmp_path / "notes.txt"
    regular.write_text("a file, not a folder")
    bad = str(regular / "sub" / ("m.onnx" if "export" in template else "out"))
    _one_error(capsys, main(_argv(template, inputs, bad, tmp_path / "unused")), 2, "notes.txt")
    assert regular.read_text() == "a file, not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


# ------------------------------------------------------------------------------------- nesting 5,000 deep

#: (id, argv with D for the deep file, the file named in the refusal): every option that reads a settings file.
DEEP = [
    ("--grid", ["cgm", "build", "{cloud}", "--grid", "D.json", "--out", "O"]),
    ("--intrinsics", ["cgm", "build", "{depth}", "--intrinsics", "D.json", "--out", "O"]),
    ("--calib", ["drive", "measure", "{image}", "--calib", "D.json"]),
    ("collision --config json", ["collision", "train", "--model", "cgmnet", "--data", "{barn}", "--config",
        "D.json", "--out", "O"]),
    ("collision --config toml", ["collision", "train", "--model", "cgmnet", "--data", "{barn}", "--config",
        "D.toml", "--out", "O"]),
    ("drive train --config json", ["drive", "train", "--config", "D.json", "--data", "{roads}", "--out", "O"]),
    ("drive train --config toml", ["drive", "train", "--config", "D.toml", "--data", "{roads}", "--out", "O"]),
    ("depth train --config toml", ["depth", "train", "--config", "D.toml", "--data", "{roads}", "--out", "O"]),
    ("drive generate --config", ["drive", "generate", "--n", "1", "--config", "D.toml", "--out", "O"]),
]  # fmt: skip


@pytest.mark.parametrize("shape", ["array", "object"])
@pytest.mark.parametrize("template", [t for _, t in DEEP], ids=[i for i, _ in DEEP])
def test_settings_nested_5000_deep_are_one_line_exit_2(inputs, tmp_path, capsys, template, shape):
    suffix = next(a for a in template if a.startswith("D."))[1:]
    deep = tmp_path / f"deep{suffix}"
    if suffix == ".toml":
        deep.write_text(
            "a = " + "[" * 5000 + "]" * 5000 + "\n" if shape == "array" else "a = " + "{b = " * 5000 + "1" + "}" * 5000
        )
    else:
        deep.write_text("[" * 5000 + "]" * 5000 if shape == "array" else '{"a":' * 5000 + "1" + "}" * 5000)
    argv = [str(deep) if a.startswith("D.") else a for a in _argv(template, inputs, "", tmp_path / "out")]
    _one_error(capsys, main(argv), 2, deep.name, "nested")
    assert not (tmp_path / "out").exists()


def _deep_copy(src: Path, dst: Path, name: str) -> Path:
    shutil.copytree(src, dst)
    (dst / name).write_text('{"a":' * 5000 + "1" + "}" * 5000)
    return dst


@pytest.mark.parametrize(
    ("what", "argv"),
    [
        ("model.json", lambda d, i: ["collision", "eval", "--checkpoint", str(d), "--data", str(i["barn"])]),
        ("model.json", lambda d, i: ["collision", "predict", "--checkpoint", str(d), str(i["cloud"])]),
        ("model.json", lambda d, i: ["drive", "measure", str(i["image"]), "--calib", "sim", "--checkpoint", str(d)]),
        ("model.json", lambda d, i: ["drive", "eval", "--checkpoint", str(d), "--data", str(i["roads"])]),
        ("model.json", lambda d, i: ["export", "onnx", "--checkpoint", str(d), "--out", str(d.parent / "m.onnx")]),
        ("rule.json", lambda d, i: ["collision", "eval", "--checkpoint", str(d), "--data", str(i["barn"])]),
        ("card.json", lambda d, i: ["collision", "eval", "--data", str(d)]),
        (
            "bdd100k_labels_images_val.json",
            lambda d, i: ["drive", "eval", "--checkpoint", str(i["seg"]), "--data", str(d)],
        ),
        (
            "card.json",
            lambda d, i: ["collision", "train", "--model", "rule", "--data", str(d), "--out", str(d.parent / "run")],
        ),
    ],
    ids=[
        "collision eval",
        "collision predict",
        "drive measure",
        "drive eval",
        "export",
        "rule",
        "eval card",
        "labels",
        "train card",
    ],
)
def test_checkpoint_and_data_set_cards_nested_5000_deep(inputs, tmp_path, capsys, what, argv):
    if what == "card.json":
        folder = _deep_copy(inputs["barn"], tmp_path / "barn", what)
    elif what.startswith("bdd100k"):
        folder = _deep_copy(inputs["roads"], tmp_path / "roads", f"labels/{what}")
    elif what == "rule.json":
        folder = _deep_copy(inputs["rule"], tmp_path / "run", what)
    else:
        folder = tmp_path / "run"
        folder.mkdir()
        (folder / "model.json").write_text('{"a":' * 5000 + "1" + "}" * 5000)
        (folder / "model.safetensors").write_bytes(struct.pack("<Q", 2) + b"{}")
    _one_error(capsys, main(argv(folder, inputs)), 2, what, "nested")


# ------------------------------------------------------------------------------------ corrupt and looping inputs


def test_a_symbolic_link_loop_says_so(inputs, tmp_path, capsys):
    loop = tmp_path / "loop.ply"
    loop.symlink_to(loop)
    _one_error(capsys, main(["cgm", "info", str(loop)]), 2, "loop.ply", "symbolic link loop")
    _one_error(capsys, main(["cgm", "build", str(loop), "--out", str(tmp_path / "o")]), 2, "symbolic link loop")


@pytest.mark.parametrize("damage", ["truncated", "garbage", "not a zip", "empty"])
def test_cgm_info_on_a_corrupt_file_is_one_line(inputs, tmp_path, capsys, damage):
    good = tmp_path / "good"
    assert main(["cgm", "build", str(inputs["cloud"]), "--out", str(good)]) == 0
    data = (good / "a.cgm.npz").read_bytes()
    bad = tmp_path / "bad.cgm.npz"
    rng = np.random.default_rng(0)
    bad.write_bytes(
        {
            "truncated": data[: len(data) // 2],
            "garbage": data[:200] + rng.bytes(len(data) - 400) + data[-200:],
            "not a zip": b"this is not an archive\n" * 40,
            "empty": b"",
        }[damage]
    )
    capsys.readouterr()
    _one_error(capsys, main(["cgm", "info", str(bad)]), 2, "bad.cgm.npz")


# --------------------------------------------------------------------------------------- EFBIG: ulimit -f

#: (id, argv with O for the output, the file size limit in bytes, the output that fails): a writer of each kind.
EFBIG = [
    ("cgm build (per-input files)", ["cgm", "build", "{cloud}", "--out", "O"], 4096),
    ("barn generate (a data set)", ["barn", "generate", "--per-class", "2", "--seed", "1", "--out", "O"], 16384),
    ("collision train (a checkpoint)", ["collision", "train", "--model", "cgmnet", "--epochs", "1", "--threads", "1",
        "--data", "{barn}", "--out", "O"], 65536),
    ("drive measure --out", ["drive", "measure", "{image}", "--calib", "{calib}", "--out", "O"], 4096),
]  # fmt: skip


@pytest.mark.parametrize(("template", "limit"), [c[1:] for c in EFBIG], ids=[c[0] for c in EFBIG])
def test_a_write_past_the_file_size_limit_is_one_line_exit_1(inputs, tmp_path, template, limit):
    out = tmp_path / "out"
    result = run_cli(_argv(template, inputs, "", out), fsize=limit)
    line = result.refused(1, "File too large", "ulimit -f")
    assert ".partial-" not in line and f"{out}/" in line  # the output's own name, not its temporary one
    assert leftovers(out) == [] and temporary_files(tmp_path) == []


# --------------------------------------------------------------------------------------------- permissions


@pytest.fixture
def strict(tmp_path):
    """Permission bits bind the commands run (:func:`_faults.permission_bits_hold`); modes restored after."""
    permission_bits_hold()
    yield
    for p in [tmp_path, *tmp_path.rglob("*")]:
        if not p.is_symlink():
            p.chmod(0o755 if p.is_dir() else 0o644)


@pytest.mark.usefixtures("strict")
def test_an_output_folder_without_write_permission_is_exit_1(inputs, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    result = run_cli(["cgm", "build", str(inputs["cloud"]), "--out", str(locked)], strict_permissions=True)
    result.refused(1, "locked", "not allowed by the permissions", "Permission denied")
    result = run_cli(["barn", "generate", "--per-class", "1", "--seed", "1", "--out", str(locked / "barn")],
                     strict_permissions=True)  # fmt: skip
    result.refused(1, "locked", "Permission denied")
    assert list(locked.iterdir()) == []


@pytest.mark.usefixtures("strict")
def test_an_unreadable_input_is_exit_1(inputs, tmp_path):
    cloud = Path(shutil.copy(inputs["cloud"], tmp_path / "secret.ply"))
    config = tmp_path / "secret.toml"
    config.write_text("epochs = 1\n")
    assert main(["cgm", "build", str(cloud), "--out", str(tmp_path / "cgms")]) == 0
    cgm = tmp_path / "cgms" / "secret.cgm.npz"
    for p in (cloud, config, cgm):
        p.chmod(0)
    run_cli(["cgm", "info", str(cgm), str(cgm)], strict_permissions=True).refused(1, "secret.cgm.npz", "Permission")
    run_cli(["cgm", "build", str(cloud), "--out", str(tmp_path / "o")], strict_permissions=True).refused(
        1, "secret.ply", "Permission denied"
    )
    run_cli(
        ["collision", "train", "--model", "cgmnet", "--data", str(inputs["barn"]), "--config", str(config),
         "--out", str(tmp_path / "run")],
        strict_permissions=True,
    ).refused(1, "secret.toml", "Permission denied")  # fmt: skip
    assert not (tmp_path / "o").exists() and not (tmp_path / "run").exists()


# ------------------------------------------------------------------------------ a full, a read-only file system


def test_a_full_disk_is_one_line_exit_1(inputs, tmp_path, capsys):
    with mounted_tmpfs(tmp_path / "small", "size=64k") as small:
        out = small / "barn"
        code = main(["barn", "generate", "--per-class", "3", "--seed", "1", "--out", str(out)])
        _one_error(capsys, code, 1, "the disk is full", os.strerror(errno.ENOSPC))
        assert leftovers(out) == [] and list(small.iterdir()) == []


def test_a_read_only_file_system_is_one_line_exit_1(inputs, tmp_path, capsys):
    with mounted_tmpfs(tmp_path / "ro", "ro,size=64k") as ro:
        code = main(["cgm", "build", str(inputs["cloud"]), "--out", str(ro / "cgms")])
        _one_error(capsys, code, 1, "read-only", os.strerror(errno.EROFS))
        code = main(["collision", "train", "--model", "rule", "--data", str(inputs["barn"]), "--out", str(ro / "r")])
        _one_error(capsys, code, 1, "read-only")
