import numpy as np
import pytest
import torch

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec
from freespace.models import create_model, load_checkpoint
from freespace.train.classifier import TrainConfig, predict_proba, shift_batch, train_classifier

SPEC = GridSpec(x_min=0, x_max=0.2, y_min=0, y_max=0.16, resolution=0.01)  # (2, 16, 20)


def _data(n, seed):
    """Separable toy CGMs: class 1 has a near blob (mean depth 0.5 m), class 0 only a far wall (1.0 m)."""
    rng = np.random.default_rng(seed)
    x = np.zeros((n, *SPEC.shape), np.float32)
    x[:, 0, 10:14] = rng.integers(1, 5, (n, 4, 20))
    x[:, 1, 10:14] = 1.0
    y = rng.integers(0, 2, n)
    for i in np.flatnonzero(y):
        r, c = rng.integers(0, 8), rng.integers(0, 14)
        x[i, 0, r : r + 4, c : c + 4] = 20
        x[i, 1, r : r + 4, c : c + 4] = 0.5
    return torch.from_numpy(x), torch.from_numpy(y.astype(np.int64))


def _model():
    torch.manual_seed(0)
    return create_model("cgmnet", grid=SPEC, hidden=32, dropout=0.5)


def test_learns_and_checkpoints(tmp_path):
    train, test = _data(96, 0), _data(32, 1)
    model = _model()
    h = train_classifier(model, train, test, TrainConfig(epochs=6, batch_size=16, seed=1), tmp_path, log=None)
    assert h.epoch == [1, 2, 3, 4, 5, 6] and h.test_accuracy[-1] >= 0.9
    loaded, info = load_checkpoint(tmp_path)
    assert info["metadata"]["metrics"]["epochs"] == 6
    np.testing.assert_array_equal(predict_proba(loaded, test[0]), predict_proba(model, test[0]))


def test_resume_needs_the_same_config(tmp_path):
    train, test = _data(64, 2), _data(16, 3)
    train_classifier(_model(), train, test, TrainConfig(epochs=2, batch_size=8, seed=3), tmp_path, log=None)
    with pytest.raises(FreespaceInputError, match="same training config"):
        train_classifier(
            _model(), train, test, TrainConfig(epochs=4, batch_size=8, seed=3, lr=0.01), tmp_path, resume=True, log=None
        )
    # more epochs is the one change allowed: the run goes on from epoch 2
    h = train_classifier(
        _model(), train, test, TrainConfig(epochs=3, batch_size=8, seed=3), tmp_path, resume=True, log=None
    )
    assert h.epoch == [1, 2, 3]


def test_resume_bit_identical(tmp_path):
    train, test = _data(64, 4), _data(16, 5)
    cfg = TrainConfig(epochs=4, batch_size=8, seed=7)
    a = _model()
    h_a = train_classifier(a, train, test, cfg, tmp_path / "a", log=None)
    # the same run interrupted after epoch 2 (as by a crash), then resumed from its checkpoint
    b = _model()
    cfg2 = TrainConfig(epochs=4, batch_size=8, seed=7)
    _train_until(b, train, test, cfg2, tmp_path / "b", stop_after=2)
    c = _model()
    h_c = train_classifier(c, train, test, cfg2, tmp_path / "b", resume=True, log=None)
    assert h_c.epoch == [1, 2, 3, 4]
    for pa, pc in zip(a.state_dict().values(), c.state_dict().values(), strict=True):
        torch.testing.assert_close(pa, pc, rtol=0, atol=0)
    assert h_a.test_loss == h_c.test_loss


