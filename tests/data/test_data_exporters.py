"""Diffusion Policy zarr export, read back with the importer."""

import pytest
import torch

from torchrl_hdp.data import (
    export_diffusion_policy_zarr,
    import_diffusion_policy_zarr,
    pusht_observation,
)

pytest.importorskip("pymunk")
from torchrl_hdp.experts.pusht import PushTExpert  # noqa: E402


def test_pusht_round_trip_through_diffusion_policy_layout(tmp_path):
    expert = PushTExpert(seed=0)
    eps = [expert.run_episode(seed=s, max_steps=12) for s in (0, 1, 2)]
    path = export_diffusion_policy_zarr(eps, tmp_path / "pusht.zarr")
    back = import_diffusion_policy_zarr(path, observation_fn=pusht_observation)
    assert [b.shape[0] for b in back] == [e.shape[0] for e in eps]
    for ours, theirs in zip(eps, back):
        # DP's state is [agent x, agent y, block x, block y, angle]
        expected_state = torch.cat([ours["agent_pos"], ours["block_pose"]], -1)
        torch.testing.assert_close(theirs["state"], expected_state)
        torch.testing.assert_close(theirs["keypoint"], ours["keypoints"])
        torch.testing.assert_close(theirs["action"], ours["action"])
        # DP's 20-D low-dim observation rebuilt from the zarr equals our env's
        torch.testing.assert_close(theirs["observation"], ours["observation"])


def test_export_is_atomic_and_names_missing_keys(tmp_path):
    from tensordict import TensorDict

    ep = TensorDict(action=torch.zeros(3, 2), batch_size=[3])
    with pytest.raises(KeyError, match="episode 0: missing 'agent_pos', needed for data/state"):
        export_diffusion_policy_zarr([ep], tmp_path / "bad.zarr")
    assert list(tmp_path.iterdir()) == []  # nothing half-written
    export_diffusion_policy_zarr([ep], tmp_path / "ok.zarr", {"action": ("action",)})
    with pytest.raises(FileExistsError):
        export_diffusion_policy_zarr([ep], tmp_path / "ok.zarr", {"action": ("action",)})
