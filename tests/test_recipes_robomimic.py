"""The robomimic recipe (robosuite Lift / Can / Square) end to end at the smoke preset, its
evaluation env and point clouds, and its bad-input errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from recipe_helpers import run_recipe, smoke_checkpoint

pytest.importorskip("robosuite")
pytest.importorskip("rerun")
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("task", ["can", "square"])
def test_config_is_the_papers_row(task):
    """The paper's hyper-parameter table, Can and Square rows: T_o/T_p/T_a/T_r 2/16/8/8,
    tau_l 0.02 m, tau_r 10 deg, tau_f 0.004 m (a quarter of the 0.016 m end-effector), R 10."""
    from torchrl_hdp.recipe import compose

    t = compose(task, "hdp", "cpu").task
    assert (t.T_o, t.T_p, t.T_a, t.T_r) == (2, 16, 8, 8)
    assert (t.tau_l, t.tau_r_deg, t.tau_f, t.R) == (0.02, 10.0, 0.004, 10.0)


def run(*args, cwd, check=True):
    return run_recipe("robomimic.py", *args, cwd=cwd, check=check, timeout=900)


def read_rrd(path: Path) -> dict[str, dict]:
    """Per entity: the steps it was logged at and, per component column, its rows."""
    from rerun.chunk import RrdReader

    out: dict[str, dict] = {}
    for chunk in RrdReader(path).stream().collect().stream():
        entry = out.setdefault(chunk.entity_path.lstrip("/"), {"steps": [], "values": {}})
        batch = chunk.to_record_batch()
        names = batch.schema.names
        steps = batch.column("step").to_pylist() if "step" in names else [None] * batch.num_rows
        entry["steps"] += [s for s in steps if s is not None]
        for name in names:
            if ":" in name:
                entry["values"].setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("smoke")
    out = run("preset=smoke", "task=lift", cwd=cwd)
    return cwd, out


def test_smoke_outputs_are_well_formed(smoke):
    cwd, out = smoke
    run_dir = cwd / "outputs" / "robomimic_smoke_lift_ph"  # relative to the working directory
    row = "| smoke | lift | ph | pointnet_hdp | 20 | 2 | 5 |"
    state = smoke_checkpoint(run_dir, out.stdout, row)
    # the Guider and the Actor each own a point encoder
    names = [k for k in state["loss"] if "point_net" in k]
    assert any("guider" in k for k in names) and any("actor" in k for k in names)
    result = json.loads((run_dir / "eval.json").read_text())
    assert [r["seed"] for r in result["per_seed"]] == list(range(100000, 100005))
    assert result["success_rate"] == pytest.approx(
        sum(r["success"] for r in result["per_seed"]) / 5)
    assert all(1 <= r["length"] <= 12 for r in result["per_seed"])  # smoke: task.max_steps=12
    assert result["task"] == "lift" and result["demos"] == 2 and result["steps"] == 20
    data = cwd / "outputs" / "data" / "smoke_lift_ph"
    assert json.loads((data / "meta.json").read_text())["task"] == "lift"

    rrd = run_dir / "rerun" / "eval_seed100000.rrd"
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify",
                             str(rrd)], capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stderr
    rec = read_rrd(rrd)
    for entity in ("world/object", "world/object/frame", "world/fingers", "world/trail",
                   "world/plan/predicted", "world/plan/executed", "metrics/success"):
        assert entity in rec, (entity, sorted(rec))
    first = result["per_seed"][0]["length"]
    assert sorted(rec["world/fingers"]["steps"]) == list(range(first))
    # the cloud drawn each step is eval.rendered_points points of the object
    positions = rec["world/object"]["values"]["Points3D:positions"]
    assert len(positions[0]) == 32
    # a fresh plan at steps 0 and 8 (T_a = 8): the predicted trajectory has T_p = 16 points
    plans = rec["world/plan/predicted/points"]
    assert sorted(plans["steps"]) == [0, 8][: 1 + (first > 8)]
    assert len(plans["values"]["Points3D:positions"][0]) == 16


def refused(argv: list[str]) -> str:
    """The message of the ``SystemExit`` the recipe's ``main(argv)`` raises (in process)."""
    from torchrl_hdp.recipe import main

    with pytest.raises(SystemExit) as err:
        main(argv, task="can", tasks=("lift", "can", "square"))
    return str(err.value.code)


