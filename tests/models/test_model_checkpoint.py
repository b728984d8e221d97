import copy
import hashlib
import json
import os

import pytest
import torch
from safetensors.torch import load, save_file

from freespace.core.errors import FreespaceInputError
from freespace.models import (
    CGMNet,
    VoxNet,
    create_model,
    load_checkpoint,
    load_optimizer_state,
    load_tensors,
    optimizer_state_to_tensors,
    quantize_dynamic_int8,
    save_checkpoint,
    save_tensors,
)
from freespace.models import checkpoint as ckpt


@pytest.fixture
def saved(tmp_path, make_cgmnet):
    """(model, json path) of a small CGMNet with non-default normalisation, saved under tmp_path/run."""
    model = make_cgmnet(mean=(0.5, 1.0), std=(2.0, 0.5)).eval()
    path = save_checkpoint(tmp_path / "run", model, metadata={"metrics": {"accuracy": 0.9}, "epochs": 3})
    return model, path


def read_weights(path):
    """A checkpoint's tensors, read into memory (``load_file`` would map the file, which the tests then rewrite)."""
    return load(path.read_bytes())


def rewrite_weights(json_path, tensors):
    """Replace a checkpoint's weights and re-sign them in the JSON (and the card's digest in the weights): a
    consistent but wrong checkpoint."""
    doc = json.loads(json_path.read_text())
    weights = json_path.parent / doc["weights"]
    save_file(tensors, weights, metadata=ckpt.read_weights_header(weights).metadata)
    doc["sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    json_path.write_text(json.dumps(doc))


def edit_json(json_path, **changes):
    doc = json.loads(json_path.read_text())
    doc.update(changes)
    json_path.write_text(json.dumps(doc))


# ------------------------------------------------------------------------------------------------ round trips


def test_files_and_card(saved, tmp_path):
    model, path = saved
    assert path == tmp_path / "run" / "model.json"
    assert sorted(os.listdir(path.parent)) == ["model.json", "model.safetensors"]
    doc = json.loads(path.read_text())
    assert doc["format"] == "freespace-checkpoint" and doc["version"] == 2
    assert doc["architecture"] == "cgmnet" and doc["task"] == "collision"
    assert doc["classes"] == ["no_collision", "collision"]
    assert doc["config"]["grid"] == model.config.grid.to_dict()
    assert doc["config"]["mean"] == [0.5, 1.0] and doc["config"]["count_transform"] == "log1p"
    assert doc["metadata"] == {"metrics": {"accuracy": 0.9}, "epochs": 3}
    assert doc["weights"] == "model.safetensors"
    assert doc["sha256"] == hashlib.sha256((path.parent / "model.safetensors").read_bytes()).hexdigest()
    weights = path.parent / "model.safetensors"
    assert weights.stat().st_mode & 0o777 == path.stat().st_mode & 0o777  # the usual permissions, not 0600
    tensors = read_weights(weights)
    assert set(tensors) == set(model.state_dict())
    info = json.loads(ckpt.read_weights_header(weights).metadata["freespace"])
    assert info == {"format": "freespace-checkpoint", "card_sha256": ckpt.card_digest(doc)}
    assert torch.equal(tensors["mean"], model.mean) and torch.equal(tensors["std"], model.std)


@pytest.mark.parametrize("which", ["dir", "json", "safetensors"])
def test_round_trip_cgmnet(saved, which, make_cgms):
    model, path = saved
    target = {"dir": path.parent, "json": path, "safetensors": path.with_suffix(".safetensors")}[which]
    loaded, info = load_checkpoint(target)
    assert isinstance(loaded, CGMNet) and not loaded.training
    assert loaded.config == model.config
    assert info["metadata"]["metrics"]["accuracy"] == 0.9 and info["architecture"] == "cgmnet"
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key
    assert torch.equal(loaded.mean, torch.tensor([0.5, 1.0]).view(1, 2, 1, 1))
    x = make_cgms(4)
    assert torch.equal(loaded(x), model(x))


def test_round_trip_voxnet_and_name(tmp_path):
    torch.manual_seed(0)
    model = create_model("voxnet", grid_size=12, hidden=8, mean=0.5).eval()
    path = save_checkpoint(tmp_path, model, name="vox")
    assert path.name == "vox.json"
    loaded, info = load_checkpoint(tmp_path, name="vox")
    assert isinstance(loaded, VoxNet) and info["config"]["dropout"] == [0.2, 0.3, 0.4]
    x = (torch.rand(2, 1, 12, 12, 12) < 0.2).float()
    assert torch.equal(loaded(x), model(x))


def test_load_onto_a_device(saved, make_cgms, device, tmp_path):
    model, path = saved
    loaded, _ = load_checkpoint(path, device=device)
    assert all(t.device.type == device.type for t in loaded.state_dict().values())
    x = make_cgms(3)
    assert torch.allclose(loaded(x.to(device)).cpu(), model(x), atol=1e-5)
    save_tensors(tmp_path / "t.safetensors", {"a": torch.arange(3)}, {})
    assert load_tensors(tmp_path / "t.safetensors", device=device)[0]["a"].device.type == device.type


def test_nan_metadata_is_kept(tmp_path, make_cgmnet):
    save_checkpoint(tmp_path, make_cgmnet(), metadata={"test_loss": float("nan")})
    _, info = load_checkpoint(tmp_path)
    assert info["metadata"]["test_loss"] != info["metadata"]["test_loss"]


def test_resave_replaces_both_files(saved, make_cgmnet):
    _, path = saved
    other = make_cgmnet(hidden=8)
    save_checkpoint(path.parent, other)
    loaded, _ = load_checkpoint(path)
    assert loaded.config.hidden == 8
    assert sorted(os.listdir(path.parent)) == ["model.json", "model.safetensors"]  # no temporaries left


# ------------------------------------------------------------------------------------------------ save errors


def test_save_refuses_bad_metadata_before_writing(tmp_path, make_cgmnet):
    with pytest.raises(FreespaceInputError, match="JSON-serialisable"):
        save_checkpoint(tmp_path / "a", make_cgmnet(), metadata={"when": object()})
    assert not (tmp_path / "a").exists() or not list((tmp_path / "a").iterdir())
    with pytest.raises(FreespaceInputError, match="metadata must be a dict"):
        save_checkpoint(tmp_path, make_cgmnet(), metadata=[1])  # type: ignore[arg-type]


def test_save_refuses_unregistered_quantized_and_nonfinite(tmp_path, make_cgmnet):
    with pytest.raises(FreespaceInputError, match="not a registered"):
        save_checkpoint(tmp_path, torch.nn.Linear(2, 2))
    with pytest.raises(FreespaceInputError, match="quantize after loading"):
        save_checkpoint(tmp_path, quantize_dynamic_int8(make_cgmnet()))
    model = make_cgmnet()
    with torch.no_grad():
        model.fc2.bias[0] = float("nan")
    with pytest.raises(FreespaceInputError, match=r"'fc2\.bias' holds NaN"):
        save_checkpoint(tmp_path, model)
    for name in ("", "../model", ".hidden", "a/b"):
        with pytest.raises(FreespaceInputError, match="plain file stem"):
            save_checkpoint(tmp_path, make_cgmnet(), name=name)
    assert list(tmp_path.iterdir()) == []


def test_failed_weight_write_leaves_the_old_checkpoint(saved, make_cgmnet, monkeypatch):
    _, path = saved
    before = {p.name: p.read_bytes() for p in path.parent.iterdir()}

    def fail(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(ckpt, "save_safetensors_bytes", fail)
    with pytest.raises(FreespaceInputError, match="disk full"):
        save_checkpoint(path.parent, make_cgmnet(hidden=8))
    assert {p.name: p.read_bytes() for p in path.parent.iterdir()} == before


def test_crash_between_the_two_files_is_detected(saved, tmp_path, make_cgmnet):
    # New weights renamed into place, then the process dies before the JSON: old card, new weights.
    _, path = saved
    model = make_cgmnet(mean=(0.5, 1.0), std=(2.0, 0.5))
    with torch.no_grad():
        model.fc2.bias += 1.0  # a later epoch's weights
    newer = save_checkpoint(tmp_path / "newer", model)
    path.with_suffix(".safetensors").write_bytes(newer.with_suffix(".safetensors").read_bytes())
    with pytest.raises(FreespaceInputError, match=r"model\.safetensors: SHA-256 differs"):
        load_checkpoint(path)


# ------------------------------------------------------------------------------------------------ load errors


def test_missing_files(saved, tmp_path):
    _, path = saved
    with pytest.raises(FreespaceInputError, match=r"nothing\.json: file not found"):
        load_checkpoint(tmp_path / "nothing.json")
    with pytest.raises(FreespaceInputError, match=r"model\.json: file not found"):
        load_checkpoint(tmp_path)  # a folder without model.json
    with pytest.raises(FreespaceInputError, match=r"expected a folder, a \.json"):
        load_checkpoint(tmp_path / "model.pt")
    path.with_suffix(".safetensors").unlink()
    with pytest.raises(FreespaceInputError, match=r"model\.safetensors: weights file missing"):
        load_checkpoint(path)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("{not json", "not valid JSON"),
        ("[1, 2]", "expected a JSON object"),
        ('{"format": "freespace-cgm", "version": 1}', "format 'freespace-checkpoint'"),
        ("\udcff", "not UTF-8"),
    ],
)
def test_bad_json(saved, text, match):
    _, path = saved
    path.write_bytes(text.encode("utf-8", "surrogateescape"))
    with pytest.raises(FreespaceInputError, match=match) as err:
        load_checkpoint(path)
    assert "model.json" in str(err.value)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"version": 3}, "unsupported freespace-checkpoint version 3"),
        ({"architecture": "resnet50"}, r"unknown architecture 'resnet50'; known: \[.*'cgmnet'"),
        ({"architecture": None}, "unknown architecture None"),
        ({"task": "segmentation"}, "task 'segmentation' does not match"),
        ({"config": [1]}, "'config' must be a JSON object"),
        ({"config": {"hidden": 32, "layers": 3}}, r"unknown config field\(s\) \['layers'\]"),
        ({"config": {"hidden": -1}}, "CGMNetConfig.hidden must be an integer"),
        ({"classes": ["free", "blocked"]}, "'classes'"),
        ({"weights": "../model.safetensors"}, "'weights' must name"),
        ({"weights": None}, "'weights' must name"),
        ({"sha256": "0" * 64}, "SHA-256 differs"),
    ],
)
def test_bad_card(saved, changes, match):
    _, path = saved
    edit_json(path, **changes)
    with pytest.raises(FreespaceInputError, match=match) as err:
        load_checkpoint(path)
    assert "model.json" in str(err.value) or "model.safetensors" in str(err.value)


