"""Scripted demonstrators for robosuite's Lift, PickPlaceCan and NutAssemblySquare.

The demonstrator reads the simulator's ground truth (end-effector site, object body pose, the
Panda finger-pad contacts) and writes *absolute* OSC_POSE actions: world-frame target position,
axis-angle target orientation and the gripper command (``-1`` open, ``+1`` close), the 7-D raw
action of a robosuite env built with ``"input_type": "absolute"`` (Diffusion Policy's ``*_abs``
robomimic datasets use the same representation).

A script is a sequence of phases - approach, descend, grasp, lift, transport, place / insert,
release, retreat - each driving a *commanded* target pose toward a goal at a bounded speed; goals
are recomputed from the current object pose every step (closed loop), so a slipped grasp or an
object that was nudged is followed. Grasps are checked with the finger-pad contacts and retried.

``mode="proficient"`` is one smooth operator (robomimic's ``ph``). ``mode="multi_human"``
(robomimic's ``mh``) draws an operator style per episode - speed, approach direction and height,
grasp height, gripper yaw, hesitations, jitter - and injects at least one misoperation of the
kinds the phased-contact algorithm has to handle:

* ``touch``: one open finger's pad brushes the object's side and withdraws; the object barely
  moves;
* ``failed_grasp``: the gripper closes too high / off-centre, lifts a little, notices the object
  is not held, opens and retries;
* ``overshoot``: the transport (or the lift) goes past its goal and comes back.

What was injected is listed in :attr:`RobosuiteExpert.misoperations` as ``(kind, first_step,
last_step)`` and the phase of every step in :attr:`RobosuiteExpert.phase` (``PHASE_NAMES``).
The expert is a :class:`~torchrl_hdp.experts.base.ScriptedExpert`; the motions its scripts are
made of (bounded-speed moves, holds, the carry of a held object) and :class:`OperatorStyle` are
in :mod:`torchrl_hdp.experts.robosuite_motion`.

Example:
    >>> expert = RobosuiteExpert("lift", mode="multi_human", seed=0)
    >>> expert.task, expert.mode  # robosuite's name of the task
    ('Lift', 'multi_human')
"""

from __future__ import annotations

import math
from collections.abc import Generator, Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from torchrl_hdp.envs.robosuite_sim import TASKS, finger_positions, sample_object_points
from torchrl_hdp.experts.robosuite_motion import (
    _PHASE,
    MISOPERATIONS,
    PHASE_NAMES,
    OperatorStyle,
    RobosuiteMotion,
    _wrap,
    _yaw_of,
)

__all__ = ["RobosuiteExpert", "OperatorStyle", "PHASE_NAMES", "MISOPERATIONS", "canonical_task"]

_NEUTRAL_YAW = math.pi / 2  # finger axis of the Panda's home pose: along world +y
_PAD_HALF_THICKNESS = 0.004
_PAD_DOWN = 0.0045  # pad lower edge below the grip site (centre 3.5 mm above, half-height 8 mm)


def canonical_task(task: str) -> str:
    """robosuite's env name for ``task`` (``"can"`` -> ``"PickPlaceCan"``).

    Example:
        >>> canonical_task("square"), canonical_task("PickPlaceCan")
        ('NutAssemblySquare', 'PickPlaceCan')
        >>> canonical_task("tilt")
        Traceback (most recent call last):
        ...
        ValueError: RobosuiteExpert has no demonstrator for task 'tilt'; expected one of ...
    """
    # the tasks these demonstrators script (Tilt has its own, in experts/tilt/)
    tasks = {k: TASKS[k] for k in ("lift", "can", "square")}
    if task in tasks.values():
        return task
    if str(task).lower() in tasks:
        return tasks[str(task).lower()]
    raise ValueError(f"RobosuiteExpert has no demonstrator for task {task!r}; expected one of "
                     f"{sorted(tasks)} or {sorted(tasks.values())}")


