"""N Push-T simulations behind one TorchRL env with ``batch_size=[N]``.

``SerialEnv``/``ParallelEnv`` pay TorchRL's per-step machinery (spec checks,
``step_mdp``, done handling) once per sub-env, which costs more than a Push-T
physics step. Here it is paid once per batched step: the N pymunk simulations
are stepped in a loop and their outputs written into one pair of arrays.
Every sub-env behaves exactly like ``PushTEnv(seed=seeds[i])`` (same physics
code, same reset sequence: seeds ``s, s + 1, ...``), so a rollout equals a
``SerialEnv`` of those envs step for step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from torchrl_hdp.envs.pusht import PushTEnv, given_reset_state, split_observation
from torchrl_hdp.envs.pusht_sim import (
    KEYPOINTS_LOCAL,
    SUCCESS_THRESHOLD,
    reference_initial_state,
)

__all__ = ["BatchedPushTEnv", "observation_rows"]

_KP = KEYPOINTS_LOCAL.astype(np.float64)


def observation_rows(
    agent: np.ndarray, block: np.ndarray, touched: np.ndarray, contact: np.ndarray,
    cov: np.ndarray, reward: np.ndarray | None = None, truncated: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~torchrl_hdp.envs.pusht.observation_arrays` for N sims at once (numpy, vectorised).

    ``agent`` (N, 2), ``block`` (N, 3) poses, ``touched`` (N,), ``contact`` (N, 2) (zeros
    where not touched), ``cov`` (N,); ``reward``/``truncated`` (N,) after a step, None
    after a reset. Same layout, row for row (a test checks a batched rollout against
    ``SerialEnv`` of ``PushTEnv``); ~2 us a row at N = 50 instead of ~20 us a call.
    """
    n = agent.shape[0]
    th = block[:, 2]
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    f = np.empty((n, 52), dtype=np.float32)
    f[:, 0:18:2] = c * _KP[:, 0] - s * _KP[:, 1] + block[:, 0:1]  # keypoints x
    f[:, 1:18:2] = s * _KP[:, 0] + c * _KP[:, 1] + block[:, 1:2]  # keypoints y
    f[:, 18:20] = agent
    f[:, 20:38] = f[:, 0:18]
    f[:, 38:40] = agent
    f[:, 40:42] = agent
    f[:, 42:44] = block[:, :2]
    f[:, 44] = th % (2.0 * math.pi)
    f[:, 45:48] = f[:, 42:45]
    f[:, 48:50] = contact
    f[:, 50] = cov
    f[:, 51] = 0.0 if reward is None else reward
    b = np.zeros((n, 5), dtype=bool)
    b[:, 0] = touched
    b[:, 1] = cov > SUCCESS_THRESHOLD
    if truncated is not None:
        b[:, 2] = b[:, 1]
        b[:, 3] = truncated
        b[:, 4] = b[:, 2] | b[:, 3]
    return f, b


