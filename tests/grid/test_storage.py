import json
import zipfile

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec, collision_grid_map, load_cgm, save_cgm


def _cgm():
    rng = np.random.default_rng(0)
    return collision_grid_map(rng.uniform([-0.8, -0.6, 0], [0.8, 0.6, 2.2], (20000, 3)))


def test_round_trip_float32(tmp_path):
    cgm = _cgm()
    path = save_cgm(tmp_path / "a.cgm.npz", cgm, GridSpec(), meta={"source": "x.ply"})
    f = load_cgm(path)
    np.testing.assert_array_equal(f.cgm, cgm)
    assert f.spec == GridSpec() and f.meta == {"source": "x.ply"} and f.stored_dtype == "float32"
    assert f.frames == 1


def test_float16_is_smaller_and_close(tmp_path):
    cgm = _cgm()
    p32 = save_cgm(tmp_path / "a.cgm.npz", cgm, GridSpec())
    p16 = save_cgm(tmp_path / "b.cgm.npz", cgm, GridSpec(), float16=True)
    assert p16.stat().st_size < p32.stat().st_size
    f = load_cgm(p16)
    assert f.stored_dtype == "float16" and f.cgm.dtype == np.float32
    np.testing.assert_array_equal(f.cgm[0], cgm[0])  # counts below 2048 are exact
    np.testing.assert_allclose(f.cgm[1], cgm[1], atol=2e-3)


def test_batch_and_spec_inside(tmp_path):
    spec = GridSpec(x_min=-1, x_max=1, y_min=-1, y_max=1, resolution=0.1)
    batch = np.zeros((3, *spec.shape), np.float32)
    f = load_cgm(save_cgm(tmp_path / "b.cgm.npz", batch, spec))
    assert f.spec == spec and f.frames == 3


def test_save_refuses_wrong_shape(tmp_path):
    with pytest.raises(FreespaceInputError, match=r"must be"):
        save_cgm(tmp_path / "x.cgm.npz", np.zeros((2, 10, 10), np.float32), GridSpec())
    assert not list(tmp_path.iterdir())


def _write_npz(path, **arrays):
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize(
    "make",
    [
        lambda p: p.write_bytes(b""),
        lambda p: p.write_bytes(b"PK\x03\x04garbage"),
        lambda p: _write_npz(p, other=np.zeros(3)),
        lambda p: _write_npz(p, cgm=np.zeros((2, 100, 150), np.float32), header=np.frombuffer(b"\xff", np.uint8)),
        lambda p: _write_npz(
            p,
            cgm=np.zeros((2, 100, 150), np.float32),
            header=np.frombuffer(json.dumps({"format": "other"}).encode(), np.uint8),
        ),
        lambda p: _write_npz(
            p,
            cgm=np.zeros((2, 10, 10), np.float32),
            header=np.frombuffer(json.dumps({"format": "freespace-cgm", "version": 1, "spec": {}}).encode(), np.uint8),
        ),
        lambda p: _write_npz(
            p,
            cgm=np.zeros((2, 100, 150), np.int32),
            header=np.frombuffer(json.dumps({"format": "freespace-cgm", "version": 1, "spec": {}}).encode(), np.uint8),
        ),
        lambda p: _write_npz(
            p,
            cgm=np.zeros((2, 100, 150), np.float32),
            header=np.frombuffer(
                json.dumps({"format": "freespace-cgm", "version": 1, "spec": {"resolution": -1}}).encode(),
                np.uint8,
            ),
        ),
        lambda p: _write_npz(p, cgm=np.array([object()], dtype=object), header=np.frombuffer(b"{}", np.uint8)),
    ],
)
def test_load_refuses_malformed(tmp_path, make):
    path = tmp_path / "bad.cgm.npz"
    try:
        make(path)
    except ValueError:  # numpy refusing to write the object array without pickle: write it with pickle
        np.savez(path, cgm=np.array([object()], dtype=object), header=np.frombuffer(b"{}", np.uint8))
    with pytest.raises(FreespaceInputError, match=r"bad\.cgm\.npz"):
        load_cgm(path)


def test_load_missing(tmp_path):
    with pytest.raises(FreespaceInputError, match="no such file"):
        load_cgm(tmp_path / "nope.cgm.npz")


def test_truncated_zip(tmp_path):
    good = save_cgm(tmp_path / "g.cgm.npz", _cgm(), GridSpec())
    bad = tmp_path / "bad.cgm.npz"
    bad.write_bytes(good.read_bytes()[:200])
    with pytest.raises(FreespaceInputError, match=r"bad\.cgm\.npz"):
        load_cgm(bad)
    assert zipfile.is_zipfile(good)
