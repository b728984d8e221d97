"""Edited settings and checkpoints that were once believed, through the command line: each exits with 2 and one line
``freespace: error: <file>: ...`` naming the field, before anything is allocated for it.

The corpus is written here from the shipped collision model and small files: a rule's ``margin: NaN`` (which
called every frame "no collision"), CGMNet's ``hidden`` of 20000 (3 GB allocated before the weights refused it),
4096 (a model that fits the limits but not the weights), 1e9, 1e40 and 10**400, a grid of 1e-4 m cells, and JSON
or TOML nested 5,000 deep in a checkpoint card, a grid spec, intrinsics, a data set card and a training config.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from freespace.cli import main
from freespace.grid import GridSpec
from freespace.io import write_ply
from freespace.models.rule import FenceRule

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "src" / "freespace" / "pretrained" / "collision_default"
DEEP = "[" * 5000 + "]" * 5000
HUGE = str(10**400)


@pytest.fixture(scope="module")
def cloud(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fence-like cloud in the default grid: a model that believed a bad checkpoint would predict on it."""
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-0.7, 0.7, 500), rng.uniform(-0.45, 0.45, 500), np.full(500, 0.8)])
    path = tmp_path_factory.mktemp("cloud") / "frame.ply"
    write_ply(path, points.astype(np.float32))
    return path


def _edited_model(tmp_path: Path, old: str, new: str) -> Path:
    """A copy of the shipped collision model with the first ``old`` (the config comes before the metadata)
    replaced by ``new`` in its model.json: text, as a person would edit it."""
    run = tmp_path / "model"
    shutil.copytree(SHIPPED, run)
    card = run / "model.json"
    text = card.read_text()
    assert old in text and text.index(old) < text.index('"metadata"'), old
    card.write_text(text.replace(old, new, 1))
    return run


def _refused(capsys: pytest.CaptureFixture[str], argv: list[str], *fragments: str) -> str:
    """``main(argv)`` exits with 2 and one stderr line ``freespace: error: ...`` holding every fragment."""
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("freespace: error: "), err
    for fragment in fragments:
        assert fragment in err[0], err[0]
    return err[0]


@pytest.mark.parametrize(
    ("old", "new", "fragments"),
    [
        ('"hidden": 32', '"hidden": 20000', ("CGMNetConfig.hidden must be an integer in [1, 8192] (MAX_CHANNELS)",)),
        ('"hidden": 32', '"hidden": 1e9', ("CGMNetConfig.hidden must be an integer", "got 1000000000.0")),
        ('"hidden": 32', '"hidden": 1000000000', ("CGMNetConfig.hidden must be an integer in [1, 8192]",)),
        ('"hidden": 32', '"hidden": 1e40', ("CGMNetConfig.hidden must be an integer", "got 1e+40")),
        ('"hidden": 32', f'"hidden": {10**40}', ("config.hidden must be a number within 64 bits",)),
        ('"hidden": 32', f'"hidden": {HUGE}', ("config.hidden must be a number within 64 bits", "400+ digits")),
        ('"hidden": 32', f'"hidden": {DEEP}', ("not valid JSON: nested deeper than 32 levels (MAX_NESTING)",)),
        ('"hidden": 32', '"hidden": NaN', ("config.hidden must be a finite number, got NaN",)),
        ('"resolution": 0.01', '"resolution": 1e-4', ("GridSpec has 150,000,000 cells", "(MAX_CELLS)")),
        ('"resolution": 0.01', '"resolution": Infinity', ("config.grid.resolution must be a finite number",)),
        ('"conv1_channels": 20', '"conv1_channels": 20, "layers": 3', ("unknown config field(s) ['layers']",)),
        ('"format": "freespace-checkpoint"', '"format": "freespace-checkpoint", "extra": 1', ("unknown key(s)",)),
    ],
)
def test_an_edited_card_is_refused_naming_the_field(tmp_path, capsys, cloud, old, new, fragments):
    run = _edited_model(tmp_path, old, new)
    line = _refused(capsys, ["collision", "predict", "--checkpoint", str(run), str(cloud)], *fragments)
    assert "model.json: " in line


def test_a_card_that_fits_the_limits_but_not_the_weights(tmp_path, capsys, cloud):
    run = _edited_model(tmp_path, '"hidden": 32', '"hidden": 4096')
    _refused(
        capsys,
        ["collision", "predict", "--checkpoint", str(run), str(cloud)],
        "model.safetensors: 'fc1.weight' has shape (32, 128), the config needs (4096, 128)",
    )