def test_ema_resume_bit_identical_and_saves_the_average(tmp_path):
    train, test = _data(64, 4), _data(16, 5)
    cfg = TrainConfig(epochs=4, batch_size=8, seed=7, ema=0.9)
    a = _model()
    h_a = train_classifier(a, train, test, cfg, tmp_path / "a", log=None)
    b = _model()
    _train_until(b, train, test, cfg, tmp_path / "b", stop_after=2)
    c = _model()
    h_c = train_classifier(c, train, test, cfg, tmp_path / "b", resume=True, log=None)
    assert h_c.test_loss == h_a.test_loss
    for pa, pc in zip(a.state_dict().values(), c.state_dict().values(), strict=True):
        torch.testing.assert_close(pa, pc, rtol=0, atol=0)
    # the checkpoint (and the model returned) is the average, not the trained weights of the last step
    loaded, _ = load_checkpoint(tmp_path / "a")
    np.testing.assert_array_equal(predict_proba(loaded, test[0]), predict_proba(a, test[0]))
    from freespace.models.checkpoint import load_tensors

    tensors, meta = load_tensors(tmp_path / "a" / "optimizer.safetensors")
    assert meta["ema_steps"] == 4 * 8
    trained = {k.split(".", 1)[1]: v for k, v in tensors.items() if k.startswith("trained_weights.")}
    assert set(trained) == {k for k, v in a.state_dict().items() if v.is_floating_point()}
    w = "fc1.weight"
    assert not torch.equal(trained[w], a.state_dict()[w])
    # the average changes only what is saved: without it the same seed trains the same weights
    d = _model()
    train_classifier(d, train, test, TrainConfig(epochs=4, batch_size=8, seed=7), tmp_path / "d", log=None)
    assert torch.equal(dict(d.state_dict())[w], trained[w])
    with pytest.raises(FreespaceInputError, match="ema"):
        TrainConfig(ema=1.0)


def _train_until(model, train, test, cfg, run_dir, stop_after):
    """Run train_classifier and interrupt it after `stop_after` epochs (as a crash would)."""

    class Stop(Exception):
        pass

    seen = []

    def log(line):
        seen.append(line)
        if len(seen) == stop_after:
            raise Stop

    with pytest.raises(Stop):
        train_classifier(model, train, test, cfg, run_dir, log=log)


def test_errors(tmp_path):
    with pytest.raises(FreespaceInputError):
        TrainConfig(epochs=0)
    with pytest.raises(FreespaceInputError):
        TrainConfig(lr=-1.0)
    empty = (torch.zeros((0, *SPEC.shape)), torch.zeros(0, dtype=torch.int64))
    with pytest.raises(FreespaceInputError, match="empty"):
        train_classifier(_model(), empty, empty, TrainConfig(), tmp_path, log=None)
    with pytest.raises(FreespaceInputError, match="resume"):
        train_classifier(_model(), _data(8, 0), _data(8, 1), TrainConfig(), tmp_path / "none", resume=True, log=None)


def test_cosine_schedule_and_validation():
    cfg = TrainConfig(epochs=4, lr=0.01)
    assert [round(cfg.epoch_lr(e), 6) for e in range(4)] == [0.01, 0.008536, 0.005, 0.001464]
    assert TrainConfig(epochs=4, lr=0.01, lr_schedule="constant").epoch_lr(3) == 0.01
    for bad in ({"lr_schedule": "step"}, {"shift": 0.5}, {"shift": -0.1}):
        with pytest.raises(FreespaceInputError):
            TrainConfig(**bad)


def test_shift_batch_moves_cells_and_empties_the_rest():
    x = torch.arange(2 * 3 * 4, dtype=torch.float32).reshape(1, 2, 3, 4) + 1
    out = shift_batch(x, 1, -2)
    assert out.shape == x.shape and out[0, :, 0].abs().sum() == 0 and out[0, :, :, 2:].abs().sum() == 0
    torch.testing.assert_close(out[0, :, 1:, :2], x[0, :, :2, 2:])
    assert shift_batch(x, 0, 0).equal(x) and shift_batch(x, 3, 0).abs().sum() == 0


