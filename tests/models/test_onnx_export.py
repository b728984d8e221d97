"""ONNX export of registered models: onnxruntime agrees with torch, metadata, dynamic batch, errors, the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from _helpers import error_lines
from freespace.cli import main
from freespace.core.errors import FreespaceInputError
from freespace.models import create_model, save_checkpoint
from freespace.models import onnx_export as onnx_export_module
from freespace.models.onnx_export import (
    DEFAULT_ATOL,
    DEFAULT_RTOL,
    export_onnx,
    read_onnx_metadata,
    tolerance_excess,
)

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

H, W = 32, 48
TINY_DEEPLAB = {"width": 0.25, "aspp_channels": 8, "low_level_channels": 8, "decoder_channels": 8, "aspp_rates": [1, 2]}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _session(path: Path):
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def _deeplab() -> nn.Module:
    torch.manual_seed(0)
    return create_model("deeplabv3plus", **TINY_DEEPLAB).eval()


@pytest.fixture(scope="module")
def deeplab_onnx(tmp_path_factory):
    model = _deeplab()
    path = tmp_path_factory.mktemp("onnx") / "deeplab.onnx"
    result = export_onnx(model, path, (1, 3, H, W), metadata={"run": "tiny", "metrics": {"miou": 0.5}})
    return model, path, result


def _ramp_cgms(n: int, grid) -> torch.Tensor:
    """(n, 2, H, W) maps of a fence-like plane (depth rising across the map) with a near blob: planes to fit."""
    _, h, w = grid.shape
    yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    maps = []
    for i in range(n):
        depth = 0.8 + 0.1 * i + 0.004 * xx + 0.002 * yy
        depth = torch.where((yy - 8).abs() + (xx - 5 - i).abs() < 3, depth - 0.1, depth)
        maps.append(torch.stack([torch.full((h, w), 5.0), depth.float()]))
    return torch.stack(maps)


@pytest.mark.parametrize("depth_clip", [None, (-0.3, 0.1)])
def test_fence_plane_cgmnet_exports_with_its_plane_as_a_second_input(tmp_path, make_cgmnet, small_grid, depth_clip):
    """The plane is a Hough vote, not a graph: the file takes it as input "fence_plane_depth" (not a constant)."""
    from freespace.models.cgmnet import fence_plane_depth

    model = make_cgmnet(depth_reference="fence_plane", depth_clip=depth_clip).eval()
    result = export_onnx(model, tmp_path / "cgm.onnx")
    assert result.side_inputs == ("fence_plane_depth",) and result.max_abs_diff <= 1e-4
    session = _session(tmp_path / "cgm.onnx")
    inputs = session.get_inputs()
    assert [i.name for i in inputs] == ["input", "fence_plane_depth"]
    assert inputs[1].shape[1:] == [1, 16, 20] and not isinstance(inputs[1].shape[0], int)
    x = _ramp_cgms(3, small_grid)
    side = fence_plane_depth(x, small_grid)
    assert bool((side > 0).all())  # a plane was fitted to every map
    (got,) = session.run(None, {"input": x.numpy(), "fence_plane_depth": side.numpy()})
    with torch.no_grad():
        want = model(x).numpy()  # torch fits the planes itself
    np.testing.assert_allclose(got, want, atol=1e-4, rtol=0)
    # the graph reads the plane it is given: another plane, other logits
    (moved,) = session.run(None, {"input": x.numpy(), "fence_plane_depth": (side + 0.05).numpy()})
    assert float(np.abs(moved - got).max()) > 1e-3
    meta = read_onnx_metadata(tmp_path / "cgm.onnx")
    assert json.loads(meta["freespace.side_inputs"]) == ["fence_plane_depth"]
    assert "fence_plane_depth" in meta["freespace.normalisation"]
    assert json.loads(meta["freespace.config"])["depth_reference"] == "fence_plane"


@pytest.mark.parametrize(
    ("depth_reference", "depth_clip", "count_transform"),
    [
        ("sensor", None, "log1p"),
        ("frame_mean", None, "log1p"),
        ("frame_mean", (-0.3, 0.1), "log1p"),
        ("frame_mean", (-0.3, 0.1), "occupancy"),
    ],
)
def test_cgmnet_export_matches_torch(
    tmp_path, make_cgmnet, make_cgms, small_grid, device, depth_reference, depth_clip, count_transform
):
    model = make_cgmnet(depth_reference=depth_reference, depth_clip=depth_clip, count_transform=count_transform).to(
        device
    )  # exported on its own device, verified on onnxruntime's CPU
    model.train()
    result = export_onnx(model, tmp_path / "cgm.onnx")  # the grid fixes the input: (1, 2, 16, 20)
    assert model.training  # the training flag is restored
    assert result.input_shape == (1, 2, 16, 20) and result.output_shape == (1, 2)
    assert result.max_abs_diff is not None and result.max_abs_diff <= 1e-4
    x = make_cgms(3)  # another batch size than traced: the batch is dynamic
    (got,) = _session(tmp_path / "cgm.onnx").run(None, {"input": x.numpy()})
    with torch.no_grad():
        want = model.eval()(x.to(device)).cpu().numpy()
    assert got.shape == (3, 2)
    np.testing.assert_allclose(got, want, atol=1e-4, rtol=0)
    meta = read_onnx_metadata(tmp_path / "cgm.onnx")
    assert meta["freespace.architecture"] == "cgmnet" and meta["freespace.task"] == "collision"
    assert json.loads(meta["freespace.classes"]) == ["no_collision", "collision"]
    assert meta["freespace.input_kind"] == "cgm_counts" and meta["freespace.input_scale"] == "1"
    assert json.loads(meta["freespace.grid"]) == small_grid.to_dict()
    assert json.loads(meta["freespace.input_shape"]) == [-1, 2, 16, 20]
    assert count_transform in meta["freespace.normalisation"]


def test_deeplab_export_matches_torch_and_carries_metadata(deeplab_onnx):
    model, path, result = deeplab_onnx
    assert result.max_abs_diff is not None and result.max_abs_diff <= 1e-4
    session = _session(path)
    (inp,) = session.get_inputs()
    assert inp.name == "input" and inp.shape[1:] == [3, H, W] and not isinstance(inp.shape[0], int)
    x = torch.rand(2, 3, H, W, generator=torch.Generator().manual_seed(5))
    (got,) = session.run(None, {"input": x.numpy()})
    with torch.no_grad():
        want = model(x).numpy()
    assert got.shape == (2, 4, H, W)
    np.testing.assert_allclose(got, want, atol=1e-4, rtol=0)
    meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert meta["freespace.format"] == "freespace-onnx" and meta["freespace.version"] == "1"
    assert meta["freespace.architecture"] == "deeplabv3plus" and meta["freespace.task"] == "segmentation"
    assert json.loads(meta["freespace.classes"]) == ["background", "ego_lane", "other_lanes", "obstacle"]
    assert meta["freespace.input_kind"] == "rgb" and meta["freespace.input_layout"] == "NCHW"
    assert meta["freespace.input_scale"] == "255" and "inside" in meta["freespace.normalisation"]
    assert json.loads(meta["freespace.config"])["width"] == 0.25
    assert "freespace.grid" not in meta and json.loads(meta["freespace.side_inputs"]) == []
    assert meta["run"] == "tiny" and json.loads(meta["metrics"]) == {"miou": 0.5}  # the caller's, verbatim


def test_xception_deeplab_exports(tmp_path):
    """The heavy backbone is standard ONNX ops too (separable convolutions, dilation, residual sums)."""
    torch.manual_seed(0)
    head = {"aspp_channels": 8, "low_level_channels": 8, "decoder_channels": 8, "aspp_rates": [1, 2]}
    model = create_model("deeplabv3plus", backbone="xception", xception_middle_blocks=1, output_stride=8, **head).eval()
    result = export_onnx(model, tmp_path / "x.onnx", (1, 3, H, W))
    assert result.max_abs_diff is not None and result.max_abs_diff <= 1e-4
    x = torch.rand(1, 3, H, W, generator=torch.Generator().manual_seed(6))
    (got,) = _session(tmp_path / "x.onnx").run(None, {"input": x.numpy()})
    with torch.no_grad():
        np.testing.assert_allclose(got, model(x).numpy(), atol=1e-4, rtol=0)


@pytest.mark.parametrize("factored", [False, True])
def test_efficientnet_lite_deeplab_exports(tmp_path, factored):
    """TF "same" padding (an asymmetric Pad before each strided convolution) and the road-factored head's
    composition (log-sigmoid, log-softmax, a stable log-add-exp) are standard ONNX ops, at odd and even sizes."""
    torch.manual_seed(0)
    head = {"aspp_channels": 8, "low_level_channels": 8, "decoder_channels": 8, "aspp_rates": [1, 2]}
    model = create_model(
        "deeplabv3plus", backbone="efficientnet_lite", road_head=factored, road_factored=factored, **head
    ).eval()
    for h, w in ((H, W), (H + 3, W + 1)):
        path = tmp_path / f"e{h}x{w}.onnx"
        result = export_onnx(model, path, (1, 3, h, w))
        assert result.max_abs_diff is not None and result.max_abs_diff <= 1e-4
        x = torch.rand(2, 3, h, w, generator=torch.Generator().manual_seed(7))
        (got,) = _session(path).run(None, {"input": x.numpy()})
        with torch.no_grad():
            np.testing.assert_allclose(got, model(x).numpy(), atol=1e-4, rtol=0)
        if factored:  # log-probabilities: they sum to one
            np.testing.assert_allclose(np.exp(got).sum(axis=1), 1.0, atol=1e-5)


def test_static_batch(tmp_path):
    model = _deeplab()
    path = tmp_path / "static.onnx"
    result = export_onnx(model, path, (1, 3, 16, 24), dynamic_batch=False, verify=False)
    assert result.max_abs_diff is None and not result.dynamic_batch
    session = _session(path)
    assert session.get_inputs()[0].shape == [1, 3, 16, 24]
    assert json.loads(read_onnx_metadata(path)["freespace.input_shape"]) == [1, 3, 16, 24]
    with pytest.raises(Exception, match=r"(?i)dimension|shape"):
        session.run(None, {"input": np.zeros((2, 3, 16, 24), np.float32)})


def test_export_errors_name_the_problem(tmp_path, make_cgmnet):
    model = make_cgmnet()
    with pytest.raises(FreespaceInputError, match=r"must end in \.onnx"):
        export_onnx(model, tmp_path / "model.txt")
    (tmp_path / "dir.onnx").mkdir()
    with pytest.raises(FreespaceInputError, match="is a folder") as info:
        export_onnx(model, tmp_path / "dir.onnx")
    assert str(tmp_path / "dir.onnx") in str(info.value)
    (tmp_path / "file").write_text("x")
    with pytest.raises(FreespaceInputError, match="not a folder"):
        export_onnx(model, tmp_path / "file" / "m.onnx")
    with pytest.raises(FreespaceInputError, match=r"takes \(B, 2, 16, 20\)"):
        export_onnx(model, tmp_path / "m.onnx", (1, 2, 32, 32))
    with pytest.raises(FreespaceInputError, match="no fixed input size"):
        export_onnx(_deeplab(), tmp_path / "m.onnx")
    with pytest.raises(FreespaceInputError, match=r"not starting with 'freespace\.'"):
        export_onnx(model, tmp_path / "m.onnx", metadata={"freespace.architecture": "mine"})
    with pytest.raises(FreespaceInputError, match="not a registered freespace model"):
        export_onnx(nn.Conv2d(3, 1, 1), tmp_path / "m.onnx", (1, 3, 8, 8))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.onnx", "file"]  # nothing written


def test_a_failed_verification_leaves_nothing(tmp_path, make_cgmnet, monkeypatch):
    monkeypatch.setattr(onnx_export_module, "_verify", lambda *args: (0.5, 0.5))
    with pytest.raises(FreespaceInputError, match=r"differ from torch's by up to 0\.5") as info:
        export_onnx(make_cgmnet(), tmp_path / "m.onnx")
    assert str(tmp_path / "m.onnx") in str(info.value)
    assert list(tmp_path.iterdir()) == []


def test_tolerance_is_absolute_near_zero_and_relative_in_the_log_probabilities_tail():
    want = np.array([-16.19, -0.5, 0.0], dtype=np.float32)
    tail = want + np.array([1.45e-4, 0, 0], dtype=np.float32)  # what a deep net's float32 rounding gives there
    worst, excess = tolerance_excess(tail, want, DEFAULT_RTOL)
    assert worst == pytest.approx(1.45e-4, rel=0.01) and excess <= DEFAULT_ATOL  # accepted by default
    assert tolerance_excess(tail, want, 0.0)[1] > DEFAULT_ATOL  # not by the absolute rule alone
    near_zero = want + np.array([0, 0, 1.5e-4], dtype=np.float32)
    assert tolerance_excess(near_zero, want, DEFAULT_RTOL)[1] > DEFAULT_ATOL  # near 0 the rule is absolute
    assert tolerance_excess(np.array([np.nan]), np.array([1.0]), DEFAULT_RTOL) == (math.inf, math.inf)
    with pytest.raises(FreespaceInputError, match="rtol must be a number >= 0"):
        onnx_export_module._check_options(17, 1e-4, -1.0)


def test_read_metadata_of_a_bad_file(tmp_path):
    with pytest.raises(FreespaceInputError, match="not found"):
        read_onnx_metadata(tmp_path / "none.onnx")
    (tmp_path / "bad.onnx").write_bytes(b"\xff\xfenot a protobuf" * 10)
    with pytest.raises(FreespaceInputError, match="not an ONNX model") as info:
        read_onnx_metadata(tmp_path / "bad.onnx")
    assert "bad.onnx" in str(info.value)


# --------------------------------------------------------------------------------------------------- CLI


def test_cli_exports_a_checkpoint(tmp_path, capsys):
    save_checkpoint(tmp_path / "run", _deeplab(), metadata={"input_size": [16, 24]})
    out = tmp_path / "m.onnx"
    assert main(["export", "onnx", "--checkpoint", str(tmp_path / "run"), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["input_shape"] == [1, 3, 16, 24] and doc["max_abs_diff"] <= 1e-4 and doc["dynamic_batch"]
    meta = read_onnx_metadata(out)
    assert meta["checkpoint"] == str(tmp_path / "run") and json.loads(meta["training_input_size"]) == [16, 24]
    assert main(["export", "onnx", "--checkpoint", str(tmp_path / "run"), "--out", str(out), "--height", "8"]) == 2
    assert "--overwrite" in error_lines(capsys)[0]  # the file exists
    argv = ["export", "onnx", "--checkpoint", str(tmp_path / "run"), "--out", str(out), "--overwrite"]
    assert main([*argv, "--height", "8"]) == 2
    assert "give both --height and --width" in error_lines(capsys)[0]


def test_cli_user_mistakes(tmp_path, make_cgmnet, capsys):
    assert main(["export", "onnx", "--checkpoint", str(tmp_path / "none"), "--out", str(tmp_path / "m.onnx")]) == 2
    (line,) = error_lines(capsys)
    assert "checkpoint not found" in line and str(tmp_path / "none") in line
    save_checkpoint(tmp_path / "plain", _deeplab())  # no input size recorded
    assert main(["export", "onnx", "--checkpoint", str(tmp_path / "plain"), "--out", str(tmp_path / "m.onnx")]) == 2
    assert "give --height and --width" in error_lines(capsys)[0]
    save_checkpoint(tmp_path / "cgm", make_cgmnet())
    args = ["export", "onnx", "--checkpoint", str(tmp_path / "cgm"), "--out", str(tmp_path / "c.onnx")]
    assert main([*args, "--height", "10"]) == 2
    assert "16 x 20" in error_lines(capsys)[0]
    assert main(args) == 0
    assert "cgmnet" in capsys.readouterr().out


def test_pool_head_cgmnet_exports_with_its_plane(tmp_path):
    """The pool head (three more convolutions, global max and mean) exports as the paper's head does: a dynamic
    batch, the fence plane as a second input, the file's logits those of torch."""
    from freespace.grid import GridSpec
    from freespace.models import create_model
    from freespace.models.cgmnet import fence_plane_depth

    grid = GridSpec(x_min=-0.16, x_max=0.16, y_min=-0.12, y_max=0.12)  # 32 x 24 cells
    torch.manual_seed(0)
    model = create_model(
        "cgmnet", grid=grid, hidden=8, head="pool", depth_reference="fence_plane", depth_clip=(-0.3, 0.1)
    ).eval()
    result = export_onnx(model, tmp_path / "pool.onnx")
    assert result.side_inputs == ("fence_plane_depth",) and result.max_abs_diff <= 1e-4
    x = _ramp_cgms(3, grid)
    (got,) = _session(tmp_path / "pool.onnx").run(
        None, {"input": x.numpy(), "fence_plane_depth": fence_plane_depth(x, grid).numpy()}
    )
    with torch.no_grad():
        want = model(x).numpy()
    assert got.shape == (3, 2)
    np.testing.assert_allclose(got, want, atol=1e-4, rtol=0)
    assert json.loads(read_onnx_metadata(tmp_path / "pool.onnx")["freespace.config"])["head"] == "pool"
