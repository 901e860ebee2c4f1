"""A training run's configuration: :class:`TrainConfig`, its device, its learning-rate schedule.

Example:
    >>> TrainConfig(pretrain_steps=10, actor_steps=5).total_steps
    15
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import torch

from torchrl_hdp import distributed
from torchrl_hdp.objectives.ema import EMA_MAX, EMA_POWER

__all__ = ["COMPILE_MODES", "TrainConfig", "compile_mode", "cosine_with_warmup",
           "resolve_device"]

#: the values ``TrainConfig.compile`` takes besides ``False``/``True`` (torch.compile's modes)
COMPILE_MODES = ("default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")


@dataclass
class TrainConfig:
    """Hyper-parameters of a training run (defaults: the paper's appendix tables).

    ``pretrain_steps`` Guider + Critic steps, then ``actor_steps`` Actor steps
    (``schedule="sequential"``); with ``schedule="joint"`` all three train for
    ``actor_steps`` steps and ``pretrain_steps`` is ignored.

    ``compile``: run each phase's loss forward + backward through ``torch.compile``
    (``False``: eager; ``True`` or a mode name from :data:`COMPILE_MODES`: compiled with
    ``compile_backend``, built once per phase at its first step); see
    :class:`~torchrl_hdp.train.Trainer`.
    """

    seed: int = 0
    schedule: str = "sequential"
    pretrain_steps: int = 1000
    actor_steps: int = 1000
    batch_size: int = 256
    lr_guider: float = 1e-3
    lr_critic: float = 1e-3
    lr_actor: float = 1e-4
    weight_decay: float = 1e-6
    betas: tuple[float, float] = (0.95, 0.999)
    warmup_steps: int = 500
    ema_power: float = EMA_POWER
    ema_max: float = EMA_MAX
    log_every: int = 50
    ckpt_every: int = 500
    eval_every: int = 0
    logger: str = "csv"
    out_dir: str = "outputs/run"
    progress: bool = True
    device: str = "cpu"
    compile: bool | str = False
    compile_backend: str = "inductor"
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.schedule not in ("sequential", "joint"):
            raise ValueError(f"schedule must be 'sequential' or 'joint', got {self.schedule!r}")
        self.betas = tuple(self.betas)  # OmegaConf gives lists
        _check_fields(self)
        try:
            resolve_device(self.device)
        except (RuntimeError, ValueError) as err:
            raise ValueError(
                f"train.device must be 'auto', 'cpu' or an available accelerator such as "
                f"'cuda' / 'cuda:1', got {self.device!r} ({err})"
            ) from None

    @property
    def total_steps(self) -> int:
        pre = self.pretrain_steps if self.schedule == "sequential" else 0
        return pre + self.actor_steps


_POSITIVE_INTS = ("batch_size", "log_every", "ckpt_every")
_NONNEGATIVE_INTS = ("pretrain_steps", "actor_steps", "eval_every", "warmup_steps")
_POSITIVE_FLOATS = ("lr_guider", "lr_critic", "lr_actor")


def _check_fields(cfg: TrainConfig) -> None:
    """Types and ranges of a :class:`TrainConfig`; ``ValueError`` lists every bad field."""
    bad = []
    for name in _POSITIVE_INTS + _NONNEGATIVE_INTS:
        v = getattr(cfg, name)
        low = 1 if name in _POSITIVE_INTS else 0
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            bad.append(f"{name}={v!r} (expected an integer >= {low})")
    for name in _POSITIVE_FLOATS + ("weight_decay",):
        v = getattr(cfg, name)
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if not ok or v < 0 or (v == 0 and name != "weight_decay"):
            bad.append(f"{name}={v!r} (expected a finite number "
                       f"{'>= 0' if name == 'weight_decay' else '> 0'})")
    if compile_mode(cfg.compile) == "?":
        bad.append(f"compile={cfg.compile!r} (expected false, true or one of "
                   f"{list(COMPILE_MODES)})")
    if not isinstance(cfg.compile_backend, str) or not cfg.compile_backend:
        bad.append(f"compile_backend={cfg.compile_backend!r} (expected a torch.compile "
                   f"backend name such as 'inductor' or 'aot_eager')")
    if not isinstance(cfg.out_dir, (str, os.PathLike)) or not str(cfg.out_dir).strip():
        bad.append(f"out_dir={cfg.out_dir!r} (expected a non-empty path)")
    if bad:
        raise ValueError("invalid TrainConfig: " + "; ".join(bad))


def compile_mode(value: object) -> str | None:
    """The torch.compile mode ``TrainConfig.compile`` asks for: ``None`` (eager), a mode of
    :data:`COMPILE_MODES` (``True`` is ``"default"``), or ``"?"`` for an invalid value.

    Example:
        >>> compile_mode(False), compile_mode(True), compile_mode("max-autotune"), compile_mode(1)
        (None, 'default', 'max-autotune', '?')
    """
    if value is False:
        return None
    if value is True:
        return "default"
    return value if isinstance(value, str) and value in COMPILE_MODES else "?"


def resolve_device(name: str) -> torch.device:
    """``"auto"`` -> ``cuda`` when a GPU is visible, else ``cpu``; any other name as given.

    Under ``torchrun`` (``WORLD_SIZE`` > 1), ``"auto"`` and ``"cuda"`` mean this rank's
    GPU, ``cuda:LOCAL_RANK``. A device that this machine lacks is an error here rather
    than at the first step.

    Example:
        >>> resolve_device("cpu")
        device(type='cpu')
    """
    ctx = distributed.torchrun_env()
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(name)
    if ctx is not None and device.type == "cuda" and device.index is None:
        device = torch.device("cuda", ctx.local_rank)  # one GPU per rank
    if device.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("CUDA is not available on this machine")
    if device.type == "cuda" and device.index is not None and (
            device.index >= torch.cuda.device_count()):
        raise RuntimeError(f"there are {torch.cuda.device_count()} CUDA devices")
    return device


def cosine_with_warmup(
    optimizer: torch.optim.Optimizer, warmup_steps: int, total_steps: int
) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up to the base lr, then a half cosine to 0 (Diffusion Policy's schedule).

    >>> opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
    >>> sched = cosine_with_warmup(opt, 2, 10)
    >>> [round(sched.lr_lambdas[0](s), 3) for s in (0, 1, 2, 6, 10)]
    [0.0, 0.5, 1.0, 0.5, 0.0]
    """
    total = max(total_steps, 1)

    def factor(step: int) -> float:
        if step < warmup_steps:
            return step / max(1, warmup_steps)
        progress = (step - warmup_steps) / max(1, total - warmup_steps)
        return max(0.0, 0.5 * (1.0 + math.cos(math.pi * min(progress, 1.0))))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