def test_unreadable_weights(saved):
    _, path = saved
    weights = path.with_suffix(".safetensors")
    weights.write_bytes(weights.read_bytes()[:1000])  # truncated, and re-signed so that the parser is reached
    edit_json(path, sha256=hashlib.sha256(weights.read_bytes()).hexdigest())
    with pytest.raises(FreespaceInputError, match=r"model\.safetensors: not a readable safetensors file"):
        load_checkpoint(path)


def test_pickle_is_never_read(saved):
    _, path = saved
    weights = path.with_suffix(".safetensors")
    torch.save(read_weights(weights), weights)  # a pickle under the safetensors name
    edit_json(path, sha256=hashlib.sha256(weights.read_bytes()).hexdigest())
    with pytest.raises(FreespaceInputError, match="not a readable safetensors file"):
        load_checkpoint(path)


def _tampered(tensors: dict, case: str) -> dict:
    t = dict(tensors)
    if case == "missing":
        del t["fc2.bias"]
    elif case == "unexpected":
        t["fc3.weight"] = torch.zeros(2, 2)
    elif case == "shape":
        t["fc2.weight"] = torch.zeros(3, 32)
    elif case == "dtype":
        t["fc1.weight"] = t["fc1.weight"].double()
    elif case == "buffer_dtype":
        t["mean"] = t["mean"].half()
    elif case == "nan":
        t["conv1.weight"] = t["conv1.weight"].clone()
        t["conv1.weight"][0, 0, 0, 0] = float("nan")
    elif case == "normalisation":
        t["mean"] = t["mean"] + 1.0
    elif case == "inf":
        t["std"] = torch.full_like(t["std"], float("inf"))
    return t


