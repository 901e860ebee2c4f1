"""The HDP training loop used by every recipe: :class:`Trainer`.

See :mod:`torchrl_hdp.train` for the schedule, the checkpoints and ``torchrun``.
"""

from __future__ import annotations

import dataclasses
import math
import random
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.record.loggers import Logger, get_logger
from tqdm.auto import tqdm

from torchrl_hdp import distributed
from torchrl_hdp._io import atomic_path, remove_stale_tmp
from torchrl_hdp.data import ActionNoise, Normaliser
from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.objectives.ema import PowerEMA
from torchrl_hdp.train.checkpoint import (
    CheckpointError,
    _rng_state,
    _set_rng_state,
    atomic_save,
    check_signature,
    nonfinite_tensors,
    read_checkpoint,
)
from torchrl_hdp.train.config import (
    COMPILE_MODES,
    TrainConfig,
    compile_mode,
    cosine_with_warmup,
    resolve_device,
)

__all__ = ["Trainer", "make_loss_step"]


def make_loss_step(
    loss: HDPLoss,
    parts: tuple[str, ...],
    *,
    compile: bool | str = False,
    backend: str = "inductor",
    call: Callable[[TensorDictBase], Any] | None = None,
) -> Callable[[TensorDictBase], Any]:
    """The Trainer's loss call of one phase, ``batch -> loss(batch, parts=parts)``.

    ``compile`` (``False``, ``True`` or a mode of
    :data:`~torchrl_hdp.train.config.COMPILE_MODES`) runs that call through ``torch.compile``
    with ``backend``: dynamo traces the loss forward and AOTAutograd compiles its backward
    with it, compiled at the first call. The input checks then run eagerly
    before each compiled call (:meth:`HDPLoss.check`: same errors, no graph break per
    entry); with inductor, torch's own random ops stay in the graph (``fallback_random``),
    so a seed draws the eager step's k and ε. ``call`` replaces the loss call (the
    Trainer's DDP module).

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl_hdp.modules import Actor
        >>> loss = HDPLoss(None, Actor(5, 2, 0, T_p=8, down_dims=(16, 32)), None, eta=0.0)
        >>> batch = TensorDict({"observation": torch.randn(3, 2, 5),
        ...                     "action": torch.rand(3, 8, 2) * 2 - 1}, [3])
        >>> step = make_loss_step(loss, ("actor",), compile=True, backend="aot_eager")
        >>> _ = torch.manual_seed(0); compiled = step(batch)["loss_actor_bc"]
        >>> _ = torch.manual_seed(0); eager = loss(batch)["loss_actor_bc"]
        >>> bool(torch.isclose(compiled, eager, rtol=1e-5))
        True
    """
    mode = compile_mode(compile)
    if mode == "?":
        raise ValueError(f"compile must be False, True or one of {list(COMPILE_MODES)}, "
                         f"got {compile!r}")
    if call is None:
        def call(batch: TensorDictBase) -> TensorDictBase:
            return loss(batch, parts=parts)

    if mode is None:
        return call
    kwargs: dict[str, Any] = {}
    if backend == "inductor":
        from torch._inductor import list_mode_options

        # torch's own random ops inside the graph: the eager step's k and ε for a seed
        kwargs["options"] = {**list_mode_options(mode), "fallback_random": True}
    elif mode != "default":
        kwargs["mode"] = mode
    _ = loss.in_keys  # built lazily: before tracing, or the second call would recompile
    compiled = torch.compile(call, backend=backend, **kwargs)

    def step(batch: TensorDictBase) -> Any:
        loss.check(batch, parts=parts)  # eagerly: no graph break per input entry
        # int attributes the modules update per call (their call counters) are graph inputs,
        # not constants: otherwise every call would be a recompile
        with torch._dynamo.config.patch(allow_unspec_int_on_nn_module=True):
            return compiled(batch)

    return step


def _buffer_action_noise(replay_buffer: Any, given: ActionNoise | None) -> ActionNoise | None:
    """The replay buffer's ActionNoise (whose generator the checkpoint saves).

    ``given`` must be that transform: noise the Trainer applied itself would make its step
    differ from ``loss(rb.sample())``.
    """
    transform = getattr(replay_buffer, "_transform", None)
    found = [t for t in getattr(transform, "transforms", [transform]) if isinstance(t, ActionNoise)]
    if given is not None and not any(t is given for t in found):
        raise ValueError(
            "action_noise is not a transform of the replay buffer: append it there "
            "(rb.append_transform(noise)); the critic reads the noised copy it writes"
        )
    return given if given is not None else (found[0] if found else None)


