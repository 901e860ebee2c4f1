"""Fast robosuite control: the same ``data.ctrl`` and the same trajectories as robosuite's own.

Every expectation comes from robosuite itself: ``RobotEnv._pre_action`` (the class method, which
the fast path replaces per instance only) computes the reference ctrl on the very same MuJoCo
state, and an env built with ``fast_control=False`` gives the reference trajectory.
"""

from __future__ import annotations

import doctest

import numpy as np
import pytest

pytest.importorskip("robosuite")

from robosuite.environments.robot_env import RobotEnv  # noqa: E402

from torchrl_hdp.envs import robosuite_fast  # noqa: E402
from torchrl_hdp.envs.robosuite import RobosuiteEnv  # noqa: E402
from torchrl_hdp.envs.robosuite_fast import (  # noqa: E402
    fast_control_of,
    install_fast_control,
    remove_fast_control,
)
from torchrl_hdp.envs.robosuite_sim import eef_pose, make_robosuite, seeded_reset  # noqa: E402
from torchrl_hdp.envs.rotation import quat_to_axis_angle  # noqa: E402
from torchrl_hdp.experts.robosuite import RobosuiteExpert  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

#: relative ctrl tolerance the fast path must meet (it is bit-identical in practice)
CTRL_RTOL = 1e-10
#: joint-position tolerance over whole trajectories (rad / m). The ctrl is bit-identical and
#: MuJoCo is deterministic, so the trajectories are too; 1e-9 leaves room only for last-bit
#: rounding amplified by contacts over 100+ steps, far below anything a policy could notice.
TRAJ_ATOL = 1e-9


