"""recipes/tilt.py: Tilt's per-episode object clouds and the recipe's config."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("robosuite")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))


def test_per_episode_clouds_are_the_envs_clouds():
    """Each sample's cloud is its own episode's box (sizes differ), moved by its own pose."""
    from robomimic import ObjectPointCloud
    from tensordict import TensorDict

    from torchrl_hdp.envs.robosuite import RobosuiteEnv

    env = RobosuiteEnv("tilt", seed=0, n_points=32)
    clouds, poses, locals_ = [], [], []
    for seed in (5, 6):
        torch.manual_seed(seed)
        td = env.rollout(3, auto_reset=False, tensordict=env.reset(reset_seed=seed))
        locals_.append(torch.as_tensor(env.object_points, dtype=torch.float32))
        poses.append(td["next", "object_pose"])
        clouds.append(td["next", "point_cloud"])
    env.close()
    extent = [(p.max(0).values - p.min(0).values) for p in locals_]
    assert not torch.allclose(extent[0], extent[1], atol=1e-3)  # two box sizes
    table = torch.stack(locals_)
    batch = TensorDict(object_pose=torch.stack([poses[1], poses[0]]),
                       episode=torch.tensor([1, 0]), batch_size=[2])
    out = ObjectPointCloud(table)(batch)["point_cloud"]
    for b, e in enumerate((1, 0)):
        torch.testing.assert_close(out[b], clouds[e], atol=1e-5, rtol=0)
    # the other episode's box does not match: the comparison can fail
    wrong = ObjectPointCloud(table)(batch.set("episode", torch.tensor([0, 1])))["point_cloud"]
    assert not torch.allclose(wrong[0], clouds[1], atol=1e-3)


def test_per_episode_points_missing_file_names_it(tmp_path):
    from robomimic import load_points
    from robomimic_dataset import episode_points_path

    from torchrl_hdp.data import write_meta

    write_meta(tmp_path, {"task": "tilt", "object_points": "object_points/episode_<k>.npy"})
    for k in (0, 3):
        (tmp_path / "episodes" / f"episode_{k:06d}").mkdir(parents=True)
    path = episode_points_path(tmp_path, 0)
    path.parent.mkdir(parents=True)
    np.save(path, np.zeros((16, 3), np.float32))
    with pytest.raises(SystemExit, match="episode_000003.npy is missing"):
        load_points(tmp_path, 2, 8)
    np.save(episode_points_path(tmp_path, 3), np.ones((16, 3), np.float32))
    pts = load_points(tmp_path, 2, 8)
    assert pts.shape == (2, 8, 3) and pts[1].min() == 1.0  # episode order: 0, then 3
    with pytest.raises(SystemExit, match="needs at least that many"):
        load_points(tmp_path, 2, 32)


def test_tilt_config_is_the_papers_tilt_row():
    from robomimic import load_config

    cfg = load_config("cpu", [], ROOT / "recipes" / "tilt.yaml", ("tilt",))
    t = cfg.task
    assert (t.name, t.T_o, t.T_p, t.T_a, t.T_r, t.max_steps) == ("tilt", 2, 4, 2, 2, 200)
    assert cfg.data.n_demos == 100 and cfg.model.n_points == 64
    assert load_config("paper", [], ROOT / "recipes" / "tilt.yaml", ("tilt",)).data.n_demos == 200
    with pytest.raises(SystemExit, match="unknown task 'can'; valid tasks: \\['tilt'\\]"):
        load_config("cpu", ["task.name=can"], ROOT / "recipes" / "tilt.yaml", ("tilt",))
