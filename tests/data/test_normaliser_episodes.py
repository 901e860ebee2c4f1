"""Normaliser and the native on-disk episode format."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_hdp.data import Normaliser, load_dataset, load_meta, make_replay_buffer, write_episode


def dataset():
    g = torch.Generator().manual_seed(0)
    obs = torch.rand(50, 4, generator=g) * torch.tensor([10.0, 1.0, 0.0, 3.0]) + 2.0
    act = torch.rand(50, 2, generator=g) * 4 - 1
    return TensorDict(observation=obs, action=act, batch_size=[50])


def test_normaliser_range_constant_dims_and_round_trip():
    data = dataset()
    norm = Normaliser().fit(data)
    out = norm(data.clone())
    o = out["observation"]
    assert torch.allclose(o.amin(0)[[0, 1, 3]], torch.tensor(-1.0), atol=1e-5)
    assert torch.allclose(o.amax(0)[[0, 1, 3]], torch.tensor(1.0), atol=1e-5)
    assert torch.all(o[:, 2] == 0)  # constant dim -> 0, no division by zero
    back = norm.denormalise(out.clone())
    torch.testing.assert_close(back["observation"], data["observation"])
    torch.testing.assert_close(norm.denormalise_action(out["action"]), data["action"])
    # state_dict round trip into an unfitted instance
    fresh = Normaliser()
    fresh.load_state_dict(norm.state_dict())
    torch.testing.assert_close(fresh(data.clone())["action"], out["action"])
    with pytest.raises(RuntimeError, match="before fit"):
        Normaliser()(data.clone())


def test_normaliser_contacts_follow_observation_dims():
    data = dataset()
    norm = Normaliser(n_fingers=1, contact_obs_dims=[0, 3]).fit(data)
    c = torch.tensor([[2.0, 2.0, 1.0], [0.0, 0.0, 0.0]])  # flagged at the obs min / no contact
    td = TensorDict(objective_contact=c, next=TensorDict(objective_contact=c.clone(),
                                                         reward=torch.ones(2, 1), batch_size=[2]),
                    batch_size=[2])
    out = norm(td.clone())
    want0 = norm.normalise_observation(torch.tensor([2.0, 0, 0, 2.0]))[[0, 3]]
    torch.testing.assert_close(out["objective_contact"][0, :2], want0)
    assert out["objective_contact"][0, 2] == 1.0  # flag untouched
    assert torch.all(out["objective_contact"][1] == 0)  # no contact stays 0
    assert torch.all(out["next", "reward"] == 1)  # rewards untouched
    torch.testing.assert_close(norm.denormalise(out)["objective_contact"], c)
    with pytest.raises(ValueError, match="n_fingers"):
        Normaliser(contact_obs_dims=[0, 1])


def test_normaliser_in_replay_buffer():
    data = dataset()
    norm = Normaliser().fit(data)
    rb = make_replay_buffer([data], T_o=2, T_p=4, T_r=2, batch_size=16, storage="tensor",
                            transforms=[norm], seed=0)
    s = rb.sample()
    for k in ["observation", ("next", "observation"), "action", ("next", "action")]:
        assert s[k].abs().max() <= 1 + 1e-5


def test_write_and_load_episodes(tmp_path):
    root = tmp_path / "ds"
    eps = [dataset()[:n] for n in (5, 8)]
    for i, ep in enumerate(eps):
        write_episode(root, i, ep, meta={"task": "t", "T_r": 8, "keys": ["observation"]})
    assert load_meta(root)["T_r"] == 8
    loaded = load_dataset(root)
    assert [e.shape[0] for e in loaded] == [5, 8]
    torch.testing.assert_close(loaded[1]["action"], eps[1]["action"])
    with pytest.raises(FileExistsError):
        write_episode(root, 0, eps[0])
    write_episode(root, 0, eps[1], overwrite=True)
    assert load_dataset(root)[0].shape[0] == 8
    # an interrupted write is skipped with a warning
    (root / "episodes" / ".tmp-episode_000002-dead").mkdir()
    with pytest.warns(UserWarning, match="incomplete"):
        assert len(load_dataset(root)) == 2
    (root / "episodes" / ".tmp-episode_000002-dead").rmdir()
    # short episodes: padded with a warning, or rejected
    with pytest.warns(UserWarning, match="padded"):
        padded = load_dataset(root, min_length=10)
    assert padded[0].shape[0] == 10
    torch.testing.assert_close(padded[0]["action"][-1], padded[0]["action"][7])
    with pytest.raises(ValueError, match="episode 0.*shorter"):
        load_dataset(root, min_length=10, on_short="reject")
    with pytest.raises(KeyError, match="episode 0.*'fingers'"):
        load_dataset(root, required_keys=("fingers",))


def test_write_episode_rejects_bad_data_and_leaves_nothing(tmp_path):
    root = tmp_path / "ds"
    bad = dataset()
    bad["action"][3, 1] = float("nan")
    with pytest.raises(ValueError, match="episode 7: key 'action'.*NaN.*step 3"):
        write_episode(root, 7, bad)
    with pytest.raises(ValueError, match="episode 1: mismatched lengths"):
        write_episode(root, 1, {"observation": torch.zeros(4, 2), "action": torch.zeros(3, 2)})
    leftovers = list((root / "episodes").iterdir()) if (root / "episodes").exists() else []
    assert leftovers == []
    write_episode(root, 2, {"observation": torch.zeros(4, 2), "action": torch.zeros(4, 2)})
    assert load_dataset(root)[0].shape[0] == 4
