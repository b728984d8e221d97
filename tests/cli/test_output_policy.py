"""One output policy for every command that writes (docs/reliability.md, "Output policy"): an existing output is
refused unless --overwrite, which replaces it whole; a training run continues only with --resume; a data set or a
report appears whole or not at all, also when the command is interrupted or killed; no empty folder is left."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from safetensors.torch import load_file

from _helpers import error_lines
from freespace.cli import build_parser, main
from freespace.cli.options import OUTPUT, OUTPUT_DIR, OUTPUT_FILES, OUTPUT_RUN, EachImage
from freespace.cli.reference import walk_parsers
from freespace.core.errors import FreespaceInputError
from freespace.core.outputs import UNFINISHED
from freespace.io import write_ply
from freespace.io.barn import load_barn_dataset
from freespace.synth.barn_dataset import generate_barn_dataset

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _tree(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (hidden ones too) by relative path, with its SHA-256."""
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _earlier(folder: Path, *names: str) -> Path:
    """A folder holding an earlier output: ``names`` (default a stale file)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in names or ("stale.txt",):
        (folder / name).write_text(f"{name} of an earlier run")
    return folder


@pytest.fixture(scope="module")
def barn(tmp_path_factory) -> Path:
    return generate_barn_dataset(tmp_path_factory.mktemp("barn") / "set", per_class=4, seed=11, progress=False)


@pytest.fixture(scope="module")
def cgmnet_run(barn, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "cgmnet"
    argv = ["collision", "train", "--model", "cgmnet", "--data", str(barn), "--out", str(out), "--epochs", "1"]
    assert main([*argv, "--hidden", "8", "--batch-size", "4"]) == 0
    return out


def _image(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((48, 64, 3), 90, np.uint8)).save(path)
    return path


def _cloud(path: Path) -> Path:
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.7, 0.7, 500), rng.uniform(-0.4, 0.4, 500), rng.uniform(0.2, 1.9, 500)])
    write_ply(path, pts.astype(np.float32))
    return path


# --------------------------------------------------------------------------------------------------- refused


#: (name, argv of (tmp_path, barn data set), the output that already holds something, what the line names)
REFUSED = [
    ("barn generate", lambda t, b: ["barn", "generate", "--per-class", "1", "--seed", "0", "--out",
                                    str(_earlier(t / "o"))], "o", "--overwrite"),
    ("barn generate --generator mesh", lambda t, b: ["barn", "generate", "--generator", "mesh", "--per-class", "1",
                                                     "--seed", "0", "--out", str(_earlier(t / "o"))], "o",
     "--overwrite"),
    ("drive generate", lambda t, b: ["drive", "generate", "--n", "1", "--out", str(_earlier(t / "o"))], "o",
     "--overwrite"),
    ("collision train over a run", lambda t, b: ["collision", "train", "--model", "rule", "--data", str(b), "--out",
                                                 str(_earlier(t / "o", "model.json"))], "o", "--resume"),
    ("collision train into a full folder", lambda t, b: ["collision", "train", "--model", "cgmnet", "--data", str(b),
                                                         "--out", str(_earlier(t / "o"))], "o", "--overwrite"),
    ("drive train", lambda t, b: ["drive", "train", "--data", str(t), "--out", str(_earlier(t / "o", "model.json"))],
     "o", "--resume"),
    ("depth train", lambda t, b: ["depth", "train", "--data", str(t), "--out", str(_earlier(t / "o"))], "o",
     "--overwrite"),
    ("collision eval --report", lambda t, b: ["collision", "eval", "--data", str(b), "--report",
                                              str(_earlier(t / "o"))], "o", "--overwrite"),
    ("collision robustness --out", lambda t, b: ["collision", "robustness", "--checkpoint", str(t / "none"),
                                                 "--out", str(_earlier(t / "o"))], "o", "--overwrite"),
    ("drive eval --report", lambda t, b: ["drive", "eval", "--checkpoint", str(t / "none"), "--data", str(t),
                                          "--report", str(_earlier(t / "o"))], "o", "--overwrite"),
    ("depth eval --report", lambda t, b: ["depth", "eval", "--checkpoint", str(t / "none"), "--data", str(t),
                                          "--report", str(_earlier(t / "o"))], "o", "--overwrite"),
    ("cgm build: its map", lambda t, b: ["cgm", "build", str(_cloud(t / "in" / "a.ply")), "--out",
                                         str(_earlier(t / "o", "a.cgm.npz"))], "o/a.cgm.npz", "--overwrite"),
    ("cgm build: an old picture of its name", lambda t, b: ["cgm", "build", str(_cloud(t / "in" / "a.ply")), "--out",
                                                            str(_earlier(t / "o", "a.png"))], "o/a.png",
     "--overwrite"),
    ("drive segment", lambda t, b: ["drive", "segment", str(_image(t / "in" / "a.jpg")), "--out",
                                    str(_earlier(t / "o", "a_overlay.png"))], "o/a_overlay.png", "--overwrite"),
    ("drive segment: a video's outputs of its name", lambda t, b: ["drive", "segment", str(_image(t / "in" / "a.jpg")),
                                                                   "--out", str(_earlier(t / "o", "a.jsonl"))],
     "o/a.jsonl", "--overwrite"),
    ("drive measure --out", lambda t, b: ["drive", "measure", str(_image(t / "in" / "a.jpg")), "--calib", "sim",
                                          "--out", str(_earlier(t / "o", "a.json"))], "o/a.json", "--overwrite"),
    ("depth predict --out", lambda t, b: ["depth", "predict", "--checkpoint", str(t / "none"),
                                          str(_image(t / "in" / "a.jpg")), "--out",
                                          str(_earlier(t / "o", "a_depth_color.png"))], "o/a_depth_color.png",
     "--overwrite"),
    ("export onnx", lambda t, b: ["export", "onnx", "--checkpoint", str(t / "none"), "--out",
                                  str(_earlier(t, "m.onnx") / "m.onnx")], "m.onnx", "--overwrite"),
    ("demo", lambda t, b: ["demo", "--out", str(_earlier(t / "o"))], "o", "--overwrite"),
]  # fmt: skip


@pytest.mark.parametrize(("make", "output", "word"), [c[1:] for c in REFUSED], ids=[c[0] for c in REFUSED])
def test_an_existing_output_is_refused_in_one_line_naming_it(tmp_path, barn, capsys, make, output, word):
    argv = make(tmp_path, barn)
    before = _tree(tmp_path)
    assert main(argv) == 2
    lines = error_lines(capsys)
    assert len(lines) == 1 and f"freespace: error: {tmp_path / output}: " in lines[0], lines
    assert word in lines[0] and "--overwrite" in lines[0]
    assert _tree(tmp_path) == before  # nothing written, nothing removed


def test_every_command_that_writes_has_overwrite():
    """A new command with an output cannot forget the policy."""
    writers = []
    for parser, _ in walk_parsers(build_parser()):
        roles = {getattr(a, "path_role", None) for a in parser._actions}
        if roles & {OUTPUT, OUTPUT_DIR, OUTPUT_FILES, OUTPUT_RUN}:
            writers.append(parser.prog)
            assert "--overwrite" in parser._option_string_actions, f"{parser.prog} writes but has no --overwrite"
    assert len(writers) >= 15, writers


# --------------------------------------------------------------------------------------------------- --overwrite


@pytest.mark.parametrize("generator", ["barn", "mesh"])
def test_barn_generate_overwrite_replaces_the_set_whole(tmp_path, capsys, generator):
    """The tester's case: an earlier set of another seed kept its clouds/ beside the new files."""
    out = tmp_path / "set"
    argv = ["barn", "generate", "--generator", generator, "--per-class", "1", "--out", str(out)]
    assert main([*argv, "--seed", "1", "--save-clouds"]) == 0
    (out / "notes.txt").write_text("mine")
    assert main([*argv, "--seed", "2"]) == 2
    assert main([*argv, "--seed", "2", "--overwrite"]) == 0
    assert not (out / "clouds").exists() and not (out / "notes.txt").exists()
    assert load_barn_dataset(out).card["seed"] == 2 and sorted(p.name for p in tmp_path.iterdir()) == ["set"]