@pytest.mark.parametrize(
    ("case", "match"),
    [
        ("missing", r"missing \['fc2.bias'\]"),
        ("unexpected", r"unexpected \['fc3.weight'\]"),
        ("shape", r"'fc2.weight' has shape \(3, 32\), the config needs \(2, 32\)"),
        ("dtype", "'fc1.weight' is torch.float64, the model needs torch.float32"),
        ("buffer_dtype", "'mean' is torch.float16"),
        ("nan", "'conv1.weight' holds NaN"),
        ("inf", "'std' holds NaN or infinity"),
        ("normalisation", r"buffer 'mean' = \[1\.5, 2\.0\] differs from the config's mean = \(0\.5, 1\.0\)"),
    ],
)
def test_bad_tensors(saved, case, match):
    _, path = saved
    rewrite_weights(path, _tampered(read_weights(path.with_suffix(".safetensors")), case))
    with pytest.raises(FreespaceInputError, match=match) as err:
        load_checkpoint(path)
    assert "model.safetensors" in str(err.value)


def test_weights_of_another_config(saved, tmp_path, make_cgmnet):
    # A config edited in the card (hidden 32 -> 16) no longer fits the weights.
    _, path = saved
    doc = json.loads(path.read_text())
    edit_json(path, config={**doc["config"], "hidden": 16})
    with pytest.raises(FreespaceInputError, match=r"'fc1\.weight' has shape"):
        load_checkpoint(path)


