"""Converting robomimic HDF5 files by replaying their states (torchrl_hdp.apps.robomimic_convert).

The files are written here in robomimic's layout from a live scripted demonstration (states
before each action, absolute actions, low-dim ``obs/object``), so the expected values come from
the live simulation and from MuJoCo directly, not from the converter.

How physics tests are written here: MuJoCo rounds differently on other CPUs, so nothing pins one
seed's outcome: the live demo is the first successful one of a few seeds (every Can seed of 100
succeeded), and the checks compare a replay with the live run on the same machine.
"""

from __future__ import annotations

import json

import h5py
import mujoco
import numpy as np
import pytest

from torchrl_hdp.apps.robomimic_convert import (
    convert_robomimic_hdf5,
    delta_to_absolute,
    read_env_args,
)
from torchrl_hdp.data import load_dataset, load_meta
from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset
from torchrl_hdp.envs.rotation import action10_to_robosuite, axis_angle_to_matrix
from torchrl_hdp.experts.robosuite import PHASE_NAMES, RobosuiteExpert

PAD_GEOMS = ("gripper0_right_finger1_pad_collision", "gripper0_right_finger2_pad_collision")
HELD = {"lift", "transport"}  # expert phases in which both pads hold the can


def _env_args(env_name: str = "PickPlaceCan", control_delta: bool = False, robots=("Panda",)):
    # robomimic's env_args as robosuite <= 1.4 wrote them
    return json.dumps(
        {
            "env_name": env_name,
            "type": 1,
            "env_kwargs": {
                "robots": list(robots),
                "controller_configs": {"type": "OSC_POSE", "control_delta": control_delta},
            },
        }
    )


@pytest.fixture(scope="module")
def live_demo():
    """A scripted Can demonstration: states before each action, actions, phases, object obs."""
    env = make_robosuite("can", seed=0, horizon=400)
    expert = RobosuiteExpert("can", mode="proficient", seed=0)
    for seed in (3, 4, 5):  # the first that succeeds (seed 3 here; 100 of 100 seeds do)
        obs = seeded_reset(env, seed)
        expert.reset(env, seed)
        states, actions, objects = [], [], []
        for _ in range(300):
            states.append(env.sim.get_state().flatten())
            objects.append(np.array(obs["object-state"]))
            a = expert.act(env)
            actions.append(a)
            obs, _, _, _ = env.step(a)
            if env._check_success():
                break
        if env._check_success():
            break
    assert env._check_success(), "the proficient demonstrator solved none of seeds 3, 4, 5"
    phases = [PHASE_NAMES[p] for p in expert.phase]
    model = env.sim.model._model
    return {
        "states": np.array(states),
        "actions": np.array(actions),
        "object": np.array(objects),
        "phases": phases,
        "model": model,
    }


def _write(path, demo, *, env_args: str | None, actions=None, states=None) -> None:
    with h5py.File(path, "w") as f:
        g = f.create_group("data")
        if env_args is not None:
            g.attrs["env_args"] = env_args
        d = g.create_group("demo_0")
        d["states"] = demo["states"] if states is None else states
        d["actions"] = demo["actions"] if actions is None else actions
        d["obs/object"] = demo["object"]
        dones = np.zeros(len(d["actions"]))
        dones[-1] = 1
        d["dones"] = dones


def _mujoco_kinematics(model, state: np.ndarray) -> mujoco.MjData:
    """MuJoCo's own kinematics of ``state`` (independent of the env and the converter)."""
    data = mujoco.MjData(model)
    data.qpos[:] = state[1 : 1 + model.nq]
    mujoco.mj_kinematics(model, data)
    return data


def _mujoco_pads(model, state: np.ndarray) -> np.ndarray:
    data = _mujoco_kinematics(model, state)
    return np.stack([data.geom_xpos[model.geom(n).id] for n in PAD_GEOMS])


def _mujoco_body_pose(model, state: np.ndarray, body: str) -> tuple[np.ndarray, np.ndarray]:
    data, b = _mujoco_kinematics(model, state), model.body(body).id
    w, x, y, z = data.xquat[b]
    return data.xpos[b].copy(), np.array([x, y, z, w])


def test_absolute_file_matches_the_live_demo(live_demo, tmp_path):
    path = tmp_path / "can_abs.hdf5"
    _write(path, live_demo, env_args=_env_args(control_delta=False))
    meta = convert_robomimic_hdf5(path, tmp_path / "out", n_points=128, log=None)
    assert meta["task"] == "can" and meta["source_actions"] == "absolute"
    assert load_meta(tmp_path / "out")["source"] == "robomimic_hdf5"
    (ep,) = load_dataset(tmp_path / "out")
    n = len(live_demo["actions"])
    assert ep.shape[0] == n
    # fingers: MuJoCo's own pad positions of each stored state
    for t in range(0, n, 7):
        expected = _mujoco_pads(live_demo["model"], live_demo["states"][t])
        np.testing.assert_allclose(ep["fingers"][t].numpy(), expected, atol=1e-6)
    # object pose: the can body's pose in MuJoCo's kinematics of each stored state
    for t in range(0, n, 7):
        pos, xyzw = _mujoco_body_pose(live_demo["model"], live_demo["states"][t], "Can_main")
        np.testing.assert_allclose(ep["object_pose"][t, :3].numpy(), pos, atol=1e-6)
        q = ep["object_pose"][t, 3:].numpy()
        assert abs(abs(float(q @ xyzw)) - 1.0) < 1e-6  # same rotation (q and -q alike)
    # contacts: both pads on the can whenever the demonstrator carries it, none while approaching
    phases = live_demo["phases"]
    held = np.array([p in HELD for p in phases])
    approach = np.array([p == "approach" for p in phases])
    assert held.sum() > 10 and approach.sum() > 5
    flags = ep["in_contact"].numpy()
    assert flags[held].all() and not flags[approach].any()
    points = ep["contact_point"].numpy()
    assert np.abs(points[approach]).max() == 0.0
    # actions pass through; action10 is the same target
    np.testing.assert_allclose(ep["action"].numpy(), live_demo["actions"], atol=1e-6)
    back = action10_to_robosuite(ep["action10"].double()).numpy()
    np.testing.assert_allclose(
        back[:, [0, 1, 2, 6]], live_demo["actions"][:, [0, 1, 2, 6]], atol=1e-5
    )
    # rotation vectors at pi are equal up to sign: compare the rotations
    np.testing.assert_allclose(
        axis_angle_to_matrix(back[:, 3:6]),
        axis_angle_to_matrix(live_demo["actions"][:, 3:6]),
        atol=1e-5,
    )
    assert bool(ep["success"][-1]) and not bool(ep["success"][0])
    assert np.load(tmp_path / "out" / "object_points.npy").shape == (128, 3)