class BatchedPushTEnv(EnvBase):
    """``len(seeds)`` Push-T envs stepped together: one TorchRL step for all of them.

    Same keys, specs (with a leading batch dimension), action clipping and reset
    semantics as :class:`~torchrl_hdp.envs.pusht.PushTEnv`; sub-env ``i`` starts
    from the reference initial state of ``seeds[i]`` and its later resets use
    ``seeds[i] + 1, seeds[i] + 2, ...``. Partial resets (TorchRL's ``"_reset"``
    mask, e.g. after one sub-env is done) reset only the masked sub-envs;
    ``"reset_state"`` (N, 5) and ``"reset_seed"`` (N,) entries work as in
    ``PushTEnv`` for the sub-envs being reset.

    Args:
        seeds: one seed per sub-env (their number is the batch size).
        max_steps: steps before ``truncated`` (reference: 300).
        shape_friction: shape friction (see ``pusht_sim``).
        reset_state_convention: how a given ``"reset_state"`` is read (see ``PushTEnv``).

    Example:
        >>> env = BatchedPushTEnv([0, 1, 2])
        >>> td = env.rollout(4)
        >>> td["next", "observation"].shape
        torch.Size([3, 4, 20])
    """

    def __init__(
        self,
        seeds: Sequence[int],
        *,
        max_steps: int = 300,
        shape_friction: float = 0.0,
        reset_state_convention: str = "pose",
    ) -> None:
        seeds = [int(s) for s in seeds]
        if not seeds:
            raise ValueError("BatchedPushTEnv needs at least one seed")
        n = len(seeds)
        super().__init__(device="cpu", batch_size=torch.Size([n]))
        # sub-envs own the simulations and the per-episode counters; their specs are
        # ours without the batch dimension
        self.envs = [
            PushTEnv(
                seed=s,
                max_steps=max_steps,
                shape_friction=shape_friction,
                reset_state_convention=reset_state_convention,
            )
            for s in seeds
        ]
        self.max_steps = int(max_steps)
        one = self.envs[0]
        spec = one.observation_spec.clone()
        del spec["reset_state"]  # read from the reset input here, never written
        self.observation_spec = spec.expand(n)
        self.action_spec = one.action_spec.expand(n, *one.action_spec.shape)
        self.reward_spec = one.reward_spec.expand(n, *one.reward_spec.shape)
        self.done_spec = one.done_spec.expand(n)
        self._f = np.zeros((n, 52), dtype=np.float32)
        self._b = np.zeros((n, 5), dtype=bool)

    def _set_seed(self, seed: int | None) -> None:
        """Seed ``s`` makes sub-env ``i``'s next reset the reference state of ``s + i``."""
        if seed is not None:
            for i, env in enumerate(self.envs):
                env._next_seed = int(seed) + i

    def _output(self, with_reward: bool) -> TensorDictBase:
        # copies: the arrays are reused by the next call, the outputs must not change
        out = split_observation(self._f.copy(), self._b.copy(), with_reward)
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        n = self.batch_size[0]
        mask = [True] * n
        states = seeds = None
        if tensordict is not None:
            if "_reset" in tensordict.keys():
                mask = tensordict.get("_reset").reshape(n).tolist()
            if "reset_state" in tensordict.keys():
                states = tensordict.get("reset_state").reshape(n, -1).tolist()
            if "reset_seed" in tensordict.keys():
                seeds = tensordict.get("reset_seed").reshape(n).tolist()
        for i, env in enumerate(self.envs):
            if not mask[i]:
                continue  # rows of envs not being reset keep their last values
            if states is not None:
                convention = env.reset_state_convention
                state = given_reset_state(states[i], convention)
            else:
                seed = seeds[i] if seeds is not None else None
                if seed is None:
                    seed = env._next_seed
                    env._next_seed += 1
                state, convention = reference_initial_state(int(seed)), "reference"
            env.sim.reset_to(state, convention)
            env._ep.step_count = 0
            env._ep.last_action = None
        rows = [i for i in range(n) if mask[i]]
        f, b = self._gather(rows)
        self._f[rows], self._b[rows] = f, b
        return self._output(with_reward=False)

    def _gather(
        self, rows: list[int], cov: list[float] | None = None,
        reward: list[float] | None = None, truncated: list[bool] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The output rows of sub-envs ``rows`` from their simulations' current state.

        ``cov``: the coverages if the caller has them (a step does), else computed here.
        """
        agent, block, touched, contact = [], [], [], []
        if cov is None:
            cov = [self.envs[i].sim.coverage() for i in rows]
        for i in rows:
            env = self.envs[i]
            sim = env.sim
            agent.append(sim.agent_pos)
            block.append(sim.block_pose)
            cp = sim.contact_point if sim.touched else None
            env._ep.last_contact = cp
            touched.append(sim.touched)
            contact.append(cp if cp is not None else (0.0, 0.0))
        arr = np.asarray
        return observation_rows(
            arr(agent), arr(block), arr(touched), arr(contact), arr(cov),
            None if reward is None else arr(reward), None if truncated is None else arr(truncated))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        n = self.batch_size[0]
        if tuple(action.shape) != (n, 2):
            raise ValueError(
                f"BatchedPushTEnv action must have shape ({n}, 2), got {tuple(action.shape)}"
            )
        acts = action.tolist()
        for i, (x, y) in enumerate(acts):  # validate all before moving any
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"BatchedPushTEnv action of sub-env {i} must be finite, "
                                 f"got {[x, y]}")
        # each sub-env steps with the single env's own logic (clip, reward, truncation)
        steps = [env._advance(x, y, self.max_steps) for env, (x, y) in zip(self.envs, acts)]
        covs, rewards, truncated = (list(column) for column in zip(*steps))
        self._f[:], self._b[:] = self._gather(list(range(n)), covs, rewards, truncated)
        return self._output(with_reward=True)
