"""Resumable, deterministic training of a frame classifier (CGMNet on CGMs, VoxNet on voxel grids).

Adam on cross-entropy (the paper's optimiser). Each epoch shuffles with a generator seeded from (seed, epoch) and
reseeds torch's global generator (dropout) the same way, so a run resumed from the checkpoint of epoch k
continues exactly as if it had never stopped. After every epoch the run directory holds:

* ``model.safetensors`` + ``model.json``: weights and config, with the history so far in the metadata;
* ``optimizer.safetensors`` + ``optimizer.json``: Adam's state and the epoch reached, for ``resume``.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from freespace.core import validate
from freespace.core.errors import FreespaceInputError
from freespace.train.engine import (
    STATE_FILE,
    check_run_folder,
    load_optimizer_tensors,
    log_above_bars,
    progress_bar,
    save_run_state,
    set_lr,
)


@dataclass(frozen=True)
class TrainConfig:
    """How to train.

    Attributes:
        epochs: passes over the training split.
        batch_size: frames per step.
        lr: Adam learning rate (the peak of the schedule).
        lr_schedule: "cosine" (from ``lr`` at the first epoch down to 0 after the last, one value per epoch,
            computed from ``epochs``: a resume with more epochs follows the longer schedule from there on) or
            "constant".
        weight_decay: Adam's L2 term. 5e-4 by default: with FC 1024's 34 M weights and a few thousand frames the
            paper's network memorises its training split without it.
        seed: seeds initialisation, shuffling, augmentation and dropout.
        threads: torch intra-op threads (None: torch's default).
        hflip: augment by mirroring each training frame left-right (the last axis, x) with probability 0.5: a
            mirrored barn is as real as the original, and the label does not change.
        shift: augment by moving each batch across the grid by a random whole number of cells, up to this share
            of the grid's width (x, last axis) and height (y, second last), emptying the cells moved in: a sensor
            a few centimetres to the side sees the same situation. 0 turns it off. The barn simulator keeps the
            most protruding head point at least 15 cm inside the label region, so 5 % (7 cm x, 5 cm y on the
            paper's grid) leaves every label true.
        fused_adam: Adam as one fused kernel over all parameters. With FC 1024's 34 M weights torch's per-tensor
            loop is half of a CGMNet step (0.43 s of 1.1 s at batch 32 on one core, against 0.05 s fused). On
            by default; False runs torch's per-tensor loop (the same update up to rounding in the last bits).
        eval_train: after each epoch, evaluate the whole training split in eval mode for the learning curve's
            training loss and accuracy (a third of a CGMNet epoch). False (default): the mean over the epoch's
            batches as they were trained (train mode: dropout and augmentation on, weights changing), the
            figure most training logs show; it reads a little below the eval-mode one.
        ema: decay per step of an exponential moving average of the weights (0: off). On, the checkpoint
            holds the average (what is evaluated after each epoch and what ``predict`` runs) and the optimizer
            state the trained weights and the step count, so that a resume continues both. The decay warms up
            as min(ema, (1 + t) / (10 + t)) at step t, so that the first steps do not pin the average to the
            initial weights.
        reference_jitter: (lo, hi) metres: augment a fence-plane CGMNet by moving each training frame's reference
            depth (its side input, the fitted fence plane) away from the sensor by an offset drawn uniformly in
            [lo, hi] (negative: towards it), so that the network does not take the fit to the centimetre: on
            fences whose parts stand at several depths (posts, a frame or hinge posts in front of the rails, wire
            or tubes) the fit lands a few centimetres behind the front, and the parts in front then read as
            something out through the fence. (0, 0) (default): none, and nothing is drawn (earlier runs keep
            their bytes). Frames without a side input are not touched.
    """

    epochs: int = 12
    batch_size: int = 32
    lr: float = 1e-3
    lr_schedule: str = "cosine"
    weight_decay: float = 5e-4
    seed: int = 0
    threads: int | None = None
    hflip: bool = True
    shift: float = 0.05
    fused_adam: bool = True
    eval_train: bool = False
    ema: float = 0.0
    reference_jitter: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        o, put = "TrainConfig", lambda name, value: object.__setattr__(self, name, value)
        put("epochs", validate.integer(o, "epochs", self.epochs, 1, validate.MAX_STEPS, limit="MAX_STEPS"))
        put("batch_size", validate.integer(o, "batch_size", self.batch_size, 1, validate.MAX_BATCH, limit="MAX_BATCH"))
        put("seed", validate.integer(o, "seed", self.seed, 0, validate.MAX_FILE_INT, limit="MAX_FILE_INT"))
        if self.threads is not None:
            put("threads", validate.integer(o, "threads", self.threads, 1, validate.MAX_WORKERS, limit="MAX_WORKERS"))
        put("lr", validate.number(o, "lr", self.lr, 0.0, lo_open=True))
        put("weight_decay", validate.number(o, "weight_decay", self.weight_decay, 0.0))
        validate.choice(o, "lr_schedule", self.lr_schedule, LR_SCHEDULES)
        for name in ("fused_adam", "eval_train", "hflip"):
            validate.boolean(o, name, getattr(self, name))
        put("shift", validate.number(o, "shift", self.shift, 0.0, 0.5, hi_open=True))
        put("ema", validate.number(o, "ema", self.ema, 0.0, 1.0, hi_open=True))
        lo, hi = validate.numbers(o, "reference_jitter", self.reference_jitter, 2)
        if not (-MAX_REFERENCE_JITTER_M <= lo <= hi <= MAX_REFERENCE_JITTER_M):
            raise FreespaceInputError(
                f"{o}.reference_jitter must be (lo, hi) metres with -{MAX_REFERENCE_JITTER_M} <= lo <= hi <= "
                f"{MAX_REFERENCE_JITTER_M}, got {self.reference_jitter!r}"
            )
        put("reference_jitter", (lo, hi))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], path: str | os.PathLike[str] | None = None) -> TrainConfig:
        """A config from a dict (a parsed TOML / JSON file, or a checkpoint's ``train_config``); keys left out
        keep their defaults.

        Raises:
            FreespaceInputError: naming ``path`` when given: unknown keys (listing the known ones) or bad values.
        """
        return validate.from_table(cls, data, path)

    def epoch_lr(self, epoch: int) -> float:
        """Learning rate of epoch ``epoch`` (0-based)."""
        if self.lr_schedule == "constant":
            return self.lr
        return self.lr * 0.5 * (1.0 + math.cos(math.pi * epoch / self.epochs))


LR_SCHEDULES: tuple[str, ...] = ("cosine", "constant")
#: Largest |offset| of :attr:`TrainConfig.reference_jitter`, metres: a fence-plane CGMNet clamps its depth channel
#: to tens of centimetres around the plane (DEFAULT_DEPTH_CLIP), so that an offset beyond it would only move the
#: cells out of the clamp.
MAX_REFERENCE_JITTER_M: float = 0.2

#: prefix of the trained weights' tensors in the optimizer state of a run with TrainConfig.ema
_TRAINED = "trained_weights."


def shift_batch(x: torch.Tensor, dy: int, dx: int) -> torch.Tensor:
    """``x`` (..., H, W) moved by ``dy`` rows and ``dx`` columns, the cells moved in set to 0 (a copy)."""
    out = torch.zeros_like(x)
    h, w = x.shape[-2:]
    if abs(dy) >= h or abs(dx) >= w:
        return out
    src_y = slice(max(-dy, 0), h - max(dy, 0))
    dst_y = slice(max(dy, 0), h - max(-dy, 0))
    src_x = slice(max(-dx, 0), w - max(dx, 0))
    dst_x = slice(max(dx, 0), w - max(-dx, 0))
    out[..., dst_y, dst_x] = x[..., src_y, src_x]
    return out


def _augment(t: torch.Tensor, flip: torch.Tensor | None, dy: int, dx: int) -> torch.Tensor:
    """A batch ``t`` (B, ..., H, W) with frames ``flip`` (B,) bool mirrored left-right (None: none), then shifted."""
    if flip is not None:
        t = torch.where(flip.view(-1, *([1] * (t.ndim - 1))), t.flip(-1), t)
    return shift_batch(t, dy, dx) if dy or dx else t


@dataclass
class History:
    """Per-epoch learning curves (the paper's Figure 12): loss and accuracy on both splits, seconds."""

    epoch: list[int] = field(default_factory=list)
    train_loss: list[float] = field(default_factory=list)
    train_accuracy: list[float] = field(default_factory=list)
    test_loss: list[float] = field(default_factory=list)
    test_accuracy: list[float] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)

    def to_dict(self) -> dict[str, list]:
        return asdict(self)

    def append(
        self,
        epoch: int,
        train_loss: float,
        train_accuracy: float,
        test_loss: float,
        test_accuracy: float,
        seconds: float,
    ) -> None:
        """One epoch's figures (``epoch`` 1-based, seconds of wall time)."""
        self.epoch.append(epoch)
        self.train_loss.append(train_loss)
        self.train_accuracy.append(train_accuracy)
        self.test_loss.append(test_loss)
        self.test_accuracy.append(test_accuracy)
        self.seconds.append(seconds)

    @classmethod
    def from_dict(cls, data: dict[str, list]) -> History:
        return cls(**{k: list(v) for k, v in data.items() if k in cls.__dataclass_fields__})


@torch.no_grad()
def predict_proba(model: nn.Module, inputs: torch.Tensor, batch_size: int = 256) -> np.ndarray:
    """(N,) P(collision) of (N, ...) inputs, in eval mode."""
    model.eval()
    out = [torch.softmax(model(inputs[i : i + batch_size]), dim=1)[:, 1] for i in range(0, len(inputs), batch_size)]
    return torch.cat(out).numpy() if out else np.zeros(0, dtype=np.float32)


@torch.no_grad()
def side_inputs(model: nn.Module, x: torch.Tensor, batch_size: int = 256) -> torch.Tensor | None:
    """``model.side_input`` of (N, ...) inputs ``x`` in batches (None: the model has none, or needs none).

    A side input is what a model derives from its input outside autograd and independent of its weights (CGMNet's
    fence-plane depth): a training run computes it once per frame instead of once per frame and epoch.
    """
    fn = getattr(model, "side_input", None)
    if fn is None or len(x) == 0:
        return None
    parts = [fn(x[i : i + batch_size]) for i in range(0, len(x), batch_size)]
    if any(p is None for p in parts):
        return None
    return torch.cat(parts)


def _call(model: nn.Module, x: torch.Tensor, side: torch.Tensor | None) -> torch.Tensor:
    return model(x) if side is None else model(x, side)


@torch.no_grad()
def _copy_into(model: nn.Module, tensors: dict[str, torch.Tensor]) -> None:
    """Overwrite the model's state entries named in ``tensors`` (name -> tensor of the same shape) in place."""
    state = model.state_dict()
    for k, v in tensors.items():
        state[k].copy_(v)


class WeightAverage:
    """An exponential moving average of a model's floating-point parameters and buffers (TrainConfig.ema).

    ``update`` after each optimizer step; ``swapped_in`` puts the average into the model for a block (evaluation,
    saving) and the trained weights back afterwards.
    """

    def __init__(self, model: nn.Module, decay: float, steps: int = 0) -> None:
        self.decay = decay
        self.steps = steps
        state = model.state_dict()
        self.names = [k for k, v in state.items() if v.is_floating_point()]
        self.average = [state[k].detach().clone() for k in self.names]

    def averaged(self) -> dict[str, torch.Tensor]:
        """The average by name (the tensors themselves, not copies)."""
        return dict(zip(self.names, self.average, strict=True))

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.steps += 1
        d = min(self.decay, (1 + self.steps) / (10 + self.steps))
        state = model.state_dict()
        torch._foreach_lerp_(self.average, [state[k].detach() for k in self.names], 1.0 - d)

    @contextlib.contextmanager
    def swapped_in(self, model: nn.Module) -> Iterator[dict[str, torch.Tensor]]:
        """Yields the trained weights (name -> tensor copy) while the model holds the average."""
        state = model.state_dict()
        trained = {k: state[k].detach().clone() for k in self.names}
        _copy_into(model, self.averaged())
        try:
            yield trained
        finally:
            _copy_into(model, trained)


@torch.no_grad()
def _evaluate(
    model: nn.Module, x: torch.Tensor, y: torch.Tensor, batch_size: int, side: torch.Tensor | None = None
) -> tuple[float, float]:
    model.eval()
    loss, correct = 0.0, 0
    for i in range(0, len(x), batch_size):
        logits = _call(model, x[i : i + batch_size], None if side is None else side[i : i + batch_size])
        loss += float(nn.functional.cross_entropy(logits, y[i : i + batch_size], reduction="sum"))
        correct += int((logits.argmax(1) == y[i : i + batch_size]).sum())
    n = max(len(x), 1)
    return loss / n, correct / n


def _epoch_seed(seed: int, epoch: int, stream: int) -> int:
    """A seed for one random stream (0: dropout, 1: shuffling) of one epoch."""
    return int(np.random.SeedSequence([seed, epoch, stream]).generate_state(1)[0])


@contextlib.contextmanager
def subnormals_flushed() -> Iterator[bool]:
    """Flush subnormal floats to zero on this thread while the block runs, and so on every torch worker thread
    started in it (threads take the setting from the thread that starts them, and keep it); undone on this
    thread afterwards.

    Enter it before the process's first parallel torch operation for a CGMNet training to keep its speed
    (:func:`_flushing_denormals`); ``freespace collision train`` and ``freespace demo`` run inside it. Yields
    False where the CPU cannot flush (nothing changes then).
    """
    flushing = bool(torch.set_flush_denormal(True))
    try:
        yield flushing
    finally:
        if flushing:
            torch.set_flush_denormal(False)


def _flushing_denormals(fn: Callable[..., History]) -> Callable[..., History]:
    """Run ``fn`` with subnormal floats flushed to zero (x86 FTZ / DAZ), as it was before afterwards.

    Adam's first moment of an FC 1024 weight whose input feature stays 0 (most of CGMNet's 33,120 features are
    0 after ReLU and max-pooling in most frames) decays by beta1 = 0.9 a step into the subnormal range after
    about 800 steps, and arithmetic on subnormals is many times slower: on an Intel Xeon 19 % of FC 1's
    first moments were subnormal after 14 epochs, and a step took 0.41 s against 0.18 s with them flushed (a
    paper-sized run's epochs grew from 21 s to 65 s from epoch 11 on). A moment below 1.2e-38 moves its weight
    by about lr * 1e-30; flushed, the run is the same to that.

    The setting is per thread: torch's worker threads take it from the thread that starts them, so it reaches
    them only when it is in effect before the process's first parallel torch operation
    (:func:`subnormals_flushed`, inside which ``freespace collision train`` and ``freespace demo`` run). Here
    it covers the calling thread, and is undone there afterwards.
    """

    @functools.wraps(fn)
    def run(*args: Any, **kwargs: Any) -> History:
        with subnormals_flushed():
            return fn(*args, **kwargs)

    return run


@_flushing_denormals
def train_classifier(
    model: nn.Module,
    train: tuple[torch.Tensor, torch.Tensor],
    test: tuple[torch.Tensor, torch.Tensor],
    config: TrainConfig,
    run_dir: str | Path,
    *,
    resume: bool = False,
    metadata: dict[str, Any] | None = None,
    log: Callable[[str], None] | None = print,
    side: tuple[torch.Tensor | None, torch.Tensor | None] | None = None,
    progress: bool = True,
    overwrite: bool = False,
) -> History:
    """Train ``model`` and write its checkpoint to ``run_dir`` after every epoch.

    Args:
        model: a registered freespace model (its config is what the checkpoint records).
        train, test: (inputs (N, ...) float32, labels (N,) int64 class indices: 0 no_collision, 1 collision).
        config: epochs, batch size, learning rate, seed.
        run_dir: folder of the checkpoint: absent or empty for a fresh run (or ``overwrite``); it appears with
            the first epoch's checkpoint, marked unfinished until the last epoch's (:func:`save_run_state`).
        resume: continue from the checkpoint in ``run_dir`` (same config) instead of starting over.
        metadata: extra provenance saved in the checkpoint (data set card, grid spec...).
        log: where one line per epoch goes (None: silent).
        side: (train, test) side inputs of the model (:func:`side_inputs`), computed before; None computes them
            here, once. They are mirrored and shifted with their frames.
        progress: a tqdm bar of the batches of every epoch on stderr (only on a terminal).
        overwrite: a fresh run may replace what ``run_dir`` holds (whole, at its first checkpoint).

    Returns:
        The learning curves of the whole run (resumed epochs included). ``model`` ends with the weights of the
        last checkpoint (with ``config.ema``: the average).

    Keeps freed memory in the process, as the command line does (:func:`freespace.core.memory.
    retain_unless_disabled`; ``FREESPACE_RETAIN_FREED_MEMORY=0`` leaves the allocator alone): without it each
    CGMNet step page-faults its few hundred megabytes of fresh tensors in again, and a paper-sized epoch called
    from Python took 56-60 s against the command's 33-38 s on 2 cores of an AMD EPYC (30 s with it).

    Long because it is the epoch loop in one place (resume, draws, pass, evaluation, checkpoint), each a call.
    """
    from freespace.core.memory import retain_unless_disabled

    run_dir = Path(run_dir)
    x_train, y_train = train
    x_test, y_test = test
    if len(x_train) == 0:
        raise FreespaceInputError("the training split is empty")
    check_run_folder(run_dir, resume, overwrite)
    retain_unless_disabled()
    if config.threads:
        torch.set_num_threads(config.threads)
    optimizer = torch.optim.Adam(
        model.parameters(), lr=config.lr, weight_decay=config.weight_decay, fused=True if config.fused_adam else None
    )
    history, start, average = History(), 0, None
    if resume:
        history, start, average = _resume(model, optimizer, config, run_dir)
    elif config.ema > 0:
        average = WeightAverage(model, config.ema)
    if side is None and start < config.epochs:
        t0 = time.perf_counter()
        side = (side_inputs(model, x_train), side_inputs(model, x_test))
        if side[0] is not None and log is not None:
            log(f"side inputs of {len(x_train) + len(x_test)} frames: {time.perf_counter() - t0:.1f} s")
    s_train, s_test = side if side is not None else (None, None)
    batches = -(-len(x_train) // config.batch_size)  # in an epoch
    bar = progress_bar(
        config.epochs * batches, "training", unit="batch", initial=min(start, config.epochs) * batches, enabled=progress
    )
    try:
        for epoch in range(start, config.epochs):
            t0 = time.perf_counter()
            draws = _EpochDraws.of(config, epoch, x_train.shape, model)
            set_lr(optimizer, config.epoch_lr(epoch))
            bar.set_postfix_str(f"epoch {epoch + 1}/{config.epochs}", refresh=False)
            run_loss, run_correct = _train_epoch(
                model, optimizer, average, (x_train, y_train, s_train), config, draws, bar
            )
            with average.swapped_in(model) if average is not None else contextlib.nullcontext({}) as trained:
                if config.eval_train:
                    train_loss, train_acc = _evaluate(model, x_train, y_train, 256, s_train)
                else:
                    train_loss, train_acc = run_loss / len(draws.order), run_correct / len(draws.order)
                test_loss, test_acc = (
                    _evaluate(model, x_test, y_test, 256, s_test) if len(x_test) else (float("nan"),) * 2
                )
                history.append(epoch + 1, train_loss, train_acc, test_loss, test_acc, time.perf_counter() - t0)
                _save_epoch(
                    run_dir,
                    model,
                    optimizer,
                    config,
                    history,
                    metadata,
                    epoch + 1,
                    average,
                    trained,
                    not resume and epoch == start,
                )
            if log is not None:
                log_above_bars(
                    log,
                    f"epoch {epoch + 1}/{config.epochs}: train loss {train_loss:.4f} acc {100 * train_acc:.1f} %, "
                    f"test loss {test_loss:.4f} acc {100 * test_acc:.1f} % ({history.seconds[-1]:.1f} s)",
                )
    finally:
        bar.close()
    if average is not None and start < config.epochs:  # the model ends as the checkpoint holds it: the average
        _copy_into(model, average.averaged())
    return history


def _resume(
    model: nn.Module, optimizer: torch.optim.Optimizer, config: TrainConfig, run_dir: Path
) -> tuple[History, int, WeightAverage | None]:
    """Load the run in ``run_dir`` into ``model`` and ``optimizer``: (its history, the epoch it reached, the
    weight average with ``config.ema``; the model then holds the trained weights, the average is apart).

    Raises:
        FreespaceInputError: no optimizer state, a training config that differs in more than ``epochs``, an ema
            run whose optimizer state lacks the trained weights.
    """
    from freespace.models.checkpoint import load_checkpoint, load_tensors

    state_path = run_dir / STATE_FILE
    if not state_path.is_file():
        raise FreespaceInputError("no optimizer state to resume from", state_path)
    saved, info = load_checkpoint(run_dir, unfinished=True)  # the run resuming itself
    model.load_state_dict(saved.state_dict())
    tensors, meta = load_tensors(state_path)
    trained = {k[len(_TRAINED) :]: v for k, v in tensors.items() if k.startswith(_TRAINED)}
    tensors = {k: v for k, v in tensors.items() if not k.startswith(_TRAINED)}
    load_optimizer_tensors(optimizer, tensors, meta)
    saved_cfg = dict(meta.get("train_config") or {})
    # only the number of epochs may grow (fields added since the run started take their defaults)
    if "reference_jitter" in saved_cfg:  # JSON's list
        saved_cfg["reference_jitter"] = tuple(saved_cfg["reference_jitter"])
    if {**asdict(TrainConfig()), **saved_cfg, "epochs": config.epochs} != asdict(config):
        raise FreespaceInputError(
            "resume needs the same training config as the run it continues (only --epochs may change)", state_path
        )
    history = History.from_dict(info["metadata"]["history"])
    average = None
    if config.ema > 0:  # the checkpoint holds the average; the trained weights are in the optimizer state
        average = WeightAverage(model, config.ema, steps=int(meta.get("ema_steps", 0)))
        if sorted(trained) != sorted(average.names):
            raise FreespaceInputError("the optimizer state lacks the trained weights of an ema run", state_path)
        _copy_into(model, trained)
    return history, int(meta["epoch"]), average


@dataclass(frozen=True)
class _EpochDraws:
    """One epoch's random draws, from a generator seeded by (seed, epoch): the order of the frames, which are
    mirrored, and each batch's shift (rows, columns)."""

    order: torch.Tensor  # (N,) int64
    flips: torch.Tensor  # (N,) bool, by position in ``order``
    dys: list[int]  # (batches,)
    dxs: list[int]  # (batches,)
    offsets: torch.Tensor | None = None  # (N,) float32 metres of TrainConfig.reference_jitter, by position; or None

    @classmethod
    def of(cls, config: TrainConfig, epoch: int, shape: torch.Size, model: nn.Module) -> _EpochDraws:
        """The draws of ``epoch`` for a training split of ``shape`` (N, ..., H, W); reseeds torch's global
        generator for the epoch's dropout and puts ``model`` in training mode on the way."""
        torch.manual_seed(_epoch_seed(config.seed, epoch, 0))  # dropout of this epoch
        shuffle = torch.Generator().manual_seed(_epoch_seed(config.seed, epoch, 1))
        order = torch.randperm(shape[0], generator=shuffle)
        model.train()
        flips = torch.rand(len(order), generator=shuffle) < 0.5
        n_batches = -(-len(order) // config.batch_size)
        h, w = shape[-2:]
        max_dy, max_dx = round(config.shift * h), round(config.shift * w)
        dys = torch.randint(-max_dy, max_dy + 1, (n_batches,), generator=shuffle).tolist()
        dxs = torch.randint(-max_dx, max_dx + 1, (n_batches,), generator=shuffle).tolist()
        offsets = None
        lo, hi = config.reference_jitter
        if (lo, hi) != (0.0, 0.0):  # a stream of its own: the draws above stay what they were without it
            jitter = torch.Generator().manual_seed(_epoch_seed(config.seed, epoch, 2))
            offsets = lo + (hi - lo) * torch.rand(len(order), generator=jitter)
        return cls(order, flips, dys, dxs, offsets)


def _train_epoch(
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    average: WeightAverage | None,
    train: tuple[torch.Tensor, torch.Tensor, torch.Tensor | None],
    config: TrainConfig,
    draws: _EpochDraws,
    bar: Any = None,
) -> tuple[float, int]:
    """One pass over ``train`` (inputs (N, ...), labels (N,), side inputs or None) in ``draws``' order and
    batches, each mirrored and shifted as drawn, an Adam step each (and the weight average's update); returns
    (the sum of the batches' losses times their sizes, the frames classified right), as they were trained.
    ``bar``: a progress bar moved on a step a batch (None: none)."""
    x_train, y_train, s_train = train
    run_loss, run_correct = 0.0, 0
    for i in range(0, len(draws.order), config.batch_size):
        idx = draws.order[i : i + config.batch_size]
        b = i // config.batch_size
        flip = draws.flips[i : i + config.batch_size] if config.hflip else None
        xb = _augment(x_train[idx], flip, draws.dys[b], draws.dxs[b])
        sb = None if s_train is None else _augment(s_train[idx], flip, draws.dys[b], draws.dxs[b])  # with its frame
        if sb is not None and draws.offsets is not None:
            sb = sb + draws.offsets[i : i + config.batch_size].to(sb.dtype).view(-1, *([1] * (sb.ndim - 1)))
        logits = _call(model, xb, sb)
        loss = nn.functional.cross_entropy(logits, y_train[idx])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if average is not None:
            average.update(model)
        run_loss += float(loss.detach()) * len(idx)
        run_correct += int((logits.detach().argmax(1) == y_train[idx]).sum())
        if bar is not None:
            bar.update(1)
    return run_loss, run_correct


def _save_epoch(
    run_dir: Path,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    config: TrainConfig,
    history: History,
    metadata: Mapping[str, Any] | None,
    epochs: int,
    average: WeightAverage | None,
    trained: Mapping[str, torch.Tensor],
    first: bool,
) -> None:
    """The checkpoint after ``epochs`` epochs: the model as it is (the average with ema) with the history, the
    config and the last epoch's accuracies; the optimizer state with the epoch, the average's step count and the
    trained weights (ema). ``first``: the first checkpoint of a fresh run (it makes the folder)."""
    meta = {
        **(metadata or {}),
        "history": history.to_dict(),
        "train_config": asdict(config),
        "metrics": {
            "test_accuracy": history.test_accuracy[-1],
            "train_accuracy": history.train_accuracy[-1],
            "epochs": epochs,
        },
    }
    state = {
        "epoch": epochs,
        "train_config": asdict(config),
        **({"ema_steps": average.steps} if average is not None else {}),
    }
    extra = {_TRAINED + k: v for k, v in trained.items()}
    save_run_state(
        run_dir,
        model,
        optimizer,
        metadata=meta,
        state=state,
        extra_tensors=extra,
        first=first,
        finished=epochs >= config.epochs,
    )