def _targets(env, n: int, seed: int, spread: float = 0.05) -> np.ndarray:
    """``(n, 7)`` absolute actions around the current grip-site pose, gripper toggled every 10."""
    rng = np.random.default_rng(seed)
    pose = eef_pose(env)
    pos = pose[:3] + rng.uniform(-spread, spread, size=(n, 3))
    aa = np.broadcast_to(quat_to_axis_angle(pose[3:]), (n, 3))
    grip = np.repeat(rng.choice([-1.0, 1.0], size=(n + 9) // 10), 10)[:n, None]
    return np.concatenate([pos, aa, grip], 1)


def _randomise_state(env, rng: np.random.Generator, vel_scale: float) -> None:
    """A random arm / gripper state near the start pose, then MuJoCo's step1 (as env.step)."""
    robot = env.robots[0]
    d = env.sim.data._data
    arm_q = robot._ref_joint_pos_indexes
    d.qpos[arm_q] = robot.init_qpos + rng.uniform(-0.3, 0.3, size=len(arm_q))
    d.qvel[robot._ref_joint_vel_indexes] = rng.normal(0.0, vel_scale, size=len(arm_q))
    g = robot._ref_gripper_joint_pos_indexes["right"]
    d.qpos[g] = np.array([1.0, -1.0]) * rng.uniform(0.0, 0.04)
    env.sim.step1()


def _ctrl_diffs(env, action_fn, n_states: int, n_sub: int, seed: int) -> tuple[list[float], int]:
    """Relative max |fast - robosuite| ctrl differences at policy steps and later substeps, and
    how many of the compared ctrl vectors had an arm torque clipped to its ctrlrange.

    ``action_fn(env, rng, tier)`` draws the action for a state of tier 0 (slow, goal close by:
    no clipping), 1 or 2 (fast, goal far: torques clip)."""
    fast = install_fast_control(env)
    d = env.sim.data._data
    gripper = env.robots[0].gripper["right"]
    rng = np.random.default_rng(seed)
    # one real step first: robosuite's controllers skip their first state update after a reset
    # (Controller.__init__ already ran it), so only from here on do two successive calls of
    # the policy step (reference, then fast) start from the same controller state
    env.step(action_fn(env, rng, 0))
    lo, hi = env.sim.model.actuator_ctrlrange[:7].T
    diffs, clipped, n0 = [], 0, fast.n_substeps
    for k in range(n_states):
        _randomise_state(env, rng, vel_scale=[0.02, 0.3, 3.0][k % 3])
        action = action_fn(env, rng, k % 3)
        # policy step: robosuite's own goal setting; the gripper ramp is stateful, replay it
        ramp = gripper.current_action.copy()
        RobotEnv._pre_action(env, action, policy_step=True)
        ref = d.ctrl.copy()
        gripper.current_action = ramp
        d.ctrl[:] = np.nan  # whatever the fast path does not write shows up
        fast.pre_action(action, policy_step=True)
        diffs.append(float(np.abs(d.ctrl - ref).max() / np.abs(ref).max()))
        for _ in range(n_sub):  # later substeps on the evolving state
            env.sim.step2()
            env.sim.step1()
            RobotEnv._pre_action(env, action, policy_step=False)
            ref = d.ctrl.copy()
            d.ctrl[:] = np.nan
            fast.pre_action(action, policy_step=False)
            diffs.append(float(np.abs(d.ctrl - ref).max() / np.abs(ref).max()))
            clipped += bool(((ref[:7] <= lo) | (ref[:7] >= hi)).any())
    assert fast.n_substeps - n0 == n_states * n_sub  # the substeps really ran the fast path
    return diffs, clipped


def test_ctrl_equals_robosuite_absolute_world_inputs():
    env = make_robosuite("can", seed=0, fast_control=False)

    def action(env, rng, tier):  # around the (randomised) current grip-site pose
        pose = eef_pose(env)
        pos = pose[:3] + rng.uniform(-1, 1, 3) * [0.005, 0.05, 0.3][tier]
        aa = quat_to_axis_angle(pose[3:]) + rng.normal(0.0, [0.01, 0.2, 1.0][tier], 3)
        return np.concatenate([pos, aa, [rng.uniform(-1, 1)]])

    diffs, clipped = _ctrl_diffs(env, action, n_states=30, n_sub=6, seed=1)
    assert len(diffs) == 30 * 7 and 0 < clipped < 30 * 6
    assert max(diffs) <= CTRL_RTOL, max(diffs)
    env.close()


def test_ctrl_equals_robosuite_delta_base_inputs():
    env = make_robosuite("lift", seed=0, absolute=False, fast_control=False)
    ctrl = env.robots[0].part_controllers["right"]
    assert (ctrl.input_type, ctrl.input_ref_frame) == ("delta", "base")
    scale = [0.05, 0.5, 1.2]  # 1.2: beyond the input range, robosuite clips it
    diffs, clipped = _ctrl_diffs(env, lambda e, rng, t: rng.uniform(-1, 1, 7) * scale[t], 30, 6, 2)
    assert len(diffs) == 30 * 7 and 0 < clipped < 30 * 6
    assert max(diffs) <= CTRL_RTOL, max(diffs)
    env.close()


def _max_qpos_deviation(slow, fast, actions) -> float:
    worst = 0.0
    for a in actions:
        slow.step(a)
        fast.step(a)
        worst = max(worst, float(np.abs(slow.sim.data.qpos - fast.sim.data.qpos).max()))
    return worst


def test_scripted_can_grasp_trajectory_matches_robosuite():
    slow = make_robosuite("can", seed=3, fast_control=False)
    fast = make_robosuite("can", seed=3)
    assert fast_control_of(fast) is not None and fast_control_of(slow) is None
    assert np.array_equal(slow.sim.data.qpos, fast.sim.data.qpos)
    expert = RobosuiteExpert("can", mode="proficient", seed=0)
    expert.reset(slow, 3)
    worst, held, steps = 0.0, 0, 0
    while steps < 200 and not slow._check_success():  # approach, grasp (~step 55), carry, place
        a = expert.act(slow)  # the expert reads the reference env; both get the same action
        worst = max(worst, _max_qpos_deviation(slow, fast, [a]))
        held += expert._held()
        steps += 1
    assert slow._check_success() and fast._check_success() and held > 20  # through contact
    assert fast_control_of(fast).n_substeps == steps * 24
    assert worst <= TRAJ_ATOL, worst
    assert np.array_equal(slow.sim.data.ctrl, fast.sim.data.ctrl)
    slow.close()
    fast.close()


def test_tilt_task_and_resets_match_robosuite():
    slow = make_robosuite("tilt", seed=5, hard_reset=True, fast_control=False)
    fast = make_robosuite("tilt", seed=5, hard_reset=True)
    worst = _max_qpos_deviation(slow, fast, _targets(slow, 40, seed=0))
    # a hard reset rebuilds the MuJoCo model and robosuite's controllers: the fast path rebinds
    old_data = fast_control_of(fast)._d
    seeded_reset(slow, 6)
    seeded_reset(fast, 6)
    worst = max(worst, _max_qpos_deviation(slow, fast, _targets(slow, 40, seed=1)))
    assert fast_control_of(fast)._d is fast.sim.data._data and fast.sim.data._data is not old_data
    assert fast_control_of(fast).n_substeps == 80 * 24
    assert worst <= TRAJ_ATOL, worst
    slow.close()
    fast.close()


def test_robosuite_env_passes_the_flag_and_steps_alike():
    import torch

    envs = [RobosuiteEnv("lift", seed=0, point_cloud=False, fast_control=f) for f in (False, True)]
    assert fast_control_of(envs[0].robosuite_env) is None
    assert fast_control_of(envs[1].robosuite_env) is not None
    tds = [e.reset(reset_seed=4) for e in envs]
    rng = np.random.default_rng(0)
    for _ in range(15):
        a = torch.as_tensor(rng.uniform(-1, 1, 10), dtype=torch.float32)
        tds = [e.step(td.set("action", a))["next"] for e, td in zip(envs, tds)]
        assert torch.equal(tds[0]["observation"], tds[1]["observation"])


def test_unsupported_configurations_raise_clearly():
    with pytest.raises(ValueError, match=r"lite_physics=False.*fast_control=False"):
        make_robosuite("lift", seed=0, lite_physics=False)
    env = make_robosuite("lift", seed=0, lite_physics=False, fast_control=False)
    assert fast_control_of(env) is None
    env.close()

    import robosuite
    from robosuite.controllers import load_composite_controller_config

    cfg = load_composite_controller_config(robot="Panda")
    cfg["body_parts"]["right"]["impedance_mode"] = "variable"
    env = robosuite.make("Lift", robots="Panda", controller_configs=cfg, has_renderer=False,
                         has_offscreen_renderer=False, use_camera_obs=False)  # fmt: skip
    with pytest.raises(ValueError, match=r"impedance_mode 'fixed'"):
        install_fast_control(env)
    assert fast_control_of(env) is None and "_pre_action" not in vars(env)
    env.close()


def test_install_is_idempotent_and_removable():
    env = make_robosuite("lift", seed=0)
    fast = fast_control_of(env)
    assert install_fast_control(env) is fast
    assert env._pre_action == fast.pre_action
    remove_fast_control(env)
    assert fast_control_of(env) is None
    assert env._pre_action.__func__ is RobotEnv._pre_action
    env.step(np.concatenate([eef_pose(env)[:3], quat_to_axis_angle(eef_pose(env)[3:]), [-1.0]]))
    env.close()


def test_docstring_examples():
    result = doctest.testmod(robosuite_fast, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
