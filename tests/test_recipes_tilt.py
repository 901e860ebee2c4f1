"""recipes/tilt.py: Tilt's per-episode object clouds, the recipe's config and its progress metrics.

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
WALL_FACE_Y, TABLE_TOP = 0.30, 0.8  # envs/tilt.py's geometry, written out


def _quat(axes: str, degrees) -> torch.Tensor:
    from scipy.spatial.transform import Rotation

    return torch.tensor(Rotation.from_euler(axes, degrees, degrees=True).as_quat(),
                        dtype=torch.float64)  # xyzw


@pytest.mark.parametrize("axis", ["x", "y"])
def test_tilt_of_a_rotation_about_a_horizontal_axis_is_its_angle(axis):
    from torchrl_hdp.recipe.tilt import tilt_deg

    for angle in (0.0, 10.0, 45.0, 75.0, 89.0):
        assert float(tilt_deg(_quat(axis, angle))) == pytest.approx(angle, abs=1e-6)
        # the yaw the box is placed with does not tilt it; a non-unit quaternion is the same pose
        q = _quat(f"z{axis}", [25.0, angle])
        assert float(tilt_deg(3.0 * q)) == pytest.approx(angle, abs=1e-6)
    # past 90 degrees the box lies on its other face: folded back (120 -> 60, 180 -> flat)
    assert float(tilt_deg(_quat(axis, 120.0))) == pytest.approx(60.0, abs=1e-6)
    assert float(tilt_deg(_quat(axis, 180.0))) == pytest.approx(0.0, abs=1e-6)
    assert float(tilt_deg(_quat("z", 30.0))) == pytest.approx(0.0, abs=1e-6)


def test_upright_is_the_demonstrator_benchs_75_degrees():
    from tensordict import TensorDict

    from torchrl_hdp.recipe.tilt import UPRIGHT_DEG, episode_metrics

    assert UPRIGHT_DEG == pytest.approx(75.0)  # benchmarks/bench_tilt.py: "tilt >= 75 deg"

    def episode(tilts):  # a 10 x 12 x 4 cm box 10 cm from the wall, tilted about x
        pose = torch.zeros(len(tilts), 7)
        pose[:, 1], pose[:, 2] = 0.1, 0.82
        pose[:, 3:] = _quat("x", [[t] for t in tilts]).float()
        state = torch.zeros(len(tilts), 13)
        state[:, 7:10] = torch.tensor([0.1, 0.12, 0.04])
        return TensorDict({"next": {"object_pose": pose, "object_state": state}}, [len(tilts)])

    rising = episode_metrics(episode([0.0, 40.0, 80.0, 60.0]))  # up to 80, fell back to 60
    assert rising["max_tilt_deg"] == pytest.approx(80.0, abs=1e-3) and rising["upright"]
    short = episode_metrics(episode([0.0, 70.0, 74.0]))
    assert short["max_tilt_deg"] == pytest.approx(74.0, abs=1e-3) and not short["upright"]
    assert not rising["at_wall"] and not short["at_wall"]


def test_recipe_tilt_docstring_examples():
    import doctest

    import torchrl_hdp.recipe.tilt as module

    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def _box_wall_contact(env) -> bool:
    m, d = env.sim.model._model, env.sim.data._data
    box, wall = m.geom("box_g0").id, m.geom("wall_collision").id
    pairs = {(int(a), int(b)) for a, b in zip(d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon])}
    return (box, wall) in pairs or (wall, box) in pairs


@pytest.mark.parametrize("yaw, tilt", [(0.0, 0.0), (20.0, 0.0), (-15.0, 80.0)])
def test_wall_gap_agrees_with_mujocos_wall_contact(yaw, tilt):
    """The box placed in the simulator at a chosen distance from the wall (its corners' largest y
    worked out by hand), held 2 cm above the table: MuJoCo's contact list has a box-wall contact
    exactly when :func:`wall_gap` says it is pressed into the wall; the gap is the planned one."""
    import mujoco

    from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset
    from torchrl_hdp.recipe.tilt import AT_WALL_TOL, wall_gap

    env = make_robosuite("tilt", seed=0)
    seeded_reset(env, 3)
    m, d = env.sim.model._model, env.sim.data._data
    hx, hy, hz = m.geom_size[m.geom("box_g0").id]
    adr = m.jnt_qposadr[m.joint("box_joint0").id]
    # R = Rz(yaw) Rx(tilt): its row y is (sin yaw, cos yaw cos tilt, -cos yaw sin tilt), its
    # row z (0, sin tilt, cos tilt); a corner's offset is R (+-hx, +-hy, +-hz)
    ps, pc, ts, tc = (np.sin(np.radians(yaw)), np.cos(np.radians(yaw)),
                      np.sin(np.radians(tilt)), np.cos(np.radians(tilt)))
    extent_y = hx * abs(ps) + hy * abs(pc * tc) + hz * abs(pc * ts)
    extent_z = hy * abs(ts) + hz * abs(tc)
    q_xyzw = _quat("ZX", [yaw, tilt]).numpy()  # intrinsic: Rz(yaw) Rx(tilt)
    for planned, touching in ((-0.001, True), (0.003, False), (0.02, False)):
        pos = [0.0, WALL_FACE_Y - extent_y - planned, TABLE_TOP + extent_z + 0.02]
        d.qpos[adr: adr + 7] = [*pos, q_xyzw[3], *q_xyzw[:3]]  # MuJoCo: wxyz
        mujoco.mj_forward(m, d)
        b = m.body("box_main").id
        xq = d.xquat[b]
        pose = torch.tensor([*d.xpos[b], xq[1], xq[2], xq[3], xq[0]], dtype=torch.float64)
        gap = float(wall_gap(pose, torch.tensor([2 * hx, 2 * hy, 2 * hz], dtype=torch.float64)))
        assert gap == pytest.approx(planned, abs=1e-6)
        assert _box_wall_contact(env) == touching == (gap < 0)
        assert (gap <= AT_WALL_TOL) == (planned < 0.005)
    env.close()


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
    # how far each test episode got (recipe.tilt): per seed, as rates, in the periodic log too
    rows = res["per_seed"]
    for r in rows:
        assert 0.0 <= r["max_tilt_deg"] <= 90.0 and r["upright"] == (r["max_tilt_deg"] >= 75.0)
        assert r["at_wall"] == (r["wall_gap_mm"] <= 5.0)
    assert res["at_wall_rate"] == pytest.approx(np.mean([r["at_wall"] for r in rows]))
    assert res["upright_rate"] == pytest.approx(np.mean([r["upright"] for r in rows]))
    assert res["max_tilt_deg"] == pytest.approx(np.mean([r["max_tilt_deg"] for r in rows]),
                                                abs=1e-3)
    assert {"at_wall_rate", "upright_rate", "max_tilt_deg"} <= set(res["periodic"][-1])
    logs = tmp_path / "outputs" / "tilt_smoke" / "logs"
    assert list(logs.rglob("eval/upright_rate.csv"))  # a curve of the training plots
    assert "| at wall | upright | max tilt (deg) |" in out.stdout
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
    from torchrl_hdp.experts.collect_record import run_demo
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
