"""``evaluate``'s ``episode_metrics`` hook on a real Push-T rollout: it sees each env's first
episode (the env's own length, not the rollout's), and its numbers land in that seed's row."""

import pytest
import torch

from torchrl_hdp import Actor, HDPPolicy

pytest.importorskip("pymunk")
from torchrl_hdp.envs.pusht import PushTEnv  # noqa: E402
from torchrl_hdp.eval import EnvPolicy, evaluate  # noqa: E402


def _policy():
    torch.manual_seed(0)
    return EnvPolicy(HDPPolicy(None, Actor(20, 2, 0, 2, 16, down_dims=(8, 16)), T_a=8),
                     None).multistep()


def _make_env(seed):  # seed 0's episode is truncated after 5 steps, then it auto-resets
    return PushTEnv(seed=seed, max_steps=5 if seed == 0 else 300)


def test_episode_metrics_see_the_first_episode_and_land_per_seed():
    seen = []

    def hook(ep):
        seen.append(ep)
        return {"steps_seen": ep.shape[0], "max_reward": float(ep["next", "reward"].max()),
                "start_agent": ep["observation"][0, -1, 18:20].tolist()}

    res = evaluate(_policy(), _make_env, [0, 1, 2], max_steps=9, num_envs=2, episode_metrics=hook,
                   return_rollouts=True)
    rows, td = res["per_seed"], res["rollouts"]
    assert len(seen) == 3
    # seed 0: the env's 5-step episode, not the 9-step rollout; the others: the whole rollout
    assert [r["steps_seen"] for r in rows] == [5, 9, 9]
    assert [r["length"] for r in rows] == [5, 9, 9]
    for i, r in enumerate(rows):
        assert r["max_reward"] == pytest.approx(r["score"])  # the episode's own max reward
        # the episode handed over starts at that seed's reset (its first observation)
        reset = PushTEnv(seed=r["seed"]).reset()["observation"][18:20]
        torch.testing.assert_close(torch.tensor(r["start_agent"]), reset)
        torch.testing.assert_close(seen[i]["next", "observation"],
                                   td[i, : r["length"]]["next", "observation"])


def test_episode_metrics_may_not_overwrite_evaluates_entries():
    with pytest.raises(ValueError, match=r"episode_metrics returned \['score'\]"):
        evaluate(_policy(), _make_env, [1], max_steps=2, num_envs=1,
                 episode_metrics=lambda ep: {"score": 1.0})
