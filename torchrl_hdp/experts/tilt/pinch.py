"""Stages 3 and 4 of the Tilt demonstrator: pinch the upright box and lift it (:class:`PinchLift`).

Phases ``release``, ``reach``, ``insert``, ``close``, ``lift``. The box stands upright against
the wall; it is grasped across its exposed top edge (the far bottom edge of the flat box): the
hand rises off the box, turns to :func:`~torchrl_hdp.experts.tilt.pinch_frame` (closing axis 60
degrees up from the wall's normal, approach 30 degrees below horizontal toward the wall), opens
half-way, moves in until the grip site is 1 cm inside the edge, and closes: the upper finger
presses down on the top end face, the lower one on the robot-side face. The steep frame keeps the
upper finger's lip off the wall behind thin boxes (a 45-degree frame reached it; at 70 degrees
the hand reaches the table). It then lifts 6 mm and pulls 1 mm away from the wall per step. The
slanted contacts need friction above 1: the Tilt env gives the finger meshes the pads' friction
2 (:data:`~torchrl_hdp.envs.tilt.FINGER_FRICTION`).

The settings follow the box's thickness (:data:`THIN_PINCH`, :data:`THINNEST_PINCH`,
:data:`THICK_PINCH`, chosen by :class:`~torchrl_hdp.experts.tilt.TiltExpert`). Measured rates:
``benchmarks/results/tilt.md``.

Example:
    >>> round(float(np.degrees(THINNEST_PINCH["angle"]))), "angle" in THIN_PINCH  # else 60
    (65, False)
    >>> THIN_PINCH["shift"], THICK_PINCH["shift"]  # grasp moved toward the robot-side face (m)
    (-0.003, -0.006)
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from torchrl_hdp.envs.robosuite_sim import eef_pose
from torchrl_hdp.experts.tilt.geometry import box_state, far_end, pinch_frame
from torchrl_hdp.experts.tilt.phases import Stage

__all__ = ["PinchLift", "THIN_PINCH", "THICK_PINCH", "THINNEST_PINCH"]

#: :class:`PinchLift` settings for boxes thinner than ``TiltExpert(thin=...)``: shallower, a
#: narrower opening and the grasp moved 3 mm toward the robot-side face, so that the upper finger
#: (and its lip) stays off the wall behind the box's 2-3.5 cm top face
THIN_PINCH = {"depth": 0.006, "open_steps": 3, "shift": -0.003}
#: :class:`PinchLift` settings for the other boxes: the grasp 6 mm toward the robot-side face, so
#: that the wedge lip stays off the wall
THICK_PINCH = {"shift": -0.006}
#: :class:`PinchLift` settings for boxes thinner than ``TiltExpert(thinnest=...)`` (2.5 cm): the
#: :data:`THIN_PINCH` at 65 degrees, so that the upper finger's lip clears the wall behind the
#: 2-2.5 cm top face (65 degrees for every thin box costs thicker ones)
THINNEST_PINCH = {**THIN_PINCH, "angle": np.radians(65.0)}


class PinchLift(Stage):
    """Grasp the upright box across its exposed top edge and lift it off the table and the wall.

    Starts from :class:`~torchrl_hdp.experts.tilt.TiltUp`'s end state with the box tipped up against
    the wall (tilt near 90 degrees: it stands on its former wall-side end, its top face leaning on
    the wall, its bottom face toward the robot, and stays there by itself), the closed fingers on
    its top. Call :meth:`act` until :attr:`done`; every goal is recomputed from the box pose each
    step. Phases (:data:`~torchrl_hdp.experts.tilt.TILT_PHASES` codes 5-9): ``release`` (the closed
    hand rises ``release_rise`` per step and moves 3 mm/step away from the wall, off the box),
    ``reach`` (the hand turns to :func:`~torchrl_hdp.experts.tilt.pinch_frame` over ``turn_steps``
    and moves, half open, to ``standoff`` outside the far edge along the bisector), ``insert``
    (along the bisector to ``depth`` inside the edge, at ``approach_speed``), ``close``
    (``close_steps`` steps of the closing command: one finger on the top end face, one on the
    robot-side face), ``lift`` (``lift_speed`` up and ``pull`` away from the wall per step for
    ``lift_steps``, then hold). :attr:`done` after ``hold_steps`` more steps.

    Args:
        env: the raw robosuite Tilt env (absolute OSC_POSE actions).
        target: the grip-site target to start from (m, world; the tilt's last target).
        rotvec: the starting gripper orientation (axis-angle, world).
        release_steps / release_rise: steps and rise per step (m) of ``release``.
        standoff: distance (m) outside the far edge, along the bisector, where ``reach`` ends.
        speed: target speed of ``reach`` (m/step).
        turn_steps: steps over which ``reach`` turns the hand to the pinch frame.
        depth: how far (m) inside the far edge the grip site goes, along the bisector.
        approach_speed: target speed of ``insert`` (m/step).
        close_steps: steps of ``close`` (the Panda gripper closes in ~8).
        lift_speed / pull: per-step rise and move away from the wall (m) while lifting.
        lift_steps / hold_steps: steps of lifting, then of holding still.
        tol / reach_tol: ``insert`` / ``reach`` end when the measured grip site is this close
            (m) to their goal...
        max_phase_steps: ...or after this many steps.
        open_steps: steps of the opening command at the start of ``reach`` (5: from closed to
            half open, ~4 cm between the pads; the pads need only clear the edge by ``depth``).
        flip: turn the pinch frame 180 degrees about the approach (the left finger on top; the
            arm then swings through the wall and the table, so off).
        shift: move the grasp this far (m) along the closing axis (< 0: toward the robot-side
            face).
        angle: the :func:`~torchrl_hdp.experts.tilt.pinch_frame` angle (rad; 60 degrees: see
            the module docstring).

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> env = make_robosuite("tilt", seed=0)
        >>> pinch = PinchLift(env, eef_pose(env)[:3], np.zeros(3))
        >>> actions = [pinch.act() for _ in range(10)]
        >>> from torchrl_hdp.experts.tilt.phases import TILT_PHASES
        >>> [TILT_PHASES[p] for p in pinch.phases[:5]]  # 4 release steps, then the reach
        ['release', 'release', 'release', 'reach', 'reach']
        >>> [float(a[-1]) for a in actions]  # closed, 5 opening steps (half open), then hold
        [1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0, -1.0, 0.0]
    """

    def __init__(
        self,
        env,
        target: np.ndarray,
        rotvec: np.ndarray,
        *,
        release_steps: int = 4,
        release_rise: float = 0.01,
        standoff: float = 0.05,
        speed: float = 0.015,
        turn_steps: int = 10,
        depth: float = 0.01,
        approach_speed: float = 0.01,
        close_steps: int = 8,
        lift_speed: float = 0.006,
        pull: float = 0.001,
        lift_steps: int = 18,
        hold_steps: int = 6,
        tol: float = 0.004,
        reach_tol: float = 0.004,
        max_phase_steps: int = 25,
        open_steps: int = 5,
        flip: bool = False,
        shift: float = 0.0,
        angle: float = np.radians(60.0),
    ) -> None:
        self.env = env
        self.target = np.asarray(target, dtype=np.float64).copy()
        self.start_rot = Rotation.from_rotvec(np.asarray(rotvec, dtype=np.float64))
        self.rotvec = self.start_rot.as_rotvec()
        self.release_steps, self.release_rise = int(release_steps), float(release_rise)
        self.standoff, self.speed, self.turn_steps = float(standoff), float(speed), int(turn_steps)
        self.depth, self.approach_speed = float(depth), float(approach_speed)
        self.close_steps = int(close_steps)
        self.lift_speed, self.pull = float(lift_speed), float(pull)
        self.lift_steps, self.hold_steps = int(lift_steps), int(hold_steps)
        self.tol, self.reach_tol = float(tol), float(reach_tol)
        self.max_phase_steps = int(max_phase_steps)
        self.open_steps = int(open_steps)
        self.flip = bool(flip)
        self.shift = float(shift)
        self.angle = float(angle)
        self.phase = 5
        self.phases: list[int] = []
        self.done = False
        self._k = 0  # steps in the current phase

    def _next(self) -> None:
        self.phase += 1
        self._k = 0

    def _across(self, goal: np.ndarray, frame: np.ndarray) -> float:
        """Distance of the measured grip site from ``goal`` across the edge (edge axis removed)."""
        err = eef_pose(self.env)[:3] - goal
        return float(np.linalg.norm(err - (err @ frame[:, 1]) * frame[:, 1]))

    def act(self) -> np.ndarray:
        """The next 7-D absolute action ``[x, y, z, axis-angle (3), gripper]``.

        Example:
            >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
            >>> env = make_robosuite("tilt", seed=0)
            >>> start = eef_pose(env)[:3]
            >>> pinch = PinchLift(env, start, np.zeros(3))
            >>> (pinch.act()[:3] - start).round(4).tolist()  # release: up and off the wall
            [0.0, -0.003, 0.01]
        """
        self._k += 1
        gripper = 1.0
        if self.phase == 5:  # off the box, closed (an opening finger would push it)
            self.target += [0.0, -0.003, self.release_rise]
            if self._k >= self.release_steps:
                self._next()
        elif self.phase in (6, 7):
            # open only part-way (the Panda command moves 0.2 per step, 0 holds): a fully open
            # wall-side finger hits the wall on thick boxes
            gripper = -1.0 if self.phase == 6 and self._k <= self.open_steps else 0.0
            edge, u, n, _, _ = far_end(*box_state(self.env))
            frame = pinch_frame(u, n, self.flip, self.angle)
            if self.phase == 6:
                alpha = min(1.0, self._k / self.turn_steps)
                rot = Slerp([0.0, 1.0], Rotation.concatenate(
                    [self.start_rot, Rotation.from_matrix(frame)]))(alpha)  # fmt: skip
                self.rotvec = rot.as_rotvec()
                goal = edge - self.standoff * frame[:, 2] + self.shift * frame[:, 0]
                self.toward(goal, self.speed)
                # done on the *measured* grip site (the arm lags its target by centimetres), in
                # the plane across the edge: along the edge any point of it will do
                if alpha >= 1.0 and self._across(goal, frame) < self.reach_tol:
                    self._next()
            else:
                self.rotvec = Rotation.from_matrix(frame).as_rotvec()
                goal = edge + self.depth * frame[:, 2] + self.shift * frame[:, 0]
                arrived = self.toward(goal, self.approach_speed) <= self.approach_speed
                if arrived and self._across(goal, frame) < self.tol:
                    self._next()
            if self._k >= self.max_phase_steps:
                self._next()
        elif self.phase == 8:
            if self._k >= self.close_steps:
                self._next()
        else:
            if self._k <= self.lift_steps:
                self.target += [0.0, -self.pull, self.lift_speed]
            self.done = self._k >= self.lift_steps + self.hold_steps
        self.phases.append(self.phase)
        return np.concatenate([self.target, self.rotvec, [gripper]])

