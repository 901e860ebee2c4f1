"""Replay-buffer transforms and HDP tuples, checked against a slow reference indexing."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_hdp.data import ActionNoise, PhasedContacts, make_replay_buffer
from torchrl_hdp.data.contacts import phased_objective_contacts

TH = dict(T_r=3, R=10.0, tau_l=0.5, tau_r=0.1, tau_f=0.3)


def make_episode(n, seed, obs_dim=5, act_dim=2, point_cloud=False):
    g = torch.Generator().manual_seed(seed)
    flags = torch.zeros(n, 1, dtype=torch.bool)
    flags[n // 4 : n // 2] = True
    obj = torch.zeros(n, 3)
    obj[n // 3 :, 0] = 1.0
    td = TensorDict(
        observation=torch.randn(n, obs_dim, generator=g),
        action=torch.randn(n, act_dim, generator=g),
        fingers=torch.randn(n, 1, 2, generator=g),
        in_contact=flags,
        object_pose=obj,
        batch_size=[n],
    )
    if point_cloud:
        td["point_cloud"] = torch.randn(n, 4, 3, generator=g)
    return td


def reference_tuple(ep, t, T_o, T_p, T_r):
    """The obvious way: loop over window positions, clamp each frame to the episode."""
    n = ep.shape[0]

    def frame(i):
        return min(max(i, 0), n - 1)

    obs = torch.stack([ep["observation"][frame(t - T_o + 1 + k)] for k in range(T_o)])
    act = torch.stack([ep["action"][frame(t - T_o + 1 + k)] for k in range(T_p)])
    nobs = torch.stack([ep["observation"][frame(t + T_r - T_o + 1 + k)] for k in range(T_o)])
    nact = torch.stack([ep["action"][frame(t + T_r - T_o + 1 + k)] for k in range(T_p)])
    return obs, act, nobs, nact


@pytest.mark.parametrize("storage", ["tensor", "memmap"])
def test_batch_matches_reference_indexing(storage, tmp_path):
    T_o, T_p, T_r = 2, 6, 3
    eps = [make_episode(n, s, point_cloud=True) for s, n in enumerate([9, 3, 14, 1])]
    rb = make_replay_buffer(
        eps,
        T_o=T_o,
        T_p=T_p,
        T_r=T_r,
        batch_size=64,
        storage=storage,
        scratch_dir=str(tmp_path / "rb") if storage == "memmap" else None,
        transforms=[PhasedContacts(**TH)],
        seed=0,
    )
    batch = rb.sample()
    assert batch.shape == (64,)
    assert batch["observation"].shape == (64, T_o, 5)
    assert batch["point_cloud"].shape == (64, T_o, 4, 3)
    assert batch["action"].shape == (64, T_p, 2)
    assert batch["next", "action"].shape == (64, T_p, 2)
    assert batch["next", "reward"].shape == batch["next", "reached"].shape == (64, 1)
    # the macro-transition label has its own key: TorchRL's done is never written
    assert ("next", "done") not in batch.keys(True)
    assert batch["objective_contact"].shape == batch["next", "objective_contact"].shape == (64, 3)
    labels = [
        phased_objective_contacts(
            e["fingers"].numpy(), e["in_contact"].numpy(), e["object_pose"].numpy(), **TH
        )
        for e in eps
    ]
    for b in range(64):
        e, t = int(batch["episode"][b]), int(batch["step"][b])
        obs, act, nobs, nact = reference_tuple(eps[e], t, T_o, T_p, T_r)
        torch.testing.assert_close(batch["observation"][b], obs)
        torch.testing.assert_close(batch["action"][b], act)
        torch.testing.assert_close(batch["next", "observation"][b], nobs)
        torch.testing.assert_close(batch["next", "action"][b], nact)
        n = eps[e].shape[0]
        pc = torch.stack([eps[e]["point_cloud"][min(max(t - 1 + k, 0), n - 1)] for k in range(2)])
        torch.testing.assert_close(batch["point_cloud"][b], pc)
        lab = labels[e]
        np.testing.assert_allclose(batch["objective_contact"][b].numpy(), lab.objective_contact[t])
        np.testing.assert_allclose(
            batch["next", "objective_contact"][b].numpy(), lab.next_objective_contact[t]
        )
        assert batch["next", "reward"][b, 0].item() == lab.reward[t]
        assert batch["next", "reached"][b, 0].item() == lab.done[t]
    # all anchors are reachable, including episode edges and the 1-step episode
    seen = set()
    for _ in range(20):
        s = rb.sample()
        seen |= set(zip(s["episode"].tolist(), s["step"].tolist()))
    assert (3, 0) in seen and (0, 0) in seen and (2, 13) in seen


def test_seeded_and_prefetch():
    eps = [make_episode(12, 0), make_episode(7, 1)]
    kw = dict(T_o=2, T_p=4, T_r=2, batch_size=8, storage="tensor")
    a = make_replay_buffer(eps, seed=3, **kw).sample()
    b = make_replay_buffer(eps, seed=3, **kw).sample()
    torch.testing.assert_close(a["observation"], b["observation"])
    rb = make_replay_buffer(eps, seed=3, prefetch=2, **kw)
    for _ in range(4):
        s = rb.sample()
        assert s["action"].shape == (8, 4, 2)


def test_phased_contacts_transform_splits_episodes():
    eps = [make_episode(10, 0), make_episode(6, 1)]
    both = torch.cat([e.clone() for e in eps], 0)
    both["episode"] = torch.tensor([0] * 10 + [1] * 6)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(16))
    rb.append_transform(PhasedContacts(**TH))
    rb.extend(both)
    stored = rb[:]
    for e, sl in zip(eps, [slice(0, 10), slice(10, 16)]):
        lab = phased_objective_contacts(
            e["fingers"].numpy(), e["in_contact"].numpy(), e["object_pose"].numpy(), **TH
        )
        np.testing.assert_allclose(stored["objective_contact"][sl].numpy(), lab.objective_contact)
        np.testing.assert_allclose(stored["next", "reward"][sl, 0].numpy(), lab.reward)
    bad = eps[0].exclude("in_contact")
    rb2 = TensorDictReplayBuffer(storage=LazyTensorStorage(16))
    rb2.append_transform(PhasedContacts(**TH))
    with pytest.raises(KeyError, match="in_contact"):
        rb2.extend(bad)


def _noise_batch(b=4000, act_dim=2):
    return TensorDict(
        action=torch.zeros(b, 16, act_dim),
        next=TensorDict(reward=torch.full((b, 1), 10.0), batch_size=[b]),
        batch_size=[b],
    )


def _normal_cdf(x: float) -> float:
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def test_action_noise_levels_and_critic_only_keys():
    t = ActionNoise(tau_n1=-0.05, tau_n2=0.05, seed=0)
    out = t(_noise_batch())
    lv = out["noise_level"][:, 0]
    frac = torch.bincount(lv, minlength=3).float() / lv.numel()
    torch.testing.assert_close(frac, torch.tensor([0.5, 0.25, 0.25]), atol=0.03, rtol=0)
    a = out["noised_action"].abs().flatten(1).amax(1)
    assert torch.all(a[lv == 0] == 0)
    assert torch.all(a[lv == 1] <= 0.05) and torch.all(a[lv == 1] > 0)
    assert a[lv == 2].mean() > 1.0  # N(0, 1) over 32 entries
    # the clean action, the reward and TorchRL's done are untouched: eq. 433's target 0 is
    # the critic's job (it reads noise_level), so the Actor and Guider never see the noise
    assert torch.all(out["action"] == 0)
    assert torch.all(out["next", "reward"] == 10)
    assert ("next", "done") not in out.keys(True)
    # seeded
    again = ActionNoise(tau_n1=-0.05, tau_n2=0.05, seed=0)(_noise_batch())
    torch.testing.assert_close(again["noised_action"], out["noised_action"])
    with pytest.raises(ValueError):
        ActionNoise(tau_n1=0.1, tau_n2=-0.1)
    with pytest.raises(ValueError, match="reading"):
        ActionNoise(tau_n1=-0.1, tau_n2=0.1, reading="both")


@pytest.mark.parametrize("reading", ["official", "paper"])
def test_action_noise_readings_match_eq_431(reading):
    """Eq. 431 read two ways. official: 50 % clean / 25 % minor / 25 % major, N(0, μ) with μ a
    standard deviation; paper: P in {0, 1} with equal probability (no clean share), μ a
    variance. The clip is wide here, so the minor noise's std is the unclipped σ₁."""
    mu1, mu2 = 0.04, 0.25
    t = ActionNoise(tau_n1=-10.0, tau_n2=10.0, mu1=mu1, mu2=mu2, reading=reading, seed=3)
    out = t(_noise_batch(20000))
    lv = out["noise_level"][:, 0]
    frac = torch.bincount(lv, minlength=3).float() / lv.numel()
    shares = [0.5, 0.25, 0.25] if reading == "official" else [0.0, 0.5, 0.5]
    torch.testing.assert_close(frac, torch.tensor(shares), atol=0.015, rtol=0)
    sigma1, sigma2 = (mu1, mu2) if reading == "official" else (math.sqrt(mu1), math.sqrt(mu2))
    noise = out["noised_action"]
    assert abs(noise[lv == 1].std().item() - sigma1) / sigma1 < 0.02
    assert abs(noise[lv == 2].std().item() - sigma2) / sigma2 < 0.02
    assert abs(noise[lv == 1].mean().item()) < 0.01 and abs(noise[lv == 2].mean().item()) < 0.02


