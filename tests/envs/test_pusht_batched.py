"""BatchedPushTEnv: one TorchRL step for N Push-T sims, equal to a SerialEnv of PushTEnvs."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import SerialEnv
from torchrl.envs.utils import ExplorationType, check_env_specs

from torchrl_hdp import Actor, HDPPolicy
from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.envs.pusht_batched import BatchedPushTEnv
from torchrl_hdp.envs.pusht_sim import reference_initial_state
from torchrl_hdp.eval import EnvPolicy, evaluate

SEEDS = [100000, 100001, 100002]


def replay(actions):
    """A policy writing pre-drawn actions, one (N, 2) row per call."""
    step = [0]

    def policy(td):
        td["action"] = actions[step[0]].clone()
        step[0] += 1
        return td

    return policy


def test_specs():
    check_env_specs(BatchedPushTEnv(SEEDS, max_steps=10))


def test_rollout_equals_serial_env_through_auto_resets():
    """Same seeds, same actions, 50 steps with max_steps=20 (two auto-resets): equal outputs."""
    actions = torch.rand(50, 3, 2, generator=torch.Generator().manual_seed(0)) * 512
    batched = BatchedPushTEnv(SEEDS, max_steps=20).rollout(
        50, replay(actions), break_when_any_done=False)
    serial_env = SerialEnv(3, [lambda s=s: PushTEnv(seed=s, max_steps=20) for s in SEEDS])
    serial = serial_env.rollout(50, replay(actions), break_when_any_done=False)
    serial_env.close()
    for key in ("observation", "keypoints", "reward", "done", "truncated", "success",
                "in_contact", "contact_point", "coverage"):
        assert torch.equal(batched["next", key], serial["next", key]), key
    assert batched["next", "truncated"][:, 19].all()  # the step limit was reached


def test_first_observation_is_the_reference_initial_state():
    td = BatchedPushTEnv(SEEDS).reset()
    for i, seed in enumerate(SEEDS):
        ax, ay, bx, by, th = reference_initial_state(seed)
        torch.testing.assert_close(td["agent_pos"][i], torch.tensor([ax, ay], dtype=torch.float32))
        # the reference's order: position, then the angle about the centre of gravity (0, 45)
        origin = [bx + 45 * math.sin(th), by + 45 * (1 - math.cos(th))]
        torch.testing.assert_close(td["block_pose"][i, :2],
                                   torch.tensor(origin, dtype=torch.float32), atol=1e-3, rtol=0)


def test_partial_reset_touches_only_the_masked_env():
    env = BatchedPushTEnv(SEEDS)
    env.reset()
    td = env.step(TensorDict(action=torch.full((3, 2), 300.0), batch_size=[3]))["next"]
    # the env's own reset (TorchRL's reset() then merges rows from the caller's TensorDict)
    out = env._reset(TensorDict(_reset=torch.tensor([[False], [True], [False]]), batch_size=[3]))
    assert torch.equal(out["agent_pos"][[0, 2]], td["agent_pos"][[0, 2]])
    ax, ay, *_ = reference_initial_state(SEEDS[1] + 1)  # its second episode
    torch.testing.assert_close(out["agent_pos"][1], torch.tensor([ax, ay], dtype=torch.float32))
    assert [e.step_count for e in env.envs] == [1, 0, 1]


def test_bad_actions_name_the_shape_and_the_sub_env():
    env = BatchedPushTEnv(SEEDS)
    env.reset()
    with pytest.raises(ValueError, match=r"shape \(3, 2\)"):
        env._step(TensorDict(action=torch.zeros(2, 2), batch_size=[2]))
    bad = torch.zeros(3, 2)
    bad[2, 0] = float("nan")
    with pytest.raises(ValueError, match="sub-env 2 must be finite"):
        env._step(TensorDict(action=bad, batch_size=[3]))
    with pytest.raises(ValueError, match="at least one seed"):
        BatchedPushTEnv([])


def test_evaluate_with_batched_env_equals_serial_env():
    """Deterministic planner: the evaluation result does not depend on how envs are batched."""
    torch.manual_seed(0)
    planner = HDPPolicy(None, Actor(20, 2, 0, down_dims=(8, 16), num_diffusion_steps=4), T_a=8)
    policy = EnvPolicy(planner, None).multistep()
    seeds = [100000, 100001, 100002, 100003]
    kw = dict(max_steps=24, num_envs=4, exploration=ExplorationType.DETERMINISTIC)
    serial = evaluate(policy, lambda s: PushTEnv(seed=s, max_steps=24), seeds, **kw)
    batched = evaluate(policy, lambda s: PushTEnv(seed=s, max_steps=24), seeds,
                       make_batched_env=lambda ss: BatchedPushTEnv(ss, max_steps=24), **kw)
    assert serial["per_seed"] == batched["per_seed"]
