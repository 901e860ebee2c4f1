"""A fast per-substep control path for the robosuite configuration HDP uses.

robosuite 1.5.1 runs its whole Python controller stack on every 2 ms physics substep (25 per
20 Hz env step): ``RobotEnv._pre_action`` -> ``Robot.control`` -> ``CompositeController`` ->
``OperationalSpaceController.run_controller`` + ``SimpleGripController.run_controller``. That
costs ~0.6 ms per substep, several times MuJoCo's own ``mj_step1`` + ``mj_step2``. Between two
policy steps nothing in it changes except the sim state it reads, so this module replaces the
env's ``_pre_action`` (per instance) by :class:`FastControl`:

* the **policy step** (the first substep of ``env.step``) still runs robosuite's own
  ``_pre_action``: goal setting (absolute or delta input), the gripper's stateful ramp
  (``PandaGripper.format_action``), the robot's proprioceptive buffers and that substep's ctrl
  are robosuite's, bit for bit;
* the **other substeps** recompute the OSC torques with the same numpy / MuJoCo calls on the
  same shapes as robosuite (``mj_jacSite``, ``mj_fullM``, robosuite's own jitted
  ``opspace_matrices`` and ``orientation_error``), with every id, index, gain and limit looked up
  once per episode, and write ``data.ctrl`` as ``Robot.control`` does (clipped to the actuator
  ``ctrlrange``); the gripper's ctrl is the one robosuite wrote at the policy step (its simple
  grip controller outputs a constant until the next goal).

What it assumes, checked when installed and again whenever robosuite rebuilds its controllers
(every reset): one Panda on a fixed base welded to the world (so the controller origin is
constant and its velocity is zero), robosuite's BASIC composite controller with exactly the
parts ``right`` (OSC_POSE: orientation control, fixed impedance, no interpolators, uncoupled
position / orientation, ``input_ref_frame`` world or base) and ``right_gripper``
(``SimpleGripController`` with action scaling, no interpolator), ``lite_physics`` on, both parts
enabled, and ``RobotEnv``'s own ``_pre_action``. Anything else raises ``ValueError`` (at install,
or at the first policy step after a reset that changed it).

Between policy steps robosuite's controller objects are not touched except ``torques`` (the OSC
controller's latest output): ``ref_pos``, ``J_full``, ``mass_matrix``... keep the values of the
policy step's substep. Nothing in torchrl_hdp reads them; the goal, gains and origin they hold
are exactly the ones used here.

Example:
    >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite  # doctest: +SKIP
    >>> env = make_robosuite("lift", seed=0, fast_control=False)  # doctest: +SKIP
    >>> fast = install_fast_control(env)  # doctest: +SKIP
    >>> obs, *_ = env.step(np.zeros(7))  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from robosuite.utils.control_utils import opspace_matrices, orientation_error

__all__ = ["FastControl", "install_fast_control", "remove_fast_control", "fast_control_of"]

_ATTR = "_hdp_fast_control"
#: robosuite's nullspace gains (``control_utils.nullspace_torques`` defaults: kp 10, kv critical)
_NULL_KP = 10
_NULL_KV = np.sqrt(_NULL_KP) * 2


def _unsupported(why: str) -> ValueError:
    return ValueError(
        f"fast robosuite control does not cover this configuration: {why}; build the env with "
        "fast_control=False (make_robosuite / RobosuiteEnv) to run robosuite's own controller"
    )


def _check(env) -> tuple[Any, Any, Any]:
    """Validate ``env`` for the fast path; return (robot, OSC controller, gripper controller)."""
    from robosuite.controllers.composite.composite_controller import CompositeController
    from robosuite.controllers.parts.arm.osc import OperationalSpaceController
    from robosuite.controllers.parts.gripper.simple_grip import SimpleGripController
    from robosuite.environments.robot_env import RobotEnv
    from robosuite.robots.fixed_base_robot import FixedBaseRobot

    if not isinstance(env, RobotEnv) or type(env)._pre_action is not RobotEnv._pre_action:
        raise _unsupported(f"{type(env).__name__} does not use RobotEnv's own _pre_action")
    if not env.lite_physics:
        raise _unsupported("lite_physics=False (the controller would call mj_forward itself)")
    if len(env.robots) != 1:
        raise _unsupported(f"{len(env.robots)} robots (only one is supported)")
    robot = env.robots[0]
    if type(robot) is not FixedBaseRobot or robot.name != "Panda":
        raise _unsupported(
            f"robot {robot.name!r} ({type(robot).__name__}); only a fixed-base Panda"
        )
    cc = robot.composite_controller
    if type(cc) is not CompositeController:
        raise _unsupported(f"composite controller {type(cc).__name__} (only robosuite's BASIC)")
    parts = list(cc.part_controllers)
    if parts != ["right", "right_gripper"]:
        raise _unsupported(f"controller parts {parts} (expected ['right', 'right_gripper'])")
    if not (robot._enabled_parts.get("right") and robot._enabled_parts.get("right_gripper")):
        raise _unsupported("a disabled body part")
    arm, grip = cc.part_controllers["right"], cc.part_controllers["right_gripper"]
    if type(arm) is not OperationalSpaceController:
        raise _unsupported(f"arm controller {type(arm).__name__} (only OSC_POSE)")
    checks = {
        "orientation control (OSC_POSE, not OSC_POSITION)": arm.use_ori,
        "impedance_mode 'fixed'": arm.impedance_mode == "fixed",
        "no interpolators": arm.interpolator_pos is None and arm.interpolator_ori is None,
        "uncouple_pos_ori=True": arm.uncoupling,
        "input_ref_frame 'world' or 'base'": arm.input_ref_frame in ("world", "base"),
        "a single reference site": arm.num_ref_sites == 1,
        "controller lite_physics": arm.lite_physics,
    }
    for what, ok in checks.items():
        if not ok:
            raise _unsupported(f"the arm controller needs {what}")
    if type(grip) is not SimpleGripController or grip.interpolator is not None:
        raise _unsupported("gripper controller is not robosuite's simple grip without interpolator")
    if not grip.use_action_scaling:
        raise _unsupported("gripper controller without action scaling")
    m = env.sim.model._model
    center = m.site(f"{arm.naming_prefix}{arm.part_name}_center").id
    if int(m.body_weldid[m.site_bodyid[center]]) != 0:
        raise _unsupported("the arm's base moves (its controller origin would move with it)")
    return robot, arm, grip


@numba.njit(cache=True)
def _osc_substep(
    jacp, jacr, full_m, qpos, qvel, bias, site_pos, site_mat, goal_pos, goal_ori, kp, kd,
    initial_joint, qpos_idx, qvel_idx, arm_act, lo, hi, grip_act, grip_ctrl, ctrl, out,
):  # fmt: skip
    """One substep's OSC torques, clipped into ``data.ctrl`` with the gripper's ctrl (jitted).

    Arguments: ``jacp, jacr`` (3, nv) of the grip site, ``full_m`` (nv, nv), ``qpos, qvel,
    qfrc_bias``, the site's position and (3, 3) orientation, the world-frame goal position and
    orientation, ``kp, kd`` (6,), the nullspace's initial joints, the arm's qpos / qvel indices
    (int64), its actuator ids and ctrl limits, the gripper's actuator ids and ctrl, ``data.ctrl``
    and the (n,) output for the unclipped torques. Same operations, in the same order and on
    the same array layouts, as robosuite's ``Controller.update``, ``OSC.run_controller`` (with
    robosuite's own jitted ``opspace_matrices`` / ``orientation_error``) and ``Robot.control``.

    Example:
        >>> _osc_substep.__name__
        '_osc_substep'
    """
    n = qvel_idx.shape[0]
    # Controller.update: C-ordered Jacobians, the mass matrix as robosuite's fancy index
    # leaves it (Fortran order), joint state copies
    j_pos, j_ori, j_full = np.empty((3, n)), np.empty((3, n)), np.empty((6, n))
    mass = np.empty((n, n)).T
    for j in range(n):
        for i in range(3):
            j_pos[i, j] = jacp[i, qvel_idx[j]]
            j_ori[i, j] = jacr[i, qvel_idx[j]]
            j_full[i, j] = j_pos[i, j]
            j_full[3 + i, j] = j_ori[i, j]
        for i in range(n):
            mass[i, j] = full_m[qvel_idx[i], qvel_idx[j]]
    joint_pos, joint_vel = qpos[qpos_idx], qvel[qvel_idx]
    # OSC.run_controller, world-frame goal; the welded base's velocity term is exactly zero
    ori_error = orientation_error(goal_ori, site_mat)
    force = np.multiply(goal_pos - site_pos, kp[0:3]) + np.multiply(-np.dot(jacp, qvel), kd[0:3])
    torque = np.multiply(ori_error, kp[3:6]) + np.multiply(-np.dot(jacr, qvel), kd[3:6])
    _, lambda_pos, lambda_ori, nullspace = opspace_matrices(mass, j_full, j_pos, j_ori)
    wrench = np.concatenate((np.dot(lambda_pos, force), np.dot(lambda_ori, torque)))
    torques = np.dot(j_full.T, wrench) + bias[qvel_idx]
    # control_utils.nullspace_torques
    pose_torques = np.dot(mass, _NULL_KP * (initial_joint - joint_pos) - _NULL_KV * joint_vel)
    torques += np.dot(nullspace.transpose(), pose_torques)
    # Robot.control: clip to the actuators' ctrlrange and write data.ctrl
    for i in range(n):
        out[i] = torques[i]
        ctrl[arm_act[i]] = np.minimum(np.maximum(torques[i], lo[i]), hi[i])  # = np.clip
    for i in range(grip_act.shape[0]):
        ctrl[grip_act[i]] = grip_ctrl[i]


class FastControl:
    """The per-instance replacement of ``env._pre_action`` (see the module docstring).

    Build it with :func:`install_fast_control`; ``slow_pre_action`` is robosuite's own bound
    method it still calls at policy steps.

    Example:
        >>> fast = install_fast_control(env)  # doctest: +SKIP
        >>> fast.env is env  # doctest: +SKIP
        True
    """

    def __init__(self, env) -> None:
        self.env = env
        self.slow_pre_action = env._pre_action
        self.action_dim = int(env.action_dim)
        #: substeps this object computed (the others ran robosuite's own controller)
        self.n_substeps = 0
        self._arm = None
        self._bind()

    # ------------------------------------------------------------------ per-episode constants

    def _bind(self) -> None:
        """Look up everything the substep needs (again after a reset rebuilt the controllers)."""
        import mujoco

        robot, arm, grip = _check(self.env)
        m, d = self.env.sim.model._model, self.env.sim.data._data
        self._mj_jacsite, self._mj_fullm = mujoco.mj_jacSite, mujoco.mj_fullM
        self._m, self._d, self._robot, self._arm, self._grip = m, d, robot, arm, grip
        # views onto MjData's buffers (fixed for the MjData's life), so no attribute lookups
        self._qpos, self._qvel, self._qm, self._bias = d.qpos, d.qvel, d.qM, d.qfrc_bias
        self._ctrl = d.ctrl
        self._sid = sid = int(m.site(arm.ref_name).id)
        self._site_pos, self._site_mat = d.site_xpos[sid], d.site_xmat[sid].reshape(3, 3)
        # int64 / float64 throughout, so the jitted kernel compiles (and caches) one signature
        self._qpos_idx = np.asarray(arm.qpos_index, dtype=np.int64)
        self._qvel_idx = np.asarray(arm.qvel_index, dtype=np.int64)
        self._jacp, self._jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        self._n = len(self._qvel_idx)
        self._full_m = np.ndarray(shape=(m.nv, m.nv), dtype=np.float64, order="C")
        arm_act = robot._ref_actuators_indexes_dict["right"]
        grip_act = robot._ref_actuators_indexes_dict["right_gripper"]
        self._arm_act = np.asarray(arm_act, dtype=np.int64)
        self._grip_act = np.asarray(grip_act, dtype=np.int64)
        rng = m.actuator_ctrlrange
        self._arm_lo, self._arm_hi = rng[arm_act, 0].copy(), rng[arm_act, 1].copy()
        self._kp, self._kd = np.asarray(arm.kp, np.float64), np.asarray(arm.kd, np.float64)
        self._initial_joint = np.asarray(arm.initial_joint, np.float64)
        self._goal_pos = self._goal_ori = self._grip_ctrl = None  # set at the next policy step

    def _sync_goal(self) -> None:
        """After robosuite's own policy step: the goal in the world frame and the gripper ctrl."""
        arm = self.env.robots[0].composite_controller.part_controllers["right"]
        if arm is not self._arm:  # robosuite rebuilt its controllers (every reset; hard resets
            # also the robot and the MuJoCo model / data)
            self._bind()
            arm = self._arm
        if arm.input_ref_frame == "base":
            # as OSC.run_controller does every substep; the origin is constant for a welded base
            self._goal_pos = arm.origin_pos + np.dot(arm.origin_ori, arm.goal_pos)
            self._goal_ori = np.dot(arm.origin_ori, arm.goal_ori)
        else:
            self._goal_pos, self._goal_ori = arm.goal_pos, arm.goal_ori
        self._goal_pos = np.ascontiguousarray(self._goal_pos, dtype=np.float64)
        self._goal_ori = np.ascontiguousarray(self._goal_ori, dtype=np.float64)
        # the simple grip controller's output is bias + weight * goal, constant until next goal
        self._grip_ctrl = self._ctrl[self._grip_act].copy()

    # ------------------------------------------------------------------ the replaced method

    def pre_action(self, action, policy_step: bool = False) -> None:
        """``env._pre_action``: robosuite's at a policy step, :meth:`substep` otherwise.

        Example:
            >>> env._pre_action(action, policy_step=False)  # doctest: +SKIP
        """
        if policy_step:
            self.slow_pre_action(action, policy_step=True)
            self._sync_goal()
            return
        if len(action) != self.action_dim:  # robosuite asserts this on every substep
            raise AssertionError(
                f"environment got invalid action dimension -- expected {self.action_dim}, got "
                f"{len(action)}"
            )
        if self._goal_pos is None or (
            self.env.robots[0].composite_controller.part_controllers["right"] is not self._arm
        ):  # no policy step since install / the last reset: robosuite's own until there is one
            self.slow_pre_action(action, policy_step=False)
            return
        self.substep()

    def substep(self) -> np.ndarray:
        """One non-policy substep's control: write the OSC torques and the gripper ctrl.

        The same arithmetic as robosuite's ``OperationalSpaceController.update`` +
        ``run_controller`` and ``Robot.control``'s clipping (see :func:`_osc_substep`). Returns
        the arm's unclipped torques (also stored as the controller's ``torques``).

        Example:
            >>> tau = fast.substep()  # doctest: +SKIP
        """
        m, jacp, jacr, full_m = self._m, self._jacp, self._jacr, self._full_m
        self._mj_jacsite(m, self._d, jacp, jacr, self._sid)
        self._mj_fullm(m, full_m, self._qm)
        torques = np.empty(self._n)
        _osc_substep(
            jacp, jacr, full_m, self._qpos, self._qvel, self._bias, self._site_pos,
            self._site_mat, self._goal_pos, self._goal_ori, self._kp, self._kd,
            self._initial_joint, self._qpos_idx, self._qvel_idx, self._arm_act, self._arm_lo,
            self._arm_hi, self._grip_act, self._grip_ctrl, self._ctrl, torques,
        )  # fmt: skip
        self._arm.torques = torques
        self.n_substeps += 1
        return torques


