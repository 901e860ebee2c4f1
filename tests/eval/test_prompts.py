"""Prompt guidance: validation, the queue's advancement (by hand), prompts steering a planner."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from prompt_helpers import START, toy_batch, trained_toy_policy
from tensordict import TensorDict
from torchrl.envs import SerialEnv, TransformedEnv

from torchrl_hdp.envs.history import observation_history
from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.eval import evaluate
from torchrl_hdp.eval.prompts import PromptedPolicy, PromptQueue, as_prompts
from torchrl_hdp.modules.policy import round_contact

NAN = float("nan")


# ---------------------------------------------------------------- validation
def test_as_prompts_forms():
    assert as_prompts([10, 20]).tolist() == [[10.0, 20.0, 1.0]]
    assert as_prompts([[10, 20], [30, 40, 1]]).tolist() == [[10, 20, 1], [30, 40, 1]]
    assert as_prompts(torch.tensor([[1.0, 2.0, 1.0]])).dtype == torch.float32
    assert as_prompts([np.int64(3), np.float32(4)]).tolist() == [[3.0, 4.0, 1.0]]
    assert as_prompts([np.array([1, 2]), (3, 4, 1)]).tolist() == [[1, 2, 1], [3, 4, 1]]
    two = as_prompts([1, 2, 3, 4, 0, 1], n_fingers=2, workspace=None)
    assert two.tolist() == [[0.0, 0.0, 3.0, 4.0, 0.0, 1.0]]  # unflagged finger zeroed


@pytest.mark.parametrize("bad, words", [
    ([1.0, 2.0, 3.0, 4.0], ["[x, y] or [x, y, flag]", "(4,)"]),
    ([[1.0, 2.0]] * 2 + [[[1.0]]], ["[x, y] or [x, y, flag]"]),
    ([600.0, 20.0], ["[600, 20, 1]", "outside the workspace", "x in [0, 512]"]),
    ([20.0, -1.0], ["[20, -1, 1]", "outside the workspace", "y in [0, 512]"]),
    ([NAN, 20.0], ["[nan, 20, 1]", "not finite"]),
    ([10.0, 20.0, 0.5], ["flags", "0 or 1"]),
    ([10.0, 20.0, 0.0], ["at least one finger flagged"]),
    ("left", ["must be numbers"]),
    ([], ["shape"]),
])
def test_as_prompts_errors_name_value_and_form(bad, words):
    with pytest.raises(ValueError) as err:
        as_prompts(bad)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_queue_rejects_a_bad_prompt_without_changing_the_queue():
    q = PromptQueue()
    q.push([100, 100])
    with pytest.raises(ValueError, match="outside the workspace"):
        q.push([[200, 200], [900, 100]])
    assert q.pending() == [1]
    with pytest.raises(IndexError, match="serves 1 envs"):
        q.push([1, 1], env=3)


# ---------------------------------------------------------------- advancement by hand
def _step(q: PromptQueue, fingers: list[tuple[float, float]]) -> TensorDict:
    td = TensorDict(fingers=torch.tensor(fingers, dtype=torch.float32).view(-1, 1, 2),
                    batch_size=[len(fingers)])
    return q(td)


def test_queue_advances_within_tau_f_and_then_hands_back_to_the_guider():
    q = PromptQueue(num_envs=1, tau_f=7.5)
    q.push([[100, 100], [200, 100], [200, 200]])
    # finger path and the expected active prompt after each step, worked out by hand:
    # 8.0 px from (100, 100) is not within 7.5; 7.0 px is; (200, 100) and (200, 200) follow
    path = [(0, 0), (108, 100), (100, 107), (150, 100), (195, 105), (200, 192.6), (200, 300)]
    hand = [(100, 100), (100, 100), (200, 100), (200, 100), (200, 200), None, None]
    reached = [False, False, True, False, True, True, False]
    changed = [True, False, True, False, True, True, False]
    for p, want, r, c in zip(path, hand, reached, changed):
        out = _step(q, [p])
        got = out["prompt"][0]
        if want is None:
            assert torch.isnan(got).all()
        else:
            assert got.tolist() == [*want, 1.0], (p, got)
        assert bool(out["prompt_reached"]) is r, p
        assert bool(out["prompt_changed"]) is c, p
    assert q.pending() == [0]
    assert out["prompts_pending"].item() == 0


def test_two_prompts_reached_at_once_both_pop():
    q = PromptQueue()
    q.push([[100, 100], [103, 100], [300, 300]])
    out = _step(q, [(101, 100)])
    assert out["prompt"][0].tolist() == [300.0, 300.0, 1.0]
    assert out["prompts_pending"].item() == 1


def test_one_queue_per_env():
    q = PromptQueue(num_envs=3)
    q.push([50, 50], env=0)
    q.push([[60, 60], [70, 70]], env=[1, 2])
    q.clear(env=2)
    out = _step(q, [(50, 52), (0, 0), (60, 60)])
    assert torch.isnan(out["prompt"][0]).all()  # env 0 reached its prompt
    assert out["prompt"][1].tolist() == [60.0, 60.0, 1.0]  # env 1 has not
    assert torch.isnan(out["prompt"][2]).all()  # env 2 was cleared
    assert out["prompt_reached"].flatten().tolist() == [True, False, False]
    assert q.pending() == [0, 2, 0]
    with pytest.raises(ValueError, match="num_envs=2"):
        _step(q, [(0, 0), (0, 0)])


def test_two_finger_prompt_needs_every_flagged_finger():
    q = PromptQueue(n_fingers=2, dim=3, workspace=None, tau_f=1.0)
    q.push([0, 0, 0, 5, 5, 5, 1, 1])
    td = TensorDict(fingers=torch.tensor([[[0.0, 0.0, 0.5], [9.0, 9.0, 9.0]]]), batch_size=[1])
    assert not q(td)["prompt_reached"].item()
    td["fingers"][0, 1] = torch.tensor([5.0, 5.0, 4.2])
    assert q(td)["prompt_reached"].item()


# ---------------------------------------------------------------- prompts steer a planner
@pytest.fixture(scope="module")
def toy():
    return trained_toy_policy()


def test_prompted_plan_ends_nearer_the_prompt(toy):
    torch.manual_seed(0)
    td = toy_batch(64, torch.Generator().manual_seed(7))
    target = td["objective_contact"][:, :2]
    with torch.no_grad():
        free = toy(td.select("observation").clone())
        prompted = toy(td.select("observation").clone().set("prompt", td["objective_contact"]))
    d_free = (free["action_plan"][:, -1] - target).norm(dim=-1)
    d_prompt = (prompted["action_plan"][:, -1] - target).norm(dim=-1)
    assert (d_prompt < d_free).float().mean() > 0.8
    assert d_prompt.median() < 0.5 * d_free.median()
    # both contacts are in the output: the Guider's own and the one used (= the prompt)
    assert torch.allclose(prompted["objective_contact"], td["objective_contact"], atol=1e-3)
    assert not torch.allclose(prompted["guider_contact"], td["objective_contact"], atol=1.0)


def _env(n: int, start=START):
    class Start(PushTEnv):
        def _reset(self, tensordict=None, **kwargs):
            return super()._reset(None, reset_state=list(start))

    return TransformedEnv(SerialEnv(n, [lambda: Start(max_steps=300)] * n),
                          observation_history(2))


#: the toy planner lands within ~30 px of its contact (Push-T's tau_f = 7.5 needs a real model)
TOY_TAU = 30.0


def test_rollout_goes_through_the_prompts_in_order_then_the_guider_takes_over(toy):
    torch.manual_seed(0)
    policy = PromptedPolicy(toy, PromptQueue(num_envs=2, tau_f=TOY_TAU))
    prompts = [[250.0, 100.0], [250.0, 200.0]]
    policy.queue.push(prompts, env=0)
    env = _env(2)
    with torch.no_grad():
        td = env.rollout(60, policy, break_when_any_done=False)
    env.close()
    agent = td["agent_pos"]  # (2, T, 2)
    d = [(agent[0] - torch.tensor(p)).norm(dim=-1) for p in prompts]
    first = [int(torch.nonzero(x <= TOY_TAU)[0]) if (x <= TOY_TAU).any() else None for x in d]
    assert first[0] is not None and first[1] is not None and first[0] < first[1], first
    # the queue's bookkeeping matches the positions: popped at the first step within tau_f
    popped = torch.nonzero(td["prompt_reached"][0].flatten()).flatten().tolist()
    assert popped == [first[0], first[1]]
    after = first[1] + 1
    assert torch.isnan(td["prompt"][0, after:]).all()
    assert td["prompt"][0, 0].tolist() == [*prompts[0], 1.0]
    # while prompted, the Actor's contact is the prompt, not the Guider's
    used, guess = td["objective_contact"][0, 1], td["guider_contact"][0, 1]
    assert used.tolist() == [*prompts[0], 1.0] and not torch.equal(used, guess)
    # once empty, the Guider's contact is used again (from the next plan on)
    late = td["replanned"][0, after:].flatten().nonzero().flatten()
    assert len(late) > 0
    t = after + int(late[0])
    # (rounded and masked: the hand-off; in env units as in the normalised space)
    assert torch.equal(td["objective_contact"][0, t], round_contact(td["guider_contact"][0, t]))
    # env 1 had no prompt: the Guider's contact was used throughout
    assert torch.isnan(td["prompt"][1]).all()
    assert torch.equal(td["objective_contact"][1], round_contact(td["guider_contact"][1]))


def test_a_new_prompt_replans_at_once(toy):
    torch.manual_seed(0)
    policy = PromptedPolicy(toy)
    env = _env(1)
    td = env.reset()
    steps = []
    with torch.no_grad():
        for t in range(12):
            if t == 3:
                policy.queue.push([400.0, 120.0])
            td = policy(td)
            steps.append(td.clone())
            td = env.step_and_maybe_reset(td)[1]
    env.close()
    replanned = [bool(s["replanned"].item()) for s in steps]
    assert replanned[:4] == [True, False, False, True]  # 3: fresh plan for the new prompt
    assert replanned[8:12] == [False, False, False, True]  # then every T_a = 8 steps
    frozen = PromptedPolicy(trained_toy_policy(), replan_on_change=False)
    assert not frozen.replan_on_change


def test_evaluate_takes_a_prompted_policy_batched(toy):
    torch.manual_seed(0)
    policy = PromptedPolicy(toy, PromptQueue(num_envs=None))
    res = evaluate(policy, lambda s: PushTEnv(seed=s), [0, 1, 2], max_steps=10, num_envs=3)
    assert len(res["per_seed"]) == 3 and policy.queue.num_envs == 3
    assert math.isfinite(res["score"])
