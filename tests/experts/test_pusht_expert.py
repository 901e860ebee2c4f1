"""Scripted Push-T demonstrator: record layout, determinism, multimodality, imperfections."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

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


def test_episode_layout_and_consistency() -> None:
    # seed 2: the first contact comes at step ~13 (before it nothing is chaotic: a free approach)
    ep = PushTExpert(seed=0).run_episode(seed=2, max_steps=60)
    n = ep.shape[0]
    assert n == 60
    for key in KEYS:
        assert key in ep.keys(), key
    assert ep["observation"].shape == (n, 20) and ep["keypoints"].shape == (n, 9, 2)
    assert ep["contact_point"].shape == (n, 1, 2) and ep["in_contact"].dtype == torch.bool
    assert (ep["seed"] == 2).all()
    # Root entries are the state at t, "next" the state at t + 1.
    torch.testing.assert_close(ep["next", "agent_pos"][:-1], ep["agent_pos"][1:])
    torch.testing.assert_close(ep["reward"], ep["next", "reward"])
    # Contact points are zero exactly when there is no contact.
    no = ~ep["in_contact"][:, 0]
    assert (ep["contact_point"][no] == 0).all()
    assert ep["next", "in_contact"].any(), "60 steps of pushing without a single contact"


def test_deterministic_given_seeds() -> None:
    a = PushTExpert(seed=3).run_episode(seed=5, max_steps=30)
    b = PushTExpert(seed=3).run_episode(seed=5, max_steps=30)
    torch.testing.assert_close(a["action"], b["action"])


def test_multimodal_across_expert_seeds() -> None:
    # Same start, different expert seeds: the contact sequences differ.
    firsts = []
    for s in range(4):
        ep = PushTExpert(seed=s).run_episode(seed=0, max_steps=40)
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
    ep = PushTExpert(seed=0).run_episode(seed=4)
    assert ep["next", "success"][-1].item()
    assert ep.shape[0] < 300
    assert ep["next", "coverage"][-1].item() > 0.95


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
    assert ep.shape[0] == 60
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
        approach = phase == 0
        n_approach += int(approach.sum())
        n_touch += int((touched & approach).sum())
    assert n_approach > 20
    # Moving around the T (the first approach step after a push may still be releasing it).
    assert n_touch <= 0.05 * n_approach, (n_touch, n_approach)
    assert PHASE_NAMES[3] == "accidental_touch"


def test_imperfect_records_its_imperfections() -> None:
    phases = set()
    for seed in range(3):
        ep = PushTExpert(seed=1, imperfect=True).run_episode(seed=seed, max_steps=120)
        phases |= set(ep["expert_phase"][:, 0].tolist())
    assert {0, 1, 2, 3} <= phases
