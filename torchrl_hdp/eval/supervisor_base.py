"""What a simulated supervisor does on any task: watch the rollout, prompt, withdraw, count.

The paper's Move-T prompt experiment (Tab. "Prompt Guidance Experiment Results"): "when the
robot is about to push the block out of the table or exhibits trajectory oscillation due to
consecutive wrong objective contacts predicted by the Guider, the supervisor will specify an
objective contact [...] to replace the one predicted by the Guider until the Guider predicts a
suitable objective contact; the number of prompts given by the supervisor does not exceed 3".

:class:`Supervisor` is the task-independent part of such a person, written as a rule; a task
subclass says what it sees and what it would point at:

* :meth:`Supervisor.read` — the task state of every env at this step (e.g. the object's pose);
* :meth:`Supervisor.cost` — how far that state is from the goal (the progress measure);
* :meth:`Supervisor.task_trouble` — the task's own trigger(s) (Move-T: the T about to leave the
  table; Push-T: the T heading into a wall; both an :class:`ApproachRule`), judged before the
  shared ones;
* :meth:`Supervisor.choose` — the prompt for this state (a full contact row, env units), or
  ``None`` when there is nothing to point at.

The shared triggers: **oscillation** (:func:`oscillating`: the Guider's contacts at the last
``osc_plans`` plans jump back and forth while the object makes no progress) and, optionally,
**stall** (no progress over ``stall_steps`` steps). A prompt is withdrawn when it is
``reached`` (the queue popped it), when the Guider ``agreed`` (its contact came within
``agree`` of the prompt on every finger the prompt flags), when a flagged finger ``touched``
the object within ``agree`` of its prompt position (the operation has begun), or on
``timeout`` after ``patience`` steps. At most ``max_prompts`` per episode (withdrawn ones
count); after each the supervisor waits ``cooldown`` steps before judging again.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .prompts import PromptedPolicy

__all__ = ["ApproachRule", "EpisodeState", "Supervisor", "contact_centre", "oscillating"]


def contact_centre(contact: Sequence[float], n_fingers: int, dim: int) -> np.ndarray | None:
    """The mean position of the fingers a contact row ``[p_1 .. p_F, flag_1 .. flag_F]`` flags,
    or ``None`` when it flags none (or is not finite).

    Example:
        >>> contact_centre([0.0, 0.0, 2.0, 4.0, 1, 1], n_fingers=2, dim=2).tolist()
        [1.0, 2.0]
        >>> contact_centre([5.0, 6.0, 0.0, 0.0, 1, 0], 2, 2).tolist()  # the first finger only
        [5.0, 6.0]
        >>> contact_centre([1.0, 2.0, 0.0], n_fingers=1, dim=2) is None  # no finger flagged
        True
    """
    c = np.asarray(contact, dtype=np.float64).reshape(-1)
    if not np.isfinite(c).all():
        return None
    pos = c[: n_fingers * dim].reshape(n_fingers, dim)
    flags = c[n_fingers * dim:] > 0.5
    return pos[flags].mean(0) if flags.any() else None


def oscillating(points: Sequence[Sequence[float]], cost_drop: float, *, jump: float,
                min_progress: float) -> bool:
    """Whether consecutive plans' contacts ``points`` (oldest first) oscillate: all but at most
    one of the jumps between consecutive contacts exceed ``jump``, some contact comes back
    within ``jump`` of the one two plans before it, and the object's distance to its goal fell
    by less than ``min_progress`` (``cost_drop``) meanwhile.

    Example:
        >>> back_and_forth = [[0.0, 0.0], [0.1, 0.0], [0.0, 0.01], [0.1, 0.01]]
        >>> oscillating(back_and_forth, 0.0, jump=0.05, min_progress=0.005)
        True
        >>> oscillating(back_and_forth, 0.02, jump=0.05, min_progress=0.005)  # it progressed
        False
        >>> oscillating([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.3, 0.0]], 0.0, jump=0.05,
        ...             min_progress=0.005)  # moving on, never back
        False
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 3:
        return False
    jumps = np.linalg.norm(p[1:] - p[:-1], axis=-1)
    back = np.linalg.norm(p[2:] - p[:-2], axis=-1)
    return bool((jumps > jump).sum() >= len(p) - 2 and (back < jump).any()
                and cost_drop < min_progress)


