"""Prompt guidance (paper §V-B): a human designates objective contacts, the Actor goes there.

A *prompt* is an objective contact chosen by a person instead of the Guider: finger positions
in the task's world frame (Push-T: the agent centre in pixels, ``[x, y]``) with one flag per
finger (``1`` = this finger should touch there). :class:`HDPPolicy` already accepts a ``prompt``
entry (a NaN row = no prompt); this module adds what a person steering a robot needs:

* :class:`PromptQueue` — one FIFO of prompts per env of a batch. Every step it reads the
  end-effector (``fingers``), pops the active prompt once every flagged finger has passed
  within ``tau_f`` of it (the paper: "when the end-effector passes through a prompt, the input
  to the Actor switches to the next prompt"), and writes the active prompt (NaN when the queue
  is empty: the Guider takes over again). Prompts are validated when they are given.
* :class:`PromptedPolicy` — queue + :class:`~torchrl_hdp.eval.policy.EnvPolicy`'s
  receding-horizon executor (which keeps the plan in every step): a policy
  for ``env.rollout`` / :func:`~torchrl_hdp.eval.rollout.evaluate` whose output TensorDict has,
  per step, the active ``prompt``, the Guider's own ``guider_contact``, the
  ``objective_contact`` the Actor used and the ``action_plan``. A new active prompt (pushed,
  reached or cleared) triggers a fresh plan at once instead of finishing the current chunk.

Keys written by the queue (``*batch`` = the TensorDict's batch):

=====================  ==============  ============================================================
key                    shape           meaning
=====================  ==============  ============================================================
``prompt``             (*batch, C)     the active prompt in env units, NaN rows when none
``prompts_pending``    (*batch, 1)     prompts still queued, the active one included (int64)
``prompt_reached``     (*batch, 1)     a prompt was reached (and popped) at this step
``prompt_changed``     (*batch, 1)     the active prompt differs from the previous step's
=====================  ==============  ============================================================
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from .policy import EnvPolicy

__all__ = ["PromptQueue", "PromptedPolicy", "as_prompts"]

#: Push-T's workspace, world frame (pixels): x and y in [0, 512]
PUSHT_WORKSPACE: tuple[tuple[float, float], ...] = ((0.0, 512.0), (0.0, 512.0))


def as_prompts(
    prompts: Any,
    *,
    n_fingers: int = 1,
    dim: int = 2,
    workspace: Sequence[tuple[float, float]] | None = PUSHT_WORKSPACE,
    default_flag: float = 1.0,
) -> torch.Tensor:
    """Validate prompts and return them as a ``(K, n_fingers * dim + n_fingers)`` float tensor.

    Accepted: one prompt or a list of ``K`` prompts, each either the finger positions alone
    (``n_fingers * dim`` numbers; every finger gets ``default_flag``) or positions then one
    flag per finger (``[p_1, ..., p_F, flag_1, ..., flag_F]``, the contact layout of
    DESIGN.md). Positions must be finite and inside ``workspace`` (one ``(lo, hi)`` per
    coordinate); flags must be 0 or 1 with at least one finger flagged. A position of an
    unflagged finger is set to 0, as in the training labels. Errors name the offending value
    and the expected form.

    Example:
        >>> as_prompts([100.0, 200.0])
        tensor([[100., 200.,   1.]])
        >>> as_prompts([[100, 200], [300, 50, 1]]).shape
        torch.Size([2, 3])
    """
    F, D = int(n_fingers), int(dim)
    pos_dim, full_dim = F * D, F * D + F
    form = ("[x, y] or [x, y, flag]" if (F, D) == (1, 2) else
            f"{pos_dim} finger coordinates, optionally followed by {F} flags")
    if isinstance(prompts, (list, tuple)) and any(not isinstance(r, numbers.Number)
                                                  for r in prompts):
        # a list of rows, possibly mixed: [x, y] rows and [x, y, flag] rows
        if not prompts or any(isinstance(r, numbers.Number) for r in prompts):
            raise ValueError(f"a prompt must be {form}, or a list of such rows; got {prompts!r}")
        for r in prompts:  # rows are flat: a list of lists of rows is not K prompts
            if isinstance(r, (list, tuple)) and any(not isinstance(v, numbers.Number) for v in r):
                raise ValueError(f"a prompt must be {form}, or a list of such rows (2 levels); "
                                 f"got a deeper nesting {prompts!r}")
        return torch.cat([as_prompts(r, n_fingers=F, dim=D, workspace=workspace,
                                     default_flag=default_flag) for r in prompts])
    try:
        t = torch.as_tensor(prompts, dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError) as err:
        raise ValueError(f"a prompt must be numbers, {form} (or a list of such rows); "
                         f"got {prompts!r}") from err
    if t.ndim == 1:
        t = t.unsqueeze(0)
    if t.ndim != 2 or t.shape[-1] not in (pos_dim, full_dim) or t.shape[0] == 0:
        raise ValueError(
            f"a prompt must be {form} (shape ({pos_dim},) or ({full_dim},)), or a list of K "
            f"such rows (shape (K, {pos_dim}) or (K, {full_dim})); got shape "
            f"{tuple(torch.as_tensor(prompts, dtype=torch.float64).shape)}"
        )
    if t.shape[-1] == pos_dim:
        t = torch.cat([t, torch.full((t.shape[0], F), float(default_flag), dtype=t.dtype)], -1)
    for row in t.tolist():
        shown = "[" + ", ".join(f"{v:g}" for v in row) + "]"
        if not all(math.isfinite(v) for v in row):
            raise ValueError(f"prompt {shown} is not finite; expected {form} with finite numbers")
        flags = row[pos_dim:]
        if any(f not in (0.0, 1.0) for f in flags) or not any(flags):
            raise ValueError(f"prompt {shown}: the finger flags {flags} must be 0 or 1 with at "
                             f"least one finger flagged (1 = this finger should touch there)")
        if workspace is not None:
            for f in range(F):
                if not flags[f]:
                    continue
                for d, (lo, hi) in enumerate(workspace):
                    v = row[f * D + d]
                    if not lo <= v <= hi:
                        ranges = ", ".join(f"{'xyz'[i] if i < 3 else i} in [{a:g}, {b:g}]"
                                           for i, (a, b) in enumerate(workspace))
                        raise ValueError(f"prompt {shown} lies outside the workspace "
                                         f"({ranges}); expected {form} inside it")
    flags = t[:, pos_dim:]
    t[:, :pos_dim] = torch.where(flags.repeat_interleave(D, -1) > 0.5, t[:, :pos_dim], 0.0)
    return t.to(torch.float32)


class PromptQueue(TensorDictModuleBase):
    """One FIFO of prompts per env; pops a prompt once the end-effector has passed through it.

    Args:
        num_envs: size of the batch the queue serves (the product of the TensorDict's batch
            dims; an unbatched TensorDict is one env). ``None``: taken from the first call.
        n_fingers, dim: the end-effector's fingers and their coordinates (Push-T: 1 and 2),
            so a prompt has ``n_fingers * dim + n_fingers`` entries (positions, then flags).
        tau_f: a prompt is reached when every flagged finger is within ``tau_f`` of its
            position (the task's reach threshold; Push-T 7.5 px).
        workspace: ``(lo, hi)`` per coordinate; prompts outside are rejected. ``None``: no check.
        fingers_key: where the end-effector's finger positions ``(*batch, F, D)`` are read
            (env units; Push-T's ``fingers``).
        prompt_key: where the active prompt is written (what :class:`HDPPolicy` reads).

    The queue is filled between steps with :meth:`push`/:meth:`set` and emptied with
    :meth:`clear`; each call (one env step) writes the keys listed in the module docstring.
    It lives across episodes: clear it when an env starts a new one.

    Example:
        >>> from tensordict import TensorDict
        >>> q = PromptQueue(num_envs=2)
        >>> q.push([[100, 100], [200, 100]], env=0)
        >>> td = TensorDict(fingers=torch.tensor([[[96.0, 100.0]], [[0.0, 0.0]]]), batch_size=[2])
        >>> q(td)["prompt"]  # env 0 was within 7.5 px of its first prompt: the second is active
        tensor([[200., 100.,   1.],
                [ nan,  nan,  nan]])
        >>> td["prompt_reached"].flatten().tolist(), q.pending()
        ([True, False], [1, 0])
    """

    def __init__(
        self,
        num_envs: int | None = 1,
        *,
        n_fingers: int = 1,
        dim: int = 2,
        tau_f: float = 7.5,
        workspace: Sequence[tuple[float, float]] | None = PUSHT_WORKSPACE,
        fingers_key: NestedKey = "fingers",
        prompt_key: NestedKey = "prompt",
        pending_key: NestedKey = "prompts_pending",
        reached_key: NestedKey = "prompt_reached",
        changed_key: NestedKey = "prompt_changed",
    ) -> None:
        super().__init__()
        if not (isinstance(tau_f, numbers.Real) and math.isfinite(tau_f) and tau_f > 0):
            raise ValueError(f"tau_f must be a finite number > 0 (a distance in env units), "
                             f"got {tau_f!r}")
        if workspace is not None and len(workspace) != dim:
            raise ValueError(f"workspace needs one (lo, hi) per coordinate ({dim}), "
                             f"got {workspace}")
        self.n_fingers, self.dim = int(n_fingers), int(dim)
        self.contact_dim = self.n_fingers * self.dim + self.n_fingers
        self.tau_f = float(tau_f)
        self.workspace = None if workspace is None else [tuple(map(float, w)) for w in workspace]
        self.fingers_key, self.prompt_key = fingers_key, prompt_key
        self.pending_key, self.reached_key, self.changed_key = pending_key, reached_key, changed_key
        self.in_keys = [fingers_key]
        self.out_keys = [prompt_key, pending_key, reached_key, changed_key]
        self._queues: list[list[torch.Tensor]] = []
        self._last: list[torch.Tensor | None] = []
        if num_envs is not None:
            self.resize(int(num_envs))

    # ------------------------------------------------------------------ the queue
    def resize(self, n: int) -> None:
        """Serve ``n`` envs from now on (every queue emptied).

        >>> q = PromptQueue(num_envs=None); q.resize(4); q.pending()
        [0, 0, 0, 0]
        """
        if n < 1:
            raise ValueError(f"num_envs must be >= 1, got {n}")
        self._queues = [[] for _ in range(n)]
        self._last = [None] * n

    @property
    def num_envs(self) -> int:
        """How many envs (queues) this queue serves (0 before the first call when unsized)."""
        return len(self._queues)

    def _envs(self, env: int | Sequence[int] | None) -> list[int]:
        n = self.num_envs
        if n == 0:
            raise RuntimeError("PromptQueue(num_envs=None) has no queues before its first call; "
                               "give num_envs to fill it earlier")
        idx = list(range(n)) if env is None else [env] if isinstance(env, int) else list(env)
        for i in idx:
            if not 0 <= int(i) < n:
                raise IndexError(f"env {i} out of range: this queue serves {n} envs (0..{n - 1})")
        return [int(i) for i in idx]

    def validate(self, prompts: Any) -> torch.Tensor:
        """:func:`as_prompts` with this queue's fingers and workspace (``(K, C)`` float32).

        >>> PromptQueue().validate([10, 20]).tolist()
        [[10.0, 20.0, 1.0]]
        """
        return as_prompts(prompts, n_fingers=self.n_fingers, dim=self.dim,
                          workspace=self.workspace)

    def push(self, prompts: Any, env: int | Sequence[int] | None = None) -> None:
        """Append one prompt or a list of prompts to the queue of ``env`` (default: every env).

        >>> q = PromptQueue(); q.push([50, 60]); q.push([[70, 80], [90, 100]]); q.pending()
        [3]
        """
        rows = self.validate(prompts)
        for i in self._envs(env):
            self._queues[i].extend(rows.unbind(0))

    def set(self, prompts: Any, env: int | Sequence[int] | None = None) -> None:
        """Replace the queue of ``env`` (default: every env) by ``prompts``.

        >>> q = PromptQueue(); q.push([50, 60]); q.set([[1, 2], [3, 4]]); q.active()[0].tolist()
        [1.0, 2.0, 1.0]
        """
        rows = self.validate(prompts)
        for i in self._envs(env):
            self._queues[i] = list(rows.unbind(0))

    def clear(self, env: int | Sequence[int] | None = None) -> None:
        """Empty the queue of ``env`` (default: every env): the Guider takes over.

        >>> q = PromptQueue(); q.push([50, 60]); q.clear(); q.pending()
        [0]
        """
        for i in self._envs(env):
            self._queues[i] = []

    def pending(self) -> list[int]:
        """Prompts queued per env, the active one included.

        >>> PromptQueue(num_envs=3).pending()
        [0, 0, 0]
        """
        return [len(q) for q in self._queues]

    def queued(self, env: int = 0) -> torch.Tensor:
        """All prompts queued for ``env``, active first, ``(K, C)`` (``K`` may be 0).

        >>> q = PromptQueue(); q.push([[1, 2], [3, 4]]); q.queued().shape
        torch.Size([2, 3])
        """
        q = self._queues[self._envs(env)[0]]
        return torch.stack(q) if q else torch.zeros(0, self.contact_dim)

    def active(self) -> torch.Tensor:
        """The active prompt of every env, ``(num_envs, C)``, NaN rows where the queue is empty.

        >>> PromptQueue().active()
        tensor([[nan, nan, nan]])
        """
        nan = torch.full((self.contact_dim,), float("nan"))
        return torch.stack([q[0] if q else nan for q in self._queues]) if self._queues else \
            torch.zeros(0, self.contact_dim)

    def reached(self, prompt: torch.Tensor, fingers: torch.Tensor) -> bool:
        """Whether every flagged finger of ``fingers`` ``(F, D)`` is within ``tau_f`` of ``prompt``.

        >>> PromptQueue().reached(torch.tensor([10.0, 10.0, 1.0]), torch.tensor([[15.0, 14.0]]))
        True
        """
        F, D = self.n_fingers, self.dim
        pos = prompt[: F * D].reshape(F, D)
        flags = prompt[F * D:] > 0.5
        dist = torch.linalg.vector_norm(fingers.reshape(F, D).to(pos) - pos, dim=-1)
        return bool((dist[flags] <= self.tau_f).all())

    # ------------------------------------------------------------------ one env step
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch = tensordict.batch_size
        n = batch.numel()
        if self.num_envs == 0:
            self.resize(n)
        if n != self.num_envs:
            raise ValueError(f"PromptQueue serves {self.num_envs} envs but the TensorDict has "
                             f"batch {tuple(batch)} ({n} envs); build it with num_envs={n}")
        fingers = tensordict.get(self.fingers_key, None)
        if fingers is None:
            raise KeyError(f"PromptQueue needs the end-effector's finger positions under "
                           f"{self.fingers_key!r}; got keys "
                           f"{sorted(map(str, tensordict.keys(True, True)))}")
        fingers = fingers.reshape(n, self.n_fingers, self.dim).detach().cpu()
        reached = torch.zeros(n, dtype=torch.bool)
        changed = torch.zeros(n, dtype=torch.bool)
        for i, q in enumerate(self._queues):
            while q and self.reached(q[0], fingers[i]):
                q.pop(0)
                reached[i] = True
            now = q[0] if q else None
            last = self._last[i]
            changed[i] = (now is None) != (last is None) or (
                now is not None and last is not None and not torch.equal(now, last))
            self._last[i] = now
        dev = tensordict.device if tensordict.device is not None else fingers.device
        tensordict.set(self.prompt_key, self.active().reshape(*batch, -1).to(dev))
        tensordict.set(self.pending_key,
                       torch.tensor(self.pending(), dtype=torch.int64).reshape(*batch, 1).to(dev))
        tensordict.set(self.reached_key, reached.reshape(*batch, 1).to(dev))
        tensordict.set(self.changed_key, changed.reshape(*batch, 1).to(dev))
        return tensordict


class PromptedPolicy(TensorDictModuleBase):
    """An env policy that takes prompts: queue, receding-horizon execution, plan recording.

    Args:
        policy: the planner in env units (:class:`~torchrl_hdp.eval.policy.EnvPolicy`). A
            planner without a Guider (Diffusion Policy) runs too, but ignores the prompts.
        queue: the prompt queue (a :class:`PromptQueue` for one env by default); fill it with
            ``policy.queue.push(...)``.
        replan_on_change: re-plan at once when the active prompt changes (pushed, reached or
            cleared) instead of finishing the current chunk of T_a actions.

    The output TensorDict of each step holds ``action`` plus the queue's keys (``prompt``,
    ``prompts_pending``, ``prompt_reached``, ``prompt_changed``) and, from
    the receding-horizon executor (:class:`~torchrl_hdp.modules.policy.ChunkExecutor`), the
    plan in force: ``action_plan``,
    ``guider_contact`` (the Guider's own prediction), ``objective_contact`` (what the Actor
    used: the prompt when there is one) and ``replanned``. Use it like any TorchRL policy, in
    ``env.rollout`` or :func:`~torchrl_hdp.eval.rollout.evaluate` (one queue row per env).

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_hdp import Actor, Guider, HDPPolicy
        >>> from torchrl_hdp.envs.history import observation_history
        >>> from torchrl_hdp.envs.pusht import PushTEnv
        >>> planner = HDPPolicy(Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=2),
        ...                     Actor(20, 2, 3, down_dims=(8, 16)), T_a=8)
        >>> policy = PromptedPolicy(EnvPolicy(planner, None))
        >>> policy.queue.push([300.0, 200.0])
        >>> td = TransformedEnv(PushTEnv(seed=0), observation_history(2)).rollout(3, policy)
        >>> td["prompt"][0].tolist(), td["objective_contact"][0].tolist()
        ([300.0, 200.0, 1.0], [300.0, 200.0, 1.0])
    """

    def __init__(
        self,
        policy: EnvPolicy,
        queue: PromptQueue | None = None,
        *,
        replan_on_change: bool = True,
    ) -> None:
        super().__init__()
        self.policy = policy
        self.queue = queue if queue is not None else PromptQueue()
        self.replan_on_change = bool(replan_on_change)
        self.executor = policy.multistep()
        self.in_keys = list(dict.fromkeys(list(self.queue.in_keys) + list(self.executor.in_keys)))
        self.out_keys = list(dict.fromkeys(list(self.queue.out_keys)
                                           + list(self.executor.out_keys)))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.queue(tensordict)
        counter_key = self.executor.counter_key
        counter = tensordict.get(counter_key, None)
        if self.replan_on_change and counter is not None:
            changed = tensordict.get(self.queue.changed_key).reshape(counter.shape)
            # a full counter makes TorchRL's executor re-plan these rows at this step
            tensordict.set(counter_key, torch.where(
                changed, torch.full_like(counter, self.executor.n_steps), counter))
        return self.executor(tensordict)