def test_fused_adam_learns_the_same_and_repeats_itself(tmp_path):
    train, test = _data(96, 0), _data(32, 1)
    cfg = TrainConfig(epochs=6, batch_size=16, seed=1, fused_adam=True)
    a, b = _model(), _model()
    h = train_classifier(a, train, test, cfg, tmp_path / "a", log=None)
    train_classifier(b, train, test, cfg, tmp_path / "b", log=None)
    assert h.test_accuracy[-1] >= 0.9
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    # the loop and the fused kernel compute the same updates, up to rounding (3 steps of batch 32)
    loop, fused = _model(), _model()
    one = {"epochs": 1, "batch_size": 32, "seed": 1}
    train_classifier(loop, train, test, TrainConfig(**one, fused_adam=False), tmp_path / "c", log=None)
    train_classifier(fused, train, test, TrainConfig(**one, fused_adam=True), tmp_path / "d", log=None)
    start = _model()
    for pl, pf, p0 in zip(loop.parameters(), fused.parameters(), start.parameters(), strict=True):
        assert not torch.equal(pl, p0)  # the step moved the weights
        torch.testing.assert_close(pf, pl, rtol=1e-4, atol=1e-6)
    assert TrainConfig().fused_adam  # the default
    with pytest.raises(FreespaceInputError, match="fused_adam"):
        TrainConfig(fused_adam="yes")  # type: ignore[arg-type]


def test_fence_plane_planes_are_fitted_once_per_frame(tmp_path, monkeypatch):
    """A fence-plane CGMNet's training fits each frame's plane once, not once per epoch and evaluation."""
    import freespace.models.cgmnet as cgmnet_module

    calls = []
    real = cgmnet_module.fence_plane_depth

    def counting(cgms, grid, floor_slope=None, candidates=cgmnet_module.PLANE_CANDIDATES):
        calls.append(len(cgms))
        return real(cgms, grid, floor_slope, candidates)

    monkeypatch.setattr(cgmnet_module, "fence_plane_depth", counting)
    train, test = _data(24, 8), _data(8, 9)
    torch.manual_seed(0)
    model = create_model("cgmnet", grid=SPEC, hidden=16, depth_reference="fence_plane", depth_clip=(-0.3, 0.1))
    h = train_classifier(model, train, test, TrainConfig(epochs=3, batch_size=8, seed=1), tmp_path, log=None)
    assert h.epoch == [1, 2, 3] and sum(calls) == 24 + 8


def test_training_curve_running_or_evaluated(tmp_path):
    """eval_train=True: the curve's training accuracy is the final model's on the split; default: the batches' mean."""
    train, test = _data(48, 10), _data(16, 11)
    cfg = TrainConfig(epochs=2, batch_size=8, seed=2)
    h_run = train_classifier(_model(), train, test, cfg, tmp_path / "run", log=None)
    model = _model()
    h_eval = train_classifier(
        model, train, test, TrainConfig(**{**cfg.__dict__, "eval_train": True}), tmp_path / "ev", log=None
    )
    acc = float((predict_proba(model, train[0]) > 0.5).astype(np.int64).__eq__(train[1].numpy()).mean())
    assert h_eval.train_accuracy[-1] == pytest.approx(acc)
    # the same weights either way (the metric does not touch the run); only the curve's training figures differ
    assert h_run.test_accuracy == h_eval.test_accuracy and h_run.test_loss == h_eval.test_loss
    assert h_run.train_loss != h_eval.train_loss and all(0 <= a <= 1 for a in h_run.train_accuracy)
    with pytest.raises(FreespaceInputError, match="eval_train"):
        TrainConfig(eval_train=1)


def _flushed() -> bool:
    """Whether subnormal float32 arithmetic is flushed to zero on this thread right now."""
    return float(torch.tensor([1e-39], dtype=torch.float32).mul(1.0)) == 0.0