@dataclass(frozen=True)
class ApproachRule:
    """A task trigger of the form "the object is within ``margin`` of a boundary (a wall, a table
    edge) and the last ``window`` steps brought it more than ``approach`` closer"; ``name`` is
    the trigger's (and its arguments' prefix, in errors).

    Example:
        >>> rule = ApproachRule("edge", margin=3.0, window=2, approach=1.0)
        >>> rule.fires([9.0, 5.0, 2.5], distance=float)  # 2.5 < 3, and 6.5 closer than 2 ago
        True
        >>> rule.fires([3.0, 2.8, 2.5], distance=float)  # near, but only 0.5 closer
        False
        >>> ApproachRule("wall", 20.0, 0, 3.0)
        Traceback (most recent call last):
        ...
        ValueError: wall_window must be >= 1 step, got 0
    """

    name: str
    margin: float
    window: int
    approach: float

    def __post_init__(self) -> None:
        if int(self.window) != self.window or self.window < 1:
            raise ValueError(f"{self.name}_window must be >= 1 step, got {self.window}")

    def fires(self, states: Sequence[Any], distance: Callable[[Any], float]) -> bool:
        """Whether the rule fires on ``states`` (oldest first), ``distance`` mapping a state to
        its distance from the boundary."""
        w = int(self.window)
        if len(states) <= w:
            return False
        now, before = distance(states[-1]), distance(states[-1 - w])
        return bool(now < self.margin and before - now > self.approach)


@dataclass
class EpisodeState:
    """One env's episode as the supervisor saw it (read by the task's rules).

    ``states`` / ``costs``: :meth:`Supervisor.read`'s state and its cost at every step (newest
    last); ``contacts``: ``(step, centre)`` of the Guider's contact at each fresh plan; ``used``:
    prompts given; ``reasons``: prompts per trigger; ``ends``: how its prompts ended
    (``reached``, ``agreed``, ``touched``, ``timeout``); ``prompt``: the active prompt row.
    """

    states: deque = field(default_factory=lambda: deque(maxlen=512))
    costs: deque = field(default_factory=lambda: deque(maxlen=512))
    contacts: deque = field(default_factory=lambda: deque(maxlen=8))
    guess: np.ndarray | None = None  # the Guider's latest contact row
    used: int = 0
    reasons: dict = field(default_factory=dict)
    ends: dict = field(default_factory=dict)
    issued_at: int | None = None
    prompt: np.ndarray | None = None
    quiet_until: int = 0
    step: int = 0
    first: bool = True  # the first episode of its env in this rollout (the one scored)
    key: tuple[int, int] = (0, 0)  # (rollout, env): sorts first episodes into seed order


