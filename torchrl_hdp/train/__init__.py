"""The HDP training loop used by every recipe: schedule, optimisers, EMA, checkpoints, logs.

The paper's (and the official implementation's) order is ``"sequential"``:
the Guider and the Critic are trained first, then the Actor against the
frozen Critic. ``"joint"`` trains all three on every batch. Steps are
gradient steps; a checkpoint holds everything needed to continue exactly
(models, EMA copies, critic targets, optimisers, schedulers, normaliser,
every RNG, the step counter and the config) and is written atomically, so a
run killed at any moment restarts from its last checkpoint when the same
command is run again.

Under ``torchrun`` (``WORLD_SIZE`` > 1 in the environment) the same loop runs on every
rank with ``DistributedDataParallel`` (see :mod:`torchrl_hdp.distributed` and
``docs/distributed.md``): ``batch_size`` stays the global batch, each rank computes its
share of it, rank 0 alone writes, and the checkpoint resumes on any number of ranks.

The package's modules: :mod:`~torchrl_hdp.train.config` (:class:`TrainConfig`, the device,
the learning-rate schedule), :mod:`~torchrl_hdp.train.checkpoint` (reading, writing and
checking checkpoints) and :mod:`~torchrl_hdp.train.trainer` (the loop, :class:`Trainer`).

Example:
    >>> from torchrl_hdp.train import TrainConfig, Trainer, read_checkpoint
    >>> TrainConfig(schedule="joint", pretrain_steps=7, actor_steps=3).total_steps
    3
"""

from torchrl_hdp.train.checkpoint import (
    CheckpointError,
    atomic_save,
    check_signature,
    nonfinite_tensors,
    read_checkpoint,
)
from torchrl_hdp.train.config import TrainConfig, cosine_with_warmup, resolve_device
from torchrl_hdp.train.trainer import Trainer, make_loss_step

__all__ = [
    "CheckpointError",
    "TrainConfig",
    "Trainer",
    "atomic_save",
    "check_signature",
    "cosine_with_warmup",
    "make_loss_step",
    "nonfinite_tensors",
    "read_checkpoint",
    "resolve_device",
]