def test_delta_to_absolute_drives_the_same_physics(live_demo):
    """A delta action and its converted absolute target give the same next state.

    Two robosuite envs, one with robosuite's delta controller, one absolute (world frame), start
    from the same stored state; the next states after one control step must agree.
    """
    delta_env = make_robosuite("can", seed=0, absolute=False)
    abs_env = make_robosuite("can", seed=0, absolute=True)
    rng = np.random.default_rng(0)
    site = abs_env.robots[0].eef_site_id["right"]
    base = abs_env.sim.model.site_name2id("robot0_right_center")
    for env in (delta_env, abs_env):  # robosuite's very first step initialises the controller
        env.step(
            np.zeros(7)
            if env is delta_env
            else np.concatenate([env.sim.data.site_xpos[site], [np.pi, 0.0, 0.0, -1.0]])
        )
    worst = 0.0
    for t in rng.choice(len(live_demo["states"]), 6, replace=False):
        s = live_demo["states"][t]
        a = np.concatenate([rng.uniform(-1.2, 1.2, 6), [rng.choice([-1.0, 1.0])]])
        for env in (delta_env, abs_env):
            env.sim.set_state_from_flattened(s)
            env.sim.forward()
        # robosuite's Panda gripper integrates its command across steps (format_action's
        # current_action), a history that is not in the MuJoCo state: start both alike
        grip = delta_env.robots[0].gripper["right"].current_action
        abs_env.robots[0].gripper["right"].current_action = np.array(grip)
        d = abs_env.sim.data
        wxyz = np.empty(4)
        mujoco.mju_mat2Quat(wxyz, d.site_xmat[site])
        eef = np.concatenate([d.site_xpos[site], wxyz[[1, 2, 3, 0]]])
        target = delta_to_absolute(a, eef, d.site_xmat[base].reshape(3, 3))
        delta_env.step(a)
        abs_env.step(target)
        q_delta = delta_env.sim.data.qpos.copy()
        q_abs = abs_env.sim.data.qpos.copy()
        worst = max(worst, float(np.abs(q_delta - q_abs).max()))
    # what is left is rounding in two rotation parametrisations (~1e-9 rad of joint angle)
    assert worst < 1e-7, worst


def test_delta_file_converts_to_absolute_targets(live_demo, tmp_path):
    # a delta "file": zero deltas (hold the current pose) with the demo's gripper commands
    deltas = np.zeros_like(live_demo["actions"])
    deltas[:, 6] = live_demo["actions"][:, 6]
    path = tmp_path / "can_delta.hdf5"
    _write(path, live_demo, env_args=_env_args(control_delta=True), actions=deltas)
    assert read_env_args(path)["absolute"] is False
    convert_robomimic_hdf5(path, tmp_path / "out", n_points=16, log=None)
    (ep,) = load_dataset(tmp_path / "out")
    # a zero delta targets the grip site's own position: observation[:3]
    np.testing.assert_allclose(
        ep["action"][:, :3].numpy(), ep["eef_pose"][:, :3].numpy(), atol=1e-6
    )
    np.testing.assert_array_equal(ep["action"][:, 6].numpy(), deltas[:, 6])


def test_bad_files_raise_naming_the_problem(live_demo, tmp_path):
    path = tmp_path / "bad.hdf5"
    _write(path, live_demo, env_args=_env_args(), states=live_demo["states"][:, :-3])
    with pytest.raises(ValueError, match=r"data/demo_0.*'states'.*does not replay"):
        convert_robomimic_hdf5(path, tmp_path / "o1", log=None)
    _write(path, live_demo, env_args=_env_args(env_name="ToolHang"))
    with pytest.raises(ValueError, match="ToolHang.*pass task"):
        convert_robomimic_hdf5(path, tmp_path / "o2", log=None)
    _write(path, live_demo, env_args=None)
    with pytest.raises(ValueError, match="absolute or delta"):
        convert_robomimic_hdf5(path, tmp_path / "o3", task="can", log=None)
    _write(path, live_demo, env_args=_env_args(robots=("Sawyer",)))
    with pytest.raises(ValueError, match="Sawyer"):
        convert_robomimic_hdf5(path, tmp_path / "o4", log=None)
    with pytest.raises(ValueError, match="7 entries"):
        delta_to_absolute(np.zeros(6), np.zeros(7), np.eye(3))


def test_examples():
    import doctest

    from torchrl_hdp.apps import robomimic_convert

    for module in (robomimic_convert,):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.attempted > 0 and result.failed == 0, module.__name__
