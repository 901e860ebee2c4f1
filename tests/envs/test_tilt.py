"""Tilt env: box size / pose randomisation, point cloud of the current size, success, specs.

Expectations come from MuJoCo's own model and data looked up by *name* (``box_g0`` geom,
``box_main`` body, ``table_collision`` / ``wall_collision``), from the task's stated ranges, and
from the box's rigid-body formulas; not from the env's helpers.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch

pytest.importorskip("robosuite")
mujoco = pytest.importorskip("mujoco")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_hdp.envs import tilt as tilt_mod  # noqa: E402
from torchrl_hdp.envs.robosuite import RobosuiteEnv  # noqa: E402
from torchrl_hdp.envs.robosuite_sim import (  # noqa: E402
    eef_pose,
    make_robosuite,
    seeded_reset,
    transform_points,
)

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

# The task's stated ranges (paper / official ManipulationGrasp), written out independently.
HALF_LOW, HALF_HIGH = np.array([0.04, 0.04, 0.01]), np.array([0.08, 0.08, 0.025])
X_RANGE, Y_RANGE, YAW_MAX = (-0.05, 0.05), (0.05, 0.15), np.pi / 6
TABLE_TOP, WALL_FACE_Y = 0.8, 0.30


@functools.cache
def _raw():
    return make_robosuite("tilt", seed=0)


@functools.cache
def _torchrl_env() -> RobosuiteEnv:
    return RobosuiteEnv("tilt", seed=0, n_points=512, max_steps=200)


def _mj(env):
    return env.sim.model._model, env.sim.data._data


def _box_state(env) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """(half-size from geom_size, centre, yaw, rotation matrix), all read by name."""
    m, d = _mj(env)
    g, b = m.geom("box_g0").id, m.body("box_main").id
    r = d.xmat[b].reshape(3, 3).copy()
    return m.geom_size[g].copy(), d.xpos[b].copy(), float(np.arctan2(r[1, 0], r[0, 0])), r


def _hold_box(env, pos: np.ndarray, steps: int) -> list[bool]:
    """Teleport the box to ``pos`` (flat, at rest) before each of ``steps`` control steps."""
    m, d = _mj(env)
    adr = m.jnt_qposadr[m.joint("box_joint0").id]
    vadr = m.jnt_dofadr[m.joint("box_joint0").id]
    hold = np.concatenate([eef_pose(env)[:3], [np.pi, 0.0, 0.0], [-1.0]])
    hold[3:6] = _rotvec(eef_pose(env)[3:])
    out = []
    for _ in range(steps):
        d.qpos[adr : adr + 7] = [*pos, 1.0, 0.0, 0.0, 0.0]
        d.qvel[vadr : vadr + 6] = 0.0
        mujoco.mj_forward(m, d)
        env.step(hold)
        out.append(bool(env._check_success()))
    return out


def _rotvec(q_xyzw: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q_xyzw).as_rotvec()


def test_box_size_and_pose_in_range_and_varied():
    env = _raw()
    halves, yaws = [], []
    for seed in range(12):
        seeded_reset(env, seed)
        half, pos, yaw, r = _box_state(env)
        assert np.all(half >= HALF_LOW - 1e-12) and np.all(half <= HALF_HIGH + 1e-12), half
        assert X_RANGE[0] <= pos[0] <= X_RANGE[1] and Y_RANGE[0] <= pos[1] <= Y_RANGE[1], pos
        assert abs(yaw) <= YAW_MAX + 1e-9
        # resting flat on the table top: z = table top + half thickness, box z-axis vertical
        assert pos[2] == pytest.approx(TABLE_TOP + half[2], abs=1e-9)
        assert r[2, 2] == pytest.approx(1.0, abs=1e-9)
        # clear of the wall: the box's largest y extent stays in front of the wall face
        assert pos[1] + abs(r[1, 0]) * half[0] + abs(r[1, 1]) * half[1] < WALL_FACE_Y
        # the observation reports the full size
        assert np.allclose(env._get_observations(force_update=True)["box_size"], 2 * half)
        halves.append(half)
        yaws.append(yaw)
    halves = np.array(halves)
    assert (halves.max(0) - halves.min(0) > 0.3 * (HALF_HIGH - HALF_LOW)).all()  # really sampled
    assert max(yaws) - min(yaws) > 0.3 * YAW_MAX


def test_box_reproducible_by_seed_and_after_other_resets():
    env = _raw()
    seeded_reset(env, 7)
    first = _box_state(env)[:3]
    seeded_reset(env, 8)
    other = _box_state(env)[:3]
    assert not np.allclose(first[0], other[0])
    seeded_reset(env, 7)
    again = _box_state(env)[:3]
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1])
    assert first[2] == again[2]
    # a freshly built env (hard reset path: new model) gives the same box for the same seed
    fresh = make_robosuite("tilt", seed=7, hard_reset=True)
    assert np.array_equal(_box_state(fresh)[0], first[0])
    assert np.allclose(_box_state(fresh)[1], first[1], atol=1e-12)
    fresh.close()


def test_mass_and_inertia_follow_size():
    env = _raw()
    seeded_reset(env, 3)
    m, _ = _mj(env)
    half = _box_state(env)[0]
    b = m.body("box_main").id
    a, bb, c = 2 * half  # full sides
    mass = 100.0 * a * bb * c
    assert m.body_mass[b] == pytest.approx(mass, rel=1e-9)
    expected = mass / 12.0 * np.array([bb**2 + c**2, a**2 + c**2, a**2 + bb**2])
    assert np.allclose(m.body_inertia[b], expected, rtol=1e-9)
    # visual geom resized with the collision geom
    assert np.array_equal(m.geom_size[m.geom("box_g0_vis").id], half)


def test_box_rests_on_table_after_settling():
    """The resized box does not sink into or float above the table, and does not move."""
    env = _raw()
    seeded_reset(env, 5)
    half, pos0, _, _ = _box_state(env)
    hold = np.concatenate([eef_pose(env)[:3], _rotvec(eef_pose(env)[3:]), [-1.0]])
    for _ in range(10):
        env.step(hold)
    _, pos, _, r = _box_state(env)
    assert pos[2] == pytest.approx(TABLE_TOP + half[2], abs=1e-3)
    assert np.linalg.norm(pos[:2] - pos0[:2]) < 1e-3
    assert r[2, 2] > 0.9999


def test_point_cloud_matches_current_box_size():
    env = _torchrl_env()
    sizes = []
    for seed in (0, 1, 2):
        td = env.reset(reset_seed=seed)
        half = _box_state(env.robosuite_env)[0]
        sizes.append(half)
        local = env.object_points
        # every point on a face: |coordinate| == half-size on one axis, within on the others
        on_face = np.abs(np.abs(local) - half) <= 1e-6
        inside = np.abs(local) <= half + 1e-6
        assert inside.all() and on_face.any(1).all()
        # extents equal the sampled (full) size
        assert np.allclose(local.max(0) - local.min(0), 2 * half, atol=2e-3)
        assert np.allclose(local.max(0), half, atol=1e-3) and np.allclose(
            local.min(0), -half, atol=1e-3
        )
        # the world cloud is the local cloud moved by the box pose, read from MuJoCo
        m, d = _mj(env.robosuite_env)
        b = m.body("box_main").id
        world = local @ d.xmat[b].reshape(3, 3).T + d.xpos[b]
        assert np.allclose(td["point_cloud"].numpy(), world, atol=1e-5)
        # and with the reported pose
        assert np.allclose(
            transform_points(local, td["object_pose"].numpy().astype(float)), world, atol=1e-5
        )
    assert not np.allclose(sizes[0], sizes[1])


def test_success_false_at_rest_true_after_held_lift():
    env = _raw()
    seeded_reset(env, 11)
    hold = np.concatenate([eef_pose(env)[:3], _rotvec(eef_pose(env)[3:]), [-1.0]])
    for _ in range(8):  # resting on the table: never a success
        _, reward, _, _ = env.step(hold)
        assert not env._check_success() and reward == 0.0
    half, pos, _, _ = _box_state(env)
    # lifted 0.2 m (lowest point well above the 0.05 m clearance), held for 4 steps: not yet
    seeded_reset(env, 11)
    assert _hold_box(env, pos + [0.0, -0.1, 0.2], 4) == [False] * 4
    # held a 5th step: success and the sparse reward
    seeded_reset(env, 11)
    flags = _hold_box(env, pos + [0.0, -0.1, 0.2], 6)
    assert flags == [False] * 4 + [True, True]
    assert env.reward() == 1.0
    # released: it falls back and the success ends within a few steps
    for _ in range(15):
        env.step(hold)
    assert not env._check_success()


def test_success_false_when_resting_on_the_wall():
    """A box lying on top of the wall is high above the table but not lifted (wall contact)."""
    env = _raw()
    seeded_reset(env, 11)
    m, _ = _mj(env)
    wall = m.geom("wall_collision").id
    wall_top = float(m.geom_size[wall][2] * 2 + TABLE_TOP)
    half = _box_state(env)[0]
    # centre over the wall (y = 0.325), resting on its top face: slightly above then it settles
    flags = _hold_box(env, np.array([0.0, 0.325, wall_top + half[2] - 1e-4]), 8)
    assert not any(flags)
    assert wall_top - TABLE_TOP == pytest.approx(0.15)


def test_torchrl_env_specs_and_rollout():
    env = _torchrl_env()
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    assert td["next", "point_cloud"].shape == (3, 512, 3)
    assert td["next", "observation"].shape == (3, 13)
    assert td["next", "object_state"].shape == (3, 13)
    assert not td["next", "success"].any()
    # object_state = box pos (3), quat xyzw (4), full size (3), gripper-to-box (3)
    half = _box_state(env.robosuite_env)[0]
    assert torch.allclose(
        td["next", "object_state"][-1, 7:10], torch.tensor(2 * half, dtype=torch.float32)
    )


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="box_half_size_range"):
        tilt_mod.Tilt(
            robots="Panda",
            box_half_size_range=((0.05, 0.05, 0.01), (0.04, 0.08, 0.02)),
            has_offscreen_renderer=False,
            use_camera_obs=False,
        )
    env = _raw()
    with pytest.raises(ValueError, match="compiled size"):
        env.set_box_half_size([0.09, 0.05, 0.02])


@pytest.mark.parametrize("module", ["tilt", "tilt_models", "table_task"])
def test_docstring_examples(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(f"torchrl_hdp.envs.{module}"),
                             optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_finger_geometry_friction_and_aperture():
    """The Tilt gripper: Panda finger geoms by name, friction 2 on them, aperture < smallest box."""
    from torchrl_hdp.envs.robosuite_sim import finger_contacts, finger_geom_ids

    env = _raw()
    m, d = _mj(env)
    names = [
        f"gripper0_right_finger{i}_{p}" for i in (1, 2) for p in ("collision", "pad_collision")
    ]
    for name in [*names, "gripper0_right_finger2_lip_collision"]:
        assert m.geom_friction[m.geom(name).id][0] == pytest.approx(2.0), name
    # the contact readers use exactly these geoms (left = finger1, right = finger2)
    left, right = finger_geom_ids(env, pads_only=False)
    assert {m.geom(int(g)).name for g in left} == {names[0], names[1]}
    lip = "gripper0_right_finger2_lip_collision"
    assert {m.geom(int(g)).name for g in right} == {names[2], names[3], lip}
    assert finger_contacts(env)[0].shape == (2,)
    # other tasks keep robosuite's finger friction (1 on the meshes)
    lift = make_robosuite("lift", seed=0)
    ml = lift.sim.model._model
    assert ml.geom_friction[ml.geom("gripper0_right_finger1_collision").id][0] == pytest.approx(1.0)
    # fully open: the gap between the pads' inner faces stays below the smallest box side (8 cm)
    seeded_reset(env, 0)
    hold = np.concatenate([eef_pose(env)[:3], _rotvec(eef_pose(env)[3:]), [-1.0]])
    for _ in range(15):
        env.step(hold)
    pads = [m.geom(n).id for n in (names[1], names[3])]
    centres = d.geom_xpos[pads]
    axis = (centres[1] - centres[0]) / np.linalg.norm(centres[1] - centres[0])
    # pad half-thickness along the closing axis, from each pad's frame and size
    half_t = [float(np.abs(d.geom_xmat[g].reshape(3, 3).T @ axis) @ m.geom_size[g]) for g in pads]
    gap = float(np.linalg.norm(centres[1] - centres[0])) - sum(half_t)
    assert 0.07 < gap < 2 * HALF_LOW[0], gap


def test_lip_sticks_out_of_the_right_finger_at_its_tip():
    """The lip: on the right finger's tip body, outside its outer face, at the fingertip."""
    env = _raw()
    m, d = _mj(env)
    lip = m.geom("gripper0_right_finger2_lip_collision").id
    assert m.body(m.geom_bodyid[lip]).name == "gripper0_right_finger_joint2_tip"
    assert m.geom_contype[lip] == 1 and m.geom_conaffinity[lip] == 1
    site = m.site("gripper0_right_grip_site").id
    r, p = d.site_xmat[site].reshape(3, 3), d.site_xpos[site]
    centre = (d.geom_xpos[lip] - p) @ r  # grip-site frame: x from left to right finger, z to tips
    pad = (d.geom_xpos[m.geom("gripper0_right_finger2_pad_collision").id] - p) @ r
    assert centre[0] > pad[0] + 0.01  # beyond the right pad, away from the left finger
    assert 0.0 < centre[2] < 0.02  # near the fingertips, past the grip site


