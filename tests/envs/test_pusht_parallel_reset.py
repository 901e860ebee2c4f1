"""``ParallelEnv(PushTEnv)`` honours ``reset_state`` (it is in the state spec), like SerialEnv."""

import functools

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

pytest.importorskip("pymunk")
from torchrl_hdp.envs.pusht import PushTEnv  # noqa: E402

SEEDS = (3, 4)
STATES = torch.tensor([[60.0, 60.0, 256.0, 256.0, 0.0], [450.0, 100.0, 200.0, 250.0, 1.0]])


def _make(seed: int):
    return functools.partial(PushTEnv, seed=seed, max_steps=3)


def _single_reset(**kwargs) -> TensorDict:
    return PushTEnv(seed=kwargs.pop("seed", 0)).reset(**kwargs)


def test_reset_state_is_in_the_state_spec():
    env = PushTEnv(seed=0)
    assert "reset_state" in env.state_spec.keys()
    for batched in (SerialEnv, ParallelEnv):  # specs and data agree, batched too
        b = batched(2, functools.partial(PushTEnv, seed=0))
        check_env_specs(b, seed=0)
        b.close()
    assert env.state_spec["reset_state"].shape == (5,)
    # every output carries zeros, "no state requested" (the agent cannot be at (0, 0)), so a
    # carried value never forces a state; episodes keep the same keys at every step
    td = env.reset()
    assert not td["reset_state"].any()
    out = env.rollout(3)
    assert not out["next", "reset_state"].any() and not out["reset_state"].any()


@pytest.mark.parametrize("cls", [ParallelEnv, SerialEnv])
def test_batched_env_honours_reset_state_then_keeps_seeding(cls):
    env = cls(2, [_make(s) for s in SEEDS])
    try:
        td = env.reset(TensorDict({"reset_state": STATES}, [2]))
        torch.testing.assert_close(td["agent_pos"], STATES[:, :2])
        for i in range(2):  # whatever convention sets the block, the single env's
            torch.testing.assert_close(
                td["block_pose"][i], _single_reset(reset_state=STATES[i])["block_pose"]
            )
        # a plain reset draws the next seed of each worker (a requested state used none)
        plain = env.reset()
        for i, s in enumerate(SEEDS):
            torch.testing.assert_close(plain["agent_pos"][i], _single_reset(seed=s)["agent_pos"])
        # an episode started from a state, truncated after 3 steps: the auto-reset is seeded
        td = env.reset(TensorDict({"reset_state": STATES}, [2]))
        out = env.rollout(5, auto_reset=False, tensordict=td, break_when_any_done=False)
        torch.testing.assert_close(out["agent_pos"][:, 0], STATES[:, :2])
        assert out["next", "truncated"][:, 2].all()
        for i, s in enumerate(SEEDS):
            first = PushTEnv(seed=s)
            first.reset()  # the plain reset above used seed s
            torch.testing.assert_close(out["agent_pos"][i, 3], first.reset()["agent_pos"])
    finally:
        env.close()
