"""`freespace collision train | eval | predict` on a tiny generated data set."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from freespace.cli import main
from freespace.core.errors import FreespaceInputError
from freespace.io import write_ply
from freespace.io.barn import load_barn_dataset
from freespace.synth.barn import barn_frame
from freespace.synth.barn_dataset import generate_barn_dataset


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return generate_barn_dataset(tmp_path_factory.mktemp("barn"), per_class=4, seed=11, progress=False)


@pytest.fixture(scope="module")
def runs(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    for name, model, epochs, extra in (
        ("cgmnet", "cgmnet", 2, []),  # the default: depth from the fence plane, clamped
        ("voxnet", "voxnet", 2, []),
        ("rule", "rule", 1, []),
        ("cgmnet_sensor", "cgmnet", 1, ["--depth-reference", "sensor"]),  # the paper's CGM
    ):
        rc = main(
            [
                "collision",
                "train",
                "--model",
                model,
                "--data",
                str(tiny),
                "--out",
                str(out / name),
                "--epochs",
                str(epochs),
                "--batch-size",
                "4",
                *extra,
            ]
        )
        assert rc == 0
    return out


def test_train_writes_checkpoints(runs):
    for name in ("model.safetensors", "model.json", "optimizer.safetensors"):
        assert (runs / "cgmnet" / name).is_file()
    info = json.loads((runs / "cgmnet" / "model.json").read_text())
    assert info["architecture"] == "cgmnet" and info["metadata"]["metrics"]["epochs"] == 2
    # the defaults of collision train (RECIPES): fence plane, clamped to [-0.3, 0.1] m, weight decay 1e-4
    assert info["config"]["depth_reference"] == "fence_plane" and info["config"]["depth_clip"] == [-0.3, 0.1]
    assert info["metadata"]["train_config"]["weight_decay"] == 1e-4
    sensor = json.loads((runs / "cgmnet_sensor" / "model.json").read_text())
    assert sensor["config"]["depth_reference"] == "sensor" and sensor["config"]["depth_clip"] is None
    voxnet = json.loads((runs / "voxnet" / "model.json").read_text())
    assert voxnet["metadata"]["train_config"]["weight_decay"] == 5e-4
    assert (runs / "rule" / "rule.json").is_file()


def test_eval_json(runs, tiny, capsys):
    capsys.readouterr()
    paths = [str(runs / m) for m in ("cgmnet", "voxnet", "rule")]
    assert main(["collision", "eval", "--checkpoint", *paths, "--data", str(tiny), "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    assert len(results) == 3
    for r in results:
        assert 0 <= r["accuracy"] <= 1 and r["ci95"][0] <= r["accuracy"] <= r["ci95"][1]
        assert np.array(r["confusion_figure13"]).sum() == r["n"] == 2  # 10 % of 4 per class, at least 1 each


def test_eval_all_frames_is_both_splits_and_the_report_says_so(runs, tiny, tmp_path, capsys):
    """--split all evaluates every frame (a set generated only to evaluate on): its counts are the two splits'."""
    path = str(runs / "cgmnet")
    got = {}
    for split in ("test", "train", "all"):
        capsys.readouterr()
        argv = ["collision", "eval", "--checkpoint", path, "--data", str(tiny), "--split", split, "--json"]
        assert main(argv + (["--report", str(tmp_path / "report")] if split == "all" else [])) == 0
        got[split] = json.loads(capsys.readouterr().out)[0]
    assert got["all"]["n"] == got["test"]["n"] + got["train"]["n"]
    np.testing.assert_array_equal(
        np.array(got["all"]["confusion_figure13"]),
        np.array(got["test"]["confusion_figure13"]) + np.array(got["train"]["confusion_figure13"]),
    )
    page = (tmp_path / "report" / "report.md").read_text()
    assert "Table 2: accuracy on the whole set (test and training splits)" in page


def _train(model, data, out, *extra):
    """``freespace collision train --model MODEL --data DATA --out OUT EXTRA...``; the exit code."""
    return main(["collision", "train", "--model", model, "--data", str(data), "--out", str(out), *extra])


def test_resume_extends_the_run(runs, tiny):
    rc = _train("cgmnet", tiny, runs / "cgmnet", "--epochs", "3", "--batch-size", "4", "--resume")
    assert rc == 0
    info = json.loads((runs / "cgmnet" / "model.json").read_text())
    assert info["metadata"]["history"]["epoch"] == [1, 2, 3]