class Trainer:
    """Trains an :class:`~torchrl_hdp.objectives.HDPLoss` on a replay buffer of HDP tuples.

    Each gradient step samples one batch from ``replay_buffer`` and calls the
    loss once, ``loss(batch, parts=phase)`` (sequential schedule: the Guider
    and Critic parts, then the Actor part against the frozen critic; joint:
    all three); each ``loss_*`` entry goes to the optimiser of the part that
    wrote it (one backward of their sum: the parts share no parameters, the
    actor's Q term reads the critic detached). The critic's action noise (eq.
    431–433) is an :class:`~torchrl_hdp.data.ActionNoise` on the buffer, which
    writes critic-only entries; ``action_noise`` names it for the checkpoint
    (found on the buffer when not given). Targets follow TorchRL's
    ``SoftUpdate`` after each critic step; the Actor and Guider have
    :class:`~torchrl_hdp.objectives.ema.PowerEMA` copies, used for evaluation.

    ``eval_fn(trainer, step) -> dict`` runs every ``eval_every`` Actor steps
    (after the Guider + Critic pretraining, which has no policy to score) and at
    the end; its scalars are logged and kept in ``trainer.eval_history``.

    The loss (all its networks and targets) is moved to ``config.device``
    (``"auto"``: a GPU when one is visible); the replay buffer stays where it
    is and each sampled batch is moved to the device. Checkpoints load onto
    whatever device the resuming run uses.

    ``config.compile`` (``train.compile``: ``false``, ``true`` or a torch.compile mode such
    as ``"max-autotune-no-cudagraphs"``) runs each phase's loss call through
    ``torch.compile`` (backend ``config.compile_backend``, inductor by default): the loss
    forward and, through AOTAutograd, its backward are compiled once per phase at the
    phase's first step (the first steps take the compile time; later batches reuse the
    graphs). The input checks then run eagerly before each compiled call
    (:meth:`~torchrl_hdp.objectives.HDPLoss.check`), with the same errors; inductor keeps
    torch's own random draws (``fallback_random``), so a seed draws the same k and ε as
    the eager step and the losses agree to float rounding. The optimisers are torch's fused
    AdamW whatever the setting.

    Under ``torchrun`` the trainer joins the job's process group (gloo on CPUs, NCCL on
    GPUs, :func:`torchrl_hdp.distributed.init_from_env`). The networks a phase trains are
    stepped through one ``DistributedDataParallel`` module per phase; targets and EMA copies
    stay local (identical on every rank: the same averaged gradients, the same updates).
    ``config.batch_size`` is the global batch: the sampler draws the same global indices on
    every rank and each keeps its share (:class:`~torchrl_hdp.distributed.ShardedSampler`),
    and the loss's random draws are the global batch's (so N ranks step exactly as one
    process with the whole batch). Logged losses are averaged over ranks; rank 0 alone
    writes checkpoints and logs. A checkpoint records its ``world_size`` and resumes on any
    number of ranks.

    Example:
        >>> # see recipes/pusht.py for a complete run
        >>> Trainer.checkpoint_name
        'last.pt'
    """

    checkpoint_name = "last.pt"

    def __init__(
        self,
        loss: HDPLoss,
        replay_buffer: Any,
        config: TrainConfig,
        *,
        normaliser: Normaliser | None = None,
        action_noise: ActionNoise | None = None,
        eval_fn: Callable[[Trainer, int], dict[str, float]] | None = None,
        logger: Logger | None = None,
    ) -> None:
        if loss.guider_loss is None and loss.critic_loss is None and config.pretrain_steps:
            # nothing to pretrain (e.g. Diffusion Policy: no Guider, no Critic)
            config = dataclasses.replace(config, pretrain_steps=0)
        self.device = resolve_device(config.device)
        #: this rank's place in a torchrun job (None: a plain process)
        self.dist = distributed.init_from_env(self.device)
        self.world_size = self.dist.world_size if self.dist is not None else 1
        self.is_main = self.dist is None or self.dist.is_main
        if config.batch_size % self.world_size:
            raise ValueError(
                f"train.batch_size={config.batch_size} is the global batch and must split "
                f"evenly across the {self.world_size} ranks: use a multiple of {self.world_size}")
        self.loss = loss.to(self.device)
        self.rb = replay_buffer
        self.cfg = config
        self.normaliser = normaliser
        self.action_noise = _buffer_action_noise(replay_buffer, action_noise)
        self._ddp: dict[tuple[str, ...], nn.Module] = {}
        #: the loss call of each phase (compiled under ``config.compile``), built at its first step
        self.loss_steps: dict[tuple[str, ...], Callable[[TensorDictBase], TensorDictBase]] = {}
        self._share_batch()
        self.eval_fn = eval_fn
        self.out_dir = Path(config.out_dir)
        self.step = 0
        self._saved_step: int | None = None
        self.eval_history: list[dict[str, float]] = []
        torch.manual_seed(config.seed)
        np.random.seed(config.seed)
        random.seed(config.seed)

        c = config
        opt = {"weight_decay": c.weight_decay, "betas": c.betas}
        self.optimizers: dict[str, torch.optim.Optimizer] = {}
        self.schedulers: dict[str, torch.optim.lr_scheduler.LambdaLR] = {}
        self.emas: dict[str, PowerEMA] = {}
        pre = c.pretrain_steps if c.schedule == "sequential" else c.actor_steps
        parts: list[tuple[str, nn.Module | None, float, int]] = [
            ("guider", loss.guider_loss, c.lr_guider, pre),
            ("critic", loss.critic_loss, c.lr_critic, pre),
            ("actor", loss.actor_loss, c.lr_actor, c.actor_steps),
        ]
        #: which optimiser each ``loss_*`` output of the loss goes to
        self.routes: dict[str, str] = {}
        for name, part, lr, steps in parts:
            if part is None:
                continue
            self.routes.update({k: name for k in part.out_keys if str(k).startswith("loss_")})
            params = [p for p in part.parameters() if p.requires_grad]
            # torch's fused AdamW kernel: ~4x faster than the per-tensor loop on CPU
            fused = all(p.device.type in ("cpu", "cuda") and p.is_floating_point() for p in params)
            self.optimizers[name] = torch.optim.AdamW(params, lr=lr, fused=fused or None, **opt)
            self.schedulers[name] = cosine_with_warmup(self.optimizers[name], c.warmup_steps, steps)
        self.emas["actor"] = PowerEMA(loss.actor_loss.actor_network, c.ema_power, c.ema_max)
        if loss.guider_loss is not None:
            self.emas["guider"] = PowerEMA(loss.guider_loss.guider_network, c.ema_power, c.ema_max)
        self._sync_from_main()
        # rank 0 alone logs
        self.logger = (logger if logger is not None else self._make_logger()) if (
            self.is_main) else None

    # ------------------------------------------------------------------ distributed
    def _share_batch(self) -> None:
        """Each rank keeps its share of the sampler's global batch, and of its action noise."""
        sampler = self.rb.sampler
        if isinstance(sampler, distributed.ShardedSampler):  # a buffer reused by a new trainer
            sampler = sampler.inner
        if self.dist is not None:
            sampler = distributed.ShardedSampler(sampler, self.dist.rank, self.world_size)
        self.rb._sampler = sampler
        if self.action_noise is not None:
            self.action_noise.shard = self.dist.shard if self.dist is not None else None

    def _sync_from_main(self) -> None:
        """Rank 0's weights, targets and EMA copies on every rank (identical from the start)."""
        if self.dist is None:
            return
        tensors = [t for t in self.loss.state_dict(keep_vars=True).values()
                   if isinstance(t, torch.Tensor)]
        for ema in self.emas.values():
            tensors += [t for t in ema.state_dict(keep_vars=True).values()
                        if isinstance(t, torch.Tensor)]
        distributed.sync_tensors(tensors)

    def _step_module(self, phase: tuple[str, ...]) -> nn.Module | None:
        """The DDP module of ``phase`` (built at its first step), or None in a plain process."""
        if self.dist is None:
            return None
        if phase not in self._ddp:
            params: list[nn.Parameter] = []
            for name in phase:
                if name in self.optimizers:
                    for group in self.optimizers[name].param_groups:
                        params += [p for p in group["params"] if all(p is not q for q in params)]
            self._ddp[phase] = distributed.wrap_ddp(self.loss, phase, params, self.device)
        return self._ddp[phase]

    def _loss_step(self, phase: tuple[str, ...]) -> Callable[[TensorDictBase], TensorDictBase]:
        """``batch -> loss(batch, parts=phase)``: eager, or compiled once (``config.compile``)."""
        step = self.loss_steps.get(phase)
        if step is None:
            step = make_loss_step(self.loss, phase, compile=self.cfg.compile,
                                  backend=self.cfg.compile_backend,
                                  call=self._step_module(phase))
            self.loss_steps[phase] = step
        return step

    def _mean_over_ranks(self, logs: dict[str, torch.Tensor]) -> dict[str, float]:
        """The global batch's value of each logged scalar: the mean of the ranks' values."""
        if not logs:
            return {}
        names = list(logs)
        values = torch.stack([logs[n].detach().reshape(()).double() for n in names])
        if self.dist is not None:
            values = values.to(self.device)
            torch.distributed.all_reduce(values)
            values = values / self.world_size
        return dict(zip(names, values.tolist()))

    # ------------------------------------------------------------------ helpers
    def _make_logger(self) -> Logger:
        kind = self.cfg.logger
        log_dir = str(self.out_dir / "logs")
        return get_logger(kind, logger_name=log_dir, experiment_name="hdp")

    @property
    def ema_actor(self) -> nn.Module:
        """The Actor's EMA copy (use it for evaluation and inference)."""
        return self.emas["actor"].ema

    @property
    def ema_guider(self) -> nn.Module | None:
        return self.emas["guider"].ema if "guider" in self.emas else None

    def _phase(self, step: int) -> tuple[str, ...]:
        if self.cfg.schedule == "joint":
            return ("guider", "critic", "actor")
        return ("guider", "critic") if step < self.cfg.pretrain_steps else ("actor",)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        transforms = {}
        if self.action_noise is not None:
            transforms["action_noise"] = self.action_noise.generator.get_state()
        sampler = self.rb.sampler
        return {
            "step": self.step,
            "world_size": self.world_size,  # the global batch is config.batch_size whatever it is
            "config": dataclasses.asdict(self.cfg),
            "loss": self.loss.state_dict(),
            "emas": {k: v.state_dict() for k, v in self.emas.items()},
            "optimizers": {k: v.state_dict() for k, v in self.optimizers.items()},
            "schedulers": {k: v.state_dict() for k, v in self.schedulers.items()},
            "normaliser": None if self.normaliser is None else self.normaliser.state_dict(),
            "sampler": sampler.state_dict() if hasattr(sampler, "state_dict") else None,
            "generators": transforms,
            "rng": _rng_state(self.device),
            "eval_history": self.eval_history,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`; a checkpoint of another configuration is an error.

        ``config.extra`` (the recipe puts the task, model and loss sections
        there) must match, and so must every parameter shape: nothing is
        loaded partially.
        """
        self.check_signature(state)
        try:
            self.loss.load_state_dict(state["loss"])
        except RuntimeError as err:
            raise CheckpointError(
                f"the checkpoint's networks do not fit this model: {err}") from err
        for k, v in state["emas"].items():
            self.emas[k].load_state_dict(v)
        for k, v in state["optimizers"].items():
            self.optimizers[k].load_state_dict(v)
        for k, v in state["schedulers"].items():
            self.schedulers[k].load_state_dict(v)
        if state["normaliser"] is not None and self.normaliser is not None:
            self.normaliser.load_state_dict(state["normaliser"])
        if state["sampler"] is not None:
            self.rb.sampler.load_state_dict(state["sampler"])
        if "action_noise" in state["generators"] and self.action_noise is not None:
            self.action_noise.generator.set_state(state["generators"]["action_noise"])
        _set_rng_state(state["rng"], self.device)
        self.eval_history = list(state.get("eval_history", []))
        self.step = int(state["step"])
        #: the number of processes the loaded checkpoint was written by (1 before it was saved)
        self.resumed_world_size = int(state.get("world_size", 1))

    def check_signature(self, state: dict[str, Any]) -> None:
        """Refuse (:class:`CheckpointError`) a checkpoint of another configuration or dataset.

        See :func:`check_signature`; ``config.extra`` is this trainer's signature.
        """
        check_signature(state["config"].get("extra", {}), self.cfg.extra)

    def _last_good(self) -> str:
        """Where a stopped run can restart from: an existing checkpoint, or none yet."""
        path = self.out_dir / self.checkpoint_name
        if path.exists() and self._saved_step is not None:
            return (f"The last good checkpoint is {path} (step {self._saved_step}); the same "
                    f"command resumes from it (with, e.g., a lower learning rate)")
        if path.exists():
            return f"{path} holds an earlier run's checkpoint; this run saved none"
        return (f"No checkpoint was written yet (train.ckpt_every={self.cfg.ckpt_every}): "
                f"rerunning starts over")

    def save_checkpoint(self) -> Path:
        """Write ``out_dir/last.pt`` atomically, unless a weight is NaN/inf.

        Non-finite weights (a diverged step whose loss was still finite) raise
        ``FloatingPointError`` naming the tensors and the last good checkpoint, which is kept.
        """
        path = self.out_dir / self.checkpoint_name
        state = self.state_dict()
        bad = nonfinite_tensors({"loss": state["loss"], "emas": state["emas"]})
        if bad:
            shown = ", ".join(bad[:5]) + (f" and {len(bad) - 5} more" if len(bad) > 5 else "")
            raise FloatingPointError(
                f"{len(bad)} weight tensors are NaN or inf after step {self.step} ({shown}); "
                f"training stopped and nothing was saved. " + self._last_good()
            )
        if self.is_main:  # every rank holds the same state; one writes it
            atomic_save(state, path)
        self._saved_step = self.step
        return path

    def maybe_resume(self, state: dict[str, Any] | None = None) -> bool:
        """Load ``out_dir/last.pt`` if it exists (or ``state``, already read); True if resumed.

        A damaged file or a checkpoint of another configuration raises
        :class:`CheckpointError` naming the file and the remedy; nothing is loaded then.
        Stale temporary files of a killed run are removed.
        """
        path = self.out_dir / self.checkpoint_name
        if self.is_main:
            remove_stale_tmp(self.out_dir)
        if state is None and path.exists():
            # onto the CPU first: a checkpoint written on a GPU resumes on a CPU-only machine
            state = read_checkpoint(path)
        if self.dist is not None:
            state = self._agree_on_state(state)
        if state is None:
            self._trim_csv_logs(0)
            return False
        bad = nonfinite_tensors({"loss": state["loss"], "emas": state["emas"]})
        if bad:  # written by a version without the finite-weights check
            raise CheckpointError(
                f"{path} holds {len(bad)} NaN/inf weight tensors ({', '.join(bad[:3])}): the "
                f"run it saved had diverged; move it away (or delete it) to start over"
            )
        try:
            self.load_state_dict(state)
        except CheckpointError as err:
            raise CheckpointError(f"{path}: {err}") from None
        self._saved_step = self.step
        self._trim_csv_logs(self.step)
        if self.is_main and self.resumed_world_size != self.world_size:
            print(f"{path} was written by {self.resumed_world_size} process(es), resumed on "
                  f"{self.world_size}: the global batch stays {self.cfg.batch_size}",
                  file=sys.stderr, flush=True)
        return True

    def _agree_on_state(self, state: dict[str, Any] | None) -> dict[str, Any] | None:
        """Rank 0's checkpoint on every rank.

        Ranks that read the same file (a shared file system) keep their copy; a rank whose
        copy differs (or that has none: a node without the file) gets rank 0's.
        """
        mine = None if state is None else int(state["step"])
        steps = distributed.all_gather_objects(mine)
        if all(s == steps[0] for s in steps):
            return state
        return distributed.broadcast_object(state if self.is_main else None)

    def _trim_csv_logs(self, step: int) -> None:
        """Drop the CSV rows logged after ``step`` (a killed run's rows past its checkpoint).

        The resumed run logs those steps again, so without this they would appear twice.
        """
        if self.cfg.logger != "csv" or not self.is_main:
            return
        for f in sorted((self.out_dir / "logs").rglob("*.csv")):
            lines = f.read_text().splitlines(keepends=True)
            keep = []
            for line in lines:
                try:
                    row_step = int(float(line.split(",", 1)[0]))
                except ValueError:
                    continue  # a torn line
                if row_step <= step and line.endswith("\n"):
                    keep.append(line)
            if len(keep) != len(lines):
                with atomic_path(f) as tmp:
                    tmp.write_text("".join(keep))

    # ------------------------------------------------------------------ training
    def train_step(self, batch: TensorDictBase) -> dict[str, float]:
        """One gradient step of every network in the current phase; returns the losses."""
        phase = self._phase(self.step)
        batch = batch.to(self.device)
        step = self._loss_step(phase)
        # the step: the parts of this phase, once (under DDP: this rank's share of the batch)
        with distributed.global_batch(self.dist.shard if self.dist is not None else None):
            out = step(batch)
        scalars: dict[str, torch.Tensor] = {}
        losses: dict[str, torch.Tensor] = {}
        for key, value in out.items():
            name = key if isinstance(key, str) else "/".join(key)
            if name.startswith("loss_"):
                opt = self.routes[name]
                losses[opt] = losses[opt] + value if opt in losses else value
            if value.numel() == 1:
                scalars[name] = value
        logs = self._mean_over_ranks(scalars)  # identical on every rank: they stop together
        for name, value in logs.items():
            if not math.isfinite(value):
                raise FloatingPointError(
                    f"{name} is {value} at step {self.step}; training stopped. "
                    + self._last_good()
                )
        for name in losses:
            self.optimizers[name].zero_grad(set_to_none=True)
        # one backward: each parameter gets the gradient of its own part only (under DDP,
        # averaged over the ranks as it is computed)
        sum(losses.values()).backward()
        for name in losses:
            self.optimizers[name].step()
            self.schedulers[name].step()
            if name in self.emas:
                self.emas[name].step()
        if "critic" in losses and self.loss.target_updater is not None:
            self.loss.target_updater.step()
        return logs

    def fit(self, stop_at: int | None = None) -> list[dict[str, float]]:
        """Run (or resume) training to ``total_steps``; returns the evaluation history.

        ``stop_at``: stop after that step instead (saving a checkpoint there), e.g. to go on
        elsewhere or with another number of ranks; the schedules still span ``total_steps``.
        Under ``torchrun``, a rank that loses its peers (one was killed) raises
        :class:`~torchrl_hdp.distributed.DistributedFailure` saying so.
        """
        cfg = self.cfg
        total = cfg.total_steps
        end = total if stop_at is None else min(total, int(stop_at))
        bar = tqdm(total=total, initial=self.step, disable=not cfg.progress or not self.is_main,
                   desc="HDP")
        try:
            while self.step < end:
                batch = self.rb.sample()
                logs = self.train_step(batch)
                self.step += 1
                bar.update(1)
                if self.step % cfg.log_every == 0 or self.step == total:
                    if self.logger is not None:
                        for name, value in logs.items():
                            self.logger.log_scalar(name, value, step=self.step)
                    bar.set_postfix({k: f"{v:.4g}" for k, v in logs.items()
                                     if k.startswith("loss_")})
                # the protocol's checkpoints are Actor steps: the pretraining has no policy
                actor_step = self.step - (total - cfg.actor_steps)
                if cfg.eval_every and self.eval_fn is not None and actor_step > 0 and (
                    actor_step % cfg.eval_every == 0 or self.step == total
                ):
                    self.evaluate()
                if self.step % cfg.ckpt_every == 0 or self.step in (total, end):
                    self.save_checkpoint()
            distributed.barrier()  # last.pt is on disk when fit returns, on every rank
        except (RuntimeError, torch.distributed.DistError) as err:
            if self.dist is None or not _is_collective_failure(err):
                raise
            raise distributed.DistributedFailure(
                distributed.failure_message(err, self.step) + ". " + self._last_good()
            ) from err
        finally:
            bar.close()
        return self.eval_history

    def evaluate(self) -> dict[str, float]:
        """Run ``eval_fn`` now and log its scalars."""
        if self.eval_fn is None:
            return {}
        result = {"step": float(self.step), **self.eval_fn(self, self.step)}
        for name, value in result.items():
            if name != "step" and self.logger is not None:
                self.logger.log_scalar(f"eval/{name}", value, step=self.step)
        self.eval_history.append(result)
        return result


def _is_collective_failure(err: BaseException) -> bool:
    """A lost peer (gloo / NCCL error, closed connection, timeout), not a bug of the step."""
    if isinstance(err, torch.distributed.DistError):
        return True
    text = str(err)
    return any(s in text for s in ("gloo", "Gloo", "NCCL", "Connection closed", "Connection reset",
                                   "timed out", "Timed out", "Broken pipe"))
