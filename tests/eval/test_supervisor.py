"""The simulated supervisor's rules on scripted rollouts (a stub policy: only the rules run)."""

from __future__ import annotations

import pytest
import torch
from shapely.geometry import Point
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from torchrl_hdp.envs.pusht_sim import t_polygon
from torchrl_hdp.eval.prompts import PromptQueue
from torchrl_hdp.eval.supervisor import PushTSupervisor, wall_distance


class _Stub(TensorDictModuleBase):
    """Stands in for a PromptedPolicy: owns a queue, plans nothing."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self.queue = PromptQueue(num_envs=n)
        self.in_keys, self.out_keys = ["fingers"], ["prompt"]

    def forward(self, td):
        return self.queue(td)


def _td(agent, pose, *, init=False, contact=None, replanned=False, touching=False):
    td = TensorDict(agent_pos=torch.tensor([agent], dtype=torch.float32),
                    fingers=torch.tensor([[agent]], dtype=torch.float32),
                    block_pose=torch.tensor([pose], dtype=torch.float32),
                    is_init=torch.tensor([[init]]), in_contact=torch.tensor([[touching]]),
                    batch_size=[1])
    if contact is not None:
        td.set("guider_contact", torch.tensor([[*contact, 1.0]]))
        td.set("replanned", torch.tensor([[replanned]]))
    return td


def _supervisor(**kw) -> PushTSupervisor:
    kw.setdefault("stall_steps", 0)
    return PushTSupervisor(_Stub(1), n_candidates=32, **kw)


def test_wall_distance_by_hand():
    # theta = 0: bar x in [196, 316], y in [256, 286]; stem down to y = 376; walls at 7 / 504
    assert wall_distance((256.0, 256.0, 0.0)) == pytest.approx(min(189, 249, 188, 128))
    assert wall_distance((80.0, 256.0, 0.0)) == pytest.approx(80 - 60 - 7)


def test_wall_rule_prompts_once_the_block_heads_into_the_wall():
    sup = _supervisor()
    # the T slides left 4 px per step; agent pushing from its right
    xs = [110.0 - 4 * k for k in range(14)]
    dist = [x - 60 - 7 for x in xs]  # 43, 39, ..., 0 px from the left wall
    fired = None
    for k, x in enumerate(xs):
        sup(_td((x + 80, 270.0), (x, 256.0, 0.0), init=k == 0))
        if sup.events and fired is None:
            fired = k
    # by hand: first step with distance < 20 and 4 steps earlier more than 3 px farther
    want = next(k for k in range(4, len(xs)) if dist[k] < 20 and dist[k - 4] - dist[k] > 3)
    assert fired == want == 6
    env, step, reason, prompt = sup.events[0]
    assert (env, step, reason) == (0, want + 1, "wall")
    # the demonstrator's push start: inside the table, next to the T (3 px off its surface)
    assert 0 < prompt[0] < 512 and 0 < prompt[1] < 512
    gap = t_polygon((xs[want], 256.0, 0.0)).distance(Point(*prompt))
    assert 15.0 <= gap <= 20.0, gap
    assert sup.queue.pending() == [1]


def test_stall_rule_and_at_most_three_prompts_per_episode():
    sup = _supervisor(stall_steps=10, patience=3, cooldown=2)
    pose = (300.0, 300.0, 0.5)
    for k in range(80):
        sup(_td((100.0, 100.0), pose, init=k == 0))
    reasons = [e[2] for e in sup.events]
    assert reasons.count("stall") == 3 and reasons.count("timeout") == 3
    assert sup.events[0][1] == 11  # the 11th step: 10 steps without progress
    assert sup.prompts_per_episode() == [3]
    # a new episode (is_init) resets the count and empties the queue
    sup.queue.push([50, 50])
    sup(_td((100.0, 100.0), pose, init=True))
    assert sup.queue.pending() == [0] and sup.prompts_per_episode() == [3, 0]


def test_oscillating_guider_contacts_trigger_a_prompt():
    sup = _supervisor()
    pose = (300.0, 300.0, 0.5)
    a, b = (200.0, 200.0), (320.0, 420.0)  # 156 px apart
    fired = []
    for k in range(40):
        replan = k % 8 == 0
        c = a if (k // 8) % 2 == 0 else b
        sup(_td((100.0, 100.0), pose, init=k == 0, contact=c, replanned=replan))
        fired += [k] if sup.events and not fired else []
    assert sup.events[0][2] == "oscillation"
    # by hand: the plans at k = 0, 8, 16, 24 (A, B, A, B) are recorded from the policy's output,
    # after that step's judgement; the 4th is first judged at k = 25: jumps 156 px > 40, plan 3
    # back at plan 1, the block still (no progress since the oldest plan): oscillation
    assert fired == [25]
    # the Guider agreeing with the prompt withdraws it (it stays counted) at the next judgement
    prompt = sup.events[0][3]
    sup(_td((100.0, 100.0), pose, contact=prompt, replanned=True))  # recorded after this step
    sup(_td((100.0, 100.0), pose))
    assert sup.events[-1][2] == "agreed" and sup.queue.pending() == [0]
    assert sup.prompts_per_episode() == [1]


def test_touching_the_block_near_the_prompt_ends_it():
    sup = _supervisor(stall_steps=5)
    pose = (300.0, 300.0, 0.5)
    for k in range(7):
        sup(_td((100.0, 100.0), pose, init=k == 0))
    prompt = sup.events[0][3]
    sup(_td((prompt[0] + 6, prompt[1] + 6), pose, touching=False))  # 8.5 px: not reached
    assert sup.queue.pending() == [1]
    sup(_td((prompt[0] + 9, prompt[1] + 9), pose, touching=True))  # 12.7 px < agree = 20
    assert sup.events[-1][2] == "touched" and sup.queue.pending() == [0]
    assert sup.episodes()[0].ends == {"touched": 1}


def _td2(pose, *, init=(False, False)):
    """One step of two envs, both blocks at ``pose``, both agents at (100, 100)."""
    agent = [[100.0, 100.0]] * 2
    return TensorDict(agent_pos=torch.tensor(agent), fingers=torch.tensor(agent)[:, None],
                      block_pose=torch.tensor([pose] * 2), is_init=torch.tensor(init)[:, None],
                      in_contact=torch.zeros(2, 1, dtype=torch.bool), batch_size=[2])


def test_first_episodes_are_listed_in_env_order_whoever_finished_first():
    sup = PushTSupervisor(_Stub(2), n_candidates=32, stall_steps=10, patience=3, cooldown=2)
    pose = (300.0, 300.0, 0.5)
    # env 1 auto-resets after 5 steps (too short for the 10-step stall rule: no prompt); env 0
    # stalls for all 30 steps: stall at step 11, timeout 4 steps later, again at 16 and 21
    for k in range(30):
        sup(_td2(pose, init=(k == 0, k in (0, 5))))
    first = sup.prompts_per_episode(first_only=True)
    assert first == [3, 0]  # env 0's episode, then env 1's (not the order they ended in)


def test_an_auto_reset_of_every_env_at_once_is_not_a_new_rollout():
    sup = PushTSupervisor(_Stub(2), n_candidates=32, stall_steps=5, patience=3, cooldown=2,
                          rollout_steps=30)
    pose = (300.0, 300.0, 0.5)
    # both envs succeed at the 10th step and auto-reset together (is_init on every env)
    for k in range(30):
        sup(_td2(pose, init=(k in (0, 10),) * 2))
    # by hand: the first episodes (10 steps): stall at step 6, timed out at step 10 -> 1 each;
    # the second (20 steps): stall at 6, 11, 16 (each timed out 4 steps on) -> 3 each
    assert sup.prompts_per_episode() == [1, 1, 3, 3]
    assert sup.prompts_per_episode(first_only=True) == [1, 1]  # only the first ones are scored
    # each prompt's end is its episode's: 1 timeout in each first episode, 3 in each second
    assert [e.ends for e in sup.episodes()] == [{"timeout": 1}] * 2 + [{"timeout": 3}] * 2
    sup(_td2(pose, init=(True, True)))  # the 31st call: the next rollout's first step
    assert sup.prompts_per_episode(first_only=True) == [1, 1, 0, 0]