def test_a_nan_margin_in_a_rule_is_refused(tmp_path, capsys, cloud):
    folder = tmp_path / "rule"
    folder.mkdir()
    path = FenceRule(spec=GridSpec(cell_depth="nearest"), margin=0.04, min_cells=5, max_front=0.5).save(
        folder / "rule.json"
    )
    assert main(["collision", "predict", "--checkpoint", str(folder), str(cloud)]) == 0  # the rule as saved runs
    capsys.readouterr()
    path.write_text(path.read_text().replace('"margin": 0.04', '"margin": NaN'))
    _refused(
        capsys,
        ["collision", "predict", "--checkpoint", str(folder), str(cloud)],
        "rule.json: config.margin must be a finite number, got NaN",
    )
    path.write_text(path.read_text().replace('"margin": NaN', '"margin": 0.9'))
    _refused(
        capsys,
        ["collision", "predict", "--checkpoint", str(folder), str(cloud)],
        "rule.json: FenceRule.margin must be a number in [0.0, 0.5)",
    )


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ('{"x_min": ' + DEEP + "}", "grid.json: not valid JSON: nested deeper than 32 levels"),
        ('{"x_min": ' + HUGE + "}", "grid.json: x_min must be a number within 64 bits"),
        ('{"resolution": 1e-4}', "grid.json: GridSpec has 150,000,000 cells"),
        ('{"z_max": NaN}', "grid.json: z_max must be a finite number, got NaN"),
    ],
)
def test_a_bad_grid_spec_is_refused(tmp_path, capsys, cloud, text, fragment):
    grid = tmp_path / "grid.json"
    grid.write_text(text)
    _refused(capsys, ["cgm", "build", str(cloud), "--grid", str(grid), "--out", str(tmp_path / "out")], fragment)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ('{"fx": ' + DEEP + "}", "cam.json: not valid JSON: nested deeper than 32 levels"),
        ('{"fx": 500, "fy": 500, "cx": 3, "cy": ' + HUGE + "}", "cam.json: cy must be a number within 64 bits"),
        ('{"fx": NaN, "fy": 500, "cx": 3, "cy": 3}', "cam.json: fx must be a finite number, got NaN"),
    ],
)
def test_bad_intrinsics_are_refused(tmp_path, capsys, text, fragment):
    depth = tmp_path / "depth.png"
    Image.fromarray(np.full((8, 8), 1000, np.uint16)).save(depth)
    cam = tmp_path / "cam.json"
    cam.write_text(text)
    argv = ["cgm", "build", str(depth), "--intrinsics", str(cam), "--out", str(tmp_path / "out")]
    _refused(capsys, argv, fragment)


def test_a_deep_data_set_card_is_refused(tmp_path, capsys):
    data = tmp_path / "barn"
    data.mkdir()
    (data / "card.json").write_text('{"format": "freespace-barn", "spec": ' + DEEP + "}")
    argv = ["collision", "train", "--model", "rule", "--data", str(data), "--out", str(tmp_path / "run")]
    _refused(capsys, argv, "card.json: not valid JSON: nested deeper than 32 levels")


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("deep = " + DEEP, "tiny.toml: not valid TOML: nested deeper than 32 levels"),
        ("crop_size = [100000, 100000]", "tiny.toml: SegTrainConfig.crop_size[0] must be an integer in [1, 8192]"),
        ("[model]\naspp_channels = 1000000", "tiny.toml: DeepLabV3PlusConfig.aspp_channels must be an integer in"),
        ("lr = nan", "tiny.toml: lr must be a finite number, got NaN"),
        ("seed = " + HUGE, "tiny.toml: seed must be a number within 64 bits"),
    ],
)
def test_a_bad_training_config_is_refused(tmp_path, capsys, text, fragment):
    config = tmp_path / "tiny.toml"
    config.write_text(text + "\n")
    argv = ["drive", "train", "--config", str(config), "--data", str(tmp_path), "--out", str(tmp_path / "run")]
    _refused(capsys, argv, fragment)


def test_a_collision_config_with_a_nan_is_refused(tmp_path, capsys):
    config = tmp_path / "tiny.json"
    config.write_text('{"epochs": 2, "lr": NaN}')
    argv = ["collision", "train", "--model", "cgmnet", "--data", str(tmp_path), "--config", str(config)]
    _refused(capsys, [*argv, "--out", str(tmp_path / "run")], "tiny.json: lr must be a finite number, got NaN")


_PEAK = """
import resource, sys
from freespace.cli import main
import freespace.models, torch  # what every run imports: the baseline
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
code = main(sys.argv[1:])
print(code, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)
"""


@pytest.mark.parametrize("hidden", [20000, 4096])
def test_a_refused_card_allocates_nothing(tmp_path, cloud, hidden):
    """Peak memory of the refusal, in a process of its own: hidden 20000 once allocated 3 GB (the network, built
    before the weights were compared), 4096 would allocate 540 MB."""
    run = _edited_model(tmp_path, '"hidden": 32', f'"hidden": {hidden}')
    argv = ["collision", "predict", "--checkpoint", str(run), str(cloud)]
    done = subprocess.run([sys.executable, "-c", _PEAK, *argv], capture_output=True, text=True, timeout=300)
    code, grown_kb = map(int, done.stdout.split())
    assert code == 2, done.stderr
    assert grown_kb < 150_000, f"peak memory grew by {grown_kb} KB while refusing the card"