def test_smooth_table_and_wall_friction_acts_on_the_box():
    """The box's contacts with the table (wall) have friction 0.4 (0.3), not the box's own 1.

    MuJoCo combines two geoms' friction by the maximum unless one has the higher priority; the
    values come from the contact list itself, for a box resting on the table and pushed on the wall.
    """
    env = make_robosuite("tilt", seed=0)
    seeded_reset(env, 0)
    m, d = _mj(env)
    box, table = m.geom("box_g0").id, m.geom("table_collision").id
    wall = m.geom("wall_collision").id
    assert m.geom_friction[box][0] == pytest.approx(1.0)
    # put the resting box against the wall face, flat, and let MuJoCo find the contacts
    qadr = m.jnt_qposadr[m.body("box_main").jntadr[0]]
    half = m.geom_size[box]
    d.qpos[qadr : qadr + 7] = [0.0, WALL_FACE_Y - half[1] + 1e-4, TABLE_TOP + half[2] - 1e-4,
                               1.0, 0.0, 0.0, 0.0]  # fmt: skip
    mujoco.mj_forward(m, d)
    mu = {}
    for k in range(d.ncon):
        pair = {int(d.contact[k].geom1), int(d.contact[k].geom2)}
        for name, g in (("table", table), ("wall", wall)):
            if pair == {box, g}:
                mu[name] = float(d.contact[k].friction[0])
    assert mu == {"table": pytest.approx(0.4), "wall": pytest.approx(0.3)}


