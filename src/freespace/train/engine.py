"""What every training loop shares: device and processes, the run folder, resume, checkpoints, schedules, progress.

A run folder holds ``model.json`` + ``model.safetensors`` (the checkpoint, :mod:`freespace.models.checkpoint`)
and ``optimizer.safetensors`` (the optimizer's tensors, and in its JSON header the iteration or epoch it stands
at and the training config). Both are rewritten together at every checkpoint, each atomically; a resumed run
refuses a pair saved at different points (a save cut short) and a config that differs in a key the loop does not
let change.

The folder (:func:`check_run_folder`): a fresh run needs it absent or empty, or ``overwrite``; nothing is written
before the first checkpoint, which makes the folder whole (written beside it, then renamed onto it: a run replaced
with ``overwrite`` keeps no file of the old one). Until the checkpoint at the schedule's end the folder holds the
:data:`~freespace.core.outputs.UNFINISHED` marker, so that a run stopped (``stop_after``, Ctrl-C, a kill) is
continued by ``resume`` and refused by the checkpoint loaders meanwhile.

An iteration-based loop (segmentation, depth) reads::

    options = RunOptions(**keywords)                      # resume, init, device, stop_after, log, ...
    run = IterationRun.from_options(run_dir, config, RESUMABLE_CHANGES, max_iter, options)
    start = run.restore(model, optimizer, scaler)         # 0, or where the resumed run stopped

    def step(it, batch):                                  # it: 0-based
        lr = poly_lr(config.lr, it, max_iter)
        set_lr(optimizer, lr)
        ...                                               # forward, loss, backward, step
        return loss_value, lr

    it = run_iterations(run, batches, step, model=model, optimizer=optimizer, run_meta=run_meta, evaluate=...)

:func:`run_iterations` follows each step with :meth:`IterationRun.step` (history and the progress line every
log_every), the validation scores when :meth:`IterationRun.due_eval`, and :meth:`IterationRun.save` when
:meth:`IterationRun.due_save`; a fresh run stopped before its first step (``stop_after`` 0) saves its initial
weights. With ``progress``, the first step opens a tqdm bar of the iterations on stderr (shown only on a
terminal), which each step moves on and :meth:`IterationRun.close` closes (the loop calls it in ``finally``).

The epoch-based collision loop (:mod:`freespace.train.classifier`) keeps its own record (per-epoch test scores,
the weight average) and shares :func:`save_run_state` / :func:`load_optimizer_tensors`, the schedules and
:func:`set_lr`.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from tqdm import tqdm

from freespace.core import validate
from freespace.core.errors import FreespaceInputError
from freespace.core.outputs import RUN_UNFINISHED, check_output_folder, recover_replaced, staged_folder

PathLike = str | os.PathLike[str]
#: Mixed-precision modes of a training config (CUDA only; the CPU trains in float32).
AMP_MODES: tuple[str, ...] = ("auto", "bf16", "fp16", "off")
#: The optimizer state's file in a run folder.
STATE_FILE = "optimizer.safetensors"


# --------------------------------------------------------------------------------------------------- processes


@dataclass(frozen=True)
class DistEnv:
    """Where this process stands in a ``torchrun`` launch (rank 0 of 1 when not launched by it)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the process that logs, evaluates and writes."""
        return self.rank == 0


def distributed_env(environ: Mapping[str, str] | None = None) -> DistEnv:
    """The launch's ``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK`` (torchrun sets them; absent: one process).

    Raises:
        FreespaceInputError: values that are not integers, or a rank outside 0..WORLD_SIZE-1.
    """
    env = os.environ if environ is None else environ
    values = {}
    for key, default in (("RANK", 0), ("WORLD_SIZE", 1), ("LOCAL_RANK", 0)):
        raw = env.get(key)
        try:
            values[key] = default if raw in (None, "") else int(raw)
        except ValueError:
            raise FreespaceInputError(f"environment variable {key} must be an integer, got {raw!r}") from None
    rank, world, local = values["RANK"], values["WORLD_SIZE"], values["LOCAL_RANK"]
    if world < 1 or not 0 <= rank < world or local < 0:
        raise FreespaceInputError(f"bad distributed launch: RANK {rank}, WORLD_SIZE {world}, LOCAL_RANK {local}")
    return DistEnv(rank, world, local)


def resolve_device(device: str | torch.device | None, env: DistEnv | None = None) -> torch.device:
    """The training device: ``device`` as given, else CUDA when there is one (``cuda:LOCAL_RANK`` under DDP).

    Raises:
        FreespaceInputError: an unknown device name, or CUDA asked for where there is none.
    """
    env = DistEnv() if env is None else env
    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise FreespaceInputError(f"unknown device {str(device)!r} (cpu, cuda, cuda:N)") from exc
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise FreespaceInputError(f"device {str(device)!r} asked for, but no CUDA device is available")
        if dev.index is None:
            dev = torch.device("cuda", env.local_rank if env.distributed else torch.cuda.current_device())
    elif dev.type != "cpu":
        raise FreespaceInputError(f"training runs on cpu or cuda, got {str(device)!r}")
    return dev


def resolve_amp(amp: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype of ``amp`` on ``device``: None (float32) on the CPU or with ``off``."""
    if amp not in AMP_MODES:
        raise FreespaceInputError(f"amp must be one of {AMP_MODES}, got {amp!r}")
    if device.type != "cuda" or amp == "off":
        return None
    if amp == "bf16" or (amp == "auto" and torch.cuda.is_bf16_supported()):
        return torch.bfloat16
    return torch.float16


