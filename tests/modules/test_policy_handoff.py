"""The Guider → Actor hand-off (the authors' ``predict_subgoal``), against hand-computed values."""

import pytest
import torch
from tensordict import TensorDict

from torchrl_hdp import Actor, Guider, HDPPolicy
from torchrl_hdp.data import Normaliser
from torchrl_hdp.modules.policy import contact_layout, round_contact


def _planner(contact_dim: int, n_fingers: int | None = None, **kwargs) -> HDPPolicy:
    torch.manual_seed(0)
    guider = Guider(4, contact_dim, hidden_dims=(8,), num_diffusion_steps=2)
    actor = Actor(4, 2, contact_dim, down_dims=(8, 16))
    return HDPPolicy(guider, actor, T_a=4, n_fingers=n_fingers, **kwargs)


def _with_guider_sample(planner: HDPPolicy, sample: torch.Tensor, monkeypatch) -> list:
    """The Guider returns ``sample``; what the Actor reads as its contact is recorded."""
    seen = []
    monkeypatch.setattr(planner.guider, "sample_from", lambda td: (td.batch_size, sample.clone()))
    actor_sample = planner.actor.sample_from

    def record(td):
        seen.append(td.get(planner.actor.contact_key).clone())
        return actor_sample(td)

    monkeypatch.setattr(planner.actor, "sample_from", record)
    return seen


def test_layouts():
    assert contact_layout(3) == (1, 2)  # Push-T [x, y, flag]
    assert contact_layout(8) == (2, 3)  # [f1 xyz, f2 xyz, flag1, flag2]
    assert contact_layout(6, 2) == (2, 2)
    with pytest.raises(ValueError, match="n_fingers"):
        contact_layout(6)
    with pytest.raises(ValueError, match="F\\*D"):
        contact_layout(7, 2)


