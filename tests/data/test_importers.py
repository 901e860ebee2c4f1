"""Importers: small files built in tmp_path with zarr / h5py, and LeRobot-layout tds."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch
import zarr
from torchrl.data.datasets.lerobot import LeRobotExperienceReplay, lerobot_columns_to_tensordict

from torchrl_hdp.data import (
    from_lerobot,
    import_diffusion_policy_zarr,
    import_robomimic_hdf5,
    make_replay_buffer,
    pusht_observation,
)


def write_pusht_zarr(path, ends=(3, 7), drop=None):
    total = ends[-1]
    rng = np.random.default_rng(0)
    arrays = {
        "state": rng.normal(size=(total, 5)).astype("f4"),
        "keypoint": rng.normal(size=(total, 9, 2)).astype("f4"),
        "action": rng.normal(size=(total, 2)).astype("f4"),
    }
    g = zarr.open_group(str(path), mode="w", zarr_format=2)
    data = g.create_group("data")
    for k, v in arrays.items():
        if k != drop:
            data.create_array(k, shape=v.shape, dtype=v.dtype)[:] = v
    meta = g.create_group("meta")
    meta.create_array("episode_ends", shape=(len(ends),), dtype="i8")[:] = np.asarray(ends)
    return arrays


def test_diffusion_policy_zarr(tmp_path):
    path = tmp_path / "pusht.zarr"
    arrays = write_pusht_zarr(path)
    eps = import_diffusion_policy_zarr(path, observation_fn=pusht_observation)
    assert [e.shape[0] for e in eps] == [3, 4]
    np.testing.assert_allclose(eps[1]["state"].numpy(), arrays["state"][3:7])
    obs = eps[0]["observation"]
    assert obs.shape == (3, 20)
    np.testing.assert_allclose(obs[:, :18].numpy(), arrays["keypoint"][:3].reshape(3, 18))
    np.testing.assert_allclose(obs[:, 18:].numpy(), arrays["state"][:3, :2])
    rb = make_replay_buffer(eps, T_o=2, T_p=4, T_r=2, batch_size=4, storage="tensor", seed=0)
    assert rb.sample()["observation"].shape == (4, 2, 20)


def test_diffusion_policy_zarr_errors(tmp_path):
    write_pusht_zarr(tmp_path / "a.zarr", drop="action")
    with pytest.raises(KeyError, match="data/action"):
        import_diffusion_policy_zarr(tmp_path / "a.zarr")
    write_pusht_zarr(tmp_path / "b.zarr", ends=(3, 6, 5))
    with pytest.raises(ValueError, match="episode_ends"):
        import_diffusion_policy_zarr(tmp_path / "b.zarr")
    g = zarr.open_group(str(tmp_path / "c.zarr"), mode="w", zarr_format=2)
    g.create_group("data")
    with pytest.raises(KeyError, match="meta"):
        import_diffusion_policy_zarr(tmp_path / "c.zarr")
    with pytest.raises(FileNotFoundError):
        import_diffusion_policy_zarr(tmp_path / "missing.zarr")


def write_robomimic(path, lengths=(4, 6), skip=None):
    rng = np.random.default_rng(1)
    with h5py.File(path, "w") as f:
        for i, n in enumerate(lengths):
            d = f.create_group(f"data/demo_{i}")
            if skip != "actions":
                d["actions"] = rng.normal(size=(n, 7))
            d["states"] = rng.normal(size=(n, 32))
            d["obs/object"] = rng.normal(size=(n, 14))
            d["obs/robot0_eef_pos"] = rng.normal(size=(n, 3))
            d["rewards"] = np.zeros(n)


def test_robomimic_hdf5(tmp_path):
    path = tmp_path / "low_dim.hdf5"
    write_robomimic(path, lengths=(4, 6, 5))
    eps = import_robomimic_hdf5(path, observation_keys=["object", "robot0_eef_pos"])
    assert [e.shape[0] for e in eps] == [4, 6, 5]
    with h5py.File(path) as f:
        np.testing.assert_allclose(eps[1]["action"].numpy(), f["data/demo_1/actions"][:],
                                   rtol=1e-6)
        np.testing.assert_allclose(eps[2]["obs", "object"].numpy(), f["data/demo_2/obs/object"][:])
        np.testing.assert_allclose(eps[0]["observation"][:, 14:].numpy(),
                                   f["data/demo_0/obs/robot0_eef_pos"][:], rtol=1e-6)
    assert eps[0]["states"].shape == (4, 32)
    eps = import_robomimic_hdf5(path, object_pose_key="object")
    with h5py.File(path) as f:
        expected = f["data/demo_1/obs/object"][:, :7]
        np.testing.assert_allclose(eps[1]["object_pose"].numpy(), expected, rtol=1e-6)


def test_robomimic_errors(tmp_path):
    write_robomimic(tmp_path / "a.hdf5", skip="actions")
    with pytest.raises(KeyError, match="demo_0 has no 'actions'"):
        import_robomimic_hdf5(tmp_path / "a.hdf5")
    write_robomimic(tmp_path / "b.hdf5")
    with pytest.raises(KeyError, match="obs has no 'cube'"):
        import_robomimic_hdf5(tmp_path / "b.hdf5", observation_keys=["cube"])
    with pytest.raises(KeyError, match=r"demo_0/obs has no object key 'cube_pose'.*'object'"):
        import_robomimic_hdf5(tmp_path / "b.hdf5", object_pose_key="cube_pose")
    with pytest.raises(ValueError, match=r"obs/robot0_eef_pos has shape \(4, 3\).*>=7"):
        import_robomimic_hdf5(tmp_path / "b.hdf5", object_pose_key="robot0_eef_pos")
    with h5py.File(tmp_path / "c.hdf5", "w") as f:
        f.create_group("mask")
    with pytest.raises(KeyError, match="'data'"):
        import_robomimic_hdf5(tmp_path / "c.hdf5")


def _columns():
    ep = torch.tensor([1, 1, 0, 0, 0, 1])
    frame = torch.tensor([1, 0, 0, 1, 2, 2])
    return {
        "observation.state": (ep * 10 + frame).float().unsqueeze(-1).repeat(1, 3),
        "action": (ep * 10 + frame).float().unsqueeze(-1),
        "episode_index": ep,
        "frame_index": frame,
        "next.reward": torch.zeros(6),
        "task": ["push"] * 6,
    }


def test_from_lerobot_td_and_replay_buffer():
    eps = from_lerobot(lerobot_columns_to_tensordict(_columns()))
    assert [e.shape[0] for e in eps] == [3, 3]
    assert eps[0]["action"][:, 0].tolist() == [0.0, 1.0, 2.0]
    assert eps[1]["observation"][:, 0].tolist() == [10.0, 11.0, 12.0]
    assert eps[1]["next", "reward"].shape == (3, 1)
    rb = LeRobotExperienceReplay.from_columns(_columns(), slice_len=2, batch_size=2)
    eps2 = from_lerobot(rb)
    torch.testing.assert_close(eps2[1]["observation"], eps[1]["observation"])
    with pytest.raises(KeyError, match="observation key"):
        from_lerobot(lerobot_columns_to_tensordict(_columns()), observation_keys=["state"])