def test_training_flushes_subnormals_and_restores_the_setting(tmp_path, monkeypatch):
    if not torch.set_flush_denormal(False):
        pytest.skip("this CPU cannot flush subnormals")
    from freespace.models.cgmnet import CGMNet

    seen = []
    forward = CGMNet.forward

    def recording(self, *args, **kwargs):
        seen.append(_flushed())
        return forward(self, *args, **kwargs)

    monkeypatch.setattr(CGMNet, "forward", recording)
    assert not _flushed()
    train, test = _data(32, 0), _data(8, 1)
    train_classifier(_model(), train, test, TrainConfig(epochs=1, batch_size=16), tmp_path, log=None)
    assert seen and all(seen)  # every forward pass of the run: flushed
    assert not _flushed()  # and back as it was afterwards

    def failing(self, *args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(CGMNet, "forward", failing)
    with pytest.raises(RuntimeError, match="boom"):
        train_classifier(_model(), train, test, TrainConfig(epochs=1, batch_size=16), tmp_path / "b", log=None)
    assert not _flushed()  # also after an error


def test_training_asks_to_keep_freed_memory(tmp_path, monkeypatch):
    """The Python API asks for the command line's allocator setting (the variable is tested in tests/core)."""
    import freespace.core.memory as memory

    calls = []
    monkeypatch.setattr(memory, "retain_unless_disabled", lambda: calls.append(True) or True)
    train, test = _data(16, 0), _data(8, 1)
    train_classifier(_model(), train, test, TrainConfig(epochs=1, batch_size=8, seed=0), tmp_path, log=None)
    assert calls == [True]


def test_reference_jitter_moves_each_frames_plane_within_its_range(tmp_path, monkeypatch):
    """``reference_jitter`` offsets each training frame's fence-plane reference by U(lo, hi) metres (the whole map
    alike, mirrored and shifted with its frame); at (0, 0) nothing is drawn and the other draws keep their bytes."""
    import freespace.train.classifier as classifier

    for bad in ((0.05, 0.0), (-0.3, 0.0), (0.0, 0.25), ("a", 0.1), (0.1,)):
        with pytest.raises(FreespaceInputError, match="reference_jitter"):
            TrainConfig(reference_jitter=bad)  # type: ignore[arg-type]
    plain, jittered = TrainConfig(seed=4), TrainConfig(seed=4, reference_jitter=(-0.01, 0.05))
    a = classifier._EpochDraws.of(plain, 0, torch.Size((40, 2, 16, 20)), _model())
    b = classifier._EpochDraws.of(jittered, 0, torch.Size((40, 2, 16, 20)), _model())
    assert a.offsets is None and torch.equal(a.order, b.order) and torch.equal(a.flips, b.flips)
    assert (a.dys, a.dxs) == (b.dys, b.dxs)
    assert b.offsets is not None and b.offsets.shape == (40,)
    assert float(b.offsets.min()) >= -0.01 and float(b.offsets.max()) <= 0.05 and float(b.offsets.std()) > 0.01

    seen = []
    real = classifier._call

    def recording(model, x, side):
        seen.append(side.clone())
        return real(model, x, side)

    monkeypatch.setattr(classifier, "_call", recording)
    train, test = _data(16, 8), _data(8, 9)
    reference = torch.full((16, 1, *SPEC.shape[1:]), 0.8)
    config = TrainConfig(epochs=1, batch_size=8, seed=2, hflip=False, shift=0.0, reference_jitter=(0.02, 0.04))
    torch.manual_seed(0)
    model = create_model("cgmnet", grid=SPEC, hidden=16, depth_reference="fence_plane", depth_clip=(-0.3, 0.1))
    train_classifier(model, train, test, config, tmp_path, side=(reference, reference[:8]), log=None)
    moved = torch.cat(seen[:2]) - 0.8  # the two training batches (evaluation batches come after them)
    per_frame = moved.flatten(1)
    assert torch.allclose(per_frame, per_frame[:, :1].expand_as(per_frame), atol=1e-6)  # one offset per map
    assert float(per_frame.min()) >= 0.02 - 1e-6 and float(per_frame.max()) <= 0.04 + 1e-6
    assert len(torch.unique(per_frame[:, 0])) == 16  # each frame its own
