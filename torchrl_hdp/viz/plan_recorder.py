"""Keep the planner's per-plan outputs in a rollout, for visualisation.

TorchRL's ``MultiStepActorWrapper`` (our ``ChunkExecutor``) calls the planner on a masked copy
of the rollout's TensorDict and writes back only the action chunk: ``action_plan``,
``guider_contact`` and ``objective_contact`` never reach the rollout. :class:`PlanRecorder`
wraps the executor, catches the planner's output and writes those entries into the step's
TensorDict (rows that did not re-plan keep the values they carried from the previous step, the
way the chunk itself is carried), plus a ``replanned`` flag marking the steps where a fresh
plan was made. :func:`collect_rollouts` runs such a rollout on a few seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase, SerialEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MultiStepActorWrapper

__all__ = ["PlanRecorder", "collect_rollouts"]

#: the planner outputs worth keeping when the planner does not say (HDPPolicy / EnvPolicy names)
DEFAULT_PLAN_KEYS: tuple[str, ...] = ("action_plan", "guider_contact", "objective_contact")


class PlanRecorder(TensorDictModuleBase):
    """Wrap a receding-horizon executor so the planner's outputs are kept in the rollout.

    Args:
        executor: a ``MultiStepActorWrapper`` (e.g. ``EnvPolicy(...).multistep()``).
        keys: planner outputs to keep; default: those of ``action_plan``, ``guider_contact``,
            ``objective_contact`` that the planner lists in its ``out_keys``.
        flag_key: where the "a fresh plan was made at this step" flag ``(*batch, 1)`` goes.

    Entries are NaN until a row's first plan. Rows re-plan where the executor's counter was
    reset (counter == 1 after the call), so partial re-plans after an env's auto-reset are
    handled row by row.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_hdp import Actor, Guider, HDPPolicy
        >>> from torchrl_hdp.envs.history import observation_history
        >>> from torchrl_hdp.envs.pusht import PushTEnv
        >>> planner = HDPPolicy(Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=2),
        ...                     Actor(20, 2, 3, down_dims=(8, 16)), T_a=8)
        >>> env = TransformedEnv(PushTEnv(seed=0), observation_history(2))
        >>> td = env.rollout(10, PlanRecorder(planner.multistep()))
        >>> td["action_plan"].shape, td["replanned"].squeeze(-1).nonzero().flatten().tolist()
        (torch.Size([10, 16, 2]), [0, 8])
    """

    def __init__(
        self,
        executor: MultiStepActorWrapper,
        keys: Sequence[NestedKey] | None = None,
        *,
        flag_key: NestedKey = "replanned",
    ) -> None:
        super().__init__()
        self.executor = executor
        planner_out = list(getattr(executor.actor, "out_keys", []))
        chunk_keys = set(map(str, executor.chunk_keys))
        if keys is None:
            keys = [k for k in planner_out if k in DEFAULT_PLAN_KEYS and str(k) not in chunk_keys]
        self.keys = list(keys)
        self.flag_key = flag_key
        self.in_keys = list(executor.in_keys)
        self.out_keys = list(executor.out_keys) + [
            k for k in [*self.keys, flag_key] if k not in executor.out_keys
        ]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        captured: list[TensorDictBase] = []

        def hook(_module: Any, _args: Any, output: TensorDictBase) -> None:
            captured.append(output)

        handle = self.executor.actor.register_forward_hook(hook)
        try:
            tensordict = self.executor(tensordict)
        finally:
            handle.remove()
        fresh = (tensordict.get(self.executor.counter_key) == 1).reshape(tensordict.shape)
        tensordict.set(self.flag_key, fresh.reshape(*tensordict.shape, 1))
        if not captured:
            return tensordict
        out = captured[-1]
        n_fresh = int(fresh.sum())
        for key in self.keys:
            value = out.get(key, None)
            if value is None:
                continue
            value = value.reshape(n_fresh, *value.shape[out.batch_dims:]) if n_fresh else value
            if value.shape[0] != n_fresh:
                raise RuntimeError(
                    f"PlanRecorder: the planner returned {value.shape[0]} rows of {key!r} but "
                    f"{n_fresh} rows re-planned (counter == 1)"
                )
            feat = value.shape[1:]
            old = tensordict.get(key, None)
            if old is None or old.shape != (*tensordict.shape, *feat):
                full = torch.full((*tensordict.shape, *feat), float("nan"),
                                  dtype=value.dtype, device=value.device)
            else:
                full = old.clone()
            full[fresh] = value
            tensordict.set(key, full)
        return tensordict


def collect_rollouts(
    policy: MultiStepActorWrapper | PlanRecorder,
    make_env: Callable[[int], EnvBase],
    seeds: Sequence[int],
    *,
    T_o: int = 2,
    max_steps: int = 300,
    observation_keys: Sequence[str] = ("observation",),
    exploration: ExplorationType = ExplorationType.RANDOM,
) -> TensorDictBase:
    """Roll ``policy`` out once per seed (batched in a ``SerialEnv``) and keep the plans.

    The same set-up as :func:`torchrl_hdp.eval.rollout.evaluate` (observation history of
    ``T_o``, ``break_when_any_done=False``), but the rollout itself is returned, shape
    ``[len(seeds), max_steps]``, with the planner's outputs kept by :class:`PlanRecorder` —
    what :func:`~torchrl_hdp.viz.rerun_log.log_pusht_rollout` and
    :func:`~torchrl_hdp.viz.plots.plot_rollout_grid` draw.

    Example:
        >>> from torchrl_hdp import Actor, HDPPolicy
        >>> from torchrl_hdp.envs.pusht import PushTEnv
        >>> from torchrl_hdp.eval.policy import EnvPolicy
        >>> planner = HDPPolicy(None, Actor(20, 2, 0, down_dims=(8, 16)), T_a=8)
        >>> td = collect_rollouts(EnvPolicy(planner, None).multistep(),
        ...                       lambda s: PushTEnv(seed=s), [0, 1], max_steps=12)
        >>> td.shape, td["action_plan"].shape
        (torch.Size([2, 12]), torch.Size([2, 12, 16, 2]))
    """
    from torchrl_hdp.envs.history import observation_history

    if not isinstance(policy, PlanRecorder):
        policy = PlanRecorder(policy)
    seeds = list(seeds)
    fns = [(lambda s=s: make_env(s)) for s in seeds]
    env = TransformedEnv(SerialEnv(len(seeds), fns), observation_history(T_o, observation_keys))
    try:
        with torch.no_grad(), set_exploration_type(exploration):
            return env.rollout(max_steps, policy, break_when_any_done=False)
    finally:
        env.close()