def test_incompatible_checkpoint_is_refused(smoke, monkeypatch):
    cwd, _ = smoke
    monkeypatch.chdir(cwd)
    msg = refused(["preset=smoke", "task=lift", "model.point_encoder=pointnet2"])
    assert ("another configuration (1 keys differ: model.point_encoder: 'pointnet_hdp' -> "
            "'pointnet2'") in msg


def test_unknown_point_encoder_task_and_dataset(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    msg = refused(["preset=smoke", "model.point_encoder=pointnet3"])
    assert "unknown model.point_encoder 'pointnet3'; valid: ['none', 'pointnet_hdp'" in msg
    msg = refused(["preset=smoke", "task=stack"])
    assert "unknown task 'stack'; valid tasks: ['lift', 'can', 'square']" in msg
    msg = refused(["preset=smoke", "dataset=xx"])
    assert "unknown dataset 'xx'; valid datasets: ['ph', 'mh']" in msg
    assert "model.use_guider=false needs loss.eta=0" in refused(
        ["preset=smoke", "model.use_guider=false"])
    assert "model.use_guider=false needs loss.eta=0" in refused(
        ["preset=smoke", "method=dp", "loss.eta=0.001"])
    assert "task.name is chosen with task=NAME" in refused(["preset=smoke", "task.name=lift"])
    assert "unknown config key 'model.point_encodr'" in refused(
        ["preset=smoke", "model.point_encodr=none"])
    assert not (tmp_path / "outputs").exists()  # refused before anything was written


def _fake_dataset(root: Path, task: str, mode: str, obs_dim: int = 13) -> None:
    """One 'generated' demo (and its attempts log), so the generator has nothing to add."""
    import numpy as np
    from tensordict import TensorDict

    from torchrl_hdp.data import write_episode, write_meta

    n = 20
    ep = TensorDict(observation=torch.zeros(n, obs_dim), action10=torch.zeros(n, 10),
                    fingers=torch.zeros(n, 2, 3), in_contact=torch.zeros(n, 2, dtype=torch.bool),
                    object_pose=torch.tensor([0.0, 0, 0.8, 0, 0, 0, 1]).expand(n, 7),
                    object_state=torch.zeros(n, 10), batch_size=[n])
    write_episode(root, 0, ep, overwrite=True)
    write_meta(root, {"task": task, "mode": mode, "data_seed": 0, "max_steps": 400,
                      "n_demos": 1})
    (root / "attempts.jsonl").write_text(json.dumps(
        {"attempt": 0, "seed": 0, "success": True, "length": n, "seconds": 0.0, "retries": 0,
         "misoperations": []}) + "\n")
    np.save(root / "object_points.npy", np.zeros((1024, 3), np.float32))


def test_dataset_of_another_task_or_shape_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    root = tmp_path / "data"
    _fake_dataset(root, "can", "proficient")
    msg = refused(["preset=smoke", "task=lift", f"data.root={root}"])
    assert "meta.json names task='can', this run wants 'lift'" in msg
    msg = refused(["preset=smoke", "task=can", "dataset=mh", f"data.root={root}"])
    assert "meta.json names mode='proficient', this run wants 'multi_human'" in msg
    # a folder of the right task whose episodes have other dims is refused by shape
    _fake_dataset(root, "can", "proficient", obs_dim=20)
    msg = refused(["preset=smoke", "task=can", f"data.root={root}", "data.n_demos=1"])
    assert "episode 0 'observation' has per-step shape (20,), the config expects (13,)" in msg
    # without a point cloud the object state is needed too
    from torchrl_hdp.data import load_dataset, write_episode

    _fake_dataset(root, "can", "proficient")
    write_episode(root, 0, load_dataset(root)[0].exclude("object_state"), overwrite=True)
    msg = refused(["preset=smoke", "task=can", f"data.root={root}", "data.n_demos=1",
                   "model.point_encoder=none"])
    assert "episode 0 has no 'object_state'" in msg


def test_training_point_cloud_is_the_envs_cloud():
    """The sample-time cloud (stored object-frame points moved by object_pose) is the env's."""
    from tensordict import TensorDict

    from torchrl_hdp.data import ObjectPointCloud
    from torchrl_hdp.envs.robosuite import RobosuiteEnv

    env = RobosuiteEnv("lift", seed=3, n_points=32)
    torch.manual_seed(0)
    td = env.rollout(4)  # random actions: the cube may move
    local = torch.as_tensor(env.object_points, dtype=torch.float32)
    env.close()
    pose = td["next", "object_pose"].unsqueeze(0)  # (1, T, 7), as a sampled window
    out = ObjectPointCloud(local)(TensorDict(object_pose=pose, batch_size=[1]))
    torch.testing.assert_close(out["point_cloud"][0], td["next", "point_cloud"],
                               atol=1e-5, rtol=0)
    # a wrong pose moves it: the comparison can fail
    shifted = pose.clone()
    shifted[..., 0] += 0.01
    moved = ObjectPointCloud(local)(TensorDict(object_pose=shifted, batch_size=[1]))
    assert not torch.allclose(moved["point_cloud"][0], td["next", "point_cloud"], atol=1e-3)


def test_eval_env_stacks_point_cloud_frames_and_object_state():
    from torchrl_hdp.recipe import compose
    from torchrl_hdp.recipe.robosuite import make_env_fn

    cfg = compose("lift", "hdp", "smoke")
    env = make_env_fn(cfg)[0](100000)
    torch.manual_seed(0)
    td = env.rollout(3)
    pc = td["point_cloud"]
    assert pc.shape == (3, cfg.task.T_o, cfg.model.n_points, 3)
    # frame window [t-1, t]: at reset the first frame is repeated, then the window slides
    torch.testing.assert_close(pc[0, 0], pc[0, 1])
    torch.testing.assert_close(pc[1, 0], pc[0, 1])
    torch.testing.assert_close(pc[2, 0], pc[1, 1])
    env.close()
    cfg = compose("lift", "hdp", "smoke", ["model.point_encoder=none"])
    env = make_env_fn(cfg)[0](100000)
    td = env.reset()
    assert "point_cloud" not in td.keys()
    assert td["observation"].shape == (13 + td["object_state"].shape[-1],)
    torch.testing.assert_close(td["observation"][13:], td["object_state"])
    env.close()


def test_examples():
    import doctest

    from torchrl_hdp.recipe import config, robosuite

    for module in (config, robosuite):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.attempted > 0 and result.failed == 0, module.__name__


def test_imported_robomimic_file_trains(tmp_path):
    """A robomimic-layout HDF5 (from a live Can demo) -> robomimic_import.py -> the recipe.

    (Can, not Lift: robosuite draws Lift's cube size per process, so a Lift state replayed in
    another process touches a slightly different cube.)
    """
    import h5py
    import numpy as np

    from torchrl_hdp.data import load_dataset
    from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset
    from torchrl_hdp.experts.robosuite import RobosuiteExpert

    env = make_robosuite("can", seed=0)
    seeded_reset(env, 1)
    expert = RobosuiteExpert("can", seed=0)
    expert.reset(env, 1)
    states, actions = [], []
    while not env._check_success() and len(actions) < 300:
        states.append(env.sim.get_state().flatten())
        actions.append(expert.act(env))
        env.step(actions[-1])
    path = tmp_path / "can_abs.hdf5"
    with h5py.File(path, "w") as f:
        f.create_group("data").attrs["env_args"] = json.dumps(
            {"env_name": "PickPlaceCan", "env_kwargs": {"robots": ["Panda"],
                                                "controller_configs": {"control_delta": False}}})
        for i in range(2):  # two copies of the demo: the smoke preset wants 2
            f[f"data/demo_{i}/states"] = np.array(states)
            f[f"data/demo_{i}/actions"] = np.array(actions)
            f[f"data/demo_{i}/obs/object"] = np.zeros((len(actions), 14))
    root = tmp_path / "can_robomimic"
    importer = subprocess.run([sys.executable, str(ROOT / "recipes" / "robomimic_import.py"),
                               str(path), "--out", str(root), "--points", "64"],
                              capture_output=True, text=True, timeout=600,
                              env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert importer.returncode == 0, importer.stderr[-3000:]
    episodes = load_dataset(root)
    assert len(episodes) == 2 and episodes[0].shape[0] == len(actions)
    assert episodes[0]["in_contact"].all(-1).any()  # the grasp is in the labels
    out = run("preset=smoke", "task=can", f"data.root={root}", "train.out_dir=run", cwd=tmp_path)
    assert "| smoke | can | ph | pointnet_hdp | 20 | 2 | 5 |" in out.stdout
    assert (tmp_path / "run" / "eval.json").exists()
