"""Stage 1 of the Tilt demonstrator: push the box flat against the wall (:class:`PushToWall`).

Phases ``approach``, ``descend``, ``push``. The gripper points down, **closed**, its finger axis
along world y, so the two fingers form one compact point pusher (an open gripper pushing as a
line rarely lands the box flat). It pushes the box's near (-y) boundary on the line through the
box centre (x = centre x) in +y, the goal a few millimetres inside the boundary and re-aimed every
step: pushing through the centre translates the box. Once its leading corner touches the wall
the push moves half the face's half-length toward the trailing end, which turns the box about
the corner until its face lies flat on the wall (faster than pushing on through the centre).

The fingertip height is chosen per box so that the hand clears the box's top (the Panda hand is
~3 cm above the grip site) and the finger meshes clear the table (they reach ~1.1 cm below the
site). Short, not too thick boxes are pushed with the fingers at their lowest, so that the lip
ends at the far bottom corner where :class:`~torchrl_hdp.experts.tilt.TiltUp` can scoop them;
pushed higher they were wedged between the lip and the wall and carried up it. When the box is
flush but the right fingertip's lip has ridden onto its top face (thin boxes), the push starts
over from behind the box (``max_reseats``). Measured rates: ``benchmarks/results/tilt.md``.

Example:
    >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
    >>> env = make_robosuite("tilt", seed=2)
    >>> push = PushToWall(env)
    >>> while not push.done:
    ...     _ = env.step(push.act())
    >>> from torchrl_hdp.experts.tilt.phases import TILT_PHASES
    >>> list(dict.fromkeys(TILT_PHASES[p] for p in push.phases))  # the phases, in order
    ['approach', 'descend', 'push']
    >>> from torchrl_hdp.envs.tilt import WALL_FACE_Y
    >>> c, rot, half = box_state(env)  # ends with a face on the wall, parallel to it
    >>> push.flush, bool(c[1] + half[1] > WALL_FACE_Y - 0.002), bool(yaw_residual(rot) < 0.035)
    (True, True, True)
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from torchrl_hdp.envs.robosuite_sim import eef_pose
from torchrl_hdp.envs.rotation import down_rotation
from torchrl_hdp.envs.tilt import TABLE_TOP_Z, WALL_FACE_Y
from torchrl_hdp.experts.tilt.geometry import (
    _extent_y,
    _ray_y,
    _signed_residual,
    box_state,
    far_end,
    lip_geom_id,
    yaw_residual,
)
from torchrl_hdp.experts.tilt.phases import Stage

__all__ = ["PushToWall"]

_HAND_ABOVE_SITE = 0.02  # site height = box top - this, so the hand (~3 cm up) clears the box
_MIN_SITE_HEIGHT = 0.015  # the finger meshes reach ~1.1 cm below the grip site
_LIP_ON_TOP = 0.004  # lip centre this close below the box top (or above): it is on the top face


class PushToWall(Stage):
    """Push the box flat against the wall with the closed fingers as a point pusher.

    Call :meth:`act` once per control step until :attr:`done`. Done when the box's face is within
    ``tol`` of the wall and its yaw residual is below ``yaw_tol`` (:attr:`flush` true) with the
    fingertip's lip below the box's top (else it re-approaches from behind, :attr:`reseats`), or
    after ``max_push_steps`` push steps (:attr:`flush` false). :attr:`phases` holds the phase index
    (:data:`~torchrl_hdp.experts.tilt.PUSH_PHASES`) of every action returned.

    Args:
        env: a raw robosuite Tilt env with absolute OSC_POSE actions (``make_robosuite``).
        speed: commanded target speed in free space (m/step).
        push_speed: commanded target speed while pushing (m/step).
        depth: how far inside the box's boundary the push goal is (m; sets the push force).
        tol: distance of the box's face from the wall counted as touching (m).
        yaw_tol: yaw residual counted as flat on the wall (rad).
        max_push_steps: give up pushing after this many steps.
        turn_offset: once the leading corner touches the wall, push this fraction of the face's
            half-length off the centre, toward the trailing end (turns the box flat faster).
        standoff: how far (m) behind the box's near boundary the fingers come down.
        max_reseats: when the box is flush but the lip has ridden onto its top face (it cannot
            drag the far face up from there), go back up and push again, at most this often.
        low_below / low_thinner: boxes shorter than ``low_below`` (m) across the wall and
            thinner than ``low_thinner`` are pushed with the fingers at their lowest, so that the
            lip sits at the far bottom corner and :class:`~torchrl_hdp.experts.tilt.TiltUp`
            can scoop. Pushed higher, short thick boxes are wedged between the lip and the wall
            and carried up it, flat (the lip's line contact sits low on the far face and a short
            box has little lever against the wall's friction); thicker ones are carried off the
            table by the lip when pushed low, and long ones jam.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> from torchrl_hdp.envs.tilt import TABLE_TOP_Z
        >>> env = make_robosuite("tilt", seed=1)
        >>> env.set_box_half_size(np.array([0.05, 0.05, 0.02]))  # 4 cm thick, 10 cm across
        >>> low = PushToWall(env)
        >>> env.set_box_half_size(np.array([0.07, 0.07, 0.02]))  # 14 cm across the wall
        >>> high = PushToWall(env)
        >>> [round(p.site_height - TABLE_TOP_Z, 3) for p in (low, high)]  # lowest, 2 cm below top
        [0.015, 0.02]
        >>> low.phase_name, low.done
        ('approach', False)
    """

    def __init__(
        self,
        env,
        *,
        speed: float = 0.02,
        push_speed: float = 0.01,
        depth: float = 0.015,
        tol: float = 0.001,
        yaw_tol: float = np.radians(2.0),
        max_push_steps: int = 200,
        turn_offset: float = 0.5,
        standoff: float = 0.03,
        max_reseats: int = 2,
        low_below: float = 0.12,
        low_thinner: float = 0.041,
    ) -> None:
        ctrl = env.robots[0].part_controllers["right"]
        if getattr(ctrl, "input_type", None) != "absolute":
            raise ValueError("PushToWall writes absolute OSC_POSE actions: build the env with "
                             "make_robosuite('tilt', absolute=True)")  # fmt: skip
        self.env = env
        self.speed, self.push_speed, self.depth = float(speed), float(push_speed), float(depth)
        self.tol, self.yaw_tol = float(tol), float(yaw_tol)
        self.max_push_steps = int(max_push_steps)
        self.turn_offset = float(turn_offset)
        self.standoff = float(standoff)
        self.max_reseats = int(max_reseats)
        self.reseats = 0
        self._lip = lip_geom_id(env)
        self.rotvec = Rotation.from_matrix(down_rotation(np.pi / 2)).as_rotvec()
        self.target = eef_pose(env)[:3].copy()
        self.phase = 0
        self.phases: list[int] = []
        self.done = False
        self.flush = False
        self._push_steps = 0
        *_, length, thick = far_end(*box_state(env))  # flat: the side across the wall
        self.site_height = TABLE_TOP_Z + max(_MIN_SITE_HEIGHT, thick - _HAND_ABOVE_SITE)
        self.low_below, self.low_thinner = float(low_below), float(low_thinner)
        if length < self.low_below and thick < self.low_thinner:  # lip at the far bottom corner
            self.site_height = TABLE_TOP_Z + _MIN_SITE_HEIGHT

    def act(self) -> np.ndarray:
        """The next 7-D absolute action ``[x, y, z, axis-angle (3), gripper]``.

        Example:
            >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
            >>> PushToWall(make_robosuite("tilt", seed=2)).act().shape
            (7,)
        """
        centre, rot, half = box_state(self.env)
        near = centre[1] - _ray_y(rot, half)  # the box's boundary below its centre, in -y
        behind = np.array([centre[0], near - self.standoff, 0.0])
        if self.phase == 0:  # above the point behind the box
            if self.toward(behind + [0.0, 0.0, TABLE_TOP_Z + 0.10], self.speed) < 1e-3:
                self.phase = 1
        elif self.phase == 1:
            if self.toward(behind + [0.0, 0.0, self.site_height], self.speed) < 1e-3:
                self.phase = 2
        else:  # push: the goal `depth` inside the boundary, re-aimed from the box's pose
            at_wall = centre[1] + _extent_y(rot, half) >= WALL_FACE_Y - self.tol
            x = centre[0]
            if at_wall:  # push the trailing end: turns the box about its corner on the wall
                axis = int(np.argmax(np.abs(rot[0, :2])))  # box axis nearest world x
                x -= np.sign(_signed_residual(rot)) * self.turn_offset * half[axis]
            self.toward(np.array([x, near + self.depth, self.site_height]), self.push_speed)
            self._push_steps += 1
            self.flush = bool(at_wall and yaw_residual(rot) < self.yaw_tol)
            self.done = self.flush or self._push_steps >= self.max_push_steps
            top = centre[2] + float(np.abs(rot[2]) @ half)
            lip_z = float(self.env.sim.data._data.geom_xpos[self._lip][2])
            if self.flush and lip_z > top - _LIP_ON_TOP and self.reseats < self.max_reseats:
                # the lip rode onto the top face (thin boxes): come down behind the box again
                self.done = self.flush = False
                self.phase = 0
                self.reseats += 1
        self.phases.append(self.phase)
        return np.concatenate([self.target, self.rotvec, [1.0]])

