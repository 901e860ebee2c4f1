"""Move-T env: IoU against hand-computed overlaps, stages on constructed states, falls, specs.

IoU expectations are areas of rectangle overlaps worked out by hand (the T is a 16 x 4 cm bar on
a 4 x 12 cm stem, area 112 cm^2); MuJoCo quantities are looked up by *name* (``tblock_root``
body, ``gripper0_right_grip_site``); states are set directly (the T's pose, the arm driven to a
pose), never taken from one seed's rollout.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import torch

pytest.importorskip("robosuite")
mujoco = pytest.importorskip("mujoco")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_hdp.envs import movet as mt  # noqa: E402
from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

AREA = 0.16 * 0.04 + 0.04 * 0.12  # 0.0112 m^2
TABLE_TOP = 0.8
TARGET = (0.0, 0.0, math.pi / 4)
END_ZONE = (-0.15, 0.27)


def _iou_from_overlap(inter: float) -> float:
    return inter / (2 * AREA - inter)


@functools.cache
def _raw():
    return make_robosuite("movet", seed=0, control_freq=5)


@functools.cache
def _torchrl_env() -> mt.MoveTEnv:
    return mt.MoveTEnv(seed=0, n_points=128, max_steps=40)


def _mj(env):
    return env.sim.model._model, env.sim.data._data


def _site(env) -> tuple[np.ndarray, np.ndarray]:
    m, d = _mj(env)
    s = m.site("gripper0_right_grip_site").id
    return d.site_xpos[s].copy(), d.site_xmat[s].reshape(3, 3).copy()


def _drive(env, xyz, yaw: float, steps: int, grip: float = -1.0) -> None:
    """Command the grip site to a pose for ``steps`` control steps (the controller's job)."""
    a = mt.movet_action_to_robosuite(np.array([*xyz, yaw, grip]))
    for _ in range(steps):
        env.step(a)


# ----------------------------------------------------------------------------- IoU


@pytest.mark.parametrize(
    "pose, other, inter",
    [
        # identical
        ((0.1, -0.2, 0.7), (0.1, -0.2, 0.7), AREA),
        # 2 cm along the bar: bars keep 14 x 4, stems overlap 2 x 12
        ((0.02, 0.0, 0.0), (0.0, 0.0, 0.0), 0.14 * 0.04 + 0.02 * 0.12),
        # 4 cm along the bar: bars keep 12 x 4, stems only touch
        ((0.04, 0.0, 0.0), (0.0, 0.0, 0.0), 0.12 * 0.04),
        # 1 cm up the stem: bars 16 x 3, stems 4 x 11, the shifted stem's top 4 x 1 in the bar
        ((0.0, 0.01, 0.0), (0.0, 0.0, 0.0), 0.16 * 0.03 + 0.04 * 0.11 + 0.04 * 0.01),
        # half a turn about the bar-stem junction: each bar meets the other's stem, 4 x 4 twice
        ((0.0, 0.0, math.pi), (0.0, 0.0, 0.0), 2 * 0.04 * 0.04),
        # far apart
        ((0.5, 0.5, 0.3), (0.0, 0.0, 0.0), 0.0),
    ],
)
def test_iou_matches_hand_computed_overlaps(pose, other, inter):
    assert mt.footprint_iou(pose, other) == pytest.approx(_iou_from_overlap(inter), abs=1e-9)
    assert mt.footprint_iou(other, pose) == pytest.approx(_iou_from_overlap(inter), abs=1e-9)


def test_iou_of_a_shift_in_the_targets_frame():
    """The 1 cm shift up the stem (IoU 0.0096 / 0.0128 = 0.75) seen from the target's frame."""
    c, s = math.cos(TARGET[2]), math.sin(TARGET[2])
    shifted = (TARGET[0] - s * 0.01, TARGET[1] + c * 0.01, TARGET[2])  # +1 cm along the T's y
    assert mt.footprint_iou(shifted) == pytest.approx(0.75, abs=1e-9)
    env = _raw()
    seeded_reset(env, 0)
    env.set_t_pose(*shifted)
    assert env.iou() == pytest.approx(0.75, abs=1e-6)


def test_t_outline_and_polygon():
    poly = mt.t_polygon((0.0, 0.0, 0.0))
    assert poly.area == pytest.approx(AREA)
    assert poly.bounds == pytest.approx((-0.08, -0.12, 0.08, 0.04))
    # a quarter turn: the stem points along +x
    assert mt.t_polygon((0.0, 0.0, math.pi / 2)).bounds == pytest.approx((-0.04, -0.08, 0.12,
                                                                          0.08))  # fmt: skip


def test_collision_geoms_match_the_footprint():
    """The T's two MuJoCo boxes (read by name) tile the outline the IoU uses."""
    env = _raw()
    seeded_reset(env, 0)
    env.set_t_pose(0.05, -0.1, 0.4)
    m, d = _mj(env)
    area = 0.0
    for name in ("tblock_bar", "tblock_stem"):
        g = m.geom(name).id
        hx, hy, hz = m.geom_size[g]
        assert hz == pytest.approx(0.015)
        area += 4 * hx * hy
        # every corner of the box's footprint lies on the polygon
        r, p = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
        poly = mt.t_polygon((0.05, -0.1, 0.4)).buffer(1e-7)
        from shapely.geometry import Point

        for sx in (-1, 1):
            for sy in (-1, 1):
                corner = p + r @ np.array([sx * hx, sy * hy, 0.0])
                assert poly.covers(Point(corner[:2]))
    assert area == pytest.approx(AREA)


# ----------------------------------------------------------------------------- reset


def test_reset_distribution_and_reproducibility():
    env = _raw()
    poses = []
    for seed in range(12):
        seeded_reset(env, seed)
        m, d = _mj(env)
        b = m.body("tblock_root").id
        x, y, z = d.xpos[b]
        r = d.xmat[b].reshape(3, 3)
        assert -0.1 <= x <= 0.15 and -0.25 <= y <= 0.25
        assert z == pytest.approx(TABLE_TOP + 0.015, abs=1e-9) and r[2, 2] == pytest.approx(1.0)
        yaw = math.atan2(r[1, 0], r[0, 0])
        assert mt.footprint_iou((x, y, yaw), TARGET) <= 0.2
        # the whole T is on the table (0.6 x 0.8 centred at the origin)
        minx, miny, maxx, maxy = mt.t_polygon((x, y, yaw)).bounds
        assert -0.3 < minx and maxx < 0.3 and -0.4 < miny and maxy < 0.4
        poses.append((x, y, yaw))
    poses = np.array(poses)
    assert np.ptp(poses[:, 2]) > 2.0 and np.ptp(poses[:, 0]) > 0.1  # really drawn
    seeded_reset(env, 5)
    again = env.t_pose2d()
    assert again == pytest.approx(tuple(poses[5]), abs=1e-12)


# ----------------------------------------------------------------------------- stages


def test_stages_on_constructed_states():
    env = _raw()
    seeded_reset(env, 1)
    assert not env.stage1_success() and not env.stage2_success()
    # the T on its target, the gripper at home (x ~ 0, y ~ 0, 1 m up): stage 1 only
    env.set_t_pose(*TARGET)
    home = _site(env)[0]
    assert abs(home[0] - END_ZONE[0]) > 0.04 or abs(home[1] - END_ZONE[1]) > 0.04
    assert env.iou() == pytest.approx(1.0) and env.t_resting()
    assert env.stage1_success() and not env.stage2_success() and not env._check_success()
    # drive the gripper over the end zone (high above the table, clear of the T)
    _drive(env, (END_ZONE[0], END_ZONE[1], 0.95), math.pi / 2, 15)
    p = _site(env)[0]
    assert abs(p[0] - END_ZONE[0]) < 0.04 and abs(p[1] - END_ZONE[1]) < 0.04
    env.set_t_pose(*TARGET)
    assert env.gripper_in_end_zone() and env.stage2_success() and env.reward() == 1.0
    # T 1 cm off along its stem (IoU 0.75 < 0.8): neither stage
    c, s = math.cos(TARGET[2]), math.sin(TARGET[2])
    env.set_t_pose(TARGET[0] - s * 0.01, TARGET[1] + c * 0.01, TARGET[2])
    assert not env.stage1_success() and not env.stage2_success() and env.reward() == 0.0
    # 3 mm off (IoU > 0.8): both again
    env.set_t_pose(TARGET[0] - s * 0.003, TARGET[1] + c * 0.003, TARGET[2])
    assert 0.8 < env.iou() < 1.0 and env.stage2_success()
    # on target but held 5 cm up: the footprint overlaps, but the T is not placed
    env.set_t_pose(*TARGET, z=TABLE_TOP + 0.065)
    assert env.iou() == pytest.approx(1.0) and not env.t_resting()
    assert not env.stage1_success() and not env.stage2_success()


def test_gripper_end_zone_is_the_square_around_its_centre():
    env = _raw()
    seeded_reset(env, 2)
    env.set_t_pose(*TARGET)
    # just inside one corner of the 8 cm square, then 1.5 cm outside it
    _drive(env, (END_ZONE[0] + 0.03, END_ZONE[1] - 0.03, 0.95), math.pi / 2, 15)
    assert env.gripper_in_end_zone()
    _drive(env, (END_ZONE[0] + 0.055, END_ZONE[1], 0.95), math.pi / 2, 10)
    p = _site(env)[0]
    assert p[0] - END_ZONE[0] > 0.04
    assert not env.gripper_in_end_zone() and not env.stage2_success()


def test_t_off_the_table():
    env = _raw()
    seeded_reset(env, 3)
    assert not env.t_off_table()
    env.set_t_pose(0.45, 0.0, 0.0, z=TABLE_TOP - 0.1)  # beyond the +x edge, below the top
    assert env.t_off_table() and not env.stage1_success()
    env.set_t_pose(0.0, 0.0, 0.0, z=TABLE_TOP - 0.01)  # 1 cm below: not yet
    assert not env.t_off_table()


# ----------------------------------------------------------------------------- actions


def test_actions_map_to_a_downward_gripper_at_yaw():
    for yaw in (0.0, 0.7, -2.0, math.pi):
        a7 = mt.movet_action_to_robosuite(np.array([0.1, 0.2, 0.9, yaw, 1.0]))
        rv = a7[3:6]
        angle = float(np.linalg.norm(rv))
        axis = rv / angle
        # Rodrigues' formula by hand
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        r = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
        c, s = math.cos(yaw), math.sin(yaw)
        assert np.allclose(r, [[c, s, 0], [s, -c, 0], [0, 0, -1]], atol=1e-9)
        assert a7[:3].tolist() == [0.1, 0.2, 0.9] and a7[6] == 1.0
        a10 = mt.movet_action_to_action10(np.array([0.1, 0.2, 0.9, yaw, 1.0]))
        assert np.allclose(a10[3:9], [c, s, 0.0, s, -c, 0.0])  # the 6-D: first two columns
        back = mt.action10_to_movet_action(a10)
        assert math.isclose(math.cos(back[3] - yaw), 1.0, abs_tol=1e-9)
    # a tilted 10-D rotation keeps its closing axis's heading
    tilt = np.array([0, 0, 0.9, math.cos(0.5) * 0.8, math.sin(0.5) * 0.8, 0.6, 0, 0, -1, 0])
    assert mt.action10_to_movet_action(tilt)[3] == pytest.approx(0.5)


def test_the_arm_reaches_the_commanded_yaw_pointing_down():
    env = _raw()
    seeded_reset(env, 4)
    for yaw in (1.2, 2.4):
        _drive(env, (0.05, -0.05, 0.95), yaw, 25)
        p, r = _site(env)
        assert np.allclose(p, [0.05, -0.05, 0.95], atol=0.005)
        assert math.cos(math.atan2(r[1, 0], r[0, 0]) - yaw) > math.cos(0.03)
        assert r[2, 2] < -0.999  # approach axis down


def test_bad_input_raises():
    with pytest.raises(ValueError, match="last dimension 5"):
        mt.movet_action_to_robosuite(np.zeros(7))
    with pytest.raises(ValueError, match="action_layout"):
        mt.MoveTEnv(action_layout="6d")
    with pytest.raises(ValueError, match="absolute"):
        mt.MoveTEnv(absolute=False)
    env = _torchrl_env()
    env.reset()
    with pytest.raises(ValueError, match="5 finite action entries"):
        env.step(env.reset().set("action", torch.zeros(5) * float("nan")))
    with pytest.raises(ValueError, match="n >= 1"):
        mt.t_point_cloud(0)


# ----------------------------------------------------------------------------- TorchRL env


def test_torchrl_env_specs_and_keys():
    env = _torchrl_env()
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    assert td["action"].shape == (3, 5)
    assert td["next", "point_cloud"].shape == (3, 128, 3)
    assert td["next", "observation"].shape == (3, 13)
    assert td["next", "object_state"].shape == (3, 10)
    for key in ("iou", "stage1_success", "off_table", "success"):
        assert td["next", key].shape == (3, 1)
    ten = mt.MoveTEnv(seed=0, point_cloud=False, action_layout="10d", max_steps=5)
    check_env_specs(ten, seed=0)
    assert ten.action_spec.shape == (10,)


def test_point_cloud_is_the_prebuilt_cloud_moved_by_the_pose():
    env = _torchrl_env()
    td = env.reset(reset_seed=7)
    local = mt.t_point_cloud(128, seed=0)
    m, d = _mj(env.robosuite_env)
    b = m.body("tblock_root").id
    world = local @ d.xmat[b].reshape(3, 3).T + d.xpos[b]
    assert np.allclose(td["point_cloud"].numpy(), world, atol=1e-5)
    other = env.reset(reset_seed=8)["point_cloud"].numpy()
    assert not np.allclose(other, world, atol=1e-3)  # another pose
    assert np.array_equal(env.object_points, local)  # the same cloud every episode


def test_point_cloud_on_the_t_surface():
    pts = mt.t_point_cloud(2000, seed=3)
    from shapely.geometry import Point

    poly = mt.t_polygon((0.0, 0.0, 0.0))
    on_cap = np.isclose(np.abs(pts[:, 2]), 0.015)
    for p, cap in zip(pts, on_cap):
        q = Point(p[:2])
        if cap:
            assert poly.buffer(1e-9).covers(q)
        else:
            assert poly.exterior.distance(q) < 1e-9  # on a side face
    # area-weighted: caps 2 x 112 cm^2, sides perimeter 56 cm x 3 cm = 168 cm^2
    share = on_cap.mean()
    assert share == pytest.approx(224 / (224 + 168), abs=0.04)
    # nothing on the inner face where the stem meets the bar (y = 0, |x| < 0.02, inside)
    inner = (np.abs(pts[:, 1]) < 1e-9) & (np.abs(pts[:, 0]) < 0.02 - 1e-9) & ~on_cap
    assert not inner.any()


def test_contacts_count_any_part_of_a_finger():
    """A T overlapping the left finger's body (not its pad) is a left-finger contact."""
    env = _torchrl_env()
    env.reset(reset_seed=0)
    sim = env.robosuite_env
    m, d = _mj(sim)
    g = m.geom("gripper0_right_finger1_collision").id
    p = d.geom_xpos[g].copy()
    # the bar's far edge 3 mm into the finger body from outside, at the finger's height
    sim.set_t_pose(p[0], p[1] - 0.04 - 0.008, 0.0, z=p[2])
    td = env.set_state(env.get_state())
    names = set()
    for k in range(d.ncon):
        a, b = m.geom(d.contact[k].geom1).name, m.geom(d.contact[k].geom2).name
        if "tblock" in a + b:
            names |= {a, b}
    left = any("finger1" in n for n in names)
    right = any("finger2" in n for n in names)
    assert left  # the constructed overlap
    assert td["in_contact"].tolist() == [left, right]
    assert not any("finger1_pad" in n for n in names)  # the body, not the pad
    assert float(td["contact_point"][0].norm()) > 0


def test_fall_terminates_and_success_terminates():
    env = mt.MoveTEnv(seed=0, point_cloud=False, max_steps=50)
    td = env.reset(reset_seed=1)
    home = td["eef_pose"][:3].double().numpy()
    hold = torch.tensor([*home, math.pi / 2, -1.0], dtype=torch.float32)
    env.robosuite_env.set_t_pose(0.6, 0.0, 0.0, z=TABLE_TOP - 0.1)  # off the table, falling
    out = env.step(td.set("action", hold))["next"]
    assert out["off_table"].item() and out["terminated"].item() and out["done"].item()
    assert not out["success"].item() and out["reward"].item() == 0.0
    # gripper driven over the end zone, T on its target: success ends the episode
    td = env.reset(reset_seed=1)
    go = torch.tensor([END_ZONE[0], END_ZONE[1], 0.95, math.pi / 2, -1.0], dtype=torch.float32)
    for _ in range(15):
        out = env.step(td.set("action", go))["next"]
        assert not out["terminated"].item()
        td = out
    env.robosuite_env.set_t_pose(*TARGET)
    out = env.step(td.set("action", go))["next"]
    assert out["stage1_success"].item() and out["success"].item()
    assert out["terminated"].item() and out["reward"].item() == 1.0
    assert out["iou"].item() == pytest.approx(1.0, abs=1e-3)
    # without terminate_on_success the episode goes on
    keep = mt.MoveTEnv(seed=0, point_cloud=False, max_steps=50, terminate_on_success=False)
    td = keep.reset(reset_seed=1)
    for _ in range(15):
        td = keep.step(td.set("action", go))["next"]
    keep.robosuite_env.set_t_pose(*TARGET)
    out = keep.step(td.set("action", go))["next"]
    assert out["success"].item() and not out["terminated"].item()


def test_paper_defaults():
    assert mt.HORIZONS == {"T_o": 2, "T_p": 16, "T_a": 8, "T_r": 8}
    assert (mt.TAU_L, mt.TAU_F, mt.END_EFFECTOR_SIZE) == (0.002, 0.0075, 0.03)
    assert mt.TAU_R == pytest.approx(math.pi / 180)
    assert (mt.CONTROL_FREQ, mt.MAX_STEPS, mt.N_POINTS, mt.IOU_THRESHOLD) == (5, 800, 700, 0.8)
    env = _raw()
    assert env.control_freq == 5
    assert env.control_timestep == pytest.approx(0.2)


@pytest.mark.parametrize("module", ["movet", "movet_geometry", "movet_task"])
def test_docstring_examples(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(f"torchrl_hdp.envs.{module}"),
                             optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