class RobosuiteExpert(RobosuiteMotion):
    """Scripted Lift / Can / Square demonstrator in proficient or multi-human style.

    Call :meth:`reset` after each ``env.reset()`` and :meth:`act` every step. The env must be a
    raw robosuite env of the same task with a Panda and an OSC_POSE arm controller in
    ``"absolute"`` input mode (world or base reference frame). Episode ``i`` of an expert with
    seed ``s`` always draws the same style (:meth:`reset` takes the episode's env seed).
    :attr:`done` once the script has run out (it then holds the last pose, gripper open).

    Args:
        task: ``"Lift"``, ``"PickPlaceCan"`` (``"can"``) or ``"NutAssemblySquare"`` (``"square"``).
        mode: ``"proficient"`` or ``"multi_human"``.
        seed: base seed of the style / misoperation draws.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset
        >>> env = make_robosuite("lift", seed=0)
        >>> expert = RobosuiteExpert("lift", seed=1)
        >>> _ = seeded_reset(env, 5); expert.reset(env, 5)
        >>> while not expert.done and len(expert.phase) < 300:
        ...     _ = env.step(expert.act(env))
        >>> list(dict.fromkeys(expert.phase_names[p] for p in expert.phase))  # in script order
        ['approach', 'descend', 'grasp', 'lift', 'retreat']
    """

    phase_names = PHASE_NAMES

    def __init__(self, task: str, mode: str = "proficient", seed: int = 0) -> None:
        if mode not in ("proficient", "multi_human"):
            raise ValueError(f"mode must be 'proficient' or 'multi_human', got {mode!r}")
        self.task = canonical_task(task)
        self.mode = mode
        self.seed = int(seed)
        self.style = OperatorStyle()
        self.misoperations: list[tuple[str, int, int]] = []
        self.phase: list[int] = []
        self.retries = 0
        self._rng = np.random.default_rng(self.seed)
        self._script: Iterator[tuple[int, np.ndarray]] | None = None
        self._env = None
        self._t = 0
        self._finished = False

    # ------------------------------------------------------------------ public

    def reset(self, env, episode_seed: int | None = None) -> None:
        """Start a new episode on ``env`` (already reset); draw the operator style.

        Example:
            >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
            >>> env = make_robosuite("lift", seed=0)
            >>> expert = RobosuiteExpert("lift", mode="multi_human", seed=3)
            >>> expert.reset(env, 7)
            >>> style = expert.style
            >>> len(style.misoperations) >= 1  # every multi-human episode has one at least
            True
            >>> expert.reset(env, 8); expert.style.speed == style.speed  # another operator
            False
            >>> expert.reset(env, 7); expert.style.speed == style.speed  # the same episode again
            True
        """
        if type(env).__name__ != self.task:
            raise ValueError(f"expert for {self.task} got a {type(env).__name__} env")
        ctrl = env.robots[0].part_controllers["right"]
        if getattr(ctrl, "input_type", None) != "absolute":
            raise ValueError("RobosuiteExpert writes absolute OSC_POSE actions: build the env with "
                             "the arm controller's input_type='absolute'")
        ep = 0 if episode_seed is None else int(episode_seed)
        self._rng = np.random.default_rng([self.seed, ep, 0 if self.mode == "proficient" else 1])
        self.style = self._draw_style()
        self.misoperations = []
        self.phase = []
        self.retries = 0
        self._env = env
        self._t = 0
        self._finished = False
        self._site = int(env.robots[0].eef_site_id["right"])
        self._points = None
        self._cmd_pos = self._eef_pos().copy()
        self._cmd_yaw = self._eef_yaw()
        self._grip = -1.0
        self._script = self._plan()

    def act(self, env) -> np.ndarray:
        """The next 7-D absolute action (position, axis-angle, gripper) for ``env``.

        After the script ends the last pose is held with the gripper open.

        Example:
            >>> from torchrl_hdp.envs.robosuite_sim import eef_pose, make_robosuite
            >>> env = make_robosuite("lift", seed=0)
            >>> expert = RobosuiteExpert("lift")
            >>> expert.reset(env, 0)
            >>> a = expert.act(env)
            >>> a.shape, float(a[-1]), expert.phase_name  # position, axis-angle, gripper open
            ((7,), -1.0, 'approach')
            >>> step = np.linalg.norm(a[:3] - eef_pose(env)[:3])
            >>> bool(0 < step <= expert.style.speed + 1e-9)  # a bounded step toward the cube
            True
        """
        if self._script is None or env is not self._env:
            self.reset(env)
        action = self._advance(hold_phase=_PHASE["retreat"])
        self._t += 1  # after the script's step, which reads it (misoperations' steps)
        return action

    # ------------------------------------------------------------------ style

    def _draw_style(self) -> OperatorStyle:
        if self.mode == "proficient":
            return OperatorStyle()
        return OperatorStyle.multi_human(self._rng)

    # ------------------------------------------------------------------ task geometry

    def _grasp_yaw(self) -> float:
        """Finger-axis yaw for the grasp (closest symmetric option to the neutral wrist)."""
        pos, quat = self._obj_pose()
        yaw = _yaw_of(quat)
        if self.task == "Lift":
            base, period = yaw, math.pi / 2
        elif self.task == "PickPlaceCan":
            return _NEUTRAL_YAW + self.style.yaw_offset
        else:  # the nut handle is gripped across the nut's local y axis
            base, period = yaw + math.pi / 2, math.pi
        want = _NEUTRAL_YAW + (self.style.yaw_offset if self.task == "Lift" else 0.0)
        k = round((want - base) / period)
        return base + k * period

    def _grasp_point(self) -> np.ndarray:
        """Grip-site target of the grasp, from the current object pose."""
        pos, quat = self._obj_pose()
        if self.task == "Lift":
            return pos + np.array([0.0, 0.0, 0.002 + self.style.grasp_dz])
        if self.task == "PickPlaceCan":
            return pos + np.array([0.0, 0.0, 0.015 + self.style.grasp_dz])
        rot = Rotation.from_quat(quat).as_matrix()
        handle = pos + rot @ np.array([0.062, 0.0, 0.0])
        return handle + np.array([0.0, 0.0, 0.003 + max(0.0, self.style.grasp_dz * 0.5)])

    def _object_top(self) -> float:
        pos, _ = self._obj_pose()
        half = {"Lift": 0.021, "PickPlaceCan": 0.04, "NutAssemblySquare": 0.01}[self.task]
        return float(pos[2] + half)

    # ------------------------------------------------------------------ the script

    def _plan(self) -> Generator:
        st = self.style
        yaw = self._grasp_yaw()
        misops = list(st.misoperations)
        for kind in misops:
            if kind == "touch":
                yield from self._misop("touch", self._touch(yaw))
            elif kind == "failed_grasp":
                yield from self._misop("failed_grasp", self._failed_grasp(yaw))
        for attempt in range(4):
            ok = yield from self._grasp(yaw, first=attempt == 0 and not misops)
            if ok:
                break
            self.retries += 1
            yaw = self._grasp_yaw()
        yield from self._maybe_hesitate()
        if self.task == "Lift":
            yield from self._lift_only()
        elif self.task == "PickPlaceCan":
            yield from self._place_can()
        else:
            yield from self._insert_nut()

    def _above(self, height: float, yaw: float, offset: np.ndarray | None = None):
        off = np.zeros(2) if offset is None else offset

        def goal():
            g = self._grasp_point()
            return np.array([g[0] + off[0], g[1] + off[1], g[2] + height]), yaw

        return goal

    def _grasp(self, yaw: float, first: bool) -> Generator:
        """Approach, descend, close, check the pads; returns True when both pads hold it."""
        st = self.style
        off = st.approach_offset if first else np.zeros(2)
        self._grip = -1.0
        yield from self._move(self._above(st.approach_height, yaw, off), "approach", st.speed,
                              tol=0.02)
        yield from self._move(self._above(st.approach_height * 0.5, yaw), "approach", st.speed,
                              tol=0.015)
        yield from self._maybe_hesitate()
        yield from self._move(self._above(0.0, yaw), "descend", st.slow, tol=0.004, settle=2)
        # the fingers take ~10 steps to close (robosuite's Panda gripper moves 0.2 per step):
        # close until both pads touch, then squeeze a little longer
        self._grip = 1.0
        for _ in range(16):
            if self._held():
                break
            yield _PHASE["grasp"], self._action()
        yield from self._hold("grasp", st.close_steps // 2)
        return self._held()

    def _extent(self, u: np.ndarray) -> float:
        """How far the object reaches from the grasp point along ``u`` near the grasp height."""
        if self._points is None:
            self._points = sample_object_points(self._env, 512, seed=0)
        pos, quat = self._obj_pose()
        world = self._points @ Rotation.from_quat(quat).as_matrix().T + pos
        rel = world - self._grasp_point()
        perp = np.array([-u[1], u[0], 0.0])
        near = (np.abs(rel[:, 2]) < 0.006) & (np.abs(rel @ perp) < 0.008)
        return float((rel[near] @ u).max()) if near.any() else 0.02

    def _touch(self, yaw: float) -> Generator:
        """One open finger's pad comes down beside the object, brushes its side, withdraws.

        The pad's inner face slides 2 mm into the object's side for a few steps: a contact
        that barely moves the object (what Merge should remove).
        """
        st = self.style
        self._grip = -1.0
        side = float(self._rng.choice([-1.0, 1.0]))
        u = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        f = finger_positions(self._env)
        w = 0.5 * float(np.linalg.norm(f[0] - f[1])) - _PAD_HALF_THICKNESS
        w = max(w, 0.0395)  # the fingers may still be opening: their fully open gap
        h = self._extent(-side * u)

        def beside(gap: float, height: float):
            def goal():
                return self._grasp_point() + side * (w - h - gap) * u + [0, 0, height], yaw

            return goal

        yield from self._move(beside(0.008, st.approach_height), "touch", st.speed, tol=0.02)
        yield from self._move(beside(0.008, 0.0), "touch", st.slow, tol=0.004, settle=1)
        yield from self._move(beside(-0.002, 0.0), "touch", st.slow * 0.5, tol=0.003,
                              max_steps=25)
        yield from self._hold("touch", int(self._rng.integers(3, 8)))
        yield from self._move(beside(0.008, 0.0), "touch", st.slow, tol=0.004)
        yield from self._move(beside(0.008, st.approach_height * 0.6), "touch", st.slow,
                              tol=0.02)

    def _failed_grasp(self, yaw: float) -> Generator:
        """Close on the object's upper edge, lift a little, see it is not held, open, retry."""
        st = self.style
        self._grip = -1.0
        yield from self._move(self._above(st.approach_height, yaw, st.approach_offset),
                              "failed_grasp", st.speed, tol=0.02)
        top = self._object_top()
        # the pads' lower edge 4-7 mm below the top: a shallow pinch that slips when lifted
        dz = top + _PAD_DOWN - float(self._rng.uniform(0.004, 0.007)) - self._grasp_point()[2]
        yield from self._move(self._above(max(dz, 0.0), yaw), "failed_grasp", st.slow, tol=0.004)
        yield from self._hold("failed_grasp", 10 + st.close_steps // 2, grip=1.0)
        # a 1 cm tug, then the fingers open fully (10 steps from closed) before moving on
        yield from self._move(self._above(max(dz, 0.0) + 0.01, yaw), "failed_grasp", st.slow,
                              tol=0.01, max_steps=8)
        yield from self._hold("failed_grasp", 12, grip=-1.0)
        yield from self._move(self._above(st.approach_height * 0.6, yaw), "failed_grasp",
                              st.slow * 1.5, tol=0.02)

    def _regrasp_if_dropped(self) -> Generator:
        """Re-grasp when the object left the fingers during transport (closed loop)."""
        if self._held():
            return True
        self.retries += 1
        self._grip = -1.0
        yield from self._hold("release", 6)
        yaw = self._grasp_yaw()
        return (yield from self._grasp(yaw, first=False))

    def _lift_only(self) -> Generator:
        st = self.style
        x, y, z = self._eef_pos()
        target = np.array([x, y, z + 0.15])
        yaw = self._cmd_yaw
        if st.overshoot > 0:
            over = target + np.array([0.0, 0.0, st.overshoot])
            yield from self._misop("overshoot", self._move(lambda: (over, yaw), "overshoot",
                                                           st.speed, tol=0.02))
        yield from self._move(lambda: (target, yaw), "lift", st.speed * 0.8, tol=0.01, settle=4)
        yield from self._hold("lift", 10)

    def _place_can(self) -> Generator:
        st = self.style
        env = self._env
        # the target quadrant's corner nearest the robot, 4-6 cm inside it: the quadrant's
        # centre is at the edge of the Panda's reach
        centre = np.array(env.target_bin_placements[env.object_id][:2])
        half = np.array(env.bin_size[:2]) / 4.0
        bin_xy = centre - half + np.array([0.045, 0.06])
        bin_z = float(env.bin2_pos[2])
        lift = self._eef_pos() + np.array([0.0, 0.0, 0.0])
        lift[2] = bin_z + 0.27
        yield from self._move(lambda: (lift, self._cmd_yaw), "lift", st.speed, tol=0.03)
        for _ in range(3):
            if not (yield from self._regrasp_if_dropped()):
                continue
            break
        high = np.array([bin_xy[0], bin_xy[1], bin_z + 0.22])
        if st.overshoot > 0:
            d = high[:2] - self._obj_pose()[0][:2]
            d = d / max(np.linalg.norm(d), 1e-9)
            over = high + np.r_[d * st.overshoot, 0.0]
            yield from self._misop("overshoot", self._carry(lambda: over, "overshoot", st.speed,
                                                            tol=0.03, max_steps=40))
        yield from self._carry(lambda: high, "transport", st.speed, tol=0.02)
        yield from self._maybe_hesitate()
        low = np.array([bin_xy[0], bin_xy[1], bin_z + 0.12])
        yield from self._carry(lambda: low, "place", st.slow * 1.5, tol=0.01, max_steps=60)
        yield from self._hold("release", 8, grip=-1.0)
        up = self._eef_pos() + np.array([0.0, 0.0, 0.15])
        yield from self._move(lambda: (up, self._cmd_yaw), "retreat", st.speed, tol=0.02)
        yield from self._hold("retreat", 5)

    def _insert_nut(self) -> Generator:
        st = self.style
        env = self._env
        peg = np.array(env.sim.data.body_xpos[env.peg1_body_id])
        lift = self._eef_pos()
        lift[2] = 1.03
        yield from self._move(lambda: (lift, self._cmd_yaw), "lift", st.speed, tol=0.03)
        for _ in range(3):
            if not (yield from self._regrasp_if_dropped()):
                lift = self._eef_pos()
                lift[2] = 1.03
                yield from self._move(lambda at=lift: (at, self._cmd_yaw), "lift", st.speed,
                                      tol=0.03)
                continue
            break
        # turn so that the nut's sides are parallel to the square peg's (yaw = 0 mod pi/2)
        # (of the four such yaws, avoid the handle pointing away from the robot: at the peg that
        # puts the gripper at the edge of the Panda's reach)
        nut_yaw = _yaw_of(self._obj_pose()[1])
        turns = [_wrap(k * math.pi / 2 - nut_yaw) for k in range(4)]
        turn = min(turns, key=lambda d: abs(d) + 1.5 * (math.cos(nut_yaw + d) > 0.5))
        yaw_target = _wrap(self._eef_yaw() + turn)

        def yaw_goal():
            return yaw_target

        high = np.array([peg[0], peg[1], 1.0])
        if st.overshoot > 0:
            d = high[:2] - self._obj_pose()[0][:2]
            d = d / max(np.linalg.norm(d), 1e-9)
            over = high + np.r_[d * st.overshoot, 0.0]
            overshoot = self._carry(lambda: over, "overshoot", st.speed, tol=0.03, max_steps=40,
                                    yaw_goal=yaw_goal)
            yield from self._misop("overshoot", overshoot)
        yield from self._carry(lambda: high, "transport", st.speed, tol=0.01, yaw_goal=yaw_goal)
        # fine alignment above the peg, then straight down
        yield from self._carry(lambda: high, "place", st.slow * 0.5, tol=0.003, settle=3,
                               max_steps=60, yaw_goal=yaw_goal)
        yield from self._maybe_hesitate()
        low = np.array([peg[0], peg[1], 0.845])
        yield from self._carry(lambda: low, "place", st.slow, tol=0.006, max_steps=80,
                               yaw_goal=yaw_goal)
        yield from self._hold("release", 8, grip=-1.0)
        up = self._eef_pos() + np.array([0.0, 0.0, 0.12])
        yield from self._move(lambda: (up, self._cmd_yaw), "retreat", st.speed, tol=0.02)
        yield from self._hold("retreat", 5)
