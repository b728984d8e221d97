import json
import subprocess
import sys

import numpy as np
import pytest

from freespace.cli import main
from freespace.grid import GridSpec, collision_grid_map, load_cgm
from freespace.io import write_pcd, write_ply


@pytest.fixture
def cloud():
    rng = np.random.default_rng(0)
    return rng.uniform([-0.8, -0.6, 0.1], [0.8, 0.6, 2.1], (3000, 3)).astype(np.float32)


def test_version_and_help_through_python_m():
    out = subprocess.run([sys.executable, "-m", "freespace", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("freespace ")
    out = subprocess.run([sys.executable, "-m", "freespace", "cgm", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "build" in out.stdout and "info" in out.stdout


def test_the_program_exits_with_the_commands_code_and_freezes_the_heap_first(monkeypatch):
    """``freespace`` and ``python -m freespace`` run :func:`freespace.cli.program`: the command's exit code, with
    what is alive frozen before the interpreter's teardown (its collections of torch's heap took 1-1.5 s)."""
    import freespace.cli as cli

    calls = []
    monkeypatch.setattr(cli, "main", lambda: calls.append("main") or 2)
    monkeypatch.setattr(cli.gc, "freeze", lambda: calls.append("freeze"))
    with pytest.raises(SystemExit) as stop:
        cli.program()
    assert stop.value.code == 2 and calls == ["main", "freeze"]


def test_build_writes_one_cgm_per_input(tmp_path, cloud, capsys):
    a, b = tmp_path / "a.ply", tmp_path / "b.pcd"
    write_ply(a, cloud)
    write_pcd(b, cloud.astype(np.float64), data="binary_compressed")
    out = tmp_path / "out"
    assert main(["cgm", "build", str(a), str(b), "--out", str(out)]) == 0
    expected = collision_grid_map(cloud, GridSpec(cell_depth="nearest"))  # the commands' default channel 1
    for stem in ("a", "b"):
        f = load_cgm(out / f"{stem}.cgm.npz")
        assert f.spec == GridSpec(cell_depth="nearest")
        np.testing.assert_array_equal(f.cgm[0], expected[0])
        np.testing.assert_allclose(f.cgm[1], expected[1], rtol=1e-6)
        assert f.meta["points"] == 3000 and f.meta["points_in_grid"] == int(expected[0].sum())
    assert "a.cgm.npz" in capsys.readouterr().out


def test_build_folder_grid_options_and_plot(tmp_path, cloud):
    src = tmp_path / "in"
    src.mkdir()
    write_ply(src / "x.ply", cloud)
    out = tmp_path / "out"
    rc = main(["cgm", "build", str(src), "--out", str(out), "--plot", "--resolution", "0.05", "--float16"])
    assert rc == 0
    f = load_cgm(out / "x.cgm.npz")
    assert f.spec.resolution == 0.05 and f.spec.shape == (2, 20, 30) and f.stored_dtype == "float16"
    png = out / "x.png"
    assert png.stat().st_size > 5000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "name, content",
    [
        (
            "trunc.ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\n"
            b"property float y\nproperty float z\nend_header\n" + b"\0" * 40,
        ),
        ("garbage.pcd", b"\x00\x01\x02 not a pcd"),
        ("empty.npy", b""),
        ("odd.bin", b"\0" * 17),
    ],
)
def test_malformed_input_exit_2_one_line_no_output(tmp_path, cloud, capsys, name, content):
    bad = tmp_path / name
    bad.write_bytes(content)
    good = tmp_path / "good.ply"
    write_ply(good, cloud)
    out = tmp_path / "out"
    assert main(["cgm", "build", str(bad), str(good), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and name in err[0] and "Traceback" not in err[0]
    assert not (out / f"{bad.name.split('.')[0]}.cgm.npz").exists()
    assert (out / "good.cgm.npz").exists()  # the good input is still built
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_missing_input(tmp_path, capsys):
    assert main(["cgm", "build", str(tmp_path / "nope.ply"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "nope.ply" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()  # nothing built: no empty output folder left behind


def test_a_folder_without_inputs_is_an_error(tmp_path, capsys):
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "notes.txt").write_text("not a cloud")
    assert main(["cgm", "build", str(tmp_path / "in"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "in: no input files in this folder" in err and ".ply" in err
    assert not (tmp_path / "o").exists()


def test_subprocess_error_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1\n")
    r = subprocess.run(
        [sys.executable, "-m", "freespace", "cgm", "build", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "bad.ply" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_bad_grid_option_is_a_clean_error(tmp_path, cloud, capsys):
    src = tmp_path / "x.ply"
    write_ply(src, cloud)
    assert main(["cgm", "build", str(src), "--out", str(tmp_path / "o"), "--resolution", "-1"]) == 2
    assert "resolution" in capsys.readouterr().err


def test_depth_png_with_sidecar_intrinsics(tmp_path):
    from PIL import Image

    depth = np.full((48, 64), 1000, dtype=np.uint16)
    Image.fromarray(depth).save(tmp_path / "d.png")
    (tmp_path / "d.json").write_text(json.dumps({"fx": 50, "fy": 50, "cx": 31.5, "cy": 23.5, "depth_scale": 0.001}))
    out = tmp_path / "out"
    assert main(["cgm", "build", str(tmp_path / "d.png"), "--out", str(out)]) == 0
    f = load_cgm(out / "d.cgm.npz")
    assert f.cgm[0].sum() == 48 * 64
    np.testing.assert_allclose(f.cgm[1][f.cgm[0] > 0], 1.0, rtol=1e-6)


def test_kitti_bin_is_turned_into_the_sensor_frame(tmp_path):
    # A LiDAR point 1 m ahead (x forward), 0.205 m left (y), 0.105 m up (z) is at x=-0.205, y=-0.105, z=1 in
    # the sensor frame: column floor(0.545 / 0.01) = 54, row floor(0.395 / 0.01) = 39.
    rec = np.array([[1.0, 0.205, 0.105, 0.5]], dtype=np.float32)
    (tmp_path / "000000.bin").write_bytes(rec.tobytes())
    out = tmp_path / "out"
    assert main(["cgm", "build", str(tmp_path / "000000.bin"), "--out", str(out)]) == 0
    cgm = load_cgm(out / "000000.cgm.npz").cgm
    iy, ix = np.argwhere(cgm[0] > 0)[0]
    assert (iy, ix) == (39, 54)


def test_info(tmp_path, cloud, capsys):
    src = tmp_path / "x.ply"
    write_ply(src, cloud)
    main(["cgm", "build", str(src), "--out", str(tmp_path / "o")])
    capsys.readouterr()
    assert main(["cgm", "info", str(tmp_path / "o" / "x.cgm.npz"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["cells"] == [100, 150] and info["frames"] == 1
    assert info["raw_cloud_bytes"] == 3000 * 12 and info["bytes_per_frame"] > 0
    assert main(["cgm", "info", str(tmp_path / "o" / "x.cgm.npz")]) == 0
    assert "KB on disk" in capsys.readouterr().out
    assert main(["cgm", "info", str(src)]) == 2


def test_build_cell_depth_and_info(tmp_path, cloud, capsys):
    """The nearest z by default (as barn data sets and the shipped collision model), the mean with
    ``--cell-depth mean``; a --grid file without cell_depth means the paper's mean (the file contract)."""
    from freespace.cli.barn import BARN_CELL_DEPTH
    from freespace.models.variants import DEFAULT_COLLISION_MODEL, pretrained_path
    from freespace.predict.collision import load_collision_model

    write_ply(tmp_path / "a.ply", cloud)
    out = tmp_path / "out"
    assert main(["cgm", "build", str(tmp_path / "a.ply"), "--out", str(out)]) == 0
    spec = GridSpec(cell_depth="nearest")
    assert (
        load_cgm(out / "a.cgm.npz").spec == spec == load_collision_model(pretrained_path(DEFAULT_COLLISION_MODEL)).spec
    )
    assert BARN_CELL_DEPTH == "nearest"
    np.testing.assert_array_equal(load_cgm(out / "a.cgm.npz").cgm, collision_grid_map(cloud, spec, backend="reference"))
    capsys.readouterr()
    assert main(["cgm", "info", str(out / "a.cgm.npz")]) == 0
    assert "the nearest (smallest) z of each cell" in capsys.readouterr().out
    assert main(["cgm", "build", str(tmp_path / "a.ply"), "--out", str(out), "--cell-depth", "mean"]) == 2  # exists
    assert "--overwrite" in capsys.readouterr().err
    assert (
        main(["cgm", "build", str(tmp_path / "a.ply"), "--out", str(out), "--cell-depth", "mean", "--overwrite"]) == 0
    )
    assert load_cgm(out / "a.cgm.npz").spec == GridSpec()
    (tmp_path / "grid.json").write_text(json.dumps({"resolution": 0.02}))
    grid = ["--grid", str(tmp_path / "grid.json"), "--overwrite"]
    assert main(["cgm", "build", str(tmp_path / "a.ply"), "--out", str(out), *grid]) == 0
    assert load_cgm(out / "a.cgm.npz").spec == GridSpec(resolution=0.02)
    with pytest.raises(SystemExit) as info:
        main(["cgm", "build", str(tmp_path / "a.ply"), "--out", str(out), "--cell-depth", "median"])
    assert info.value.code == 2
