"""Oracle contacts on Push-T: the Guider replaced by the demonstrator's planned next contact.

Scoring a trained HDP with :class:`PushTOracle` instead of its Guider separates the two levels:
the oracle's score is what the Actor does with a contact the demonstrator would choose (the
hand-off's upper bound), and the gap to the Guider's score is what the Guider's contacts cost.

At every plan (each T_a steps, when the chunk executor calls it) the oracle runs the scripted
demonstrator's planner (:meth:`PushTExpert.plan <torchrl_hdp.experts.pusht.PushTExpert.plan>`,
the simulator as its model) from the env's current state and hands the Actor the point where that
push starts, ``[x, y, 1]`` in env units: the pre-push point just off the T for a fresh push, the
agent's own position for a push it continues. Training labels are the agent's centre where it
touches the T, in the same place to within a few px (below tau_f = 7.5 px).

With ``choose_among=k`` the oracle does not replace the Guider: it draws k Guider samples and
hands over the one nearest its own contact. That is the ceiling of choosing among the Guider's
draws with a perfect score, the lever left once the draws themselves are what they are.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ..envs.pusht_sim import PushTSim
from ..experts.pusht import PushTExpert
from ..modules.policy import ChunkExecutor
from .policy import EnvPolicy

__all__ = ["ContactProbe", "PushTOracle"]


class PushTOracle(TensorDictModuleBase):
    """An :class:`~torchrl_hdp.eval.policy.EnvPolicy` whose every plan gets the oracle's contact.

    Reads ``agent_pos`` and ``block_pose`` (env units) besides the policy's inputs and writes the
    policy's outputs; the oracle's contact is the ``prompt`` the planner uses in place of its
    Guider (so ``objective_contact`` is the oracle's and ``guider_contact`` the Guider's own).

    Args:
        policy: the env-unit planner of a trained HDP (with a Guider: a planner without one,
            Diffusion Policy, cannot take a contact).
        seed: the demonstrator's random stream (its candidate pushes).
        n_candidates: candidate pushes per plan (the demonstrator's default: 64).
        choose_among: 0 (default) hands over the oracle's contact; k > 0 hands over the one of k
            Guider draws (rounded and masked, env units) whose position is nearest the oracle's
            contact (a flagged draw before an unflagged one).

    Example:
        >>> from torchrl_hdp import Actor, Guider, HDPPolicy
        >>> from torchrl_hdp.envs.pusht import PushTEnv
        >>> from torchrl_hdp.eval import evaluate
        >>> planner = HDPPolicy(Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=2),
        ...                     Actor(20, 2, 3, down_dims=(8, 16)), T_a=8)
        >>> oracle = PushTOracle(EnvPolicy(planner, None), n_candidates=8)
        >>> res = evaluate(oracle.multistep(), lambda s: PushTEnv(seed=s), [0], max_steps=9)
        >>> len(oracle.contacts), oracle.contacts[0][2]   # two plans, each a flagged contact
        (2, 1.0)
        >>> chooser = PushTOracle(EnvPolicy(planner, None), n_candidates=8, choose_among=4)
        >>> res = evaluate(chooser.multistep(), lambda s: PushTEnv(seed=s), [0], max_steps=1)
        >>> len(chooser.draws[0]), chooser.chosen[0] in chooser.draws[0]   # one of 4 draws
        (4, True)
    """

    def __init__(self, policy: EnvPolicy, *, seed: int = 0, n_candidates: int = 64,
                 choose_among: int = 0) -> None:
        super().__init__()
        if policy.planner.guider is None:
            raise ValueError("PushTOracle needs an HDP planner with a Guider: a planner without "
                             "one (Diffusion Policy) takes no objective contact")
        if int(choose_among) < 0:
            raise ValueError(f"choose_among must be 0 (the oracle's contact) or a number of "
                             f"Guider draws >= 1, got {choose_among}")
        self.choose_among = int(choose_among)
        self.policy = policy
        self.expert = PushTExpert(seed=seed, n_candidates=n_candidates)
        self.rng = np.random.default_rng(seed)
        self.sim = PushTSim()
        self.in_keys = list(dict.fromkeys([*policy.in_keys, "agent_pos", "block_pose"]))
        self.in_keys = [k for k in self.in_keys if k != policy.planner.prompt_key]
        self.out_keys = list(policy.out_keys)
        self.T_a = policy.T_a
        #: every contact handed over, ``[x, y, 1]`` (env units), in call order
        self.contacts: list[list[float]] = []
        #: with ``choose_among``: each plan's Guider draws (env units) and the one handed over
        self.draws: list[list[list[float]]] = []
        self.chosen: list[list[float]] = []

    def contact(self, agent: list[float], pose: list[float]) -> list[float]:
        """The demonstrator's next contact ``[x, y, 1]`` from the state (agent xy, block pose).

        Example:
            >>> from torchrl_hdp import Actor, Guider, HDPPolicy
            >>> planner = HDPPolicy(Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=2),
            ...                     Actor(20, 2, 3, down_dims=(8, 16)), T_a=8)
            >>> c = PushTOracle(EnvPolicy(planner, None), n_candidates=8).contact(
            ...     [100.0, 100.0], [256.0, 300.0, 0.0])
            >>> c[2], bool(0 < c[0] < 512 and 0 < c[1] < 512)
            (1.0, True)
        """
        self.sim.reset_to([*agent, *pose])
        push = self.expert.plan(self.sim, self.rng)
        if push is None:  # no candidate pushes the T closer: stay where the agent is
            return [float(agent[0]), float(agent[1]), 1.0]
        return [float(push.p0[0]), float(push.p0[1]), 1.0]

    def contacts_for(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The oracle's contact for each env of ``tensordict``'s state, ``(*batch, 3)``, float32
        (each row appended to :attr:`contacts`)."""
        batch = tensordict.batch_size
        n = math.prod(batch) if len(batch) else 1
        agent = tensordict.get("agent_pos").reshape(n, 2).tolist()
        pose = tensordict.get("block_pose").reshape(n, 3).tolist()
        rows = [self.contact(a, p) for a, p in zip(agent, pose)]
        self.contacts += rows
        return torch.tensor(rows, dtype=torch.float32, device=tensordict.device).reshape(*batch, 3)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        prompt = self.contacts_for(tensordict)
        if self.choose_among:
            batch = prompt.shape[:-1]
            prompt = self._nearest_draw(tensordict, prompt.reshape(-1, 3)).reshape(*batch, 3)
        tensordict.set(self.policy.planner.prompt_key, prompt)
        return self.policy(tensordict)

    def _nearest_draw(self, tensordict: TensorDictBase, target: torch.Tensor) -> torch.Tensor:
        """Of ``choose_among`` Guider draws per row (handed-over form, env units), the one whose
        position is nearest ``target``'s (n, 3); unflagged draws only where none is flagged."""
        p, n = self.policy, target.shape[0]
        _, draws = p.guider_draws(tensordict, self.choose_among)
        if p.normaliser is not None:
            draws = p.normaliser.normalise_contact(draws, inverse=True)
        gap = (draws[..., :2] - target[:, None, :2]).norm(dim=-1)  # (n, k)
        gap = torch.where(draws[..., 2] > 0.5, gap, gap + torch.inf)  # flagged first
        chosen = draws[torch.arange(n), gap.argmin(-1)]
        self.draws += draws.tolist()
        self.chosen += chosen.tolist()
        return chosen.to(target.dtype)

    def multistep(self, action_key="action") -> ChunkExecutor:
        """Receding-horizon execution: one plan (and one oracle contact) per chunk of T_a
        actions."""
        return ChunkExecutor(self, n_steps=self.T_a, action_keys=[action_key],
                             chunk_keys=[self.policy.planner.chunk_key])