def prepare_cuda(device: torch.device, deterministic: bool) -> None:
    """On CUDA: make ``device`` current and pick cuDNN's deterministic kernels (or its autotuner); else nothing."""
    if device.type == "cuda":
        torch.cuda.set_device(device)
        torch.backends.cudnn.deterministic = deterministic
        torch.backends.cudnn.benchmark = not deterministic


@contextlib.contextmanager
def process_group(env: DistEnv, device: torch.device) -> Iterator[None]:
    """The torch.distributed process group of a torchrun launch (NCCL on CUDA, gloo on the CPU), started on entry
    when there are several processes and none is running yet, and destroyed on exit if it was started here."""
    started = False
    if env.distributed and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo", rank=env.rank, world_size=env.world_size)
        started = True
    try:
        yield
    finally:
        if started:
            dist.destroy_process_group()


# --------------------------------------------------------------------------------------------------- schedules


def poly_lr(base_lr: float, iteration: int, max_iter: int, power: float = 0.9) -> float:
    """DeepLab's poly learning rate ``base_lr * (1 - iteration / max_iter) ** power`` (0 from max_iter on).

    Args:
        base_lr: learning rate at iteration 0.
        iteration: 0-based step index.
        max_iter: the run's number of steps (>= 1).
        power: the exponent (0.9).
    """
    if max_iter < 1 or iteration < 0:
        raise FreespaceInputError(f"poly_lr needs iteration >= 0 and max_iter >= 1, got {iteration} and {max_iter}")
    return base_lr * max(0.0, 1.0 - iteration / max_iter) ** power


def cosine_lr(base_lr: float, iteration: int, max_iter: int) -> float:
    """``base_lr * (1 + cos(pi * iteration / max_iter)) / 2`` (0 from max_iter on), iteration 0-based."""
    if max_iter < 1 or iteration < 0:
        raise FreespaceInputError(f"cosine_lr needs iteration >= 0 and max_iter >= 1, got {iteration} and {max_iter}")
    return base_lr * 0.5 * (1.0 + math.cos(math.pi * min(iteration, max_iter) / max_iter))


def set_lr(optimizer: torch.optim.Optimizer, lr: float) -> None:
    """Every parameter group of ``optimizer`` at learning rate ``lr``."""
    for group in optimizer.param_groups:
        group["lr"] = lr


