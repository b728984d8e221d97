"""`freespace drive train | eval | segment | generate` on a tiny BDD100K-layout data set written here."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from _helpers import TINY_DEEPLAB_TOML, checkpoint_info, error_lines, train_run, write_bdd
from freespace.cli import main

H, W = 32, 48
TINY_TOML = (
    """\
base_size = [32, 48]
crop_size = [24, 40]
scale_range = [0.75, 1.25]
batch_size = 4
iterations = 2
workers = 0
log_every = 1
"""
    + TINY_DEEPLAB_TOML
)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return write_bdd(tmp_path_factory.mktemp("bdd"), n_train=4, horizon_jitter=0)


@pytest.fixture(scope="module")
def run(tiny, config, tmp_path_factory) -> Path:
    return train_run(tmp_path_factory, "drive", config, tiny)


# --------------------------------------------------------------------------------------------------- train


def test_train_writes_the_checkpoint(run):
    info = checkpoint_info(run)
    meta = info["metadata"]
    assert info["classes"] == ["background", "ego_lane", "other_lanes", "obstacle"]
    assert meta["input_size"] == [H, W] and meta["iteration"] == 2
    assert meta["data"]["format"] == "bdd100k" and meta["data"]["frames"] == 4 and meta["data"]["val_frames"] == 2
    assert meta["metrics"]["val"]["frames"] == 2


def test_train_resume_continues_the_run(tiny, config, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["drive", "train", "--config", str(config), "--data", str(tiny), "--out", str(out), "--no-val"]
    assert main([*args, "--iterations", "1"]) == 0
    assert main([*args, "--iterations", "1"]) == 2  # a fresh run does not overwrite one
    assert "already holds a run" in error_lines(capsys)[0]
    assert main([*args, "--iterations", "3", "--resume"]) == 0
    assert json.loads((out / "model.json").read_text())["metadata"]["iteration"] == 3
    assert "3/3 iterations" in capsys.readouterr().out


def test_train_stop_after_then_resume_keeps_the_schedule(tiny, config, tmp_path, capsys):
    out = tmp_path / "parts"
    args = ["drive", "train", "--config", str(config), "--data", str(tiny), "--out", str(out), "--no-val"]
    assert main([*args, "--iterations", "4", "--stop-after", "2"]) == 0
    meta = json.loads((out / "model.json").read_text())["metadata"]
    assert meta["iteration"] == 2 and meta["max_iterations"] == 4
    assert "2/4 iterations" in capsys.readouterr().out
    assert main([*args, "--iterations", "4", "--resume"]) == 0  # the same schedule, from iteration 2 on
    assert json.loads((out / "model.json").read_text())["metadata"]["iteration"] == 4
    assert "4/4 iterations" in capsys.readouterr().out
    assert main([*args, "--iterations", "4", "--stop-after", "0"]) == 2


def test_train_on_two_folders_reads_every_frame(tiny, config, tmp_path, capsys):
    other = write_bdd(tmp_path / "other", n_train=3, n_val=0, seed=1, horizon_jitter=0)
    for split in ("val",):  # a folder without a val split: the first folder's val frames are scored
        for sub in ("images/100k", "drivable_maps/labels"):
            (other / sub / split).rmdir()
    out = tmp_path / "run"
    args = ["drive", "train", "--config", str(config), "--data", str(tiny), str(other), "--out", str(out)]
    assert main(args) == 0
    assert "the other folders' are scored" in capsys.readouterr().err
    data = json.loads((out / "model.json").read_text())["metadata"]["data"]
    assert data["root"] == [str(tiny), str(other)] and data["frames"] == 4 + 3 and data["val_frames"] == 2
    assert main([*args[:6], str(tiny), "--out", str(tmp_path / "twice")]) == 2
    assert "names this folder twice" in error_lines(capsys)[0]
    assert not (tmp_path / "twice").exists()


def test_concat_road_datasets_refuses_other_schemes(tiny):
    from freespace.core.errors import FreespaceInputError
    from freespace.drive import concat_road_datasets, load_road_dataset

    a = load_road_dataset(tiny, "bdd100k", "train")
    both = concat_road_datasets([a, load_road_dataset(tiny, "bdd100k", "val")])
    assert len(both) == 6 and both.names[4:] == ("val0", "val1")
    assert np.array_equal(both[4].labels, load_road_dataset(tiny, "bdd100k", "val")[0].labels)
    with pytest.raises(FreespaceInputError, match="label scheme 'default' and 'binary'"):
        concat_road_datasets([a, load_road_dataset(tiny, "bdd100k", "train", "binary")])
    with pytest.raises(ValueError, match="at least one"):
        concat_road_datasets([])


def test_train_init_needs_the_same_classes(run, tiny, config, tmp_path, capsys):
    binary = tmp_path / "binary.toml"
    binary.write_text('scheme = "binary"\n' + TINY_TOML)
    args = ["drive", "train", "--data", str(tiny), "--out", str(tmp_path / "fine"), "--no-val", "--init", str(run)]
    assert main([*args, "--config", str(binary)]) == 2
    (line,) = error_lines(capsys)
    assert "classes" in line and "'drivable'" in line and str(run) in line
    assert main([*args, "--config", str(config), "--iterations", "1"]) == 0
    assert json.loads((tmp_path / "fine" / "model.json").read_text())["metadata"]["init"] == str(run)


@pytest.mark.parametrize(
    ("setup", "needle"),
    [
        ("missing_data", "missing folder"),
        ("bad_key", "unknown training config key(s) ['learning_rate']"),
        ("bad_model_key", "unknown model key(s) ['depth']"),
        ("bad_toml", "not valid TOML"),
        ("yaml", "a training config is a .toml or .json file"),
        ("missing_init", "--init checkpoint not found"),
    ],
)
def test_train_user_mistakes_exit_2_with_one_line(setup, needle, tiny, config, tmp_path, capsys):
    cfg, data, extra = config, tiny, []
    if setup == "missing_data":
        data = tmp_path / "nope"
    elif setup == "bad_key":
        cfg = tmp_path / "bad.toml"
        cfg.write_text("learning_rate = 0.1\n")
    elif setup == "bad_model_key":
        cfg = tmp_path / "bad.json"
        cfg.write_text(json.dumps({"model": {"depth": 50}}))
    elif setup == "bad_toml":
        cfg = tmp_path / "bad.toml"
        cfg.write_text("lr = = 1\n")
    elif setup == "yaml":
        cfg = tmp_path / "cfg.yaml"
        cfg.write_text("lr: 0.1\n")
    elif setup == "missing_init":
        extra = ["--init", str(tmp_path / "no_such_run")]
    rc = main(["drive", "train", "--config", str(cfg), "--data", str(data), "--out", str(tmp_path / "o"), *extra])
    assert rc == 2
    (line,) = error_lines(capsys)
    assert needle in line
    assert not (tmp_path / "o" / "model.json").exists()


# --------------------------------------------------------------------------------------------------- eval


def test_eval_json(run, tiny, capsys):
    capsys.readouterr()
    assert main(["drive", "eval", "--checkpoint", str(run), "--data", str(tiny), "--format", "bdd100k", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["frames"] == 2 and set(result["iou"]) == {"background", "ego_lane", "other_lanes", "obstacle"}
    for key in ("miou", "pixel_accuracy", "binary_drivable_iou"):
        assert 0 <= result[key] <= 1
    assert result["drivable_classes"] == ["ego_lane", "other_lanes"]
    assert result["conditions"]["night"]["frames"] == 1 and result["frames_per_second"] > 0
    assert np.array(result["confusion"]).sum() == result["pixels"] == 2 * H * W


def test_eval_and_segment_flip_average(run, tiny, tmp_path, capsys):
    capsys.readouterr()
    argv = ["drive", "eval", "--checkpoint", str(run), "--data", str(tiny), "--json", "--flip-average"]
    assert main(argv) == 0
    flipped = json.loads(capsys.readouterr().out)
    assert flipped["flip_average"] is True and flipped["frames"] == 2
    image = next((tiny / "images/100k/val").iterdir())
    out = tmp_path / "seg"
    assert main(["drive", "segment", "--checkpoint", str(run), str(image), "--out", str(out), "--flip-average"]) == 0
    classes = np.asarray(Image.open(out / f"{image.stem}.png"))
    assert classes.shape == (H, W) and classes.max() < 4


def test_eval_and_segment_scales(run, tiny, tmp_path, capsys):
    capsys.readouterr()
    argv = ["drive", "eval", "--checkpoint", str(run), "--data", str(tiny), "--json", "--scales", "0.75", "1", "1.5"]
    assert main([*argv, "--flip-average"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["scales"] == [0.75, 1.0, 1.5] and result["flip_average"] is True and result["frames"] == 2
    image = next((tiny / "images/100k/val").iterdir())
    out = tmp_path / "seg"
    assert main(["drive", "segment", "--checkpoint", str(run), str(image), "--out", str(out), "--scales", "1.25"]) == 0
    assert np.asarray(Image.open(out / f"{image.stem}.png")).shape == (H, W)


@pytest.mark.parametrize("bad", [["0"], ["1", "9"], ["nan"]])
def test_bad_scales_exit_2_with_one_line(run, tiny, bad, capsys):
    capsys.readouterr()
    assert main(["drive", "eval", "--checkpoint", str(run), "--data", str(tiny), "--scales", *bad]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--scales" in err[0] and "Traceback" not in err[0]


def _write_kitti(training: Path) -> None:
    """A KITTI road ``training`` folder of two H x W frames: road in the lower half, the ego lane's file for um."""
    rng = np.random.default_rng(3)
    (training / "image_2").mkdir(parents=True)
    (training / "gt_image_2").mkdir()
    road = np.zeros((H, W, 3), np.uint8)
    road[:] = (255, 0, 0)
    road[H // 2 :] = (255, 0, 255)
    lane = road.copy()
    lane[H // 2 :, : W // 3] = (255, 0, 0)
    for name in ("um_000000", "umm_000001"):
        Image.fromarray(rng.integers(0, 256, (H, W, 3), dtype=np.uint8)).save(training / "image_2" / f"{name}.png")
        category, number = name.split("_")
        Image.fromarray(road).save(training / "gt_image_2" / f"{category}_road_{number}.png")
    Image.fromarray(lane).save(training / "gt_image_2" / "um_lane_000000.png")


def test_eval_kitti_without_a_split_scores_its_training_folder(run, tmp_path, capsys):
    _write_kitti(tmp_path / "data_road" / "training")
    capsys.readouterr()
    for data in (tmp_path / "data_road", tmp_path / "data_road" / "training"):  # the root or the split's folder
        assert (
            main(["drive", "eval", "--checkpoint", str(run), "--data", str(data), "--format", "kitti", "--json"]) == 0
        )
        result = json.loads(capsys.readouterr().out)
        # only um has a lane file: its H/2 x W road pixels count; umm's road (lane unknown) is ignored
        assert result["frames"] == 2 and result["pixels"] == 2 * H * W - H // 2 * W
    argv = ["drive", "eval", "--checkpoint", str(run), "--data", str(tmp_path / "data_road"), "--format", "kitti"]
    assert main([*argv, "--split", "val"]) == 2
    assert "no ground truth; use 'training'" in error_lines(capsys)[0]


def test_eval_text_and_report(run, tiny, tmp_path, capsys):
    report = tmp_path / "report"
    assert main(["drive", "eval", "--checkpoint", str(run), "--data", str(tiny), "--report", str(report)]) == 0
    out = capsys.readouterr().out
    assert "mIoU" in out and "IoU ego_lane" in out and "night: 1 frames" in out and "frames/s" in out
    assert json.loads((report / "report.json").read_text())["frames"] == 2
    assert "| condition |" in (report / "report.md").read_text()
    pictures = sorted((report / "overlays").glob("*.png"))
    assert [p.stem for p in pictures] == ["val0", "val1"]
    width, height = Image.open(pictures[0]).size
    assert width == 2 * W and height > H  # labels | prediction under a strip of titles


def test_eval_missing_checkpoint_exits_2(tiny, tmp_path, capsys):
    assert main(["drive", "eval", "--checkpoint", str(tmp_path / "none"), "--data", str(tiny)]) == 2
    (line,) = error_lines(capsys)
    assert "checkpoint not found" in line and str(tmp_path / "none") in line


# --------------------------------------------------------------------------------------------------- segment


def test_segment_writes_maps_at_the_input_size_and_reports_bad_images(run, tmp_path, capsys):
    rng = np.random.default_rng(1)
    good_png = tmp_path / "in" / "wide.png"
    good_png.parent.mkdir()
    Image.fromarray(rng.integers(0, 256, (50, 70, 3), dtype=np.uint8)).save(good_png)
    good_jpg = tmp_path / "in" / "small.jpg"
    Image.fromarray(rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)).save(good_jpg)
    bad = tmp_path / "in" / "broken.jpg"
    bad.write_bytes(b"not a jpeg at all")
    missing = tmp_path / "in" / "missing.png"
    out = tmp_path / "out"
    capsys.readouterr()
    args = ["drive", "segment", "--checkpoint", str(run), str(good_png), str(bad), str(missing), str(good_jpg)]
    rc = main([*args, "--out", str(out)])
    assert rc == 2
    lines = error_lines(capsys)
    assert len(lines) == 2 and str(bad) in lines[0] and str(missing) in lines[1]
    for path, (h, w) in ((good_png, (50, 70)), (good_jpg, (20, 30))):
        classes = Image.open(out / f"{path.stem}.png")
        assert classes.mode == "L" and classes.size == (w, h)
        assert np.asarray(classes).max() < 4
        assert Image.open(out / f"{path.stem}_overlay.png").size == (w, h)
    assert sorted(p.name for p in out.iterdir()) == ["small.png", "small_overlay.png", "wide.png", "wide_overlay.png"]


def test_segment_a_folder_all_good(run, tiny, tmp_path):
    out = tmp_path / "out"
    assert (
        main(["drive", "segment", "--checkpoint", str(run), str(tiny / "images" / "100k" / "val"), "--out", str(out)])
        == 0
    )
    assert sorted(p.name for p in out.glob("*.png") if "overlay" not in p.name) == ["val0.png", "val1.png"]


def test_segment_refuses_to_overwrite_its_input(run, tmp_path, capsys):
    image = tmp_path / "frame.png"
    Image.fromarray(np.zeros((H, W, 3), np.uint8)).save(image)
    before = image.read_bytes()
    assert main(["drive", "segment", "--checkpoint", str(run), str(image), "--out", str(tmp_path)]) == 2
    assert "overwrite" in error_lines(capsys)[0] and image.read_bytes() == before


# --------------------------------------------------------------------------------------------------- generate


def test_generate_writes_a_loadable_data_set_with_obstacles(tmp_path, capsys):
    from freespace.drive import load_road_dataset

    out = tmp_path / "roads"
    args = ["drive", "generate", "--n", "3", "--out", str(out), "--seed", "3", "--width", "96", "--height", "64"]
    assert main(args) == 0
    assert str(out) in capsys.readouterr().out
    train = load_road_dataset(out, "bdd100k", "train")
    assert len(train) == 2 and train[0].image.shape == (64, 96, 3) and train[0].labels.shape == (64, 96)
    assert len(load_road_dataset(out, "bdd100k", "val")) == 1
    assert main(["drive", "generate", "--n", "0", "--out", str(tmp_path / "other")]) == 2
    assert "--n must be >= 1" in error_lines(capsys)[0]


def test_generate_takes_a_simulator_config(tmp_path, capsys):
    from freespace.drive import load_road_dataset

    config = tmp_path / "night_truck.toml"
    config.write_text('camera_height_m = [2.4, 2.6]\nconditions = ["night"]\nwidth = 80\nheight = 48\n')
    out = tmp_path / "roads"
    argv = ["drive", "generate", "--n", "2", "--out", str(out), "--seed", "5", "--val-fraction", "0"]
    assert main([*argv, "--config", str(config), "--width", "96"]) == 0  # --width wins over the file's
    card = json.loads((out / "card.json").read_text())
    assert card["config"]["camera_height_m"] == [2.4, 2.6] and card["config"]["conditions"] == ["night"]
    assert card["config"]["width"] == 96 and card["config"]["p_rain"] == 0.15  # the rest: the defaults
    frames = load_road_dataset(out, "bdd100k", "train")
    assert frames[0].image.shape == (48, 96, 3) and all(f.conditions >= {"night"} for f in frames)
    calib = json.loads(next((out / "calib").rglob("*.json")).read_text())
    assert 2.4 <= calib["camera_height_m"] <= 2.6
    capsys.readouterr()
    for text, needle in (
        ("camera_hieght_m = [2, 3]\n", "RoadConfig has no fields ['camera_hieght_m']"),
        ("camera_height_m = [3, 2]\n", "camera_height_m must satisfy"),
        ("p_rain = 2\n", "p_rain must be a probability"),
        ("width = [\n", "not valid TOML"),
    ):
        config.write_text(text)
        assert main([*argv, "--config", str(config), "--overwrite"]) == 2
        (line,) = error_lines(capsys)
        assert needle in line and str(config) in line
    assert main([*argv, "--config", str(tmp_path / "cfg.yaml"), "--overwrite"]) == 2
    assert "a simulator config is a .toml or .json file" in error_lines(capsys)[0]
