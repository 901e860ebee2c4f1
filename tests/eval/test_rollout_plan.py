"""Rollouts carry the plan: every step of a real Push-T rollout holds the plan and contacts."""

import pytest
import torch
from tiny_hdp import tiny_planner
from torchrl.envs import TransformedEnv

from torchrl_hdp.modules.policy import round_contact

pytest.importorskip("pymunk")
from torchrl_hdp.envs.history import observation_history  # noqa: E402
from torchrl_hdp.envs.pusht import PushTEnv  # noqa: E402
from torchrl_hdp.eval import EnvPolicy, evaluate  # noqa: E402

T_O, T_P, T_A = 2, 16, 8


def _check_every_step_holds_the_plan(td) -> None:
    n, steps = td.shape
    assert td["action_plan"].shape == (n, steps, T_P, 2)
    assert td["guider_contact"].shape == td["objective_contact"].shape == (n, steps, 3)
    for key in ("action_plan", "guider_contact", "objective_contact"):
        assert torch.isfinite(td[key]).all(), key
    # the Actor's contact is the hand-off of the Guider's sample (no prompt here)
    torch.testing.assert_close(td["objective_contact"], round_contact(td["guider_contact"]))
    fresh = td["replanned"].squeeze(-1)
    for i in range(n):
        plans = fresh[i].nonzero().flatten().tolist()
        assert plans[0] == 0
        for start, stop in zip(plans, plans[1:] + [steps]):
            # the plan in force is the same on every step it is executed, and the action sent
            # at step start + j is its prediction T_o - 1 + j (Diffusion Policy's indices)
            for key in ("action_plan", "guider_contact", "objective_contact"):
                v = td[key][i, start:stop]
                torch.testing.assert_close(v, v[:1].expand_as(v))
            j = torch.arange(stop - start)
            torch.testing.assert_close(
                td["action"][i, start:stop], td["action_plan"][i, start, T_O - 1 + j]
            )


def test_env_rollout_of_multistep_carries_the_plan_on_every_step():
    env = TransformedEnv(PushTEnv(seed=0), observation_history(T_O))
    with torch.no_grad():
        td = env.rollout(
            20, tiny_planner(T_O, T_P, T_A).multistep(require_normalised=False),
            break_when_any_done=False,
        )
    _check_every_step_holds_the_plan(td.unsqueeze(0))
    assert td["replanned"].squeeze(-1).nonzero().flatten().tolist() == [0, 8, 16]


def test_evaluate_returns_rollouts_that_carry_the_plan():
    # env 0 is truncated after 5 steps: it re-plans at its auto-reset, the others do not
    def make_env(seed):
        return PushTEnv(seed=seed, max_steps=5 if seed == 0 else 300)

    res = evaluate(
        EnvPolicy(tiny_planner(T_O, T_P, T_A), None).multistep(),
        make_env,
        [0, 1, 2],
        max_steps=12,
        num_envs=2,
        return_rollouts=True,
    )
    td = res["rollouts"]
    assert td.shape == (3, 12)  # two batches of envs (2 + 1), one row per seed
    assert [r["seed"] for r in res["per_seed"]] == [0, 1, 2]
    _check_every_step_holds_the_plan(td)
    assert td["replanned"][0].squeeze(-1).nonzero().flatten().tolist() == [0, 5, 10]
    assert td["replanned"][1].squeeze(-1).nonzero().flatten().tolist() == [0, 8]
    # the score is the rollout's: max reward up to the first done
    first = int(td["next", "done"][0].squeeze(-1).nonzero()[0])
    assert res["per_seed"][0]["score"] == pytest.approx(
        float(td["next", "reward"][0, : first + 1].max())
    )
    assert "rollouts" not in evaluate(
        EnvPolicy(tiny_planner(T_O, T_P, T_A), None).multistep(), make_env, [1], max_steps=4,
        num_envs=1,
    )