class ContactProbe(PushTOracle):
    """The policy run unchanged (its own Guider's contacts) while, at every plan, the oracle
    says what it would have handed over from the same state: the Guider's on-policy error.

    Per plan row: ``obs`` (the normalised observation window, as the Guider reads it),
    ``guider`` (the handed-over contact, env px), ``raw`` (the Guider's sample) and ``oracle``
    (``[x, y, 1]``). The oracle draws from numpy only, so the torch stream (and the rollout) is
    that of the policy alone. Arguments: those of :class:`PushTOracle`.

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl_hdp import Actor, Guider, HDPPolicy
        >>> probe = ContactProbe(EnvPolicy(HDPPolicy(
        ...     Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=2),
        ...     Actor(20, 2, 3, down_dims=(8, 16)), T_a=8), None), n_candidates=8)
        >>> state = TensorDict(observation=torch.zeros(1, 2, 20),  # one env's state, by hand
        ...     agent_pos=torch.tensor([[60.0, 60.0]]),
        ...     block_pose=torch.tensor([[256.0, 280.0, 0.7]]), batch_size=[1])
        >>> out = probe(state)
        >>> {k: tuple(v.shape) for k, v in probe.stacked().items()}  # one plan
        {'obs': (1, 2, 20), 'guider': (1, 3), 'raw': (1, 3), 'oracle': (1, 3)}
        >>> bool((probe.stacked()["guider"] == out["objective_contact"]).all())  # the Guider's
        True
    """

    def __init__(self, policy: EnvPolicy, *, seed: int = 0, n_candidates: int = 64) -> None:
        super().__init__(policy, seed=seed, n_candidates=n_candidates)
        # the policy's own inputs (a prompt included): the probe hands nothing over
        self.in_keys = list(dict.fromkeys([*policy.in_keys, "agent_pos", "block_pose"]))
        self.rows: dict[str, list[torch.Tensor]] = {"obs": [], "guider": [], "raw": [],
                                                     "oracle": []}

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        n = math.prod(tensordict.batch_size) if tensordict.batch_dims else 1
        obs = tensordict.get("observation")
        norm = self.policy.normaliser
        obs = norm.normalise_observation(obs) if norm is not None else obs
        oracle = self.contacts_for(tensordict).reshape(n, 3).cpu()
        tensordict = self.policy(tensordict)
        p = self.policy.planner
        self.rows["obs"].append(obs.reshape(n, *obs.shape[-2:]).clone())
        self.rows["guider"].append(tensordict.get(p.actor.contact_key).reshape(n, -1).clone())
        self.rows["raw"].append(tensordict.get(p.guider_contact_key).reshape(n, -1).clone())
        self.rows["oracle"].append(oracle)
        return tensordict

    def stacked(self) -> dict[str, torch.Tensor]:
        """Every plan's record, one row per plan (call order)."""
        return {k: torch.cat(v) for k, v in self.rows.items()}