def param_groups(model: nn.Module, weight_decay: float) -> list[dict[str, Any]]:
    """The optimizer's parameter groups: convolution weights decay by ``weight_decay``; BatchNorm scale / shift and
    biases (1-D tensors) do not."""
    decay = [p for p in model.parameters() if p.requires_grad and p.ndim > 1]
    rest = [p for p in model.parameters() if p.requires_grad and p.ndim <= 1]
    return [{"params": decay, "weight_decay": weight_decay}, {"params": rest, "weight_decay": 0.0}]


# --------------------------------------------------------------------------------------------------- progress


def progress_bar(total: int, desc: str, *, unit: str = "it", initial: int = 0, enabled: bool = True) -> tqdm:
    """A tqdm bar of ``total`` steps (``initial`` of them done) on stderr, shown only on a terminal and never when
    not ``enabled``; it clears its line when closed."""
    return tqdm(
        total=total,
        initial=initial,
        desc=desc,
        unit=unit,
        file=sys.stderr,
        disable=None if enabled else True,
        leave=False,
        dynamic_ncols=True,
    )


def log_above_bars(log: Callable[[str], None], line: str) -> None:
    """``log(line)`` with the progress bars on the terminal cleared first and drawn again after it."""
    with tqdm.external_write_mode():
        log(line)


# --------------------------------------------------------------------------------------------------- run folders


def check_run_settings(owner: str, config: Any) -> None:
    """The settings of an iteration-based training config: ``backbone_weights`` a file path or None, ``seed`` in
    [0, 2**63 - 1], ``checkpoint_every`` and ``log_every`` in [1, MAX_STEPS], ``eval_every`` in [0, MAX_STEPS] (0:
    only at the end).

    Raises:
        FreespaceInputError: naming ``owner`` and the field.
    """
    weights = config.backbone_weights
    if weights is not None and (not isinstance(weights, str) or not weights):
        raise FreespaceInputError(f"{owner}.backbone_weights must be a file path or null, got {weights!r}")
    validate.integer(owner, "seed", config.seed, 0, validate.MAX_FILE_INT, limit="MAX_FILE_INT")
    validate.integer(owner, "checkpoint_every", config.checkpoint_every, 1, validate.MAX_STEPS, limit="MAX_STEPS")
    validate.integer(owner, "log_every", config.log_every, 1, validate.MAX_STEPS, limit="MAX_STEPS")
    validate.integer(owner, "eval_every", config.eval_every, 0, validate.MAX_STEPS, limit="MAX_STEPS")


def check_stop_after(stop_after: object) -> int | None:
    """``stop_after`` if it is None or an integer >= 0; else FreespaceInputError."""
    if stop_after is not None and (isinstance(stop_after, bool) or not isinstance(stop_after, int) or stop_after < 0):
        raise FreespaceInputError(f"stop_after must be an integer >= 0, got {stop_after!r}")
    return stop_after


def check_run_folder(run_dir: Path, resume: bool, overwrite: bool = False) -> None:
    """A resumed run needs a checkpoint in ``run_dir``; a fresh one needs an absent or empty folder, unless
    ``overwrite`` (the folder is then replaced whole at the run's first checkpoint).

    Raises:
        FreespaceInputError: naming the folder.
    """
    if resume and overwrite:
        raise FreespaceInputError(
            "--resume continues the run in this folder, --overwrite replaces it: give one", run_dir
        )
    recover_replaced(run_dir)  # a kill between the two renames of a checkpoint
    if resume and not (run_dir / "model.json").is_file():
        raise FreespaceInputError(
            "nothing to resume: no model.json (a run folder holds model.* and optimizer.*)", run_dir
        )
    if not resume and not overwrite and any((run_dir / name).exists() for name in ("model.json", "rule.json")):
        raise FreespaceInputError(
            "the run folder already holds a run; add --resume to continue it or --overwrite to replace it, or "
            "choose another",
            run_dir,
        )
    if not resume:
        check_output_folder(run_dir, overwrite, resume=False)


