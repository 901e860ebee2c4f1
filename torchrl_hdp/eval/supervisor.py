"""A simulated human supervisor for Push-T: it prompts the policy when the rollout goes wrong.

The paper's Move-T prompt experiment (Tab. "Prompt Guidance Experiment Results"): "when the
robot is about to push the block out of the table or exhibits trajectory oscillation due to
consecutive wrong objective contacts predicted by the Guider, the supervisor will specify an
objective contact through the visual interface [...]; the number of prompts given by the
supervisor does not exceed 3". :class:`PushTSupervisor` is that person, as a rule: the shared
:class:`~torchrl_hdp.eval.supervisor_base.Supervisor` with Push-T's state and wall trigger:

* **wall**: the T is within ``wall_margin`` px of a wall and the last ``wall_window`` steps
  brought it ``wall_approach`` px closer;
* **oscillation**: the Guider's contacts at the last ``osc_plans`` plans jump back and forth
  (each jump > ``osc_jump`` px, the contact of plan k close to that of plan k − 2) while the
  block makes no progress (the keypoint distance to the goal,
  :func:`~torchrl_hdp.experts.pusht.plan_cost`, improved by less than ``min_progress`` px since
  the oldest of those plans; :func:`~torchrl_hdp.eval.supervisor_base.oscillating`);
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

import numpy as np
from tensordict import TensorDictBase

from ..envs.pusht_sim import AGENT_RADIUS, WALL_HI, WALL_LO, WALL_RADIUS, PushTSim, t_polygon
from ..experts.pusht import PushTExpert, plan_cost
from .prompts import PromptedPolicy
from .supervisor_base import ApproachRule, EpisodeState, Supervisor

__all__ = ["PushTState", "PushTSupervisor", "wall_distance"]

_INNER_LO, _INNER_HI = WALL_LO + WALL_RADIUS, WALL_HI - WALL_RADIUS

#: what the Push-T supervisor reads each step: ``((agent x, y), (block x, y, theta))``
PushTState = tuple[tuple[float, float], tuple[float, float, float]]


def wall_distance(pose: tuple[float, float, float]) -> float:
    """Distance (px) from the T at ``pose`` to the nearest wall's inner face.

    >>> round(wall_distance((256.0, 256.0, 0.0)), 1)
    128.0
    """
    x0, y0, x1, y1 = t_polygon(pose).bounds
    return float(min(x0 - _INNER_LO, y0 - _INNER_LO, _INNER_HI - x1, _INNER_HI - y1))


class PushTSupervisor(Supervisor):
    """Watches a Push-T :class:`~torchrl_hdp.eval.prompts.PromptedPolicy` and prompts it when
    the T heads into a wall, the Guider's contacts oscillate or the block stalls (module
    docstring).

    Args:
        policy: the prompted policy; its queue (one row per env) receives the prompts.
        max_prompts: prompts per episode (the paper: at most 3).
        wall_margin, wall_window, wall_approach: the wall rule (px, steps, px).
        osc_plans, osc_jump, min_progress: the oscillation rule (plans, px, px).
        stall_steps: the stall rule (``0`` turns it off).
        patience: steps a prompt may stay unreached before it is withdrawn.
        agree: the Guider's contact, or a touch of the T, this close (px) to the prompt
            withdraws it.
        cooldown: steps after a prompt before the next judgement.
        seed, n_candidates: the demonstrator's planner (its own random stream).
        rollout_steps: the rollouts' length (``evaluate``'s ``max_steps``; see the base class).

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
        ...                                      PromptQueue(num_envs=None)), stall_steps=8,
        ...                       rollout_steps=20)
        >>> res = evaluate(sup, lambda s: PushTEnv(seed=s), [0, 1], max_steps=20, num_envs=2)
        >>> len(sup.prompts_per_episode(first_only=True)), all(
        ...     n <= 3 for n in sup.prompts_per_episode())  # one scored episode per seed
        (2, True)
    """

    def __init__(self, policy: PromptedPolicy, *, max_prompts: int = 3, wall_margin: float = 20.0,
                 wall_window: int = 4, wall_approach: float = 3.0, osc_plans: int = 4,
                 osc_jump: float = 40.0, min_progress: float = 3.0, stall_steps: int = 100,
                 patience: int = 40, agree: float = 20.0, cooldown: int = 24, seed: int = 0,
                 n_candidates: int = 64, rollout_steps: int | None = None) -> None:
        super().__init__(policy, state_keys=("agent_pos", "block_pose"), max_prompts=max_prompts,
                         osc_plans=osc_plans, osc_jump=osc_jump, min_progress=min_progress,
                         stall_steps=stall_steps, patience=patience, agree=agree,
                         cooldown=cooldown, rollout_steps=rollout_steps)
        self.wall = ApproachRule("wall", float(wall_margin), wall_window, float(wall_approach))
        self.expert = PushTExpert(seed=seed, n_candidates=n_candidates)
        self.rng = np.random.default_rng(seed)
        self.sim = PushTSim()

    # ------------------------------------------------------------------ the task's part
    def read(self, tensordict: TensorDictBase, n: int) -> list[PushTState]:
        """Each env's ``(agent_pos, block_pose)`` as tuples of floats."""
        agent = tensordict.get("agent_pos").reshape(n, 2).tolist()
        pose = tensordict.get("block_pose").reshape(n, 3).tolist()
        return [(tuple(a), tuple(p)) for a, p in zip(agent, pose)]

    def cost(self, state: PushTState) -> float:
        return plan_cost(state[1])

    def task_trouble(self, s: EpisodeState) -> str | None:
        """``"wall"`` when the T is near a wall and the last steps moved it toward it."""
        return "wall" if self.wall.fires(s.states, lambda state: wall_distance(state[1])) else None

    def choose(self, s: EpisodeState, state: PushTState) -> list[float] | None:
        """The demonstrator's next push from this state: where its finger meets the T
        (``[x, y]``, kept ``AGENT_RADIUS + 8`` px inside the walls), or ``None``."""
        agent, pose = state
        self.sim.reset_to([*agent, *pose])
        for _ in range(4):
            push = self.expert.plan(self.sim, self.rng)
            if push is None:
                return None
            if not push.cont:  # a fresh push: it starts next to the surface, a real designation
                lo, hi = AGENT_RADIUS + 8.0, 512.0 - AGENT_RADIUS - 8.0
                return [float(np.clip(push.p0[0], lo, hi)), float(np.clip(push.p0[1], lo, hi))]
        return None
