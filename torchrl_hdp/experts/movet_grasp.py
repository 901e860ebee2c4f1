"""The Move-T demonstrator's grasp mode (:class:`GraspMode`): grasp the bar or the stem from
above, lift, carry the T so that its measured pose lands on the target, place, release, and
re-grasp a place that misses (see :mod:`torchrl_hdp.experts.movet` for the method).

Example:
    >>> sorted(_GRASPS)
    ['bar_left', 'bar_right', 'stem']
"""

from __future__ import annotations

import math
from collections.abc import Generator

import numpy as np

from torchrl_hdp.envs.movet_geometry import T_HALF_HEIGHT, footprint_iou
from torchrl_hdp.experts.movet_motion import (
    _CARRY_DZ,
    _GRASP_Z,
    _NO_OFFSET,
    _TOP,
    IOU_GOAL,
    TRAVEL_Z,
    YAW_RANGE,
    MoveTMotion,
    _rot,
    _wrap,
)

__all__ = ["GraspMode"]

_GRASPS = {  # part -> (grasp point in the T frame, closing axis heading relative to the T's x)
    "bar_left": (np.array([-0.05, 0.02]), math.pi / 2),
    "bar_right": (np.array([0.05, 0.02]), math.pi / 2),
    "stem": (np.array([0.0, -0.045]), 0.0),
}



class GraspMode(MoveTMotion):
    """Grasp mode: grasp, lift, carry onto the target (the T as measured in the grip), place,
    release; up to 3 corrections.

    Example:
        >>> from shapely.geometry import Point
        >>> from torchrl_hdp.envs.movet_geometry import t_polygon
        >>> from torchrl_hdp.experts.movet import MoveTExpert
        >>> expert = MoveTExpert("grasp")
        >>> expert._rng, expert._yaw = np.random.default_rng(0), math.pi / 2
        >>> expert._target = np.array([0.0, 0.0, math.pi / 4])
        >>> pose = np.array([0.1, -0.1, 2.0])
        >>> point, yaw = expert._choose_grasp(pose)
        >>> t_polygon(pose).contains(Point(point)), bool(YAW_RANGE[0] <= yaw <= YAW_RANGE[1])
        (True, True)
    """

    def _grasp_mode(self) -> Generator:
        for attempt in range(4):
            pose = self._t_pose()
            if footprint_iou(pose, self._target) >= IOU_GOAL or self._steps_left() < 110:
                return
            if attempt:
                self.retries += 1
            if self._misop("touch"):
                yield from self._touch()
            yield from self._grasp_and_place(pose)

    def _choose_grasp(self, pose: np.ndarray) -> tuple[np.ndarray, float]:
        """Grasp point (world) and an unwrapped yaw such that the carry stays in the wrist range."""
        turn = _wrap(self._target[2] - pose[2])
        options = []
        lo, hi = YAW_RANGE
        for part, (_, rel) in _GRASPS.items():
            for k in range(-4, 5):
                yaw0 = pose[2] + rel + k * math.pi
                if lo <= yaw0 <= hi and lo <= yaw0 + turn <= hi:
                    options.append((part, yaw0))
        parts = sorted({p for p, _ in options})
        part = str(self._rng.choice(parts))
        yaw0 = min((y for p, y in options if p == part), key=lambda y: abs(y - self._yaw))
        local = _GRASPS[part][0]
        return _rot(pose[2]) @ local + pose[:2], yaw0

    def _grasp_and_place(self, pose: np.ndarray) -> Generator:
        point, yaw0 = self._choose_grasp(pose)
        self._grip = -1.0
        yield from self._travel(point, _GRASP_Z + 0.03, yaw0)
        yield from self._to([*point, _GRASP_Z], yaw0, "descend", speed=0.01)
        yield from self._hold("grasp", 4, grip=1.0)
        yield from self._to([*point, _GRASP_Z + _CARRY_DZ], self._yaw, "lift", speed=0.01,
                            tol=0.006)  # fmt: skip
        # where the gripper has the T: the measured T pose in the grip frame
        t_now = self._t_pose()
        g_xy, g_yaw = self._eef_pos()[:2], self._eef_yaw()
        if self._env.sim.data._data.xpos[self._env.tblock_body_id][2] < _TOP + T_HALF_HEIGHT + 0.01:
            yield from self._hold("release", 3, grip=-1.0)  # not held: open and retry
            return
        del t_now, g_xy, g_yaw

        def goal(offset: np.ndarray = _NO_OFFSET) -> tuple[np.ndarray, float]:
            # gripper pose that puts the T, as held now (measured), on the target
            t_now, g_xy, g_yaw = self._t_pose(), self._eef_pos()[:2], self._eef_yaw()
            rel_xy = _rot(-g_yaw) @ (t_now[:2] - g_xy)
            rel_yaw = _wrap(t_now[2] - g_yaw)
            gy = self._target[2] - rel_yaw
            gxy = self._target[:2] - _rot(gy) @ rel_xy + offset
            yaw = self._yaw + _wrap(gy - self._yaw)
            return np.array([*gxy, _GRASP_Z + _CARRY_DZ]), yaw

        if self._misop("overshoot"):
            start = len(self.phase)
            d = goal()[0][:2] - self._eef_pos()[:2]
            u = d / max(np.linalg.norm(d), 1e-9)
            off = u * float(self._rng.uniform(0.03, 0.05))
            yield from self._move(lambda: goal(off), "overshoot", self.speed, tol=0.01)
            self._record("overshoot", start)
        yield from self._move(goal, "transport", self.speed, tol=0.004, max_steps=80)
        yield from self._move(goal, "transport", 0.004, tol=0.002, max_steps=10, settle=1)
        place = goal()[0]
        place[2] = _GRASP_Z + 0.002
        yield from self._to(place, self._yaw, "place", speed=0.008, tol=0.004, max_steps=8)
        yield from self._release()
        here = self._eef_pos()
        yield from self._to([*here[:2], TRAVEL_Z], self._yaw, "retreat", speed=0.015, tol=0.01)