def save_run_state(
    run_dir: Path,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    *,
    metadata: Mapping[str, Any],
    state: Mapping[str, Any],
    extra_tensors: Mapping[str, torch.Tensor] | None = None,
    first: bool = False,
    finished: bool = False,
) -> None:
    """Write the checkpoint (``model.*``, with ``metadata`` in its card) and ``optimizer.safetensors`` (the
    optimizer's tensors and ``extra_tensors``; ``state`` and the optimizer's layout in its header).

    Each checkpoint is written whole into a folder beside ``run_dir`` and renamed onto it
    (:func:`~freespace.core.outputs.staged_folder`): a kill during a save leaves the previous checkpoint, never
    a model of one step beside the optimizer state of another. While the run is short of its schedule's end the
    folder holds the :data:`~freespace.core.outputs.UNFINISHED` marker: the checkpoint loaders refuse it,
    ``--resume`` continues it.

    Args:
        first: the first checkpoint of a fresh run: what ``run_dir`` held is replaced whole
            (:func:`check_run_folder` allowed it); later ones keep the folder's other files.
        finished: the run reached the end of its schedule: no marker.
    """
    from freespace.models.checkpoint import optimizer_state_to_tensors, save_checkpoint, save_tensors

    staged = staged_folder(
        run_dir, overwrite=True, keep_unfinished=not finished, reason=RUN_UNFINISHED, carry=not first
    )
    with staged as folder:
        save_checkpoint(folder, model, metadata=dict(metadata))
        tensors, opt_meta = optimizer_state_to_tensors(optimizer)
        save_tensors(folder / STATE_FILE, {**tensors, **(extra_tensors or {})}, {"optimizer": opt_meta, **state})


def load_optimizer_tensors(
    optimizer: torch.optim.Optimizer, tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any]
) -> None:
    """Load the optimizer's state from an ``optimizer.safetensors`` read back (its tensors and header)."""
    from freespace.models.checkpoint import load_optimizer_state

    load_optimizer_state(optimizer, dict(tensors), meta["optimizer"])


def load_resume_state(
    run_dir: PathLike,
    state_path: PathLike,
    config: Any,
    resumable: tuple[str, ...],
) -> tuple[nn.Module, dict[str, Any], dict[str, Any], dict[str, Any]]:
    """What a resumed run continues from: (saved model, its card's metadata, optimizer tensors, optimizer meta).

    Args:
        run_dir: the run folder (``model.json`` + ``model.safetensors``).
        state_path: its ``optimizer.safetensors``.
        config: the training config of the resuming run (a config class with ``to_dict`` and ``from_dict``).
            The saved config is read back through the same class, so that fields added to it since the run
            was saved take their defaults instead of differing.
        resumable: config keys that may differ from the saved run's.

    Raises:
        FreespaceInputError: the optimizer state is missing, the model and optimizer were saved at different
            iterations (a save cut short), or the config differs in a key outside ``resumable``.
    """
    from freespace.models.checkpoint import load_checkpoint, load_tensors

    if not Path(state_path).is_file():
        raise FreespaceInputError("nothing to resume: the optimizer state is missing", state_path)
    saved, info = load_checkpoint(run_dir, unfinished=True)  # the run resuming itself
    tensors, meta = load_tensors(state_path)
    saved_meta = info.get("metadata") or {}
    if meta.get("iteration") != saved_meta.get("iteration"):
        raise FreespaceInputError(
            f"model.json is at iteration {saved_meta.get('iteration')}, the optimizer state at "
            f"{meta.get('iteration')}: the last save was cut short; restart the run",
            state_path,
        )
    try:
        then = type(config).from_dict(dict(meta.get("train_config") or {})).to_dict()
    except FreespaceInputError as exc:
        raise FreespaceInputError(f"the saved training config no longer loads: {exc}", state_path) from exc
    now = config.to_dict()
    keys = sorted(k for k in set(now) | set(then) if k not in resumable and now.get(k) != then.get(k))
    if keys:
        raise FreespaceInputError(
            f"resume needs the training config of the run it continues; these differ: {keys} (only "
            f"{list(resumable)} may change)",
            state_path,
        )
    return saved, saved_meta, tensors, meta