# ------------------------------------------------------------------------------------------------ tensor dicts


def test_tensors_round_trip(tmp_path):
    base = torch.arange(12.0)
    tensors = {
        "step": torch.tensor(3.0),
        "ints": torch.arange(5, dtype=torch.int64),
        "half": torch.rand(2, 3).half(),
        "mask": torch.tensor([True, False]),
        "view": base[2:6],  # shares memory with "base"
        "base": base,
        "t": torch.rand(3, 2).t(),  # not contiguous
    }
    meta = {"epoch": 4, "lr": 1e-3, "nested": {"betas": [0.9, 0.999]}, "note": "é"}
    json_path = save_tensors(tmp_path / "opt.safetensors", tensors, meta)
    assert json_path == tmp_path / "opt.json"
    for target in (tmp_path / "opt.safetensors", json_path):
        got, got_meta = load_tensors(target)
        assert got_meta == meta
        assert set(got) == set(tensors)
        for key, value in tensors.items():
            assert got[key].dtype == value.dtype and torch.equal(got[key], value), key


def test_tensors_errors(tmp_path, saved):
    with pytest.raises(FreespaceInputError, match=r"\.safetensors file"):
        save_tensors(tmp_path / "opt.pt", {}, {})
    with pytest.raises(FreespaceInputError, match="meta must be a dict"):
        save_tensors(tmp_path / "opt.safetensors", {}, None)  # type: ignore[arg-type]
    with pytest.raises(FreespaceInputError, match="'a' is ndarray"):
        save_tensors(tmp_path / "opt.safetensors", {"a": __import__("numpy").zeros(2)}, {})
    with pytest.raises(FreespaceInputError, match="tensor names"):
        save_tensors(tmp_path / "opt.safetensors", {1: torch.zeros(1)}, {})  # type: ignore[dict-item]
    with pytest.raises(FreespaceInputError, match="JSON-serialisable"):
        save_tensors(tmp_path / "opt.safetensors", {}, {"x": {1, 2}})
    assert list(tmp_path.glob("opt.*")) == []
    with pytest.raises(FreespaceInputError, match="file not found"):
        load_tensors(tmp_path / "opt.safetensors")
    with pytest.raises(FreespaceInputError, match="got a folder"):
        load_tensors(tmp_path)
    _, model_json = saved
    with pytest.raises(FreespaceInputError, match="format 'freespace-tensors'"):
        load_tensors(model_json)  # a model checkpoint is not a tensor file
    path = save_tensors(tmp_path / "opt.safetensors", {"a": torch.zeros(3)}, {"k": 1})
    edit_json(path, meta=[1])
    with pytest.raises(FreespaceInputError, match="'meta' must be a JSON object"):
        load_tensors(path)
    save_tensors(tmp_path / "opt.safetensors", {"a": torch.zeros(3)}, {"k": 1})
    (tmp_path / "opt.safetensors").write_bytes(b"\0" * 16)
    with pytest.raises(FreespaceInputError, match=r"opt\.safetensors: SHA-256 differs"):
        load_tensors(path)


