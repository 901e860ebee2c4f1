"""recipes/tilt.py: Tilt's per-episode object clouds and the recipe's config.

How physics tests are written here: MuJoCo rounds differently on other CPUs and a Tilt episode is
chaotic, so no test pins one seed's outcome: a situation is constructed (here the env's success
flag forced on during the tilt), or the check holds for any trajectory (a demo's success is its
last step; the phases a successful demo passes through).
"""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("robosuite")
ROOT = Path(__file__).resolve().parents[1]


def test_per_episode_clouds_are_the_envs_clouds():
    """Each sample's cloud is its own episode's box (sizes differ), moved by its own pose."""
    from tensordict import TensorDict

    from torchrl_hdp.data import ObjectPointCloud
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
    batch = TensorDict(
        object_pose=torch.stack([poses[1], poses[0]]), episode=torch.tensor([1, 0]), batch_size=[2]
    )
    out = ObjectPointCloud(table)(batch)["point_cloud"]
    for b, e in enumerate((1, 0)):
        torch.testing.assert_close(out[b], clouds[e], atol=1e-5, rtol=0)
    # the other episode's box does not match: the comparison can fail
    wrong = ObjectPointCloud(table)(batch.set("episode", torch.tensor([0, 1])))["point_cloud"]
    assert not torch.allclose(wrong[0], clouds[1], atol=1e-3)


def test_per_episode_points_missing_file_names_it(tmp_path):
    from torchrl_hdp.data import write_meta
    from torchrl_hdp.experts.collect import episode_points_path
    from torchrl_hdp.recipe.robosuite import load_points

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
    from torchrl_hdp.recipe import compose, main

    cfg = compose("tilt", "hdp", "cpu")
    t = cfg.task
    assert (t.name, t.T_o, t.T_p, t.T_a, t.T_r, t.max_steps) == ("tilt", 2, 4, 2, 2, 200)
    # the paper's hyper-parameter table, Tilt row: tau_l 0.02 m, tau_r 10 deg, tau_f 0.004 m, R 10
    assert (t.tau_l, t.tau_r_deg, t.tau_f, t.R) == (0.02, 10.0, 0.004, 10.0)
    assert cfg.data.n_demos == 100 and cfg.model.n_points == 64
    assert compose("tilt", "hdp", "paper").data.n_demos == 200
    with pytest.raises(SystemExit, match="unknown task 'can'; valid tasks: \\['tilt'\\]"):
        main(["task=can"], task="tilt", tasks=("tilt",))


def test_smoke_run_trains_on_tilt_demos(tmp_path):
    """preset=smoke end to end: Tilt demos with their own box clouds, training, evaluation."""
    import json
    import os
    import subprocess

    from torchrl_hdp.data import load_dataset

    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "tilt.py"), "preset=smoke"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    res = json.loads((tmp_path / "outputs" / "tilt_smoke" / "eval.json").read_text())
    assert res["task"] == "tilt" and res["demos"] == 2 and len(res["per_seed"]) == 3
    data = tmp_path / "outputs" / "data" / "smoke_tilt"
    episodes = load_dataset(data)
    assert len(episodes) == 2
    ids = sorted(int(p.name.split("_")[1]) for p in (data / "episodes").iterdir())
    for k, ep in zip(ids, episodes):
        assert bool(ep["success"][-1]) and not bool(ep["success"][:-1].any())
        size = ep["object_size"][0].numpy()
        assert np.allclose(ep["object_size"].numpy(), size)  # one box per episode
        pts = np.load(data / "object_points" / f"episode_{k:06d}.npy")
        extent = pts.max(0) - pts.min(0)  # the box's cloud spans the box's full size
        np.testing.assert_allclose(np.sort(extent), np.sort(size), atol=3e-3)
    assert (tmp_path / "outputs" / "tilt_smoke" / "rerun" / "eval_seed100000.rrd").exists()

    # one demo as a rerun recording, read back: the push, tilt and pinch phases and the phased
    # objective contacts (two fingers on the box once it is pinched)
    from rerun.chunk import RrdReader

    from torchrl_hdp.viz.demos import log_episode_rerun

    rrd = log_episode_rerun(data, ids[0], tmp_path / "demo.rrd", points=64)
    text, objective = [], []
    for chunk in RrdReader(rrd).stream().collect().stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if chunk.entity_path.lstrip("/") == "events" and name.endswith(":text"):
                text += [str(t) for t in batch.column(name).to_pylist()]
            if chunk.entity_path.lstrip("/") == "world/contact/objective" and ":positions" in name:
                objective += batch.column(name).to_pylist()
    log = " ".join(text)
    for phase in ("push", "tilt", "close", "lift"):
        assert f"phase: {phase}" in log, phase
    assert max(len(p or []) for p in objective) == 2  # both fingers' objective contacts


def test_tilt_demo_ends_at_the_pinch_lift_not_a_lip_lift():
    """Now and then the scoop's lip alone carries a box > 5 cm up, free of table and wall, in the
    tilt (2 of seeds 0..99; seed 56 with ``low_thinner=1`` did here), and the env's success flag
    is on there. The demo must go on and, if it succeeds, end in the pinch's ``close`` / ``lift``.

    Constructed: the env's success flag is forced on in every tilt and hold step (which box the
    lip carries up is chaotic and differs across CPUs)."""
    from torchrl_hdp.envs.robosuite_sim import make_robosuite
    from torchrl_hdp.experts.collect import run_demo
    from torchrl_hdp.experts.tilt import PHASE_NAMES, TiltExpert

    env = make_robosuite("tilt", seed=0, horizon=320)
    expert = TiltExpert()
    real = env._check_success
    forced = []

    def lip_lift_success() -> bool:  # the flag as a lip lift in the tilt would set it
        in_tilt = bool(expert.phase) and PHASE_NAMES[expert.phase[-1]] in ("tilt", "hold")
        forced.append(in_tilt)
        return in_tilt or bool(real())

    env._check_success = lip_lift_success
    try:
        ep, success = run_demo(env, expert, 0, 300)
    finally:
        env._check_success = real
    assert any(forced)  # the flag was on during the tilt
    names = [PHASE_NAMES[int(c)] for c in ep["expert_phase"]]
    assert "tilt" in names
    pinch = names.index("release") if "release" in names else len(names)
    assert not any(ep["success"][:pinch])  # no success counted before the pinch
    if success:
        assert names[-1] in ("close", "lift") and bool(ep["success"][-1])
    else:
        assert len(names) == 300