@pytest.mark.parametrize("model", ["cgmnet", "voxnet", "rule"])
def test_predict_json_on_binary_ply_and_depth_png(runs, tmp_path, capsys, model):
    from PIL import Image

    frame = barn_frame(5, collision=True)
    from freespace.grid.reference import reference_depth_points

    intr = frame.camera.intrinsics
    pts = reference_depth_points(frame.depth, intr, frame.camera.depth_scale).astype(np.float32)
    write_ply(tmp_path / "frame.ply", pts)  # a binary PLY in the sensor frame, as other programs write
    Image.fromarray(frame.depth).save(tmp_path / "frame_depth.png")

    (tmp_path / "frame_depth.json").write_text(
        json.dumps({"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy, "depth_scale": 0.001})
    )
    capsys.readouterr()
    rc = main(
        [
            "collision",
            "predict",
            "--checkpoint",
            str(runs / model),
            str(tmp_path / "frame.ply"),
            str(tmp_path / "frame_depth.png"),
            "--json",
        ]
    )
    assert rc == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["path"] for r in rows] == [str(tmp_path / "frame.ply"), str(tmp_path / "frame_depth.png")]
    for r in rows:
        assert r["label"] in ("collision", "no_collision") and 0 <= r["probability"] <= 1
        assert r["nearest"] is None or set(r["nearest"]) >= {"x", "y", "z", "distance"}
    # same frame, two formats: the PLY's float32 points move some cell depths by an ulp, which can tip a cell
    # across CGMNet's floor-slope threshold (0.001 in P for this frame); the answer stays the same
    assert rows[0]["label"] == rows[1]["label"]
    assert rows[0]["probability"] == pytest.approx(rows[1]["probability"], abs=0.01)


def test_predict_reads_bare_depth_images_as_the_trained_camera(runs, tmp_path, capsys):
    """A depth PNG without intrinsics (no flag, no sidecar) is read as the D435 the checkpoint's barn frames came
    from, at the preset of the image's size; another size, or a model without a data card, is told what to give."""
    from PIL import Image

    frame = barn_frame(5, collision=True)
    assert frame.depth.shape == (480, 848)
    Image.fromarray(frame.depth).save(tmp_path / "bare.png")
    Image.fromarray(np.full((480, 640), 900, np.uint16)).save(tmp_path / "vga.png")
    Image.fromarray(np.full((720, 1280), 900, np.uint16)).save(tmp_path / "hd.png")
    ckpt = str(runs / "cgmnet")
    capsys.readouterr()
    assert main(["collision", "predict", "--checkpoint", ckpt, str(tmp_path / "bare.png"), "--json"]) == 0
    out = capsys.readouterr()
    (bare,) = json.loads(out.out)
    assert out.err.count("freespace: note:") == 1 and "d435-848x480" in out.err
    argv = ["collision", "predict", "--checkpoint", ckpt, str(tmp_path / "bare.png"), "--json"]
    assert main([*argv, "--intrinsics", "d435-848x480"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out) == [bare] and "note" not in out.err  # the same frame as with the preset named
    argv = ["collision", "predict", "--checkpoint", ckpt, str(tmp_path / "vga.png"), str(tmp_path / "hd.png")]
    assert main([*argv, "--json"]) == 2
    out = capsys.readouterr()
    assert [r["path"] for r in json.loads(out.out)] == [str(tmp_path / "hd.png")]  # d435-1280x720
    (line,) = [x for x in out.err.splitlines() if x.startswith("freespace: error:")]
    assert "vga.png" in line and "640 x 480" in line and "give --intrinsics" in line
    assert main(["collision", "predict", "--checkpoint", str(runs / "rule"), str(tmp_path / "bare.png")]) == 2
    assert "a depth image needs intrinsics" in capsys.readouterr().err


def test_predict_bad_input(runs, tmp_path, capsys):
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 9\nproperty float x\nend_header\n")
    capsys.readouterr()
    assert main(["collision", "predict", "--checkpoint", str(runs / "cgmnet"), str(bad), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.ply" in err[0]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["collision", "predict", "--checkpoint", str(runs / "cgmnet"), str(empty), "--json"]) == 2
    assert "no input files in this folder" in capsys.readouterr().err


def test_train_bad_data_folder(tmp_path, capsys):
    assert main(["collision", "train", "--model", "cgmnet", "--data", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "card.json" in capsys.readouterr().err


@pytest.mark.parametrize("run", ["cgmnet", "cgmnet_sensor"])
def test_bench_predict_times_float32_and_int8_with_accuracy(runs, tiny, capsys, run):
    """The fence-plane CGMNet (the default: its ONNX graph takes the plane, fitted per frame inside the timing)
    and the paper's."""
    capsys.readouterr()
    args = [
        "bench",
        "predict",
        "--checkpoint",
        str(runs / run),
        "--data",
        str(tiny),
        "--frames",
        "2",
        "--iters",
        "3",
        "--all-cores",
        "--json",
    ]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out)
    names = ["float32", "int8", "onnxruntime float32", "onnxruntime int8", "native float32", "native int8"]
    assert result["frame"] == "848x480" and [r["variant"] for r in result["rows"]] == names
    for r in result["rows"]:
        assert 0 < r["cgm_build"]["median_ms"] <= r["total"]["median_ms"]
        assert 0.0 <= r["test_accuracy"] <= 1.0 and 0 <= r["disagreements"] <= result["test_frames"]
    assert result["test_frames"] == 2 * 1 and 0 <= result["int8_disagreements"] <= result["test_frames"]
    native = result["rows"][4]
    assert native["disagreements"] == 0  # the same network to float rounding
    assert native["fc1_rows"] == 33120 and 0 < native["fc1_rows_read"] < native["fc1_rows"]


def test_native_engines_agree_with_torch_in_predict_and_eval(runs, tiny, tmp_path, capsys):
    frames = []
    for i, collision in enumerate((True, False, True)):
        frame = barn_frame(40 + i, collision=collision)
        from freespace.grid.reference import reference_depth_points

        pts = reference_depth_points(frame.depth, frame.camera.intrinsics, frame.camera.depth_scale)
        frames.append(tmp_path / f"f{i}.ply")
        write_ply(frames[-1], pts.astype(np.float32))
    for run in ("cgmnet", "cgmnet_sensor"):
        got = {}
        for engine in ("torch", "native", "native-int8"):
            capsys.readouterr()
            args = ["collision", "predict", "--checkpoint", str(runs / run), *map(str, frames), "--json"]
            assert main([*args, "--engine", engine]) == 0
            got[engine] = json.loads(capsys.readouterr().out)
        for a, b in zip(got["torch"], got["native"], strict=True):
            assert a["label"] == b["label"] and a["nearest"] == b["nearest"]
            assert b["probability"] == pytest.approx(a["probability"], abs=1e-5)
        for a, b in zip(got["torch"], got["native-int8"], strict=True):
            assert b["probability"] == pytest.approx(a["probability"], abs=0.02)
    capsys.readouterr()
    paths = [str(runs / m) for m in ("cgmnet", "voxnet", "rule")]
    evals = {}
    for engine in ("torch", "native"):
        assert (
            main(["collision", "eval", "--checkpoint", *paths, "--data", str(tiny), "--json", "--engine", engine]) == 0
        )
        evals[engine] = json.loads(capsys.readouterr().out)
    for a, b in zip(evals["torch"], evals["native"], strict=True):
        assert a["accuracy"] == b["accuracy"] and a["confusion_figure13"] == b["confusion_figure13"]
    with pytest.raises(SystemExit) as exc:
        main(["collision", "predict", "--checkpoint", str(runs / "cgmnet"), str(frames[0]), "--engine", "gpu"])
    assert exc.value.code == 2 and "invalid choice: 'gpu'" in capsys.readouterr().err


def test_bench_predict_refuses_a_voxnet(runs, capsys):
    cpus, threads = os.sched_getaffinity(0), torch.get_num_threads()
    assert main(["bench", "predict", "--checkpoint", str(runs / "voxnet"), "--iters", "1", "--frames", "1"]) == 2
    # pinned to one core and one torch thread while it ran, and back as it was after (later processes inherit it)
    assert os.sched_getaffinity(0) == cpus and torch.get_num_threads() == threads
    assert "voxnet" in capsys.readouterr().err


def test_robustness_sweep_over_noise(runs, tmp_path, capsys):
    capsys.readouterr()
    paths = [str(runs / m) for m in ("cgmnet", "voxnet", "rule")]
    args = [
        "collision",
        "robustness",
        "--checkpoint",
        *paths,
        "--levels",
        "0.05",
        "0.4",
        "--per-class",
        "2",
        "--seed",
        "500",
        "--out",
        str(tmp_path / "rob"),
        "--json",
    ]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out)
    assert [r["level"] for r in result["rows"]] == [0.05, 0.4]
    for row in result["rows"]:
        assert set(row["models"]) == {"cgmnet", "voxnet", "rule"}
        assert all(m["n"] == 4 for m in row["models"].values())
    md = (tmp_path / "rob" / "robustness.md").read_text()
    assert "| subpixel (px) | frames | cgmnet | voxnet | rule |" in md and "| 0.4 | 4 |" in md


def test_robustness_refuses_the_training_seed(runs, capsys):
    # the tiny data set was generated with seed 11
    args = ["collision", "robustness", "--checkpoint", str(runs / "cgmnet"), "--levels", "0.1", "--seed", "11"]
    assert main(args) == 2
    assert "seed" in capsys.readouterr().err


def test_generate_with_fixed_noise(tmp_path, capsys):
    out = tmp_path / "noisy"
    generate = ["barn", "generate", "--per-class", "2", "--seed", "4"]
    assert main([*generate, "--out", str(out), "--subpixel", "0.3", "0.3", "--distance", "0.9", "0.9"]) == 0
    card = json.loads((out / "card.json").read_text())
    assert card["scene_config"]["subpixel"] == [0.3, 0.3] and card["scene_config"]["distance_m"] == [0.9, 0.9]
    assert main([*generate, "--out", str(tmp_path / "bad"), "--distance", "1.0", "0.5"]) == 2
    assert "distance_m" in capsys.readouterr().err and not (tmp_path / "bad").exists()


def test_generate_with_a_margin_between_the_classes(tmp_path, capsys):
    out = tmp_path / "margin"
    generate = ["barn", "generate", "--per-class", "2", "--seed", "4", "--test-fraction", "0.5"]
    margin = ["--through", "0.1", "0.45", "--hard-through", "0.1", "0.14", "--slight", "-0.05", "0", "--inside"]
    assert main([*generate, "--out", str(out), *margin, "-0.4", "-0.05"]) == 0
    card = json.loads((out / "card.json").read_text())
    drawn = {k: card["scene_config"][k] for k in ("through_m", "hard_through_m", "slight_m", "inside_m")}
    assert drawn == {
        "through_m": [0.1, 0.45],
        "hard_through_m": [0.1, 0.14],
        "slight_m": [-0.05, 0.0],
        "inside_m": [-0.4, -0.05],
    }
    frames = [f for split in ("train", "test") for f in load_barn_dataset(out).split(split).frames]
    for f in frames:  # a collision frame's head is >= 10 cm out, no cow part of another frame past the face
        assert f["protrusion_m"] >= 0.1 - 1e-3 if f["label"] == 1 else f["protrusion_all_m"] <= 1e-3
    # a collision head nearer than the threshold (5 cm) is refused, naming the field
    assert main([*generate, "--out", str(tmp_path / "bad"), "--through", "0.02", "0.3"]) == 2
    assert "through_m" in capsys.readouterr().err and not (tmp_path / "bad").exists()


@pytest.mark.parametrize("reference", ["frame_mean", "fence_plane"])
def test_depth_reference_and_the_adam_loop_reach_the_checkpoint(tiny, tmp_path, capsys, reference):
    out = tmp_path / "fm"
    args = ["collision", "train", "--model", "cgmnet", "--data", str(tiny), "--out", str(out), "--epochs", "1"]
    assert main([*args, "--batch-size", "4", "--depth-reference", reference, "--no-fused-adam"]) == 0
    # the command flushed subnormal floats while it trained, and left this thread as it was
    assert float(np.float32(1e-39) * np.float32(1.0)) != 0.0
    import torch

    assert float(torch.tensor([1e-39], dtype=torch.float32).mul(1.0)) != 0.0
    info = json.loads((out / "model.json").read_text())
    assert info["config"]["depth_reference"] == reference
    # Depth from the map's mean: centred; from the fence plane: cows and walls behind it pull the mean up a little.
    assert info["config"]["mean"][1] == pytest.approx(0.0, abs=0.05 if reference == "frame_mean" else 0.2)
    assert info["metadata"]["train_config"]["fused_adam"] is False
    capsys.readouterr()
    assert main(["collision", "eval", "--checkpoint", str(out), "--data", str(tiny), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["n"] == 2


def test_depth_clip_reaches_the_checkpoint_and_a_bad_one_is_refused(tiny, tmp_path, capsys):
    out = tmp_path / "clip"
    args = ["collision", "train", "--model", "cgmnet", "--data", str(tiny), "--epochs", "1", "--batch-size", "4"]
    assert main([*args, "--out", str(out), "--depth-reference", "frame_mean", "--depth-clip", "-0.3", "0.1"]) == 0
    assert json.loads((out / "model.json").read_text())["config"]["depth_clip"] == [-0.3, 0.1]
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "bad"), "--depth-clip", "0.1", "-0.3"]) == 2
    assert "depth_clip" in capsys.readouterr().err and not (tmp_path / "bad").exists()
    vox = ["collision", "train", "--model", "voxnet", "--data", str(tiny), "--out", str(tmp_path / "vox")]
    assert main([*vox, "--depth-clip", "-0.3", "0.1"]) == 2
    assert "CGMNet's options" in capsys.readouterr().err and not (tmp_path / "vox").exists()


def test_resume_keeps_the_runs_depth_input_and_refuses_another(tiny, tmp_path, capsys):
    """What a resume does not give comes from the run; a depth input other than the run's is refused."""
    out = tmp_path / "paper"
    args = ["collision", "train", "--model", "cgmnet", "--data", str(tiny), "--out", str(out), "--batch-size", "4"]
    assert main([*args, "--epochs", "1", "--depth-reference", "sensor", "--weight-decay", "0.002"]) == 0
    assert main([*args, "--epochs", "2", "--resume"]) == 0  # no --depth-reference, no --weight-decay: the run's
    info = json.loads((out / "model.json").read_text())
    assert info["config"]["depth_reference"] == "sensor" and info["config"]["depth_clip"] is None
    assert info["metadata"]["train_config"]["weight_decay"] == 0.002
    assert info["metadata"]["history"]["epoch"] == [1, 2]
    before = (out / "model.safetensors").read_bytes()
    capsys.readouterr()
    assert main([*args, "--epochs", "3", "--resume", "--depth-reference", "fence_plane"]) == 2
    err = capsys.readouterr().err
    assert "model.json" in err and "'sensor'" in err and "Traceback" not in err
    assert main([*args, "--epochs", "3", "--resume", "--depth-clip", "-0.3", "0.1"]) == 2
    assert (out / "model.safetensors").read_bytes() == before  # nothing written


def test_no_depth_clip_and_conflicting_clip_options(tiny, tmp_path, capsys):
    out = tmp_path / "noclip"
    args = ["collision", "train", "--model", "cgmnet", "--data", str(tiny), "--epochs", "1", "--batch-size", "4"]
    assert main([*args, "--out", str(out), "--no-depth-clip"]) == 0
    info = json.loads((out / "model.json").read_text())
    assert info["config"]["depth_reference"] == "fence_plane" and info["config"]["depth_clip"] is None
    capsys.readouterr()
    bad = tmp_path / "both"
    assert main([*args, "--out", str(bad), "--no-depth-clip", "--depth-clip", "-0.3", "0.1"]) == 2
    assert "exclude each other" in capsys.readouterr().err and not bad.exists()
    vox = ["collision", "train", "--model", "voxnet", "--data", str(tiny), "--out", str(tmp_path / "vox")]
    assert main([*vox, "--no-depth-clip"]) == 2 and not (tmp_path / "vox").exists()


def test_train_on_several_data_sets(tiny, tmp_path, capsys):
    """--data takes several sets: all their training frames, the learning curve on all their test frames."""
    import shutil

    other = generate_barn_dataset(tmp_path / "other", per_class=4, seed=12, progress=False)
    out = tmp_path / "two"
    args = ["collision", "train", "--model", "voxnet", "--epochs", "1", "--batch-size", "4"]
    assert main([*args, "--data", str(tiny), str(other), "--out", str(out)]) == 0
    info = json.loads((out / "model.json").read_text())
    assert info["metadata"]["data"] == [str(tiny), str(other)]
    assert info["metadata"]["data_card"]["counts"]["train"] == {"collision": 6, "no_collision": 6}  # 3 + 3 each
    capsys.readouterr()
    assert main([*args, "--data", str(tiny), str(tiny), "--out", str(tmp_path / "twice")]) == 2
    assert "twice" in capsys.readouterr().err and not (tmp_path / "twice").exists()
    copy = Path(shutil.copytree(tiny, tmp_path / "copy"))
    assert main([*args, "--data", str(tiny), str(copy), "--out", str(tmp_path / "same")]) == 2
    err = capsys.readouterr().err
    assert "the same frames" in err and "card.json" in err and not (tmp_path / "same").exists()


def test_cell_depth_from_generate_to_predict(tiny, tmp_path, capsys):
    """`barn generate` keeps each cell's nearest z by default (`--cell-depth mean`: the paper's mean); the maps,
    the checkpoint's grid and predict all use the set's choice."""
    from PIL import Image

    from freespace.cli.barn import BARN_CELL_DEPTH
    from freespace.grid import GridSpec, depth_to_cgm
    from freespace.io.barn import load_barn_dataset
    from freespace.synth.barn_dataset import BARN_SPEC

    assert BARN_CELL_DEPTH == BARN_SPEC.cell_depth == "nearest" and BARN_SPEC == GridSpec(cell_depth="nearest")
    near, paper = tmp_path / "near", tmp_path / "paper"
    assert main(["barn", "generate", "--per-class", "4", "--seed", "11", "--out", str(near)]) == 0
    assert (
        main(["barn", "generate", "--per-class", "4", "--seed", "11", "--out", str(paper), "--cell-depth", "mean"]) == 0
    )
    mean, nearest = load_barn_dataset(paper), load_barn_dataset(near)
    assert nearest.spec == GridSpec(cell_depth="nearest") and nearest.card["spec"]["cell_depth"] == "nearest"
    assert mean.spec == GridSpec() and "cell_depth" not in mean.card["spec"]
    np.testing.assert_array_equal(nearest.train.cgm, load_barn_dataset(tiny).train.cgm)  # the library's default
    # the same frames: the same counts, and a cell's nearest z is at most its mean
    a, b = mean.train.cgm, nearest.train.cgm
    np.testing.assert_array_equal(a[:, 0], b[:, 0])
    hit = a[:, 0] > 0
    assert (b[:, 1][hit] <= a[:, 1][hit] + 1e-6).all() and (b[:, 1][hit] < a[:, 1][hit] - 1e-4).any()
    # mixing a mean and a nearest set is refused: their grids differ
    args = ["collision", "train", "--model", "cgmnet", "--epochs", "1", "--batch-size", "4"]
    capsys.readouterr()
    assert main([*args, "--data", str(paper), str(near), "--out", str(tmp_path / "mixed")]) == 2
    assert "grid spec" in capsys.readouterr().err
    run = tmp_path / "run"
    assert main([*args, "--data", str(near), "--out", str(run)]) == 0
    info = json.loads((run / "model.json").read_text())
    assert info["config"]["grid"]["cell_depth"] == "nearest"
    # predict builds the nearest map of a depth image: the same probability as the map itself
    frame = barn_frame(5, collision=True)
    intr = frame.camera.intrinsics
    Image.fromarray(frame.depth).save(tmp_path / "f_depth.png")
    (tmp_path / "f_depth.json").write_text(
        json.dumps({"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy, "depth_scale": 0.001})
    )
    from freespace.predict.collision import load_collision_model

    model = load_collision_model(run)
    cgm = depth_to_cgm(frame.depth, intr, GridSpec(cell_depth="nearest"), 0.001)
    expected = float(model.predict_proba(cgm[None])[0])
    capsys.readouterr()
    assert main(["collision", "predict", "--checkpoint", str(run), str(tmp_path / "f_depth.png"), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["probability"] == pytest.approx(expected, abs=1e-5)


def _load_benchmark(name):
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_error_benchmark_prices_the_bad_planes(runs, tiny, capsys):
    from freespace.eval.collision_errors import true_face_depth
    from freespace.grid.plane import FLOOR_BEHIND_M
    from freespace.io.barn import load_barn_dataset
    from freespace.predict.collision import load_collision_model

    bench = _load_benchmark("collision_errors")
    data = load_barn_dataset(tiny)
    split = data.test
    model = load_collision_model(runs / "cgmnet")
    _, _, planes = bench.fitted_planes(split.cgm, list(split.frames), data.spec)
    face, known = true_face_depth(list(split.frames), data.spec)
    slope = model.net.config.floor_slope
    # No frame swapped: the reference is the network's own fit, to the bit, and so are its probabilities.
    none = np.zeros(len(split.labels), dtype=bool)
    ref = bench.reference_if_true_face(split.cgm, planes, list(split.frames), none, data.spec, slope)
    own = model.net.side_input(torch.from_numpy(np.asarray(split.cgm, dtype=np.float32))).numpy()
    assert np.array_equal(ref, own)
    p = bench.proba_with_reference(model.net, split.cgm, ref, batch=3)
    assert np.allclose(p, model.predict_proba(model.inputs_from_split(split)), atol=1e-6)
    # Every frame swapped: the true face, with the floor-like cells still behind.
    ref = bench.reference_if_true_face(split.cgm, planes, list(split.frames), known, data.spec, slope)
    floor = ref[:, 0] != face[:, 0]
    assert known.all() and floor.any() and not floor.all()
    assert np.allclose(ref[:, 0][floor], np.asarray(split.cgm)[:, 1][floor] - FLOOR_BEHIND_M, atol=1e-6)
    assert bench.main(["--data", str(tiny), "--checkpoint", str(runs / "cgmnet"), "--split", "all"]) == 0
    out = capsys.readouterr().out
    assert "head-point oracle" in out and "with the true face as the reference of the" in out


def test_train_reads_a_config_file_and_flags_override_it(tiny, tmp_path, capsys):
    cfg = tmp_path / "cgmnet.toml"
    cfg.write_text(
        'epochs = 1\nbatch_size = 4\nseed = 3\nlr = 0.002\nlr_schedule = "constant"\nshift = 0.0\n'
        'depth_reference = "sensor"\ndepth_clip = false\n'
    )
    args = ["collision", "train", "--model", "cgmnet", "--data", str(tiny), "--config", str(cfg)]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    info = json.loads((tmp_path / "a" / "model.json").read_text())
    train = info["metadata"]["train_config"]
    assert (train["epochs"], train["batch_size"], train["seed"], train["lr"]) == (1, 4, 3, 0.002)
    assert train["lr_schedule"] == "constant" and train["shift"] == 0.0
    assert info["config"]["depth_reference"] == "sensor" and info["config"]["depth_clip"] is None
    assert main([*args, "--out", str(tmp_path / "b"), "--seed", "5", "--depth-clip", "-0.2", "0.2"]) == 0
    info = json.loads((tmp_path / "b" / "model.json").read_text())
    assert info["metadata"]["train_config"]["seed"] == 5 and info["config"]["depth_clip"] == [-0.2, 0.2]


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("epochz = 3\n", "unknown training config key(s) ['epochz']"),
        ("batch_size = 0\n", "batch_size must be an integer in [1, 4096] (MAX_BATCH)"),
        ('depth_reference = "lidar"\n', "depth_reference must be sensor, frame_mean or fence_plane"),
        ("depth_clip = [0.1, -0.1]\n", "depth_clip must be [lo, hi] metres"),
        ("epochs = [\n", "not valid TOML"),
    ],
)
def test_train_refuses_a_bad_config_file_naming_it(tiny, tmp_path, capsys, text, fragment):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    rc = _train("cgmnet", tiny, tmp_path / "r", "--config", str(cfg))
    err = capsys.readouterr().err
    assert rc == 2 and str(cfg) in err and fragment in err
    assert not (tmp_path / "r" / "model.json").exists()


def test_train_refuses_depth_settings_in_a_voxnet_config(tiny, tmp_path, capsys):
    cfg = tmp_path / "voxnet.toml"
    cfg.write_text('epochs = 1\ndepth_reference = "sensor"\n')
    rc = _train("voxnet", tiny, tmp_path / "v", "--config", str(cfg))
    assert rc == 2 and "CGMNet's options" in capsys.readouterr().err


def test_predict_and_eval_take_the_sensor_pose(runs, tiny, tmp_path, capsys):
    frame = barn_frame(5, collision=True)
    from freespace.grid.reference import reference_depth_points

    pts = reference_depth_points(frame.depth, frame.camera.intrinsics, frame.camera.depth_scale).astype(np.float32)
    write_ply(tmp_path / "frame.ply", pts)
    m = frame.metadata
    pose = ["--pitch", str(m["pitch_deg"]), "--height", str(m["sensor_height_m"])]
    for extra in ([], pose):
        capsys.readouterr()
        rc = main(
            [
                "collision",
                "predict",
                str(tmp_path / "frame.ply"),
                "--checkpoint",
                str(runs / "cgmnet"),
                "--json",
                *extra,
            ]
        )
        assert rc == 0
        row = json.loads(capsys.readouterr().out)[0]
        assert 0 <= row["probability"] <= 1
    rc = main(
        ["collision", "predict", str(tmp_path / "frame.ply"), "--checkpoint", str(runs / "cgmnet"), "--pitch", "10"]
    )
    assert rc != 0 and "--height" in capsys.readouterr().err
    capsys.readouterr()
    assert (
        main(
            [
                "collision",
                "eval",
                "--checkpoint",
                str(runs / "cgmnet"),
                "--data",
                str(tiny),
                "--json",
                "--pose",
                "--split",
                "all",
            ]
        )
        == 0
    )
    with_pose = json.loads(capsys.readouterr().out)[0]
    assert with_pose["n"] == 8 and 0 <= with_pose["accuracy"] <= 1


def test_hidden_makes_a_small_cgmnet_and_resumes_with_it(tiny, tmp_path, capsys):
    out = tmp_path / "small"
    args = ["collision", "train", "--model", "cgmnet", "--data", str(tiny), "--out", str(out), "--batch-size", "4"]
    assert main([*args, "--epochs", "1", "--hidden", "16"]) == 0
    info = json.loads((out / "model.json").read_text())
    assert info["config"]["hidden"] == 16
    assert (out / "model.safetensors").stat().st_size < 3_000_000  # the paper's FC 1024 alone is 135 MB
    assert main([*args, "--epochs", "2", "--resume"]) == 0  # the saved width, not the default's
    assert json.loads((out / "model.json").read_text())["config"]["hidden"] == 16
    assert (
        main(
            [
                "collision",
                "train",
                "--model",
                "voxnet",
                "--data",
                str(tiny),
                "--out",
                str(tmp_path / "v"),
                "--hidden",
                "8",
            ]
        )
        != 0
    )
    assert "--hidden" in capsys.readouterr().err


def test_count_transform_occupancy_trains_resumes_and_ignores_the_hit_count(tiny, tmp_path, capsys):
    """channel 0 as occupancy: saved in the config, kept on resume, refused for another value or model; the count
    of hits in a cell no longer matters (the C++ kernel's parity: tests/models/test_native_cgmnet.py)."""
    import numpy as np
    import torch

    from freespace.models import load_checkpoint

    out = tmp_path / "occ"
    args = ["collision", "train", "--model", "cgmnet", "--data", str(tiny), "--out", str(out), "--batch-size", "4"]
    assert main([*args, "--epochs", "1", "--hidden", "8", "--count-transform", "occupancy"]) == 0
    assert json.loads((out / "model.json").read_text())["config"]["count_transform"] == "occupancy"
    assert main([*args, "--epochs", "2", "--resume"]) == 0
    assert json.loads((out / "model.json").read_text())["config"]["count_transform"] == "occupancy"
    capsys.readouterr()
    assert main([*args, "--epochs", "3", "--resume", "--count-transform", "log1p"]) == 2
    assert "count transform" in capsys.readouterr().err
    voxnet = ["collision", "train", "--model", "voxnet", "--data", str(tiny), "--out", str(tmp_path / "v")]
    assert main([*voxnet, "--count-transform", "occupancy"]) == 2
    assert "--count-transform" in capsys.readouterr().err

    model = load_checkpoint(out)[0].eval()
    from freespace.io.barn import load_barn_dataset

    x = torch.from_numpy(load_barn_dataset(tiny).test.cgm[:4])
    denser = x.clone()
    denser[:, 0] = torch.where(denser[:, 0] > 0, denser[:, 0] * 7, denser[:, 0])  # 7 x the hits, the same cells
    with torch.no_grad():
        want = torch.softmax(model(x), 1).numpy()
        np.testing.assert_allclose(torch.softmax(model(denser), 1).numpy(), want, atol=1e-6)


def test_reference_jitter_is_a_training_setting_of_fence_plane_cgmnets(tiny, tmp_path, capsys):
    """--reference-jitter LO HI: in the run's training config, which a resume must give again (as every training
    setting); refused out of range and for a model that reads no fence plane."""
    args = ["collision", "train", "--model", "cgmnet", "--data", str(tiny), "--batch-size", "4", "--hidden", "8"]
    out = tmp_path / "jit"
    assert main([*args, "--out", str(out), "--epochs", "1", "--reference-jitter", "0.01", "0.03"]) == 0
    assert json.loads((out / "model.json").read_text())["metadata"]["train_config"]["reference_jitter"] == [0.01, 0.03]
    capsys.readouterr()
    assert main([*args, "--out", str(out), "--epochs", "2", "--resume"]) == 2
    assert "resume needs the same training config" in capsys.readouterr().err
    assert main([*args, "--out", str(out), "--epochs", "2", "--resume", "--reference-jitter", "0.01", "0.03"]) == 0
    assert json.loads((out / "model.json").read_text())["metadata"]["train_config"]["reference_jitter"] == [0.01, 0.03]
    assert main([*args, "--out", str(tmp_path / "far"), "--reference-jitter", "0", "0.5"]) == 2
    assert "reference_jitter must be (lo, hi) metres" in capsys.readouterr().err
    sensor = [*args, "--out", str(tmp_path / "s"), "--depth-reference", "sensor", "--reference-jitter", "0", "0.02"]
    assert main(sensor) == 2
    assert "--reference-jitter moves the fence plane" in capsys.readouterr().err
    voxnet = ["collision", "train", "--model", "voxnet", "--data", str(tiny), "--out", str(tmp_path / "v")]
    assert main([*voxnet, "--reference-jitter", "0", "0.02"]) == 2
    assert "--reference-jitter moves the fence plane" in capsys.readouterr().err


def test_plane_candidates_are_the_models_and_reach_its_references(tiny, tmp_path, capsys):
    """--plane-candidates: saved in the config, used for the side input the model reads (and for its ONNX
    note), kept on resume, refused for another value, another model or out of range; a config without the
    field (a checkpoint made before it) reads as 2 candidates."""
    from freespace.grid.plane import fence_depth_f32
    from freespace.models import load_checkpoint
    from freespace.models.cgmnet import CGMNetConfig

    out = tmp_path / "cand"
    args = ["collision", "train", "--model", "cgmnet", "--data", str(tiny), "--out", str(out), "--batch-size", "4"]
    assert main([*args, "--epochs", "1", "--hidden", "8", "--plane-candidates", "8"]) == 0
    assert json.loads((out / "model.json").read_text())["config"]["plane_candidates"] == 8
    assert main([*args, "--epochs", "2", "--resume"]) == 0
    assert json.loads((out / "model.json").read_text())["config"]["plane_candidates"] == 8
    capsys.readouterr()
    assert main([*args, "--epochs", "3", "--resume", "--plane-candidates", "2"]) == 2
    assert "8 candidate planes" in capsys.readouterr().err
    voxnet = ["collision", "train", "--model", "voxnet", "--data", str(tiny), "--out", str(tmp_path / "v")]
    assert main([*voxnet, "--plane-candidates", "8"]) == 2
    assert "--plane-candidates is CGMNet's option" in capsys.readouterr().err
    assert main([*args[:-4], "--out", str(tmp_path / "c0"), "--plane-candidates", "0"]) == 2
    assert "--plane-candidates must be in [1, 64]" in capsys.readouterr().err
    # The training split's references from other candidates: recorded, and kept when the run resumes.
    mixed = [*args[:-4], "--out", str(tmp_path / "mixed"), "--batch-size", "4", "--hidden", "8"]
    assert main([*mixed, "--epochs", "1", "--plane-candidates", "8", "--train-plane-candidates", "1"]) == 0
    card = json.loads((tmp_path / "mixed" / "model.json").read_text())
    assert (card["config"]["plane_candidates"], card["metadata"]["train_plane_candidates"]) == (8, 1)
    assert main([*mixed, "--epochs", "2", "--resume"]) == 0
    card = json.loads((tmp_path / "mixed" / "model.json").read_text())
    assert (card["config"]["plane_candidates"], card["metadata"]["train_plane_candidates"]) == (8, 1)
    assert json.loads((out / "model.json").read_text())["metadata"]["train_plane_candidates"] == 8

    model = load_checkpoint(out)[0].eval()
    cgm = load_barn_dataset(tiny).test.cgm[:3]
    side = model.side_input(torch.from_numpy(cgm)).numpy()
    for i in range(len(cgm)):
        np.testing.assert_array_equal(side[i, 0], fence_depth_f32(cgm[i], model.config.grid, 1.3, 8))
    saved = json.loads((out / "model.json").read_text())["config"]
    del saved["plane_candidates"]
    assert CGMNetConfig(**{**saved, "grid": model.config.grid}).plane_candidates == 2
    with pytest.raises(FreespaceInputError, match="plane_candidates"):
        CGMNetConfig(plane_candidates=0)


def test_family_benchmark_folds_keep_to_the_families_asked_for():
    from freespace.synth.barn_families import FAMILY_AXES, all_families, parse_families

    bench = _load_benchmark("collision_families")
    # Every family: fold k holds out the k-th of every axis that has one, and nothing is restricted.
    assert bench.held_out(0) == {axis: families[0] for axis, families in FAMILY_AXES.items()}
    assert bench.restricted(all_families()) == []
    five = "post_and_rail,neck_rail,headlock,diagonal,cable"
    axes = parse_families([f"fence={five}"])
    assert bench.held_out(5, axes) == {"clutter": "column", "sensor": "real"}  # no sixth fence family left
    assert "fence" in bench.held_out(4, axes) and bench.held_out(4, axes)["fence"] == "cable"
    assert bench.restricted(axes) == [f"fence={five}"]
    assert bench.restricted(axes, skip="fence") == []
    with pytest.raises(SystemExit):
        bench.main(["--out", "unused", "--families", "fence=tractor"])


def test_head_is_the_models_kept_on_resume_and_refused_elsewhere(tiny, tmp_path, capsys):
    """--head pool: saved in the config and used by eval and predict, kept on resume, another head on resume
    refused, refused for VoxNet; the native engine (the default) and torch agree on it, and native-int8 (the paper
    head's FC 1 in int8) refuses it with a reason, not a traceback."""
    out = tmp_path / "pool"
    args = ["collision", "train", "--model", "cgmnet", "--data", str(tiny), "--out", str(out), "--batch-size", "4"]
    assert main([*args, "--epochs", "1", "--hidden", "8", "--head", "pool"]) == 0
    config = json.loads((out / "model.json").read_text())["config"]
    assert config["head"] == "pool" and config["head_channels"] == 64
    assert main([*args, "--epochs", "2", "--resume"]) == 0
    assert json.loads((out / "model.json").read_text())["config"]["head"] == "pool"
    capsys.readouterr()
    assert main([*args, "--epochs", "3", "--resume", "--head", "fc"]) == 2
    assert "resume needs the run's own head, 'pool'" in capsys.readouterr().err
    scored = {}
    for engine in ("native", "torch"):
        assert main(["collision", "eval", "--checkpoint", str(out), "--data", str(tiny), "--json", "--engine",
                     engine]) == 0  # fmt: skip
        (scored[engine],) = json.loads(capsys.readouterr().out)
    assert 0.0 <= scored["native"]["accuracy"] <= 1.0
    assert scored["native"]["accuracy"] == scored["torch"]["accuracy"]
    assert main(["collision", "eval", "--checkpoint", str(out), "--data", str(tiny), "--engine", "native-int8"]) == 2
    err = capsys.readouterr().err
    assert "pool head's FC 1 is small" in err and "Traceback" not in err
    voxnet = ["collision", "train", "--model", "voxnet", "--data", str(tiny), "--out", str(tmp_path / "v")]
    assert main([*voxnet, "--head", "pool"]) == 2
    assert "--head is CGMNet's option" in capsys.readouterr().err
