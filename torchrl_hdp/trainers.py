"""HDP in TorchRL's own ``torchrl.trainers.Trainer``, offline: no env, a fixed replay buffer.

TorchRL's ``Trainer`` is built around a collector: it iterates over collected
batches and, between two of them, runs ``optim_steps_per_batch`` optimisation
steps on batches that its hooks sample. Offline there is nothing to collect, so
:class:`OfflineCollector` stands in for the collector (it yields one empty
batch per round and counts it as one frame), and :func:`make_offline_trainer`
wires TorchRL's own hooks: ``ReplayBufferTrainer.sample`` (each step's batch,
and ``td_error`` priorities after the loss when the sampler is prioritized),
the optimiser over every ``loss_*`` entry, and the target / EMA updaters after
each optimiser step. ``parts`` selects the parts of ``HDPLoss`` a run trains,
so the paper's schedule (Guider + Critic first, then the Actor against the
frozen Critic) is two runs; :class:`~torchrl_hdp.train.Trainer` is the
recipes' loop (the same step, plus checkpoints, resume, cosine warm-up).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.record.loggers import Logger
from torchrl.trainers import ReplayBufferTrainer, Trainer

__all__ = ["OfflineCollector", "make_offline_trainer"]


class _Parts(nn.Module):
    """``loss(batch, parts=parts)`` as a module (the Trainer saves its loss's state_dict)."""

    def __init__(self, loss: nn.Module, parts: tuple[str, ...]) -> None:
        super().__init__()
        self.loss = loss
        self.parts = parts

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.loss(tensordict, parts=self.parts)


class OfflineCollector:
    """The collector of an offline ``torchrl.trainers.Trainer`` run: ``n_rounds`` empty batches.

    Each batch is an empty ``TensorDict`` of batch size ``[1]`` (one "frame"),
    so ``Trainer(total_frames=n_rounds, optim_steps_per_batch=k)`` makes
    ``n_rounds * k`` optimisation steps. It has what the ``Trainer`` calls on
    a collector (``init_random_frames``, ``set_seed``, ``update_policy_weights_``,
    ``shutdown``, ``state_dict``) and nothing else.

    Example:
        >>> collector = OfflineCollector(3)
        >>> [batch.numel() for batch in collector]
        [1, 1, 1]
    """

    init_random_frames = 0

    def __init__(self, n_rounds: int) -> None:
        if int(n_rounds) < 1:
            raise ValueError(f"n_rounds must be >= 1, got {n_rounds}")
        self.n_rounds = int(n_rounds)
        self.rounds_done = 0

    def __iter__(self) -> Iterator[TensorDictBase]:
        while self.rounds_done < self.n_rounds:
            self.rounds_done += 1
            yield TensorDict({}, batch_size=[1])

    def __len__(self) -> int:
        return self.n_rounds

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        return seed

    def update_policy_weights_(self, *args: Any, **kwargs: Any) -> None:
        """Nothing to update: no policy acts offline."""

    def shutdown(self) -> None:
        """Nothing to shut down."""

    def state_dict(self) -> dict[str, Any]:
        return {"rounds_done": self.rounds_done}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.rounds_done = int(state_dict["rounds_done"])


def make_offline_trainer(
    loss: nn.Module | Callable[[TensorDictBase], TensorDictBase],
    replay_buffer,
    optimizer: torch.optim.Optimizer,
    *,
    total_steps: int,
    steps_per_round: int = 1,
    parts: Sequence[str] | None = None,
    updaters: Sequence[Any] = (),
    logger: Logger | None = None,
    log_interval: int = 100,
    clip_norm: float | None = None,
    seed: int | None = None,
    progress_bar: bool = False,
) -> Trainer:
    """A ``torchrl.trainers.Trainer`` that trains ``loss`` on ``replay_buffer`` for ``total_steps``.

    Every step samples ``replay_buffer`` (TorchRL's ``ReplayBufferTrainer``
    hook; with a ``PrioritizedSampler``, priorities are updated from the
    loss's ``td_error`` after the loss), calls ``loss(batch)``, sums its
    ``loss_*`` entries, steps ``optimizer`` once (give it one parameter
    group per network for the paper's learning rates: the HDP losses keep
    each network's gradient to its own objective), then steps each of
    ``updaters`` (``SoftUpdate`` of the critic targets, the ``PowerEMA`` of
    the inference weights: anything with ``.step()``, or a callable).
    ``parts`` (e.g. ``("guider", "critic")`` then ``("actor",)``) is passed to
    ``HDPLoss``: only those parts run and train.
    ``logger`` gets the mean of each loss entry every ``log_interval`` steps.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl.objectives import SoftUpdate
        >>> from torchrl_hdp import Actor, Critic, Guider
        >>> from torchrl_hdp.objectives import HDPLoss
        >>> B = 8
        >>> data = TensorDict({
        ...     "observation": torch.randn(B, 2, 5), "objective_contact": torch.randn(B, 3),
        ...     "action": torch.rand(B, 8, 2) * 2 - 1,
        ...     "next": {"observation": torch.randn(B, 2, 5),
        ...              "objective_contact": torch.randn(B, 3),
        ...              "action": torch.rand(B, 8, 2) * 2 - 1, "reward": torch.zeros(B, 1),
        ...              "reached": torch.zeros(B, 1, dtype=torch.bool)}}, [B])
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(B), batch_size=4)
        >>> _ = rb.extend(data)
        >>> loss = HDPLoss(Guider(5, 3, hidden_dims=(16,), num_diffusion_steps=4),
        ...                Actor(5, 2, 3, T_p=8, down_dims=(8, 16)),
        ...                Critic(5, 2, 3, T_r=4, hidden_dims=(16,)))
        >>> trainer = make_offline_trainer(
        ...     loss, rb, torch.optim.AdamW(loss.parameters(), lr=1e-4), total_steps=3,
        ...     updaters=[SoftUpdate(loss, tau=0.005)])
        >>> trainer.train()
        >>> trainer._optim_count
        3
    """
    if int(total_steps) < 1 or int(steps_per_round) < 1:
        raise ValueError("total_steps and steps_per_round must be >= 1")
    n_rounds, rest = divmod(int(total_steps), int(steps_per_round))
    if rest:
        raise ValueError(
            f"total_steps={total_steps} is not a multiple of steps_per_round={steps_per_round}"
        )
    with warnings.catch_warnings():
        # TorchRL 0.14 warns that its OptimizerHook (what optimizer= builds) will be replaced
        warnings.simplefilter("ignore", FutureWarning)
        trainer = Trainer(
            collector=OfflineCollector(n_rounds),
            total_frames=n_rounds,
            frame_skip=1,
            optim_steps_per_batch=int(steps_per_round),
            loss_module=loss if parts is None else _Parts(loss, tuple(parts)),
            optimizer=optimizer,
            logger=logger,
            clip_grad_norm=clip_norm is not None,
            clip_norm=clip_norm,
            progress_bar=progress_bar,
            seed=seed,
            log_interval=log_interval,
            save_trainer_file=None,
            auto_log_optim_steps=logger is not None,
        )
    buffer_hook = ReplayBufferTrainer(replay_buffer)
    trainer.register_op("process_optim_batch", buffer_hook.sample)
    with warnings.catch_warnings():
        # 'post_loss' is the one stage that sees the batch the loss wrote td_error into
        warnings.simplefilter("ignore", FutureWarning)
        trainer.register_op("post_loss", buffer_hook.update_priority)
    trainer.register_module("replay_buffer", buffer_hook)
    for updater in updaters:
        trainer.register_op("post_optim", updater.step if hasattr(updater, "step") else updater)
    return trainer