# --------------------------------------------------------------------------------------------------- one run


@dataclass(frozen=True)
class RunOptions:
    """How an iteration-based run goes, beside its data and recipe: the keyword options of
    :func:`~freespace.train.depth.train_depth` and :func:`~freespace.train.segmentation.train_segmentation`."""

    resume: bool = False
    """Continue the run in the run folder exactly (the same config but for the loop's ``RESUMABLE_CHANGES``);
    the checkpoint's weights win over ``init``."""
    init: PathLike | None = None
    """A local checkpoint a fresh run starts from (fine-tuning; the loop says which it takes)."""
    device: str | torch.device | None = None
    """``cpu``, ``cuda``, ``cuda:N``; None: CUDA when there is one (:func:`resolve_device`)."""
    stop_after: int | None = None
    """Stop, with a checkpoint, once this many iterations are done, as if pre-empted; None: at the schedule's
    end."""
    metadata: Mapping[str, Any] | None = None
    """Extra provenance for the checkpoint's card (data set root, format, splits...)."""
    log: Callable[[str], None] | None = print
    """Where progress lines go (the main process only; None: silent)."""
    progress: bool = True
    """A tqdm bar of the iterations on stderr (the main process, only on a terminal)."""
    overwrite: bool = False
    """A fresh run may replace what the run folder holds (whole, at its first checkpoint)."""


@dataclass
class TrainResult:
    """What an iteration-based run reached.

    Attributes:
        model: the trained network (eval mode, unwrapped from DDP).
        iteration: steps done (resumed ones included).
        max_iterations: the schedule's max_iter.
        history: ``iteration``, ``loss`` (mean over the logging interval), ``lr`` lists.
        metrics: ``train_loss`` and, when a validation split was scored, ``val``.
    """

    model: nn.Module
    iteration: int
    max_iterations: int
    history: dict[str, list[float]]
    metrics: dict[str, Any]