def test_drive_generate_overwrite_replaces_the_set_whole(tmp_path, capsys):
    out = _earlier(tmp_path / "roads", "images")
    argv = ["drive", "generate", "--n", "1", "--out", str(out), "--width", "64", "--height", "48"]
    assert main([*argv, "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["calib", "card.json", "depth", "drivable_maps", "images", "labels"]
    assert (out / "images").is_dir()  # the new set's folder, not the stale file of that name


def test_a_rule_never_lands_beside_a_network(tmp_path, barn, cgmnet_run, capsys):
    """The tester's case: a rule tuned into a CGMNet run folder, then loaded from it as --checkpoint."""
    run = tmp_path / "run"
    (run).mkdir()
    for p in cgmnet_run.iterdir():
        (run / p.name).write_bytes(p.read_bytes())
    argv = ["collision", "train", "--model", "rule", "--data", str(barn), "--out", str(run)]
    assert main(argv) == 2 and "already holds a run" in error_lines(capsys)[0]
    assert main([*argv, "--resume"]) == 2 and "nothing to resume" in error_lines(capsys)[0]
    assert main([*argv, "--overwrite"]) == 0
    assert sorted(p.name for p in run.iterdir()) == ["rule.json"]
    assert main(["collision", "predict", "--checkpoint", str(run), str(_cloud(tmp_path / "a.ply")), "--json"]) == 0
    capsys.readouterr()
    argv = ["collision", "train", "--model", "cgmnet", "--data", str(barn), "--out", str(run), "--epochs", "1"]
    assert main([*argv, "--hidden", "8", "--batch-size", "4", "--overwrite", "--resume"]) == 2
    assert "give one" in error_lines(capsys)[0]


def test_eval_report_overwrite_replaces_the_report_whole(tmp_path, barn, cgmnet_run, capsys):
    report = _earlier(tmp_path / "report", "stale.png")
    argv = ["collision", "eval", "--checkpoint", str(cgmnet_run), "--data", str(barn), "--report", str(report)]
    assert main([*argv, "--overwrite"]) == 0
    assert (report / "report.md").is_file() and not (report / "stale.png").exists()
    assert f"report: {report / 'report.md'}" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]
    # --overwrite never removes an input: the checkpoint's own folder as the report
    before = _tree(cgmnet_run)
    assert main([*argv[:-1], str(cgmnet_run), "--overwrite"]) == 2
    assert "input" in error_lines(capsys)[0] and _tree(cgmnet_run) == before


def test_cgm_build_overwrite_never_leaves_an_old_picture_beside_a_new_map(tmp_path, capsys):
    cloud = _cloud(tmp_path / "in" / "a.ply")
    out = tmp_path / "cgms"
    assert main(["cgm", "build", str(cloud), "--out", str(out), "--plot"]) == 0
    (out / "other.txt").write_text("not ours")  # a folder of per-input files may hold others
    assert main(["cgm", "build", str(cloud), "--out", str(out)]) == 2
    assert "a.cgm.npz" in error_lines(capsys)[0]
    assert main(["cgm", "build", str(cloud), "--out", str(out), "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["a.cgm.npz", "other.txt"]  # the picture of the old map: gone


def test_export_overwrite_replaces_the_file(tmp_path, cgmnet_run, capsys):
    target = tmp_path / "m.onnx"
    argv = ["export", "onnx", "--checkpoint", str(cgmnet_run), "--out", str(target), "--no-verify"]
    assert main(argv) == 0
    first = target.stat().st_mtime_ns
    assert main(argv) == 2 and "--overwrite" in error_lines(capsys)[0]
    assert main([*argv, "--overwrite"]) == 0 and target.stat().st_mtime_ns >= first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.onnx"]


def test_demo_overwrite_replaces_the_page_whole(tmp_path, capsys):
    out = _earlier(tmp_path / "demo_out", "old_picture.png")
    tiny = ["--per-class", "2", "--workers", "1", "--real-frames", "1", "--skip-drive", "--skip-training"]
    assert main(["demo", "--out", str(out), *tiny, "--overwrite"]) == 0
    assert (out / "index.html").is_file() and not (out / "old_picture.png").exists()
    assert f"open {out / 'index.html'}" in capsys.readouterr().out
    assert "partial" not in (out / "index.html").read_text(encoding="utf-8")  # no path of the temporary folder


# --------------------------------------------------------------------------------------------------- per-input files


def test_each_image_refuses_before_it_starts_and_overwrite_removes_other_outputs_of_the_name(tmp_path):
    image = _image(tmp_path / "in" / "a.jpg")
    out = _earlier(tmp_path / "out", "a_overlay.mp4", "b.png")
    family = (".png", "_overlay.png", "_overlay.mp4", ".jsonl")
    with pytest.raises(FreespaceInputError, match="--overwrite") as info:
        EachImage([str(image)], out, (".png", "_overlay.png"), family=family)
    assert info.value.path == str(out / "a_overlay.mp4")
    images = EachImage([str(image)], out, (".png", "_overlay.png"), overwrite=True, family=family)
    assert [p.name for p, _, _ in images.each(lambda p: ((b"1", b"2"), None))] == ["a.jpg"]
    assert sorted(p.name for p in out.iterdir()) == ["a.png", "a_overlay.png", "b.png"]  # b: another input's


def test_each_image_leaves_no_folder_it_made_and_no_half_pair_after_ctrl_c(tmp_path, monkeypatch):
    image = _image(tmp_path / "in" / "a.jpg")
    out = tmp_path / "new" / "out"

    def interrupted(path):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        list(EachImage([str(image)], out, (".png",)).each(interrupted))
    assert not (tmp_path / "new").exists()
    from freespace.core import atomic  # write_outputs imports it where it writes

    calls = []
    original = atomic.atomic_write

    def second_fails(path, suffix=None):
        calls.append(path)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return original(path, suffix)

    monkeypatch.setattr(atomic, "atomic_write", second_fails)
    with pytest.raises(KeyboardInterrupt):
        list(EachImage([str(image)], out, (".png", "_overlay.png")).each(lambda p: ((b"1", b"2"), None)))
    assert not (tmp_path / "new").exists()  # the first of the pair removed again, then the folder


def test_cgm_build_ctrl_c_leaves_no_folder_it_made(tmp_path, monkeypatch, capsys):
    from freespace.cli import cgm

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cgm, "build_one", interrupted)
    assert main(["cgm", "build", str(_cloud(tmp_path / "a.ply")), "--out", str(tmp_path / "new" / "cgms")]) == 130
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.ply"]


def test_training_ctrl_c_before_the_first_checkpoint_leaves_no_folder(tmp_path, barn, monkeypatch, capsys):
    from freespace.train import classifier

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(classifier, "_train_epoch", interrupted)
    argv = ["collision", "train", "--model", "cgmnet", "--data", str(barn), "--out", str(tmp_path / "runs" / "c")]
    assert main([*argv, "--hidden", "8", "--epochs", "2"]) == 130
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------------- killed runs


def _freespace(*argv: str) -> subprocess.Popen:
    """``python -m freespace argv`` with Ctrl-C's default disposition: a test run started in the background has
    SIGINT ignored, and an ignored signal stays ignored across exec."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "freespace", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _wait_for(condition, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not condition():
        if proc.poll() is not None:
            _, err = proc.communicate()
            pytest.fail(f"the command ended before the condition held (rc {proc.returncode}): {err.decode()[-2000:]}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail("the condition did not hold in time")
        time.sleep(0.01)


def _partials(folder: Path) -> list[Path]:
    return sorted(folder.glob(".*.partial-*"))


def _clouds_written(parent: Path, n: int):
    return lambda: any(
        len(list((p / "clouds").glob("*.ply"))) >= n for p in _partials(parent) if (p / "clouds").is_dir()
    )


@pytest.mark.parametrize(("sig", "code", "workers"), [(signal.SIGINT, 130, "2"), (signal.SIGTERM, 143, "1")])
def test_an_interrupted_generation_leaves_nothing(tmp_path, sig, code, workers):
    """The tester's case: Ctrl-C with --save-clouds left PLYs and no card; now nothing, not even the folders (the
    worker processes, which write the clouds, are stopped before the temporary folder goes)."""
    out = tmp_path / "new" / "set"
    argv = ["barn", "generate", "--per-class", "40", "--seed", "1", "--save-clouds", "--workers", workers]
    proc = _freespace(*argv, "--out", str(out))
    _wait_for(_clouds_written(out.parent, 2), proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err.decode()
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_killed_generation_leaves_only_a_temporary_folder_no_loader_accepts(tmp_path, capsys):
    out = tmp_path / "set"
    proc = _freespace("barn", "generate", "--per-class", "40", "--seed", "1", "--save-clouds", "--out", str(out))
    _wait_for(_clouds_written(tmp_path, 2), proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    (partial,) = _partials(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [partial.name] and (partial / UNFINISHED).is_file()
    with pytest.raises(FreespaceInputError, match="unfinished"):
        load_barn_dataset(partial)
    assert main(["collision", "eval", "--data", str(partial)]) == 2
    assert "unfinished output" in error_lines(capsys)[0]
    # the next run into the same place removes it (its process is gone)
    assert main(["barn", "generate", "--per-class", "1", "--seed", "1", "--out", str(out)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]


def test_a_killed_road_generation_is_no_road_or_depth_data_set(tmp_path):
    from freespace.drive import load_road_dataset
    from freespace.drive.depth_maps import load_depth_dataset

    out = tmp_path / "roads"
    proc = _freespace("drive", "generate", "--n", "200", "--width", "160", "--height", "96", "--out", str(out))
    _wait_for(lambda: any(len(list(p.rglob("*.jpg"))) >= 2 for p in _partials(tmp_path)), proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    (partial,) = _partials(tmp_path)
    with pytest.raises(FreespaceInputError, match="unfinished"):
        load_road_dataset(partial, "bdd100k", "train")
    with pytest.raises(FreespaceInputError, match="unfinished"):
        load_depth_dataset(partial, "train")


def _weights(run: Path) -> dict[str, bytes]:
    return {k: v.numpy().tobytes() for k, v in load_file(run / "model.safetensors").items()}


@pytest.fixture(scope="module")
def bigger_barn(tmp_path_factory) -> Path:
    """Enough frames that an epoch of the tiny CGMNet takes a while (36 training frames, batches of 2)."""
    return generate_barn_dataset(tmp_path_factory.mktemp("barn") / "set", per_class=20, seed=3, progress=False)


def test_a_training_killed_after_its_first_checkpoint_resumes_to_the_same_weights(tmp_path, bigger_barn, capsys):
    """Fault injection: SIGKILL once the first checkpoint is there; the run folder is refused as a checkpoint
    until --resume finishes it, and the weights are those of the run that was never stopped, byte for byte."""
    train = ["collision", "train", "--model", "cgmnet", "--data", str(bigger_barn), "--hidden", "8"]
    recipe = ["--epochs", "30", "--batch-size", "2", "--threads", "1", "--seed", "5"]
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    whole = subprocess.run(
        [sys.executable, "-m", "freespace", *train, "--out", str(straight), *recipe], capture_output=True
    )
    assert whole.returncode == 0, whole.stderr.decode()[-2000:]
    assert not (straight / UNFINISHED).exists()

    proc = _freespace(*train, "--out", str(killed), *recipe)
    _wait_for(lambda: (killed / "model.json").is_file(), proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert (killed / UNFINISHED).is_file(), "the run ended before the kill: make its epochs slower"
    epochs = json.loads((killed / "model.json").read_text())["metadata"]["metrics"]["epochs"]
    assert 1 <= epochs < 30
    assert main(["collision", "eval", "--checkpoint", str(killed), "--data", str(bigger_barn)]) == 2
    (line,) = error_lines(capsys)
    assert "unfinished" in line and "--resume" in line
    assert main([*train, "--out", str(killed), *recipe]) == 2  # a fresh run over it: refused
    assert "--resume" in error_lines(capsys)[0]

    resumed = subprocess.run(
        [sys.executable, "-m", "freespace", *train, "--out", str(killed), *recipe, "--resume"], capture_output=True
    )
    assert resumed.returncode == 0, resumed.stderr.decode()[-2000:]
    assert not (killed / UNFINISHED).exists() and not _partials(tmp_path)
    assert _weights(killed) == _weights(straight)
    assert main(["collision", "eval", "--checkpoint", str(killed), "--data", str(bigger_barn), "--json"]) == 0
