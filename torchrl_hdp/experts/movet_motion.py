"""The Move-T demonstrator's shared layer: its phases, heights and speeds, the T-frame helpers
(rotations, contact candidates along the T's edges) and :class:`MoveTMotion`, the commanded
grip-site pose driven toward goals at a bounded speed (travel, hold, release, the ``touch``
misoperation) that the push mode (:mod:`torchrl_hdp.experts.movet_push`) and the grasp mode
(:mod:`torchrl_hdp.experts.movet_grasp`) script with.

:mod:`torchrl_hdp.experts.movet` describes the demonstrator and re-exports the public names.

Example:
    >>> PHASE_NAMES[_PHASE["push"]], IOU_GOAL
    ('push', 0.9)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator

import numpy as np
from shapely.geometry import LineString

from torchrl_hdp.envs.movet_geometry import (
    T_HALF_HEIGHT,
    T_OUTLINE,
    TABLE_TOP_Z,
    movet_action_to_robosuite,
    t_polygon,
)
from torchrl_hdp.envs.robosuite_sim import contacts_from_data
from torchrl_hdp.experts.base import PICK_AND_PLACE_PHASES, GeneratorExpert

__all__ = ["PHASE_NAMES", "MODES", "MISOPERATIONS", "IOU_GOAL", "YAW_RANGE", "PUSH_Z", "TRAVEL_Z",
           "FACE", "PUSH_GAP", "MoveTMotion", "near_yaw"]

PHASE_NAMES = dict(enumerate((*PICK_AND_PLACE_PHASES, "push", "retreat", "end_zone", "hold",
                               "touch", "overshoot")))  # fmt: skip
_PHASE = {v: k for k, v in PHASE_NAMES.items()}
MODES = ("push", "grasp")
MISOPERATIONS = ("touch", "overshoot")
#: the demonstrators work until the IoU passes this (margin over the 0.8 success threshold)
IOU_GOAL = 0.9
#: unwrapped grip-site yaw the wrist reaches (rad; home is pi/2, measured with margins)
YAW_RANGE = (-0.4, 5.0)

_TOP = TABLE_TOP_Z
#: the grip site's height while pushing (m): fingertips 5 mm above the table (they reach 9 mm
#: below the grip site)
PUSH_Z = _TOP + 0.014
_GRASP_Z = _TOP + 0.013  # pads centred on the T's mid-height
#: the grip site's height when travelling over the T (m): fingertips 3.5 cm over its top
TRAVEL_Z = _TOP + 2 * T_HALF_HEIGHT + 0.045
_CARRY_DZ = 0.025
_MAX_LEAD = 0.015  # how far a push's command may run ahead of the grip site
_NO_OFFSET = np.zeros(2)
#: the closed fingers' outer face, from the grip site along the closing axis (m, with a margin)
FACE = 0.028
#: a push starts with the face this far (m) off the T's edge, the grip site at
#: ``contact - normal * (FACE + PUSH_GAP)``
PUSH_GAP = 0.012
_CLEAR = 0.036  # low travel keeps the grip site this far from the T's outline
_OUTLINE = np.asarray(T_OUTLINE)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def near_yaw(heading: float, yaw: float, period: float = math.pi) -> float:
    """The unwrapped wrist yaw equal to ``heading`` modulo ``period`` (the gripper is symmetric
    under half a turn) nearest the current unwrapped ``yaw``, inside :data:`YAW_RANGE` when one is.

    Example:
        >>> round(near_yaw(0.0, 4.0), 4)  # a closing axis at heading 0: half a turn less than 4
        3.1416
        >>> round(near_yaw(0.0, 4.0, period=2 * math.pi), 4)  # a full turn: 2 pi is out of range
        0.0
    """
    base = yaw + _wrap((heading - yaw) * (2 * math.pi / period)) * (period / (2 * math.pi))
    cands = [base + k * period for k in range(-4, 5)]
    ok = [c for c in cands if YAW_RANGE[0] <= c <= YAW_RANGE[1]]
    return min(ok or cands, key=lambda c: abs(c - yaw))


def _rot(th: np.ndarray) -> np.ndarray:
    c, s = np.cos(th), np.sin(th)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def _edge_candidates(spacing: float = 0.01, margin: float = 0.012):
    """Contact points (T frame) along each edge, ``margin`` from its ends; inward normals."""
    pts, normals = [], []
    for i in range(len(_OUTLINE)):
        a, b = _OUTLINE[i], _OUTLINE[(i + 1) % len(_OUTLINE)]
        length = float(np.linalg.norm(b - a))
        u = (b - a) / length
        for s in np.arange(margin, length - margin + 1e-9, spacing):
            pts.append(a + s * u)
            normals.append(np.array([-u[1], u[0]]))
    return np.array(pts), np.array(normals)


_CAND_PTS, _CAND_N = _edge_candidates()


class MoveTMotion(GeneratorExpert):
    """The commanded grip-site pose of a Move-T demonstrator and the motions scripts are made of.

    Holds the state :meth:`~torchrl_hdp.experts.movet.MoveTExpert.reset` sets (the env, the
    command, its unwrapped yaw, the gripper, the speeds, the episode's generator and
    misoperations); each motion is a generator of ``(phase code, robosuite 7-D action)``.
    :class:`~torchrl_hdp.experts.movet.MoveTExpert` is the demonstrator built on it.

    Example:
        >>> from torchrl_hdp.experts.movet import MoveTExpert
        >>> expert = MoveTExpert("push")
        >>> expert._yaw = 4.0  # a closing axis at heading 0, reached by half a turn less
        >>> round(expert._near_yaw(0.0), 4)
        3.1416
    """

    # ------------------------------------------------------------------ state
    def _eef_pos(self) -> np.ndarray:
        return np.array(self._env.sim.data._data.site_xpos[self._site])

    def _eef_yaw(self) -> float:
        x_axis = self._env.sim.data._data.site_xmat[self._site].reshape(3, 3)[:, 0]
        return math.atan2(x_axis[1], x_axis[0])

    def _t_pose(self) -> np.ndarray:
        return np.array(self._env.t_pose2d())

    def _touching(self) -> bool:
        flags, _ = contacts_from_data(self._env.sim.data._data, self._fingers, self._obj_geoms)
        return bool(flags.any())

    def _steps_left(self) -> int:
        return self.max_steps - len(self.phase)

    # ------------------------------------------------------------------ motion
    def _action(self) -> np.ndarray:
        a5 = np.array([*self._cmd, self._yaw, self._grip])
        return movet_action_to_robosuite(a5)

    def _near_yaw(self, heading: float, period: float = math.pi) -> float:
        """The yaw equal to ``heading`` modulo ``period`` nearest the current one, in range."""
        return near_yaw(heading, self._yaw, period)

    def _move(self, goal: Callable[[], tuple[np.ndarray, float]], phase: str, speed: float,
              tol: float = 0.004, max_steps: int = 60, settle: int = 0) -> Generator:  # fmt: skip
        """Drive the command toward ``goal()`` (position, unwrapped yaw; re-read each step)."""
        code = _PHASE[phase]
        done_for = 0
        for _ in range(max_steps):
            pos, yaw = goal()
            delta = pos - self._cmd
            dist = float(np.linalg.norm(delta))
            self._cmd = self._cmd + delta * min(1.0, speed / max(dist, 1e-9))
            dyaw = yaw - self._yaw
            self._yaw += float(np.clip(dyaw, -self.rot_speed, self.rot_speed))
            yield code, self._action()
            err = float(np.linalg.norm(self._eef_pos() - pos))
            if dist <= speed and abs(dyaw) <= self.rot_speed and err < tol:
                done_for += 1
                if done_for > settle:
                    return

    def _to(self, pos, yaw: float, phase: str, speed: float | None = None, **kw) -> Generator:
        p = np.asarray(pos, dtype=np.float64)
        yield from self._move(lambda: (p, yaw), phase, speed or self.speed, **kw)

    def _hold(self, phase: str, steps: int, grip: float | None = None) -> Generator:
        if grip is not None:
            self._grip = grip
        for _ in range(steps):
            yield _PHASE[phase], self._action()

    def _travel(self, xy: np.ndarray, z: float, yaw: float, phase: str = "approach") -> Generator:
        """Go to ``(xy, z)``: straight when low and the path keeps clear of the T, else over it."""
        here = self._eef_pos()
        if here[2] < z + 0.02:
            path = LineString([tuple(here[:2]), tuple(xy)])
            if path.distance(t_polygon(self._t_pose())) > _CLEAR:
                yield from self._to([*xy, z], yaw, phase, tol=0.004)
                return
            yield from self._to([*here[:2], TRAVEL_Z], self._yaw, phase, tol=0.01)
        up = max(self._cmd[2], TRAVEL_Z)
        yield from self._to([*xy, up], yaw, phase, tol=0.01)
        yield from self._to([*xy, z], yaw, "descend", speed=min(self.speed, 0.015))

    def _misop(self, kind: str) -> bool:
        """Whether to inject ``kind`` now (each drawn misoperation once)."""
        if kind in self._misops and not any(m[0] == kind for m in self.misoperations):
            return len(self.phase) >= self._misops[kind]
        return False

    def _record(self, kind: str, start: int) -> None:
        self.misoperations.append((kind, start, len(self.phase) - 1))

    def _release(self) -> Generator:
        """Open until the fingers have left the T (and 2 steps more), at most 10 steps."""
        self._grip = -1.0
        clear = 0
        for _ in range(10):
            yield _PHASE["release"], self._action()
            clear = 0 if self._touching() else clear + 1
            if clear >= 2:
                return

    def _touch(self) -> Generator:
        """An open finger advances on an edge until it touches the T, then withdraws."""
        start = len(self.phase)
        pose = self._t_pose()
        i = int(self._rng.integers(len(_CAND_PTS)))
        r = _rot(pose[2])
        contact, normal = _CAND_PTS[i] @ r.T + pose[:2], _CAND_N[i] @ r.T
        grip = self._grip
        yaw = self._near_yaw(math.atan2(normal[1], normal[0]) + math.pi / 2)
        pre = contact - normal * 0.03
        yield from self._travel(pre, PUSH_Z, yaw, phase="touch")
        for _ in range(12):
            if self._touching():
                break
            self._cmd = self._cmd + np.array([*(normal * 0.002), 0.0])
            yield _PHASE["touch"], self._action()
        back = self._cmd - np.array([*(normal * 0.03), 0.0])
        yield from self._to(back, self._yaw, "touch", speed=self.slow * 2, tol=0.008, max_steps=6)
        self._grip = grip
        self._record("touch", start)