class Supervisor(TensorDictModuleBase):
    """Watches a :class:`~torchrl_hdp.eval.prompts.PromptedPolicy` and prompts it when in trouble.

    The task-independent base (see the module docstring): subclasses implement :meth:`read`,
    :meth:`cost`, :meth:`choose` and, optionally, :meth:`task_trouble`.

    Args:
        policy: the prompted policy; its queue (one row per env) receives the prompts.
        state_keys: the TensorDict entries :meth:`read` needs (added to ``in_keys``).
        max_prompts: prompts per episode (the paper: at most 3).
        osc_plans, osc_jump, min_progress: the oscillation rule (:func:`oscillating` over the
            last ``osc_plans`` plans, progress measured by :meth:`cost`).
        stall_steps: the stall rule (``0``: off).
        patience: steps a prompt may stay unreached before it is withdrawn.
        agree: the Guider's contact, or a flagged finger's touch, this close to the prompt
            withdraws it.
        cooldown: steps after a prompt before the next judgement.
        fingers_key, contact_key: the fingers' positions ``(F, D)`` and their contact flags.
        rollout_steps: the length of each rollout it is called in (``evaluate``'s
            ``max_steps``): a new rollout every that many calls. ``None``: a step where every env
            is at ``is_init`` starts one (also an auto-reset of all envs at the same step).

    ``events`` lists what happened: ``(env, step, reason, prompt or None)``, the prompt as
    :meth:`choose` gave it. Episodes restart
    (per env) when the rollout's ``is_init`` is set: counts and queue are reset. A new rollout
    (see ``rollout_steps``) starts a new set of scored first episodes (:meth:`episodes`).

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl_hdp import Actor, Guider, HDPPolicy
        >>> from torchrl_hdp.eval import EnvPolicy, PromptQueue
        >>> class Corner(Supervisor):  # a toy task: the prompt is always the corner (10, 10)
        ...     def read(self, td, n): return [None] * n
        ...     def cost(self, state): return 0.0
        ...     def choose(self, s, state): return [10.0, 10.0, 1.0]
        >>> planner = HDPPolicy(Guider(4, 3, hidden_dims=(16,), num_diffusion_steps=2),
        ...                     Actor(4, 2, 3, down_dims=(8, 16)), T_a=2)
        >>> sup = Corner(PromptedPolicy(EnvPolicy(planner, None), PromptQueue(workspace=None)),
        ...              stall_steps=2, cooldown=0, agree=1.0)
        >>> for t in range(4):  # no progress at all: the stall rule fires at the third step
        ...     td = sup.observe(TensorDict(fingers=torch.zeros(1, 1, 2), batch_size=[1],
        ...                                 in_contact=torch.zeros(1, 1, dtype=torch.bool)))
        >>> sup.events, sup.queue.active().tolist()
        ([(0, 3, 'stall', [10.0, 10.0, 1.0])], [[10.0, 10.0, 1.0]])

        In a rollout, call the supervisor as the policy (``env.rollout(n, sup)`` or
        :func:`~torchrl_hdp.eval.rollout.evaluate`): it judges, then the prompted policy plans.
    """

    def __init__(
        self,
        policy: PromptedPolicy,
        *,
        state_keys: Sequence[str] = (),
        max_prompts: int = 3,
        osc_plans: int = 4,
        osc_jump: float = 40.0,
        min_progress: float = 3.0,
        stall_steps: int = 0,
        patience: int = 40,
        agree: float = 20.0,
        cooldown: int = 24,
        fingers_key: str = "fingers",
        contact_key: str = "in_contact",
        rollout_steps: int | None = None,
    ) -> None:
        super().__init__()
        for name, v in (("max_prompts", max_prompts), ("osc_plans", osc_plans),
                        ("stall_steps", stall_steps), ("patience", patience),
                        ("cooldown", cooldown)):
            if int(v) != v or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
        if int(osc_plans) < 3:
            raise ValueError(f"osc_plans must be >= 3 (a jump there and one back), got {osc_plans}")
        self.policy = policy
        self.queue = policy.queue
        self.max_prompts = int(max_prompts)
        self.osc_plans, self.osc_jump = int(osc_plans), float(osc_jump)
        self.min_progress, self.stall_steps = float(min_progress), int(stall_steps)
        self.patience, self.cooldown, self.agree = int(patience), int(cooldown), float(agree)
        self.fingers_key, self.contact_key = fingers_key, contact_key
        self.in_keys = list(dict.fromkeys([*policy.in_keys, *state_keys, fingers_key,
                                           contact_key]))
        self.out_keys = list(policy.out_keys)
        self._envs: list[EpisodeState] = []
        self._episodes: list[EpisodeState] = []
        self._rollouts = 0
        if rollout_steps is not None and int(rollout_steps) < 1:
            raise ValueError(f"rollout_steps must be >= 1 (or None), got {rollout_steps!r}")
        self.rollout_steps = None if rollout_steps is None else int(rollout_steps)
        self._calls = 0
        self.events: list[tuple[int, int, str, list[float] | None]] = []

    # ------------------------------------------------------------------ the task's part
    def read(self, tensordict: TensorDictBase, n: int) -> list[Any]:
        """The task state of each of the ``n`` envs at this step (what the rules look at)."""
        raise NotImplementedError

    def cost(self, state: Any) -> float:
        """How far ``state`` is from the task's goal (lower is better; the progress measure)."""
        raise NotImplementedError

    def choose(self, s: EpisodeState, state: Any) -> list[float] | None:
        """The prompt for ``state`` (a full contact row in env units), or ``None``."""
        raise NotImplementedError

    def task_trouble(self, s: EpisodeState) -> str | None:
        """The task's own trigger: its name when it fires on ``s``, else ``None``."""
        return None

    # ------------------------------------------------------------------ the shared rules
    def trouble(self, s: EpisodeState) -> str | None:
        """Which rule fires on ``s`` now (the task's first, then oscillation, then stall)."""
        reason = self.task_trouble(s)
        if reason is not None:
            return reason
        k = self.osc_plans
        if len(s.contacts) >= k:
            last = list(s.contacts)[-k:]
            since = s.step - last[0][0]  # steps since the oldest of these plans
            drop = s.costs[-1 - min(since, len(s.costs) - 1)] - s.costs[-1]
            if oscillating([c for _, c in last], drop, jump=self.osc_jump,
                           min_progress=self.min_progress):
                return "oscillation"
        n = self.stall_steps
        if n and len(s.costs) > n and s.costs[-1 - n] - s.costs[-1] < self.min_progress:
            return "stall"
        return None

    def _finger_gap(self, prompt: np.ndarray, fingers: np.ndarray) -> float:
        """Largest distance between a finger the prompt flags and its prompt position."""
        F, D = self.queue.n_fingers, self.queue.dim
        pos, flags = prompt[: F * D].reshape(F, D), prompt[F * D:] > 0.5
        return float(np.linalg.norm(np.asarray(fingers).reshape(F, D) - pos, axis=-1)[flags].max())

    def withdraw(self, s: EpisodeState, i: int, fingers: np.ndarray,
                 touching: np.ndarray) -> str | None:
        """Why env ``i``'s prompt ends now (``reached``, ``agreed``, ``touched``, ``timeout``),
        or ``None`` while it stays."""
        if self.queue.pending()[i] == 0:
            return "reached"
        F, D = self.queue.n_fingers, self.queue.dim
        if s.guess is not None and np.isfinite(s.guess).all():
            if self._finger_gap(s.prompt, s.guess[: F * D]) <= self.agree:
                return "agreed"
        flags = s.prompt[F * D:] > 0.5
        if (touching & flags).any():
            gaps = np.linalg.norm(fingers.reshape(F, D) - s.prompt[: F * D].reshape(F, D), axis=-1)
            if (gaps[touching & flags] <= self.agree).any():
                return "touched"
        if s.step - s.issued_at > self.patience:
            return "timeout"
        return None

    # ------------------------------------------------------------------ one env step
    def observe(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Judge this step (update each env's episode, withdraw or give prompts); the policy is
        not called (:meth:`forward` does both)."""
        n = tensordict.batch_size.numel()
        init = tensordict.get("is_init", torch.zeros(n, 1, dtype=torch.bool)).reshape(n)
        # every env at is_init is also what an auto-reset of all envs at once looks like:
        # with rollout_steps given, rollouts are counted in calls instead
        k = self.rollout_steps
        new_rollout = (self._calls % k == 0) if k else bool(init.all())
        self._calls += 1
        fresh = len(self._envs) != n or new_rollout
        if fresh:
            self._episodes += [s for s in self._envs if s.step]
            self._rollouts += 1
            self._envs = [EpisodeState(key=(self._rollouts, i)) for i in range(n)]
        if self.queue.num_envs != n:
            self.queue.resize(n)
        if fresh:  # nothing the last rollout queued carries over
            self.queue.clear()
        F, D = self.queue.n_fingers, self.queue.dim
        fingers = tensordict.get(self.fingers_key).reshape(n, F, D).detach().cpu().double().numpy()
        touching = tensordict.get(self.contact_key, torch.zeros(n, F, dtype=torch.bool))
        touching = touching.reshape(n, F).cpu().numpy().astype(bool)
        states = self.read(tensordict, n)
        for i in range(n):
            s = self._envs[i]
            if bool(init[i]):
                if s.step:  # an auto-reset: a new, unscored episode
                    self._episodes.append(s)
                    self._envs[i] = s = EpisodeState(first=False, key=s.key)
                self.queue.clear(i)
            s.states.append(states[i])
            s.costs.append(float(self.cost(states[i])))
            s.step += 1
            if s.issued_at is not None:
                why = self.withdraw(s, i, fingers[i], touching[i])
                if why is not None:
                    if why != "reached":
                        self.queue.clear(i)
                    self.events.append((i, s.step, why, None))
                    s.ends[why] = s.ends.get(why, 0) + 1
                    s.issued_at = s.prompt = None
                continue
            if s.used >= self.max_prompts or s.step < s.quiet_until:
                continue
            reason = self.trouble(s)
            if reason is None:
                continue
            prompt = self.choose(s, states[i])
            if prompt is None:
                continue
            try:
                row = self.queue.validate(prompt)[0]
            except ValueError:  # outside the queue's workspace: nothing a person would point at
                continue
            self.queue.push(row, env=i)
            s.used += 1
            s.reasons[reason] = s.reasons.get(reason, 0) + 1
            s.issued_at, s.prompt = s.step, row.double().numpy()
            s.quiet_until = s.step + self.cooldown
            s.contacts.clear()
            # the prompt as the task chose it (Push-T: [x, y]; the queue's row adds the flag)
            self.events.append((i, s.step, reason,
                                [float(v) for v in np.asarray(prompt).reshape(-1)]))
        return tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.policy(self.observe(tensordict))
        n = tensordict.batch_size.numel()
        guess = tensordict.get("guider_contact", None)
        replanned = tensordict.get("replanned", None)
        if guess is None or replanned is None:  # a planner without a Guider
            return tensordict
        guess = guess.reshape(n, -1).detach().cpu().double().numpy()
        replanned = replanned.reshape(n).cpu()
        F, D = self.queue.n_fingers, self.queue.dim
        for i, s in enumerate(self._envs):
            if bool(replanned[i]) and np.isfinite(guess[i]).all():
                s.guess = guess[i]
                centre = contact_centre(guess[i], F, D)
                if centre is not None:
                    s.contacts.append((s.step, centre))
        return tensordict

    # ------------------------------------------------------------------ what happened
    def episodes(self, first_only: bool = False) -> list[EpisodeState]:
        """The finished and running episodes; ``first_only``: only each env's first episode of
        a rollout (what :func:`~torchrl_hdp.eval.rollout.evaluate` scores), in seed order."""
        eps = self._episodes + [s for s in self._envs if s.step]
        if first_only:
            return sorted((e for e in eps if e.first), key=lambda e: e.key)
        return eps

    def prompts_per_episode(self, first_only: bool = False) -> list[int]:
        """Prompts issued in each episode (see :meth:`episodes`)."""
        return [e.used for e in self.episodes(first_only)]

    def summary(self) -> dict[str, Any]:
        """Prompts per trigger and their ends (``reached``, ``agreed``, ``touched``,
        ``timeout``) over all episodes, and prompts per episode (mean, max)."""
        reasons: dict[str, int] = {}
        for _, _, reason, _ in self.events:
            reasons[reason] = reasons.get(reason, 0) + 1
        per = self.prompts_per_episode()
        return {"reasons": reasons, "max_per_episode": max(per, default=0),
                "mean_per_episode": float(np.mean(per)) if per else math.nan}