@dataclass
class IterationRun:
    """An iteration-based run in a folder: where it starts and ends, its loss history, metrics and checkpoints.

    Attributes:
        run_dir: the run folder.
        config: the training config (``to_dict``, ``from_dict``, ``log_every``, ``checkpoint_every``,
            ``eval_every``).
        resumable: config keys a resumed run may change.
        max_iter: the schedule's length, iterations.
        resume: continue the run in ``run_dir`` (:meth:`restore` loads it).
        overwrite: a fresh run may replace what ``run_dir`` holds (whole, at its first checkpoint).
        stop_after: stop, with a checkpoint, once this many iterations are done (None: at ``max_iter``).
        init: the checkpoint a fresh run was started from (provenance), or None.
        log: where progress lines go (None: silent; pass None on every rank but the main one).
        is_main: this process writes checkpoints (rank 0).
        progress: a tqdm bar of the iterations on stderr from the first :meth:`step` to :meth:`close` (only on
            a terminal, only on the main process).
    """

    run_dir: Path
    config: Any
    resumable: tuple[str, ...]
    max_iter: int
    resume: bool = False
    stop_after: int | None = None
    init: str | None = None
    overwrite: bool = False
    log: Callable[[str], None] | None = None
    is_main: bool = True
    progress: bool = False
    start: int = 0
    history: dict[str, list[float]] = field(default_factory=lambda: {"iteration": [], "loss": [], "lr": []})
    loss_acc: list[float] = field(default_factory=lambda: [0.0, 0])  # (sum of losses, iterations) since the last entry
    metrics: dict[str, Any] = field(default_factory=dict)
    _t0: float = field(default_factory=time.perf_counter, repr=False)
    _bar: tqdm | None = field(default=None, repr=False)
    _saved: bool = field(default=False, repr=False)  # this call has written a checkpoint

    @classmethod
    def from_options(
        cls,
        run_dir: PathLike,
        config: Any,
        resumable: tuple[str, ...],
        max_iter: int,
        options: RunOptions,
        is_main: bool = True,
    ) -> IterationRun:
        """The run of ``options`` (its resume, stop, init, overwrite, log and progress; the log only where
        ``is_main``)."""
        return cls(
            Path(run_dir),
            config,
            resumable,
            max_iter,
            resume=options.resume,
            stop_after=options.stop_after,
            init=None if options.init is None else str(options.init),
            overwrite=options.overwrite,
            log=options.log if is_main else None,
            is_main=is_main,
            progress=options.progress,
        )

    def __post_init__(self) -> None:
        self.run_dir = Path(self.run_dir)
        check_stop_after(self.stop_after)
        check_run_folder(self.run_dir, self.resume, self.overwrite)
        self.init = None if self.init is None else str(self.init)

    @property
    def state_path(self) -> Path:
        return self.run_dir / STATE_FILE

    @property
    def end(self) -> int:
        """The iteration this call of the loop stops at: ``max_iter``, or ``stop_after`` (not before the start)."""
        return self.max_iter if self.stop_after is None else min(self.max_iter, max(self.stop_after, self.start))

    def restore(
        self, model: nn.Module, optimizer: torch.optim.Optimizer, scaler: torch.amp.GradScaler | None = None
    ) -> int:
        """Load a resumed run's weights, optimizer (and gradient scaler) state, history and metrics into place;
        returns the iteration to start at (0 for a fresh run). The progress lines' clock starts here."""
        self._t0 = time.perf_counter()
        if not self.resume:
            return self.start
        saved, saved_meta, tensors, meta = load_resume_state(self.run_dir, self.state_path, self.config, self.resumable)
        model.load_state_dict(saved.state_dict())
        load_optimizer_tensors(optimizer, tensors, meta)
        if scaler is not None and scaler.is_enabled() and meta.get("scaler"):
            scaler.load_state_dict(meta["scaler"])
        self.start = int(meta["iteration"])
        self.history = {k: list(v) for k, v in (saved_meta.get("history") or self.history).items()}
        self.loss_acc = list(meta.get("loss_acc") or self.loss_acc)
        self.init = saved_meta.get("init")
        self.metrics = dict(saved_meta.get("metrics") or {})
        return self.start

    def close(self) -> None:
        """Close the progress bar (if one is open)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def step(self, iteration: int, loss: float, lr: float) -> None:
        """Count one iteration's loss; every ``log_every`` iterations (and at the end) append the mean since the
        last entry to the history and log the progress line."""
        self.loss_acc[0] += loss
        self.loss_acc[1] += 1
        if self._bar is None and self.progress and self.is_main:
            self._bar = progress_bar(self.end, "training", unit="iter", initial=iteration - 1)
        if self._bar is not None:
            self._bar.update(1)
        if iteration % self.config.log_every == 0 or iteration == self.end:
            mean = self.loss_acc[0] / max(self.loss_acc[1], 1)
            self.history["iteration"].append(iteration)
            self.history["loss"].append(mean)
            self.history["lr"].append(lr)
            self.loss_acc = [0.0, 0]
            self.metrics["train_loss"] = mean
            self.metrics["iteration"] = iteration
            if self._bar is not None:
                self._bar.set_postfix_str(f"loss {mean:.4f}", refresh=False)
            if self.log is not None:
                log_above_bars(
                    self.log,
                    f"iteration {iteration}/{self.max_iter}: loss {mean:.4f}, lr {lr:.3g} "
                    f"({time.perf_counter() - self._t0:.1f} s)",
                )

    def due_eval(self, iteration: int, has_val: bool) -> bool:
        """Score the validation split now: at the schedule's end and every ``eval_every`` iterations."""
        every = self.config.eval_every
        return has_val and self.is_main and (iteration == self.max_iter or bool(every and iteration % every == 0))

    def due_save(self, iteration: int) -> bool:
        """Write a checkpoint now: every ``checkpoint_every`` iterations and where this call stops."""
        return self.is_main and (iteration % self.config.checkpoint_every == 0 or iteration == self.end)

    def save(
        self,
        iteration: int,
        model: nn.Module,
        optimizer: torch.optim.Optimizer,
        run_meta: Mapping[str, Any],
        scaler: torch.amp.GradScaler | None = None,
    ) -> None:
        """The checkpoint at ``iteration``: ``run_meta`` with the config, iteration, history and metrics. The
        first of a fresh run makes the folder (:func:`save_run_state`); the one at ``max_iter`` finishes it."""
        config = self.config.to_dict()
        meta = {**run_meta, "train_config": config, "iteration": iteration, "history": self.history}
        state: dict[str, Any] = {"iteration": iteration, "train_config": config}
        if scaler is not None:
            state["scaler"] = scaler.state_dict() if scaler.is_enabled() else {}
        state["loss_acc"] = self.loss_acc
        save_run_state(
            self.run_dir,
            model,
            optimizer,
            metadata={**meta, "metrics": self.metrics},
            state=state,
            first=not self.resume and not self._saved,
            finished=iteration >= self.max_iter,
        )
        self._saved = True

    def due_initial_save(self, iteration: int) -> bool:
        """After the loop: a fresh run stopped before its first step (``stop_after`` 0) still saves its initial
        weights."""
        return iteration == self.start and self.is_main and not self.resume and not self._saved