# ------------------------------------------------------------------------------------------------ optimizers


def _steps(model, optimizer, batches):
    model.train()
    for x, y in batches:
        optimizer.zero_grad(set_to_none=True)
        torch.nn.functional.cross_entropy(model(x), y).backward()
        optimizer.step()


def _batches(make_cgms, start, n):
    return [(make_cgms(4, seed=s), torch.tensor([0, 1, 1, 0])) for s in range(start, start + n)]


@pytest.mark.parametrize(
    "make_optimizer",
    [
        lambda p: torch.optim.Adam(p, lr=1e-3, weight_decay=1e-4),
        lambda p: torch.optim.Adam(p, lr=1e-3, amsgrad=True, betas=(0.8, 0.99)),
        lambda p: torch.optim.AdamW(p, lr=1e-3),
        lambda p: torch.optim.SGD(p, lr=1e-2, momentum=0.9, nesterov=True),
    ],
    ids=["adam", "adam-amsgrad", "adamw", "sgd-nesterov"],
)
def test_resume_is_bit_identical(tmp_path, make_cgmnet, make_cgms, make_optimizer):
    # Never stopping: 3 steps, then 3 more.
    model = make_cgmnet(dropout=0.0)
    optimizer = make_optimizer(model.parameters())
    _steps(model, optimizer, _batches(make_cgms, 0, 3))
    save_checkpoint(tmp_path, model)
    tensors, meta = optimizer_state_to_tensors(optimizer)
    save_tensors(tmp_path / "optimizer.safetensors", tensors, {"optimizer": meta, "epoch": 3})
    state_before = copy.deepcopy(optimizer.state_dict())  # state_dict() holds the live tensors
    _steps(model, optimizer, _batches(make_cgms, 3, 3))

    # Stopping after 3 steps: everything comes back from the files.
    resumed, _ = load_checkpoint(tmp_path)
    optimizer2 = make_optimizer(resumed.parameters())
    tensors2, meta2 = load_tensors(tmp_path / "optimizer.safetensors")
    load_optimizer_state(optimizer2, tensors2, meta2["optimizer"])
    restored = optimizer2.state_dict()
    assert restored["param_groups"] == state_before["param_groups"]  # betas stay tuples, ints stay ints
    for pid, state in state_before["state"].items():
        for key, value in state.items():
            got = restored["state"][pid][key]
            assert type(got) is type(value) and (torch.equal(got, value) if torch.is_tensor(value) else got == value)
    _steps(resumed, optimizer2, _batches(make_cgms, 3, 3))
    for (name, p), q in zip(model.named_parameters(), resumed.parameters(), strict=True):
        assert torch.equal(p, q), name


def test_optimizer_state_errors(make_cgmnet, make_cgms):
    model = make_cgmnet()
    adam = torch.optim.Adam(model.parameters())
    _steps(model, adam, _batches(make_cgms, 0, 1))
    tensors, meta = optimizer_state_to_tensors(adam)
    assert json.loads(json.dumps(meta)) == meta
    assert "state.0.exp_avg" in tensors and tensors["state.0.step"].ndim == 0
    with pytest.raises(FreespaceInputError, match="the optimizer is a SGD"):
        load_optimizer_state(torch.optim.SGD(model.parameters(), lr=0.1), tensors, meta)
    with pytest.raises(FreespaceInputError, match="format 'freespace-optimizer-state'"):
        load_optimizer_state(adam, tensors, {"format": "x"})
    with pytest.raises(FreespaceInputError, match="not in the tensor file"):
        load_optimizer_state(adam, {k: v for k, v in tensors.items() if k != "state.0.exp_avg"}, meta)
    with pytest.raises(FreespaceInputError, match="not part of the saved"):
        load_optimizer_state(adam, {**tensors, "extra": torch.zeros(1)}, meta)
    fewer = torch.optim.Adam(list(model.parameters())[:2])
    with pytest.raises(FreespaceInputError, match="does not fit"):
        load_optimizer_state(fewer, tensors, meta)
    with pytest.raises(FreespaceInputError, match=r"torch\.optim\.Optimizer"):
        optimizer_state_to_tensors(model)  # type: ignore[arg-type]
