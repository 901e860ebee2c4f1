"""Scripted Tilt demonstrator from simulator ground truth - first phase: push to the wall.

The Tilt task (:mod:`torchrl_hdp.envs.tilt`) is solved in four phases: **push** the box to the
wall, **tilt** it up against the wall, **pinch** it from the side, **lift** it. This module holds
the phases that work so far as closed-loop controllers: each recomputes its goal from the box's
ground-truth pose and size every step and writes an *absolute* OSC_POSE action (world-frame
grip-site position, axis-angle orientation, gripper ``-1`` open / ``+1`` closed), the 7-D raw
action of an env built with ``make_robosuite("tilt", absolute=True)``.

:class:`PushToWall` (phases approach, descend, push): the gripper points down, **closed**, its
finger axis along world y, so the two fingers form one compact point pusher. It pushes the box's
near (-y) boundary on the line through the box centre (x = centre x) in +y, the goal a few
millimetres inside the boundary and re-aimed every step; pushing through the centre translates the
box; once its leading corner touches the wall the push moves half the face's half-length toward
the trailing end, which turns the box about the corner until its face lies flat on the wall. The
fingertip height is chosen per box so that the hand clears the box's top (the Panda hand is ~3 cm
above the grip site) and the finger meshes clear the table (they reach ~1.1 cm below the site).

Measured while building it (scratch scripts; the numbers are in the issue's notes): an open
gripper with its finger axis along x (a two-point line pusher) aligned only 6 of 20 boxes, and
turning that pusher flat against the face 2 of 20 (one finger meets the face first and the box
spins); the closed point pusher pushing through the centre all the way aligned 39 of 40 seeds but
needed up to 220 steps for the last degrees; with the trailing-end push at the wall, 20 of 20 in
40-57 steps.

Not implemented yet: tilt, pinch, lift.

Example:
    >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
    >>> env = make_robosuite("tilt", seed=2)
    >>> push = PushToWall(env)
    >>> while not push.done:
    ...     _ = env.step(push.act())
    >>> push.flush
    True
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from torchrl_hdp.envs.robosuite_sim import eef_pose
from torchrl_hdp.envs.tilt import TABLE_TOP_Z, WALL_FACE_Y

__all__ = ["PushToWall", "box_state", "yaw_residual", "PUSH_PHASES"]

#: phase names of :class:`PushToWall`, in order
PUSH_PHASES = ("approach", "descend", "push")
_HAND_ABOVE_SITE = 0.02  # site height = box top - this, so the hand (~3 cm up) clears the box
_MIN_SITE_HEIGHT = 0.015  # the finger meshes reach ~1.1 cm below the grip site


def box_state(env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Box centre ``(3,)``, rotation matrix ``(3, 3)`` (box to world) and half-size ``(3,)``.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> c, r, h = box_state(make_robosuite("tilt", seed=0))
        >>> r.shape, h.shape
        ((3, 3), (3,))
    """
    d = env.sim.data._data
    b = env.box_body_id
    return d.xpos[b].copy(), d.xmat[b].reshape(3, 3).copy(), env.box_half_size


def yaw_residual(rot: np.ndarray) -> float:
    """How far (rad, >= 0) the box's yaw is from having a face parallel to the wall.

    Example:
        >>> round(yaw_residual(np.eye(3)), 6)
        0.0
    """
    yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
    return abs((yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4)


def _signed_residual(rot: np.ndarray) -> float:
    """The box's yaw folded to [-pi/4, pi/4): > 0 when its +x end is nearer the wall."""
    yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
    return (yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4


def _extent_y(rot: np.ndarray, half: np.ndarray) -> float:
    """Half-extent of the (flat) box along world y."""
    return float(abs(rot[1, 0]) * half[0] + abs(rot[1, 1]) * half[1])


def _ray_y(rot: np.ndarray, half: np.ndarray) -> float:
    """Distance from the (flat) box's centre to its boundary along world -y."""
    s, c = abs(rot[0, 1]), abs(rot[1, 1])  # |sin yaw|, |cos yaw|
    return float(min(half[0] / s if s > 1e-9 else np.inf, half[1] / c if c > 1e-9 else np.inf))


def _down(yaw: float) -> np.ndarray:
    """Gripper pointing down (z = -world z), finger axis (x) at ``yaw`` in the xy-plane."""
    x = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.stack([x, np.cross(z, x), z], axis=1)


class PushToWall:
    """Push the box flat against the wall with the closed fingers as a point pusher.

    Call :meth:`act` once per control step until :attr:`done`. Done when the box's face is within
    ``tol`` of the wall and its yaw residual is below ``yaw_tol`` (:attr:`flush` true), or after
    ``max_push_steps`` push steps (:attr:`flush` false). :attr:`phases` holds the phase index
    (:data:`PUSH_PHASES`) of every action returned.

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

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> push = PushToWall(make_robosuite("tilt", seed=1))
        >>> push.phase_name
        'approach'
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
        self.rotvec = Rotation.from_matrix(_down(np.pi / 2)).as_rotvec()
        self.target = eef_pose(env)[:3].copy()
        self.phase = 0
        self.phases: list[int] = []
        self.done = False
        self.flush = False
        self._push_steps = 0
        half = box_state(env)[2]
        self.site_height = TABLE_TOP_Z + max(_MIN_SITE_HEIGHT, 2 * half[2] - _HAND_ABOVE_SITE)

    @property
    def phase_name(self) -> str:
        """The current phase's name (:data:`PUSH_PHASES`).

        Example:
            >>> PUSH_PHASES[0]
            'approach'
        """
        return PUSH_PHASES[self.phase]

    def _toward(self, goal: np.ndarray, speed: float) -> float:
        """Move the commanded target toward ``goal`` by at most ``speed``; distance before."""
        step = goal - self.target
        dist = float(np.linalg.norm(step))
        self.target = goal.copy() if dist <= speed else self.target + step / dist * speed
        return dist

    def act(self) -> np.ndarray:
        """The next 7-D absolute action ``[x, y, z, axis-angle (3), gripper]``.

        Example:
            >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
            >>> PushToWall(make_robosuite("tilt", seed=2)).act().shape
            (7,)
        """
        centre, rot, half = box_state(self.env)
        near = centre[1] - _ray_y(rot, half)  # the box's boundary below its centre, in -y
        behind = np.array([centre[0], near - 0.03, 0.0])
        if self.phase == 0:  # above the point behind the box
            if self._toward(behind + [0.0, 0.0, TABLE_TOP_Z + 0.10], self.speed) < 1e-3:
                self.phase = 1
        elif self.phase == 1:
            if self._toward(behind + [0.0, 0.0, self.site_height], self.speed) < 1e-3:
                self.phase = 2
        else:  # push: the goal `depth` inside the boundary, re-aimed from the box's pose
            at_wall = centre[1] + _extent_y(rot, half) >= WALL_FACE_Y - self.tol
            x = centre[0]
            if at_wall:  # push the trailing end: turns the box about its corner on the wall
                axis = int(np.argmax(np.abs(rot[0, :2])))  # box axis nearest world x
                x -= np.sign(_signed_residual(rot)) * self.turn_offset * half[axis]
            self._toward(np.array([x, near + self.depth, self.site_height]), self.push_speed)
            self._push_steps += 1
            self.flush = bool(at_wall and yaw_residual(rot) < self.yaw_tol)
            self.done = self.flush or self._push_steps >= self.max_push_steps
        self.phases.append(self.phase)
        return np.concatenate([self.target, self.rotvec, [1.0]])
