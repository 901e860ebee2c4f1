"""Oracle contacts: the demonstrator's next push start replaces the Guider's contact at each plan.

Physics tests here construct their states (``reset_state``) and assert properties that hold for
any trajectory (where a contact lies relative to the T, what the Actor was handed), never one
seed's chaotic outcome.
"""

import pytest
import torch
from shapely.geometry import Point
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hdp import Actor, Guider, HDPPolicy
from torchrl_hdp.envs.history import observation_history
from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.envs.pusht_sim import AGENT_RADIUS, t_polygon
from torchrl_hdp.eval import EnvPolicy, evaluate
from torchrl_hdp.eval.oracle import ContactProbe, PushTOracle


def _planner(with_guider=True):
    torch.manual_seed(0)
    guider = Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=2) if with_guider else None
    return HDPPolicy(guider, Actor(20, 2, 3 if with_guider else 0, down_dims=(8, 16)), T_a=4)


@pytest.mark.parametrize("seed", range(5))
def test_a_fresh_push_starts_just_off_the_t(seed):
    """Agent far from the T: the contact is a pre-push point, 3 px beyond the agent's radius from
    the T's outline (the demonstrator's _PRE = 15 + 3 px), flagged."""
    oracle = PushTOracle(EnvPolicy(_planner(), None), seed=seed, n_candidates=16)
    pose = [256.0, 280.0, 0.7]
    x, y, flag = oracle.contact([60.0, 60.0], pose)
    assert flag == 1.0
    gap = t_polygon(pose).distance(Point(x, y))
    assert AGENT_RADIUS + 3.0 - 1.0 <= gap <= AGENT_RADIUS + 3.0 + 1.0


def test_the_actor_is_handed_the_oracle_contact():
    oracle = PushTOracle(EnvPolicy(_planner(), None), n_candidates=16)
    env = TransformedEnv(PushTEnv(), observation_history(2))
    td = env.reset(reset_state=[60.0, 60.0, 256.0, 280.0, 0.7])
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        out = oracle(td.clone())
    # the Actor's contact is the oracle's, the Guider's own prediction is kept apart
    torch.testing.assert_close(out["objective_contact"], torch.tensor(oracle.contacts[0]))
    assert not torch.allclose(out["guider_contact"], out["objective_contact"])


def test_the_oracle_plans_once_per_chunk():
    oracle = PushTOracle(EnvPolicy(_planner(), None), n_candidates=16)
    env = TransformedEnv(PushTEnv(), observation_history(2))
    start = env.reset(reset_state=[60.0, 60.0, 256.0, 280.0, 0.7])
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        env.rollout(9, oracle.multistep(), auto_reset=False, tensordict=start)
    assert len(oracle.contacts) == 3  # plans at steps 0, 4 and 8 (T_a = 4)


def test_every_step_of_a_rollout_carries_the_oracle_contact_in_force():
    oracle = PushTOracle(EnvPolicy(_planner(), None), n_candidates=16)
    env = TransformedEnv(PushTEnv(), observation_history(2))
    start = env.reset(reset_state=[60.0, 60.0, 256.0, 280.0, 0.7])
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        td = env.rollout(9, oracle.multistep(), auto_reset=False, tensordict=start)
    for step in range(9):  # the plan of step 4k holds for steps 4k .. 4k + 3
        expected = torch.tensor(oracle.contacts[step // 4])
        torch.testing.assert_close(td["objective_contact"][step], expected)
    assert not torch.allclose(td["guider_contact"][0], td["objective_contact"][0])


@pytest.mark.parametrize("seed", range(3))
def test_choose_among_hands_over_the_flagged_draw_nearest_the_oracle(seed):
    torch.manual_seed(seed)
    oracle = PushTOracle(EnvPolicy(_planner(), None), seed=seed, n_candidates=16, choose_among=6)
    env = TransformedEnv(PushTEnv(), observation_history(2))
    td = env.reset(reset_state=[60.0, 60.0, 256.0, 280.0, 0.7])
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        out = oracle(td.clone())
    draws, (ox, oy, _) = oracle.draws[0], oracle.contacts[0]
    assert len(draws) == 6
    for x, y, flag in draws:  # the handed-over form: flags in {0, 1}, unflagged at the origin
        assert flag in (0.0, 1.0) and (flag == 1.0 or (x, y) == (0.0, 0.0))
    flagged = [d for d in draws if d[2] == 1.0]
    # by hand: the flagged draw with the least Euclidean distance, else the first draw
    expected = (min(flagged, key=lambda d: ((d[0] - ox) ** 2 + (d[1] - oy) ** 2) ** 0.5)
                if flagged else draws[0])
    assert oracle.chosen[0] == pytest.approx(expected)
    torch.testing.assert_close(out["objective_contact"], torch.tensor(expected))


def test_choose_among_rejects_a_negative_count():
    with pytest.raises(ValueError, match="choose_among"):
        PushTOracle(EnvPolicy(_planner(), None), choose_among=-1)


def test_a_planner_without_a_guider_is_refused():
    with pytest.raises(ValueError, match="Guider"):
        PushTOracle(EnvPolicy(_planner(with_guider=False), None))


def test_probe_leaves_the_rollout_unchanged():
    torch.manual_seed(0)
    planner = HDPPolicy(Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=2),
                        Actor(20, 2, 3, down_dims=(8, 16)), T_a=8)
    policy = EnvPolicy(planner, None)

    def run(actor):
        res = evaluate(actor, lambda s: PushTEnv(seed=s), [3, 4], max_steps=20, num_envs=2,
                       return_rollouts=True)
        return res["rollouts"]["action"]

    probe = ContactProbe(policy, n_candidates=4)
    assert torch.equal(run(policy.multistep()), run(probe.multistep()))
    rows = probe.stacked()
    # 20 steps at T_a = 8: plans at steps 0, 8, 16, for each of the 2 envs
    assert rows["oracle"].shape == (6, 3) and bool((rows["oracle"][:, 2] == 1).all())
    assert rows["obs"].shape == (6, 2, 20)


def test_probe_records_the_contacts_the_policy_handed_over_and_the_oracle_would_have():
    probe = ContactProbe(EnvPolicy(_planner(), None), n_candidates=16)
    plain = PushTOracle(EnvPolicy(_planner(), None), n_candidates=16)  # same seed: same draws
    env = TransformedEnv(PushTEnv(), observation_history(2))
    td = env.reset(reset_state=[60.0, 60.0, 256.0, 280.0, 0.7])
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        out = probe(td.clone())
    rows = probe.stacked()
    torch.testing.assert_close(rows["oracle"][0], torch.tensor(plain.contact([60.0, 60.0],
                                                                         [256.0, 280.0, 0.7])))
    # nothing handed over: the Actor's contact is the Guider's rounded sample, not the oracle's
    torch.testing.assert_close(rows["guider"], out["objective_contact"].reshape(1, 3))
    torch.testing.assert_close(rows["raw"], out["guider_contact"].reshape(1, 3))
    assert not torch.allclose(rows["guider"], rows["oracle"])


def test_docstring_examples():
    import doctest

    from torchrl_hdp.eval import oracle

    result = doctest.testmod(oracle, extraglobs={"torch": torch}, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
