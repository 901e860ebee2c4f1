"""benchmarks/bench_dagger.py: the oracle contact -> training label conversion, the contact
distances and the demo/on-policy mixing (the probe: tests/eval/test_oracle.py)."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from benchmarks import bench_dagger as dagger
from torchrl_hdp.data import Normaliser


def _pusht_like_normaliser() -> Normaliser:
    # agent x spans 100..300 and y 50..450 in the data: min-max to [-1, 1]
    obs = torch.tensor([[100.0, 50.0], [300.0, 450.0]])
    data = TensorDict(observation=obs, action=obs.clone(), batch_size=[2])
    return Normaliser(n_fingers=1, contact_obs_dims=[0, 1]).fit(data)


def test_oracle_contact_becomes_a_normalised_flagged_label():
    norm = _pusht_like_normaliser()
    label = dagger.oracle_label(torch.tensor([[150.0, 350.0, 1.0], [300.0, 50.0, 1.0]]), norm)
    # by hand: x (150 - 100) / 200 * 2 - 1 = -0.5, y (350 - 50) / 400 * 2 - 1 = 0.5
    assert label.flatten().tolist() == pytest.approx([-0.5, 0.5, 1.0, 1.0, -1.0, 1.0])


def test_an_unflagged_or_misshaped_oracle_contact_is_refused():
    norm = _pusht_like_normaliser()
    with pytest.raises(ValueError, match=r"flagged\); got flags \[0.0, 1.0\]"):
        dagger.oracle_label(torch.tensor([[1.0, 2.0, 0.0], [1.0, 2.0, 1.0]]), norm)
    with pytest.raises(ValueError, match=r"shape \(1, 2\)"):
        dagger.oracle_label(torch.tensor([[1.0, 2.0]]), norm)


def test_distances_count_only_flagged_guider_contacts():
    guider = torch.tensor([[6.0, 8.0, 1.0], [100.0, 100.0, 0.0], [0.0, 0.0, 1.0],
                           [30.0, 40.0, 1.0]])
    oracle = torch.tensor([[0.0, 0.0, 1.0]] * 4)
    out = dagger.contact_distances(guider, oracle)
    # flagged rows: distances 10, 0, 50 (the unflagged 141 px row is left out)
    assert out == {"n": 4, "flag_share": 0.75, "px_median": 10.0, "px_mean": 20.0}


def test_mixing_is_uniform_over_demo_windows_and_pairs():
    rb = ReplayBuffer(storage=LazyTensorStorage(30), batch_size=4000)
    rb.extend(TensorDict(observation=torch.zeros(30, 2, 3), objective_contact=torch.zeros(30, 3),
                         action=torch.full((30, 2), 7.0), batch_size=[30]))
    pairs = torch.arange(1.0, 11.0)  # pair i: observation window all i, label [i, i, 1]
    obs = pairs.view(10, 1, 1).expand(10, 2, 3).clone()
    lab = torch.stack([pairs, pairs, torch.ones(10)], -1)
    mix = dagger.MixedBuffer(rb, obs, lab, n_windows=30, seed=0)
    b = mix.sample()
    replaced = b["objective_contact"][:, 2] == 1
    # 10 pairs among 30 windows: each row a pair with p = 1/4 (s.e. of the share ~0.007)
    assert float(replaced.float().mean()) == pytest.approx(0.25, abs=0.03)
    # a replaced row carries one pair's window and label together; other keys stay the demo's
    assert torch.equal(b["observation"][:, 0, 0], b["objective_contact"][:, 0])
    assert bool((b["action"] == 7.0).all())
    assert mix.sampler is rb.sampler  # the Trainer saves the wrapped buffer's sampler state


def test_mixing_refuses_mismatched_pairs():
    with pytest.raises(ValueError, match="3 observation windows vs 2 labels"):
        dagger.MixedBuffer(None, torch.zeros(3, 2, 20), torch.zeros(2, 3), n_windows=5)