def run_iterations(
    run: IterationRun,
    batches: Iterable[Any],
    step: Callable[[int, Any], tuple[float, float]],
    *,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    run_meta: Mapping[str, Any],
    evaluate: Callable[[], Any] | None = None,
    scaler: torch.amp.GradScaler | None = None,
) -> int:
    """The loop of an iteration-based run from ``run.start``: for each batch in turn ``step(iteration, batch)``
    (0-based; it returns the loss and the learning rate), then what follows the step (``it`` steps done):
    :meth:`IterationRun.step`; when :meth:`IterationRun.due_eval`, the validation scores ``evaluate()`` in
    ``metrics["val"]`` (``evaluate`` None: no validation split); when :meth:`IterationRun.due_save`, the
    checkpoint of ``model``, ``optimizer`` and ``scaler`` with ``run_meta`` (:meth:`IterationRun.save`).

    The progress bar is closed at the end, also on an error or Ctrl-C; a fresh run stopped before its first step
    (``stop_after`` 0) saves its initial weights. Returns the iterations done (resumed ones included).
    """
    it = run.start
    try:
        for batch in batches:
            loss, lr = step(it, batch)
            it += 1
            run.step(it, loss, lr)
            if evaluate is not None and run.due_eval(it, True):
                run.metrics["val"] = evaluate()
                run.metrics["val_iteration"] = it
            if run.due_save(it):
                run.save(it, model, optimizer, run_meta, scaler)
    finally:
        run.close()
    if run.due_initial_save(it):
        run.save(it, model, optimizer, run_meta, scaler)
    return it


__all__ = [
    "AMP_MODES",
    "STATE_FILE",
    "DistEnv",
    "IterationRun",
    "RunOptions",
    "TrainResult",
    "check_run_folder",
    "check_run_settings",
    "check_stop_after",
    "cosine_lr",
    "distributed_env",
    "load_optimizer_tensors",
    "load_resume_state",
    "log_above_bars",
    "param_groups",
    "poly_lr",
    "prepare_cuda",
    "process_group",
    "progress_bar",
    "resolve_amp",
    "resolve_device",
    "run_iterations",
    "save_run_state",
    "set_lr",
]
