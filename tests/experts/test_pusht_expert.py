"""Scripted Push-T demonstrator: record layout, determinism, multimodality, imperfections.

How physics tests are written here: pymunk rounds differently on other CPUs and a push episode
is chaotic, and which initial state a seed gives is the reset convention's business, so no test
pins one seed's outcome: a start is constructed (:class:`_StartAt`, the block at angle 0, where
every reading of a reset vector gives the same pose), or k of n seeds must pass
(:func:`_at_least`), or the check holds on any trajectory (layout, phases, where touches occur).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from physics_helpers import at_least as _at_least  # noqa: E402

from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.envs.pusht_sim import GOAL_POSE, PushTSim
from torchrl_hdp.experts.pusht import PushTExpert, plan_cost

KEYS = [
    "observation",
    "action",
    "agent_pos",
    "block_pose",
    "keypoints",
    "fingers",
    "in_contact",
    "contact_point",
    "object_pose",
    "coverage",
    "reward",
    "seed",
]


#: constructed starts (agent x, y, block x, y, angle): the block 70-110 px from the agent (the
#: expert's first touch came at steps 6-11 with expert seeds 0..3, the tests allow 40)
STARTS = ([150.0, 150.0, 220.0, 280.0, 0.0], [400.0, 140.0, 330.0, 260.0, 0.0])


class _StartAt(PushTEnv):
    """A Push-T env whose resets start at ``state`` (agent x, y, block x, y, angle) whatever the
    seed: at angle 0, setting the block's position before or after its angle gives one pose."""

    def __init__(self, state, **kwargs) -> None:
        super().__init__(**kwargs)
        self._start = [float(v) for v in state]

    def reset(self, tensordict=None, **kwargs):
        kwargs.setdefault("reset_state", self._start)
        return super().reset(tensordict, **kwargs)


def test_constructed_start_is_the_reset_state() -> None:
    env = _StartAt(STARTS[0], seed=7)
    td = env.reset()
    torch.testing.assert_close(td["agent_pos"].double(), torch.tensor(STARTS[0][:2]).double())
    block = td["block_pose"].double()
    torch.testing.assert_close(block, torch.tensor(STARTS[0][2:]).double(), atol=1e-6, rtol=0)


def test_episode_layout_and_consistency() -> None:
    ep = PushTExpert(seed=0).run_episode(seed=1, max_steps=40, env=_StartAt(STARTS[0]))
    n = ep.shape[0]
    assert n == 40
    for key in KEYS:
        assert key in ep.keys(), key
    assert ep["observation"].shape == (n, 20) and ep["keypoints"].shape == (n, 9, 2)
    assert ep["contact_point"].shape == (n, 1, 2) and ep["in_contact"].dtype == torch.bool
    assert (ep["seed"] == 1).all()
    # Root entries are the state at t, "next" the state at t + 1.
    torch.testing.assert_close(ep["next", "agent_pos"][:-1], ep["agent_pos"][1:])
    torch.testing.assert_close(ep["reward"], ep["next", "reward"])
    # Contact points are zero exactly when there is no contact.
    no = ~ep["in_contact"][:, 0]
    assert (ep["contact_point"][no] == 0).all()
    assert ep["next", "in_contact"].any(), "40 steps of pushing without a single contact"


def test_deterministic_given_seeds() -> None:
    a = PushTExpert(seed=3).run_episode(seed=5, max_steps=30)
    b = PushTExpert(seed=3).run_episode(seed=5, max_steps=30)
    torch.testing.assert_close(a["action"], b["action"])


def test_multimodal_across_expert_seeds() -> None:
    # Same (constructed) start, different expert seeds: the contact sequences differ.
    firsts = []
    env = _StartAt(STARTS[1])
    for s in range(4):
        ep = PushTExpert(seed=s).run_episode(seed=0, max_steps=40, env=env)
        touched = ep["next", "in_contact"][:, 0]
        assert touched.any()
        firsts.append(ep["next", "contact_point"][touched][0, 0])
    pts = torch.stack(firsts)
    assert torch.cdist(pts, pts).max() > 10.0