def test_pusht_rounding_and_masking_by_hand(monkeypatch):
    planner = _planner(3)
    sample = torch.tensor(
        [
            [0.4, -0.3, 0.62],  # flag 0.62 -> 1: position kept
            [0.4, -0.3, 0.38],  # flag 0.38 -> 0: position zeroed
            [-0.9, 0.7, 1.3],  # above 1 -> 1
            [-0.9, 0.7, -0.2],  # below 0 -> 0
            [0.1, 0.2, 0.5],
        ]
    )  # exactly 0.5 -> 0 (torch.round(0.5) == 0)
    expected = torch.tensor(
        [[0.4, -0.3, 1.0], [0.0, 0.0, 0.0], [-0.9, 0.7, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    )
    seen = _with_guider_sample(planner, sample, monkeypatch)
    out = planner(TensorDict(observation=torch.randn(5, 2, 4), batch_size=[5]))
    torch.testing.assert_close(seen[0], expected)
    torch.testing.assert_close(out["objective_contact"], expected)
    torch.testing.assert_close(out["guider_contact"], sample)  # the raw sample is kept


def test_gripper_rounding_masks_each_finger_by_its_own_flag(monkeypatch):
    planner = _planner(8)
    sample = torch.tensor(
        [[0.1, 0.2, 0.3, -0.4, -0.5, -0.6, 0.9, 0.2], [0.1, 0.2, 0.3, -0.4, -0.5, -0.6, 0.3, 0.7]]
    )
    expected = torch.tensor(
        [[0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, -0.4, -0.5, -0.6, 0.0, 1.0]]
    )
    seen = _with_guider_sample(planner, sample, monkeypatch)
    planner(TensorDict(observation=torch.randn(2, 2, 4), batch_size=[2]))
    torch.testing.assert_close(seen[0], expected)


def test_off_switch_hands_over_the_raw_sample(monkeypatch):
    planner = _planner(3, round_contacts=False)
    sample = torch.tensor([[0.4, -0.3, 0.38]])
    seen = _with_guider_sample(planner, sample, monkeypatch)
    planner(TensorDict(observation=torch.randn(1, 2, 4), batch_size=[1]))
    torch.testing.assert_close(seen[0], sample)


def test_prompts_keep_their_own_flags(monkeypatch):
    planner = _planner(3)
    sample = torch.tensor([[0.4, -0.3, 0.38], [0.4, -0.3, 0.38]])
    prompt = torch.tensor([[0.2, 0.1, 0.6], [float("nan")] * 3])
    seen = _with_guider_sample(planner, sample, monkeypatch)
    planner(TensorDict(observation=torch.randn(2, 2, 4), prompt=prompt, batch_size=[2]))
    # row 0: the prompt as given (flag 0.6 not rounded); row 1: the rounded Guider sample
    torch.testing.assert_close(seen[0], torch.tensor([[0.2, 0.1, 0.6], [0.0, 0.0, 0.0]]))


def test_zero_is_the_normalised_no_contact_label(monkeypatch):
    # Push-T: contacts normalised like the agent's xy (obs dims 0, 1), range [0, 512] -> [-1, 1]
    obs = torch.tensor([[0.0, 0.0, 5.0, 5.0], [512.0, 512.0, 6.0, 6.0]])
    norm = Normaliser(n_fingers=1, contact_obs_dims=[0, 1]).fit(
        TensorDict(observation=obs, action=obs[:, :2], batch_size=[2])
    )
    labels = torch.tensor(
        [
            [0.0, 0.0, 0.0],  # no contact: raw position 0
            [256.0, 128.0, 1.0],  # (256, 128) -> (0, -0.5) by hand
            [0.0, 0.0, 1.0],
        ]
    )  # a real contact at raw 0 -> -1
    trained_on = norm.normalise_contact(labels)
    torch.testing.assert_close(
        trained_on, torch.tensor([[0.0, 0.0, 0.0], [0.0, -0.5, 1.0], [-1.0, -1.0, 1.0]])
    )
    # the Actor saw (0, 0, 0) for "no contact": not (-1, -1, 0), the normalised raw 0
    planner = _planner(3)
    sample = torch.tensor([[0.07, -0.12, 0.21], [0.02, -0.47, 0.93], [-0.98, -1.03, 0.66]])
    seen = _with_guider_sample(planner, sample, monkeypatch)
    planner(TensorDict(observation=torch.randn(3, 2, 4), batch_size=[3]))
    torch.testing.assert_close(seen[0][0], trained_on[0])
    torch.testing.assert_close(seen[0][:, 2], trained_on[:, 2])
    # and the hand-off maps back to the raw label in env units
    torch.testing.assert_close(norm.normalise_contact(seen[0], inverse=True)[0], labels[0])


def test_round_contact_matches_the_authors_formula():
    # predict_subgoal: flags = round(flags); position_i *= flag_i (for flags in [0, 1])
    torch.manual_seed(0)
    c = torch.rand(64, 8)
    flags = torch.round(c[:, 6:])
    pos = c[:, :6].reshape(64, 2, 3) * flags[:, :, None]
    torch.testing.assert_close(round_contact(c), torch.cat([pos.reshape(64, 6), flags], -1))


def test_recipe_config_reaches_the_planner():
    from types import SimpleNamespace

    from torchrl_hdp.recipe import INFERENCE_KEYS, compose, make_planner

    assert compose("pusht", "hdp", "smoke").model.round_contacts is True
    cfg = compose("pusht", "hdp", "smoke", ["model.round_contacts=false"])
    planner = _planner(3)
    trainer = SimpleNamespace(ema_guider=planner.guider, ema_actor=planner.actor)
    policy = make_planner(
        trainer, None, 4, n_fingers=cfg.task.n_fingers, round_contacts=cfg.model.round_contacts
    )
    assert policy.planner.round_contacts is False
    assert "round_contacts" in INFERENCE_KEYS  # not in a checkpoint's signature: old runs resume


def test_guider_samples_hand_over_the_medoid(monkeypatch):
    """k = 4 samples per observation (rows i * n + j: sample i of observation j). Observation 0:
    three flagged samples near (0.5, 0.5) and one with flag 0.2 (handed over as (0, 0, 0)); by hand
    the summed distances are 1.2647, 1.2814, 1.2650, 3.6745: sample 0 is the medoid.
    Observation 1: samples 1-3 unflagged (all (0, 0, 0) once rounded), sample 0 flagged: the
    medoid is sample 1, the first of the three identical ones, handed over as (0, 0, 0)."""
    planner = _planner(3, guider_samples=4)
    obs0 = [[0.5, 0.5, 1.0], [0.52, 0.5, 1.0], [0.5, 0.48, 1.0], [-0.9, 0.1, 0.2]]
    obs1 = [[0.3, -0.3, 0.9], [0.1, 0.2, 0.1], [0.4, 0.1, 0.3], [-0.2, 0.6, 0.0]]
    sample = torch.tensor([row for pair in zip(obs0, obs1) for row in pair])  # (k * n, 3)
    seen = _with_guider_sample(planner, sample, monkeypatch)
    out = planner(TensorDict({"observation": torch.zeros(2, 2, 4)}, [2]))
    assert seen[0].tolist() == [[0.5, 0.5, 1.0], [0.0, 0.0, 0.0]]
    assert torch.allclose(out["guider_contact"], torch.tensor([[0.5, 0.5, 1.0], [0.1, 0.2, 0.1]]))
    with pytest.raises(ValueError, match="guider_samples"):
        _planner(3, guider_samples=0)