def test_action_noise_clips_each_dimension_with_its_own_bound():
    """Per-dimension bounds: each dimension's minor noise stays in its own [lo, hi], and the
    share of clipped entries is P(|σz| ≥ τ_d) = 2 (1 − Φ(τ_d / σ)) for that dimension."""
    tau = torch.tensor([0.02, 0.1, 0.3])
    t = ActionNoise(tau_n1=-tau, tau_n2=tau, mu1=0.1, seed=4)
    out = t(_noise_batch(12000, act_dim=3))
    minor = out["noised_action"][out["noise_level"][:, 0] == 1]  # (n, 16, 3)
    for d in range(3):
        x = minor[..., d]
        assert x.abs().max().item() <= tau[d].item() + 1e-7
        clipped = (x.abs() >= tau[d] - 1e-7).float().mean().item()
        expected = 2 * (1 - _normal_cdf(tau[d].item() / 0.1))
        assert abs(clipped - expected) < 0.01, (d, clipped, expected)


def test_action_noise_in_replay_buffer():
    """On the buffer, ActionNoise adds the critic's entries and changes nothing else: the
    batch equals the same sampler's batch without it."""
    eps = [make_episode(12, 0)]
    kw = dict(T_o=2, T_p=4, T_r=3, batch_size=32, storage="tensor", seed=0)
    rb = make_replay_buffer(
        eps,
        **kw,
        transforms=[PhasedContacts(**TH), ActionNoise(tau_n1=-0.1, tau_n2=0.1, seed=1)],
    )
    clean = make_replay_buffer(eps, **kw, transforms=[PhasedContacts(**TH)])
    s, c = rb.sample(), clean.sample()
    assert s["noise_level"].shape == (32, 1)
    assert (s.exclude("noised_action", "noise_level") == c).all()
    noised = s["noise_level"][:, 0] > 0
    assert not torch.isclose(s["noised_action"], s["action"]).flatten(1).all(1)[noised].any()
    torch.testing.assert_close(s["noised_action"][~noised], s["action"][~noised])