def test_plan_improves_cost_in_model() -> None:
    sim = PushTSim()
    sim.reset_to([100.0, 100.0, 200.0, 320.0, 0.3])
    push = PushTExpert(seed=0).plan(sim, np.random.default_rng(0))
    assert push is not None
    assert push.cost < plan_cost(sim.block_pose)
    assert plan_cost(GOAL_POSE) == pytest.approx(0.0, abs=1e-9)


def test_clean_expert_solves_an_episode() -> None:
    """1 of 3 seeds (100 of seeds 0..99 succeed, in at most 269 of the 300 steps)."""

    def check(seed):
        ep = PushTExpert(seed=0).run_episode(seed=seed)
        assert ep["next", "success"][-1].item()
        assert ep.shape[0] < 300
        assert ep["next", "coverage"][-1].item() > 0.95

    _at_least(1, (4, 5, 6), check)


def test_accidental_touch_barely_moves_the_block() -> None:
    env = PushTEnv()
    env.reset(reset_state=[120.0, 300.0, 256.0, 300.0, 0.0])
    expert = PushTExpert(seed=0, imperfect=True)
    rng = np.random.default_rng(0)
    start = np.array(env.sim.block_pose)
    touched = False
    for a in expert._accidental_touch(env.sim, rng, lambda: np.array(env.sim.agent_pos)):
        env.sim.step(a)
        touched |= env.sim.touched
    end = np.array(env.sim.block_pose)
    assert touched
    assert np.hypot(*(end[:2] - start[:2])) < 1.5
    assert abs(end[2] - start[2]) < math.radians(1.0)


def test_imperfect_episode_runs() -> None:
    ep = PushTExpert(seed=0, imperfect=True).run_episode(seed=2, max_steps=60)
    # the episode runs to max_steps, or ends at the first success
    assert ep.shape[0] == 60 or (ep.shape[0] < 60 and ep["next", "success"][-1].item())
    assert not ep["next", "success"][:-1].any()
    assert torch.isfinite(ep["action"]).all()
    assert ((ep["action"] >= 0) & (ep["action"] <= 512)).all()


def test_clean_approach_does_not_touch_and_phases_are_recorded() -> None:
    from torchrl_hdp.experts.pusht import PHASE_NAMES

    n_approach = n_touch = 0
    for seed in (0, 1):
        ep = PushTExpert(seed=0).run_episode(seed=seed, max_steps=150)
        phase = ep["expert_phase"][:, 0]
        assert set(phase.unique().tolist()) <= {0, 1}  # clean: approach and push only
        touched = ep["next", "in_contact"][:, 0]
        # the approach moves around the T: only its first step after a push may still be
        # releasing the block (every approach touch of seeds 0..3, 18 of 18, was such a step)
        approach = phase == 0
        release = approach & torch.cat([torch.tensor([False]), phase[:-1] == 1])
        n_approach += int((approach & ~release).sum())
        n_touch += int((touched & approach & ~release).sum())
    assert n_approach > 20
    assert n_touch <= 1, (n_touch, n_approach)  # 0 on seeds 0..3
    assert PHASE_NAMES[3] == "accidental_touch"


def test_imperfect_records_its_imperfections() -> None:
    # hesitations (2) and accidental touches (3) come at random: seeds 0..7 showed them in 6 and
    # 4 of 8 episodes; stop once both were seen (after 2 here)
    phases = set()
    for seed in range(8):
        ep = PushTExpert(seed=1, imperfect=True).run_episode(seed=seed, max_steps=120)
        phases |= set(ep["expert_phase"][:, 0].tolist())
        if {0, 1, 2, 3} <= phases:
            break
    assert {0, 1, 2, 3} <= phases
