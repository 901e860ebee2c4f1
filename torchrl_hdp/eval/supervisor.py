"""A simulated human supervisor for Push-T: it prompts the policy when the rollout goes wrong.

The paper's Move-T prompt experiment (Tab. "Prompt Guidance Experiment Results"): "when the
robot is about to push the block out of the table or exhibits trajectory oscillation due to
consecutive wrong objective contacts predicted by the Guider, the supervisor will specify an
objective contact through the visual interface [...]; the number of prompts given by the
supervisor does not exceed 3". :class:`PushTSupervisor` is that person, as a rule:

* **wall**: the T is within ``wall_margin`` px of a wall and the last ``wall_window`` steps
  brought it ``wall_approach`` px closer;
* **oscillation**: the Guider's contacts at the last ``osc_plans`` plans jump back and forth
  (each jump > ``osc_jump`` px, the contact of plan k close to that of plan k − 2) while the
  block makes no progress (the keypoint distance to the goal,
  :func:`~torchrl_hdp.experts.pusht.plan_cost`, improved by less than ``min_progress`` px);
* **stall**: no such progress over the last ``stall_steps`` steps.

The prompt is chosen by the scripted demonstrator's planner (:meth:`PushTExpert.plan
<torchrl_hdp.experts.pusht.PushTExpert.plan>`, the simulator as the model) from the current
state: the agent position where its chosen push starts (the pre-push point, 3 px off the T's
surface, next to where the training contacts lie). As in the paper, the prompt replaces the
Guider's contact "until the Guider predicts a suitable objective contact": it is withdrawn when
it is reached (the queue pops it), when the Guider's own contact comes within ``agree`` px of
it, when the agent touches the T within ``agree`` px of it (the push has begun), or after
``patience`` steps. At most ``max_prompts`` per episode (withdrawn ones count); after each the
supervisor waits ``cooldown`` steps before judging again.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ..envs.pusht_sim import AGENT_RADIUS, WALL_HI, WALL_LO, WALL_RADIUS, PushTSim, t_polygon
from ..experts.pusht import PushTExpert, plan_cost
from .prompts import PromptedPolicy

__all__ = ["PushTSupervisor"]

_INNER_LO, _INNER_HI = WALL_LO + WALL_RADIUS, WALL_HI - WALL_RADIUS


def wall_distance(pose: tuple[float, float, float]) -> float:
    """Distance (px) from the T at ``pose`` to the nearest wall's inner face.

    >>> round(wall_distance((256.0, 256.0, 0.0)), 1)
    128.0
    """
    x0, y0, x1, y1 = t_polygon(pose).bounds
    return float(min(x0 - _INNER_LO, y0 - _INNER_LO, _INNER_HI - x1, _INNER_HI - y1))


@dataclass
class _EnvState:
    poses: deque = field(default_factory=lambda: deque(maxlen=512))
    costs: deque = field(default_factory=lambda: deque(maxlen=512))
    contacts: deque = field(default_factory=lambda: deque(maxlen=8))
    used: int = 0
    issued_at: int | None = None
    prompt: tuple[float, float] | None = None
    quiet_until: int = 0
    step: int = 0
    first: bool = True  # the first episode of its env in this rollout (the one scored)


class PushTSupervisor(TensorDictModuleBase):
    """Watches a :class:`~torchrl_hdp.eval.prompts.PromptedPolicy` and prompts it when in trouble.

    Args:
        policy: the prompted policy; its queue (one row per env) receives the prompts.
        max_prompts: prompts per episode (the paper: at most 3).
        wall_margin, wall_window, wall_approach: the wall rule (see the module docstring).
        osc_plans, osc_jump, min_progress: the oscillation rule.
        stall_steps: the stall rule (``0`` turns it off).
        patience: steps a prompt may stay unreached before it is withdrawn.
        agree: the Guider's contact, or a touch of the T, this close (px) to the prompt
            withdraws it.
        cooldown: steps after a prompt before the next judgement.
        seed, n_candidates: the demonstrator's planner (its own random stream).

    ``events`` lists what happened: ``(env, step, reason, prompt [x, y] or None)``. Episodes
    restart (per env) when the rollout's ``is_init`` is set: counts and queue are reset.

    Example:
        >>> from torchrl_hdp import Actor, Guider, HDPPolicy
        >>> from torchrl_hdp.envs.pusht import PushTEnv
        >>> from torchrl_hdp.eval import EnvPolicy, evaluate
        >>> from torchrl_hdp.eval.prompts import PromptQueue
        >>> planner = HDPPolicy(Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=2),
        ...                     Actor(20, 2, 3, down_dims=(8, 16)), T_a=8)
        >>> sup = PushTSupervisor(PromptedPolicy(EnvPolicy(planner, None),
        ...                                      PromptQueue(num_envs=None)), stall_steps=8)
        >>> res = evaluate(sup, lambda s: PushTEnv(seed=s), [0, 1], max_steps=20, num_envs=2)
        >>> all(n <= 3 for n in sup.prompts_per_episode())
        True
    """

    def __init__(
        self,
        policy: PromptedPolicy,
        *,
        max_prompts: int = 3,
        wall_margin: float = 20.0,
        wall_window: int = 4,
        wall_approach: float = 3.0,
        osc_plans: int = 4,
        osc_jump: float = 40.0,
        min_progress: float = 3.0,
        stall_steps: int = 100,
        patience: int = 40,
        agree: float = 20.0,
        cooldown: int = 24,
        seed: int = 0,
        n_candidates: int = 64,
    ) -> None:
        super().__init__()
        self.policy = policy
        self.queue = policy.queue
        self.max_prompts = int(max_prompts)
        self.wall_margin, self.wall_window = float(wall_margin), int(wall_window)
        self.wall_approach = float(wall_approach)
        self.osc_plans, self.osc_jump = int(osc_plans), float(osc_jump)
        self.min_progress, self.stall_steps = float(min_progress), int(stall_steps)
        self.patience, self.cooldown = int(patience), int(cooldown)
        self.agree = float(agree)
        self.expert = PushTExpert(seed=seed, n_candidates=n_candidates)
        self.rng = np.random.default_rng(seed)
        self.sim = PushTSim()
        self.in_keys = list(dict.fromkeys(list(policy.in_keys) + ["agent_pos", "block_pose"]))
        self.out_keys = list(policy.out_keys)
        self._envs: list[_EnvState] = []
        self.events: list[tuple[int, int, str, list[float] | None]] = []
        self._episodes: list[tuple[bool, int]] = []

    def prompts_per_episode(self, first_only: bool = False) -> list[int]:
        """Prompts issued in each finished or running episode, in the order they started.

        ``first_only``: only each env's first episode of a rollout (what
        :func:`~torchrl_hdp.eval.rollout.evaluate` scores; in seed order), not the episodes
        the envs auto-reset into after ``done``.
        """
        eps = self._episodes + [(s.first, s.used) for s in self._envs if s.step]
        return [used for first, used in eps if first or not first_only]

    # ------------------------------------------------------------------ the rules
    def _trouble(self, s: _EnvState) -> str | None:
        poses, costs = s.poses, s.costs
        w = self.wall_window
        if len(poses) > w:
            now, before = wall_distance(poses[-1]), wall_distance(poses[-1 - w])
            if now < self.wall_margin and before - now > self.wall_approach:
                return "wall"
        c = list(s.contacts)
        k = self.osc_plans
        if len(c) >= k:
            last = np.asarray(c[-k:])
            jumps = np.hypot(*(last[1:] - last[:-1]).T)
            back = np.hypot(*(last[2:] - last[:-2]).T)
            span = min(len(costs), 8 * k)
            stuck = span > 1 and costs[-span] - costs[-1] < self.min_progress
            if (jumps > self.osc_jump).sum() >= k - 2 and (back < self.osc_jump).any() and stuck:
                return "oscillation"
        n = self.stall_steps
        if n and len(costs) > n and costs[-1 - n] - costs[-1] < self.min_progress:
            return "stall"
        return None

    def _choose(self, agent: tuple[float, float], pose: tuple[float, float, float]):
        """The demonstrator's next push from this state: where its finger meets the T."""
        self.sim.reset_to([*agent, *pose])
        for _ in range(4):
            push = self.expert.plan(self.sim, self.rng)
            if push is None:
                return None
            if not push.cont:  # a fresh push: it starts next to the surface, a real designation
                lo, hi = AGENT_RADIUS + 8.0, 512.0 - AGENT_RADIUS - 8.0
                return [float(np.clip(push.p0[0], lo, hi)), float(np.clip(push.p0[1], lo, hi))]
        return None

    def _withdraw(self, s: _EnvState, agent: list[float], guess: torch.Tensor | None, i: int,
                  n: int, touching: bool) -> str | None:
        """Why the supervisor's prompt ends now (``reached``, ``agreed``, ``touched``,
        ``timeout``), or ``None`` while it stays."""
        if self.queue.pending()[i] == 0:
            return "reached"
        px, py = s.prompt
        if guess is not None:
            g = guess.reshape(n, -1)[i, :2].tolist()
            if math.hypot(g[0] - px, g[1] - py) <= self.agree:
                return "agreed"
        if touching and math.hypot(agent[0] - px, agent[1] - py) <= self.agree:
            return "touched"
        if s.step - s.issued_at > self.patience:
            return "timeout"
        return None

    # ------------------------------------------------------------------ one env step
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        n = tensordict.batch_size.numel()
        init = tensordict.get("is_init", torch.zeros(n, 1, dtype=torch.bool)).reshape(n)
        new_rollout = bool(init.all())
        if len(self._envs) != n:
            self._episodes += [(s.first, s.used) for s in self._envs if s.step]
            self._envs = [_EnvState() for _ in range(n)]
        if self.queue.num_envs == 0:
            self.queue.resize(n)
        agent = tensordict.get("agent_pos").reshape(n, 2).tolist()
        pose = tensordict.get("block_pose").reshape(n, 3).tolist()
        replanned = tensordict.get("replanned", None)
        guess = tensordict.get("guider_contact", None)
        touching = tensordict.get("in_contact", torch.zeros(n, 1, dtype=torch.bool)).reshape(n)
        for i in range(n):
            s = self._envs[i]
            if bool(init[i]):
                if s.step:
                    self._episodes.append((s.first, s.used))
                self._envs[i] = s = _EnvState(first=new_rollout)
                self.queue.clear(i)
            s.poses.append(tuple(pose[i]))
            s.costs.append(plan_cost(tuple(pose[i])))
            if replanned is not None and guess is not None and bool(replanned.reshape(n)[i]):
                g = guess.reshape(n, -1)[i, :2]
                if torch.isfinite(g).all():
                    s.contacts.append(g.tolist())
            s.step += 1
            if s.issued_at is not None:
                why = self._withdraw(s, agent[i], guess, i, n, bool(touching[i]))
                if why is not None:
                    if why != "reached":
                        self.queue.clear(i)
                    self.events.append((i, s.step, why, None))
                    s.issued_at = s.prompt = None
                continue
            if s.used >= self.max_prompts or s.step < s.quiet_until:
                continue
            reason = self._trouble(s)
            if reason is None:
                continue
            prompt = self._choose(tuple(agent[i]), tuple(pose[i]))
            if prompt is None:
                continue
            self.queue.push(prompt, env=i)
            s.used += 1
            s.issued_at, s.prompt = s.step, (prompt[0], prompt[1])
            s.quiet_until = s.step + self.cooldown
            s.contacts.clear()
            self.events.append((i, s.step, reason, prompt))
        return self.policy(tensordict)

    def summary(self) -> dict[str, Any]:
        """Prompts per reason (``wall``, ``oscillation``, ``stall``), their ends (``reached``,
        ``agreed``, ``touched``, ``timeout``) and prompts per episode.

        Example: see the class; ``sup.summary()["max_per_episode"] <= sup.max_prompts``.
        """
        reasons: dict[str, int] = {}
        for _, _, reason, _ in self.events:
            reasons[reason] = reasons.get(reason, 0) + 1
        per = self.prompts_per_episode()
        return {"reasons": reasons, "max_per_episode": max(per, default=0),
                "mean_per_episode": float(np.mean(per)) if per else math.nan}