def install_fast_control(env) -> FastControl:
    """Replace ``env._pre_action`` (this instance only) by :class:`FastControl`'s.

    Idempotent: a second call returns the installed object. Raises ``ValueError`` for a
    configuration the fast path does not cover (see the module docstring). Call it on a reset
    env (:func:`~torchrl_hdp.envs.robosuite_sim.make_robosuite` does).

    Example:
        >>> fast = install_fast_control(env)  # doctest: +SKIP
        >>> fast_control_of(env) is fast  # doctest: +SKIP
        True
    """
    fast = getattr(env, _ATTR, None)
    if fast is not None:
        return fast
    fast = FastControl(env)
    # why: robosuite's per-substep Python controller dominates env.step (see module docstring)
    env._pre_action = fast.pre_action
    setattr(env, _ATTR, fast)
    return fast


def remove_fast_control(env) -> None:
    """Undo :func:`install_fast_control`: robosuite's own ``_pre_action`` runs again.

    Example:
        >>> remove_fast_control(env)  # doctest: +SKIP
        >>> fast_control_of(env) is None  # doctest: +SKIP
        True
    """
    if getattr(env, _ATTR, None) is not None:
        del env._pre_action  # the instance attribute; the class method shows through again
        setattr(env, _ATTR, None)


def fast_control_of(env) -> FastControl | None:
    """The :class:`FastControl` installed on ``env``, or ``None``.

    Example:
        >>> fast_control_of(object()) is None
        True
    """
    return getattr(env, _ATTR, None)
