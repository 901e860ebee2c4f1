"""The dataset's Normaliser as TorchRL env transforms: reset and step, actions, specs, Collector."""

import pytest
import torch
from tensordict import TensorDict
from tiny_hdp import tiny_planner
from torchrl.collectors import Collector
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_hdp.data import Normaliser

pytest.importorskip("pymunk")
from torchrl_hdp.envs.history import observation_history  # noqa: E402
from torchrl_hdp.envs.pusht import PushTEnv  # noqa: E402
from torchrl_hdp.eval import EnvPolicy  # noqa: E402

T_O, T_P, T_A = 2, 16, 8
LO, HI = 40.0, 480.0  # the fitted action range


def _normaliser() -> Normaliser:
    # observations: per-dim min/max of a real random rollout; actions: [LO, HI] in both dims
    torch.manual_seed(0)
    episode = PushTEnv(seed=3).rollout(40)
    actions = torch.linspace(LO, HI, 40)[:, None].expand(40, 2)
    return Normaliser().fit(
        TensorDict(observation=episode["observation"], action=actions, batch_size=[40])
    )


def _env(norm: Normaliser, seed: int = 0) -> TransformedEnv:
    return TransformedEnv(
        PushTEnv(seed=seed), Compose(norm.env_transforms(), observation_history(T_O))
    )


def test_reset_and_step_are_normalised_and_actions_denormalised_by_hand():
    norm = _normaliser()
    lo, hi = norm.obs_lo, norm.obs_lo + 2.0 / norm.obs_scale  # the fitted per-dim min / max
    env = TransformedEnv(PushTEnv(seed=0), norm.env_transforms())
    raw = PushTEnv(seed=0)
    td, td_raw = env.reset(), raw.reset()
    # min-max to [-1, 1], by hand: 2 (x - min) / (max - min) - 1
    expected = 2 * (td_raw["observation"] - lo) / (hi - lo) - 1
    torch.testing.assert_close(td["observation"], expected)
    assert td["normalised"].all()
    # the policy's action a_n reaches the env as min + (a_n + 1) (max - min) / 2
    a_n = torch.tensor([0.5, -0.25])
    a_env = torch.tensor([LO + 1.5 * (HI - LO) / 2, LO + 0.75 * (HI - LO) / 2])
    out = env.step(td.set("action", a_n))
    out_raw = raw.step(td_raw.set("action", a_env))
    torch.testing.assert_close(out["action"], a_n)  # the rollout keeps the policy's units
    torch.testing.assert_close(
        out["next", "observation"], 2 * (out_raw["next", "observation"] - lo) / (hi - lo) - 1
    )
    assert out["next", "normalised"].all()
    # the action spec the policy sees is the env's [0, 512] box in normalised units
    space = env.action_spec.space
    torch.testing.assert_close(space.low, torch.full((2,), 2 * (0 - LO) / (HI - LO) - 1))
    torch.testing.assert_close(space.high, torch.full((2,), 2 * (512 - LO) / (HI - LO) - 1))
    check_env_specs(_env(norm), seed=0)


def test_policy_multistep_on_a_normalised_env_rollout_carries_the_plan():
    norm = _normaliser()
    env = _env(norm)
    with torch.no_grad():
        td = env.rollout(12, tiny_planner(T_O, T_P, T_A).multistep(), break_when_any_done=False)
    assert td["observation"].shape == (12, T_O, 20)
    assert td["action_plan"].shape == (12, T_P, 2) and torch.isfinite(td["action_plan"]).all()
    # the Actor's samples are clipped to [-1, 1]: what the env received is their de-normalised
    # value, inside the fitted range
    assert td["action"].abs().max() <= 1.0
    env_action = norm.denormalise_action(td["action"])
    assert ((env_action >= LO - 1e-3) & (env_action <= HI + 1e-3)).all()


def test_the_buffer_normaliser_refuses_to_be_an_env_transform():
    # it would normalise step outputs only, and send actions in [-1, 1] to the env
    with pytest.raises(RuntimeError, match="env_transforms"):
        TransformedEnv(PushTEnv(seed=0), _normaliser()).reset()


def test_a_policy_on_a_raw_env_is_an_error_not_garbage():
    env = TransformedEnv(PushTEnv(seed=0), observation_history(T_O))
    with pytest.raises(RuntimeError, match="normalised"):
        env.rollout(3, tiny_planner(T_O, T_P, T_A).multistep())
    # EnvPolicy normalises itself: on an env that already normalises it refuses too
    policy = EnvPolicy(tiny_planner(T_O, T_P, T_A), _normaliser())
    with pytest.raises(RuntimeError, match="already normalises"):
        _env(_normaliser()).rollout(3, policy.multistep())


def test_collector_with_normalising_transforms_and_multistep():
    norm = _normaliser()
    collector = Collector(
        lambda: _env(norm),
        tiny_planner(T_O, T_P, T_A).multistep(),
        frames_per_batch=16,
        total_frames=32,
    )
    batches = []
    for batch in collector:
        batches.append(batch.clone())
    collector.shutdown()
    assert len(batches) == 2
    td = torch.cat(batches)
    assert td.numel() == 32
    assert td["normalised"].all() and td["next", "normalised"].all()
    # the observations are normalised: their agent xy (dims 18, 19) maps back to the raw
    # agent_pos entry, which the transforms leave in pixels
    raw = norm.denormalise_observation(td["observation"][:, -1])
    torch.testing.assert_close(raw[:, 18:20], td["agent_pos"], rtol=0, atol=1e-3)
    assert not torch.allclose(td["observation"][:, -1, 18:20], td["agent_pos"])
    # every step holds the plan; the plan is re-made every T_a steps across batches
    for key in ("action_plan", "guider_contact", "objective_contact"):
        assert torch.isfinite(td[key]).all(), key
    fresh = td["replanned"].reshape(-1)
    assert fresh.nonzero().flatten().tolist() == [0, 8, 16, 24]