def test_table_tasks_take_robosuite_keywords_over_their_own_defaults():
    """Tilt and Move-T (TableTask) pass robosuite's arguments on; the mixin is no robosuite task."""
    import robosuite
    from robosuite.environments.base import REGISTERED_ENVS

    import torchrl_hdp.envs.movet  # noqa: F401  (registers MoveT)

    assert "TableTask" not in REGISTERED_ENVS and {"Tilt", "MoveT"} <= set(REGISTERED_ENVS)
    kw = dict(robots="Panda", has_renderer=False, has_offscreen_renderer=False,
              use_camera_obs=False)
    movet = robosuite.make("MoveT", **kw)
    assert (movet.horizon, movet.control_freq) == (800, 5)  # the paper's Move-T: 5 Hz, 800 steps
    tilt = robosuite.make("Tilt", horizon=7, reward_scale=2.5, hold_steps=1, **kw)
    assert (tilt.horizon, tilt.control_freq, tilt.hold_steps) == (7, 20, 1)
    tilt.reset()
    assert tilt.reward() == 0.0
    # lift the box clear of table and wall for one control step: success pays reward_scale
    m, d = _mj(tilt)
    qadr = m.jnt_qposadr[m.joint(tilt.box.joints[0]).id]
    d.qpos[qadr : qadr + 3] = [0.0, 0.0, TABLE_TOP + 0.3]
    mujoco.mj_forward(m, d)
    tilt._post_action(np.zeros(7))
    assert tilt.reward() == 2.5
    with pytest.raises(TypeError, match="no_such_argument"):
        robosuite.make("MoveT", no_such_argument=1, **kw)
