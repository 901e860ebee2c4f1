"""Stage 2 of the Tilt demonstrator: tip the pushed box up against the wall (:class:`TiltUp`).

Phases ``tilt``, ``hold``. The box's far (robot-side) end is lifted first by friction, the
*drag*: the closed fingers stay pressed ``depth`` into the far face while their height goal rises
``rise`` per step, re-aimed every step at the face and capped ``cap`` above the far top edge (a
goal at a fixed offset from a moving face stalls: the OSC's force is proportional to the error).
Once the far end is a few degrees up, and if the lip's edge is at the far bottom corner (thin
boxes, pushed with the fingers at their lowest), the *scoop* takes over: the Tilt gripper's wedge
lip (:data:`~torchrl_hdp.envs.tilt.LIP_POS`) slides under the bottom face and pushes the box up
along its thin axis, which turns it about its wall-side end with no friction needed at the
finger; the drag's push along the far face turns it only by friction, and thin boxes jam there.

Past ``atan(length / thickness)`` the box tips over onto the wall by itself and comes to rest
**upright** (tilt ~90 degrees): standing on its former wall-side end face, its top face leaning
on the wall, its bottom face toward the robot; it needs no support. In the ``hold`` after the
drag a box past that angle is no longer pressed (pressing on flings thick boxes off); after the
scoop the lip withdraws from where the hand is. Measured rates: ``benchmarks/results/tilt.md``.

Example:
    >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
    >>> from torchrl_hdp.experts.tilt import PushToWall
    >>> env = make_robosuite("tilt", seed=3)
    >>> push = PushToWall(env)
    >>> while not push.done:
    ...     _ = env.step(push.act())
    >>> tilt = TiltUp(env, push.target, push.rotvec)
    >>> tilt.phase_name, round(tilt_angle(box_state(env)[1]), 2)  # flat on the wall
    ('tilt', 0.0)
    >>> while not tilt.done:
    ...     _ = env.step(tilt.act())
    >>> tilt.phase_name, tilt.mode in ("scoop", "plain")  # held after the tilt
    ('hold', True)
    >>> bool(tilt_angle(box_state(env)[1]) > np.radians(10))  # the far end went up
    True
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from torchrl_hdp.envs.robosuite_sim import eef_pose
from torchrl_hdp.envs.tilt import LIP_ANGLE, LIP_HALF_SIZE, WALL_FACE_Y
from torchrl_hdp.experts.tilt.geometry import box_state, far_end, lip_geom_id, tilt_angle
from torchrl_hdp.experts.tilt.phases import Stage

__all__ = ["TiltUp"]

_LIP_EDGE = np.array([0.0, LIP_HALF_SIZE[1], LIP_HALF_SIZE[2]])  # the wedge's edge, geom frame


class TiltUp(Stage):
    """Tilt the pushed box up against the wall by dragging its far face up with the fingers.

    Starts from :class:`~torchrl_hdp.experts.tilt.PushToWall`'s end state (closed fingers pointing
    down, pressed on the far face) and continues its commanded target. Call :meth:`act` until
    :attr:`done`: phase ``tilt`` while the tilt is below ``target``, then ``hold`` for
    ``hold_steps``: the goal height frozen and the finger still pressed, or, once the box is past
    its tipping angle ``atan(length / thickness)``, the goal on the measured grip site: the finger
    stops pressing and the box settles against the wall (pressing on would fling short thick boxes
    off the table once upright). :attr:`reached` says whether the tilt got to ``target`` within
    ``max_steps`` tilt steps; :attr:`phases` holds 3 (tilt) / 4 (hold) per action
    (:data:`~torchrl_hdp.experts.tilt.TILT_PHASES`).

    **Scoop** (``scoop=True``): once the drag has lifted the far end ``scoop_from``, if the lip's
    outer edge (:data:`~torchrl_hdp.envs.tilt.LIP_POS`, a wedge) is at the far bottom corner
    (within ``scoop_low`` of the bottom face's plane: thin boxes, whose push runs the fingers at
    their lowest), the edge slides ``scoop_in`` under the bottom face and pushes the box up along
    its thin axis ``n`` (``scoop_press`` into the face), which turns it about its wall-side end
    with no friction needed at the finger (the drag pushes along the far face, which only friction
    turns: thin boxes jam). The goal also pulls the box's wall-side end back to
    where it would be with its top edge on the wall (it slides away otherwise), and past the lip's
    incline angle plus ``scoop_pitch_margin`` the hand turns its wall-side end up (at most
    ``scoop_max_pitch``) so that it clears the wall. The scoop runs to ``past_tipping`` beyond the
    box's tipping angle (88 degrees at most) when that is set, else to ``tilt_target``; in its
    ``hold`` the lip withdraws along ``-n`` from where the hand is once the box is past its tipping
    angle (below it, the lip holds the box up). Otherwise (the lip higher on the far face, thicker
    boxes) the drag goes on as before.

    Args:
        env: the raw robosuite Tilt env (absolute OSC_POSE actions).
        target: position of the grip site to start from (m, world; the push's last target).
        rotvec: gripper orientation (axis-angle, world).
        tilt_target: tilt (rad) at which the height goal stops rising.
        rise: height-goal increase per step (m).
        depth: how far beyond the far face the goal is, along world y (m; the pressing force).
        cap: the height goal stays at most this far above the far top edge (m).
        hold_steps: steps of ``hold``.
        max_steps: give up tilting (and hold) after this many ``tilt`` steps.
        stall_steps: give up tilting (and hold) when the tilt, above 3 degrees or 10 degrees
            below its highest so far (fallen back flat), has grown less than 1 degree over this
            many steps (a jammed box: :class:`~torchrl_hdp.experts.tilt.TiltExpert` starts
            over).
        scoop: whether to scoop (above) when the lip is at the far bottom corner.
        scoop_from / scoop_low / scoop_in / scoop_press: tilt (rad) at which the choice is made,
            how close (m) the lip's edge must be to the bottom face's plane, how far (m) it goes
            under the face and how far (m) its goal is pressed into it.
        scoop_speed: commanded target speed of the scoop (m/step).
        scoop_pitch_margin / scoop_max_pitch: the hand turns up by the tilt minus the lip's
            incline minus this margin (rad), at most this much (rad).
        past_tipping: the scoop's end, beyond the tipping angle (rad); ``None``: ``tilt_target``.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> env = make_robosuite("tilt", seed=0)
        >>> tilt = TiltUp(env, eef_pose(env)[:3], np.zeros(3), hold_steps=3, max_steps=4)
        >>> for _ in range(7):  # far from the box: it stays flat, the tilt ends at max_steps
        ...     _ = env.step(tilt.act())
        >>> from torchrl_hdp.experts.tilt.phases import TILT_PHASES
        >>> [TILT_PHASES[p] for p in tilt.phases], tilt.done, tilt.reached  # then 3 more held
        (['tilt', 'tilt', 'tilt', 'hold', 'hold', 'hold', 'hold'], True, False)
    """

    def __init__(self, env, target: np.ndarray, rotvec: np.ndarray, *,
                 tilt_target: float = np.radians(45.0), rise: float = 0.003, depth: float = 0.007,
                 cap: float = 0.008, hold_steps: int = 20, max_steps: int = 120,
                 stall_steps: int = 15, scoop: bool = True, scoop_from: float = np.radians(6.0),
                 scoop_low: float = 0.002, scoop_in: float = 0.008, scoop_press: float = 0.006,
                 scoop_speed: float = 0.004, scoop_pitch_margin: float = np.radians(15.0),
                 scoop_max_pitch: float = np.radians(50.0),
                 past_tipping: float | None = None) -> None:
        self.env = env
        self.scoop = bool(scoop)
        self.scoop_from, self.scoop_low = float(scoop_from), float(scoop_low)
        self.scoop_in, self.scoop_press = float(scoop_in), float(scoop_press)
        self.scoop_speed = float(scoop_speed)
        self.scoop_pitch_margin = float(scoop_pitch_margin)
        self.scoop_max_pitch = float(scoop_max_pitch)
        self.past_tipping = None if past_tipping is None else float(past_tipping)
        #: ``"drag"``, then ``"scoop"`` or ``"plain"`` (the drag goes on) from ``scoop_from``
        self.mode = "drag"
        self._lip = lip_geom_id(env)
        self._start_rot = Rotation.from_rotvec(np.asarray(rotvec, dtype=np.float64))
        self._lip_offset: np.ndarray | None = None
        self._prev_edge: np.ndarray | None = None
        self._pitch = 0.0
        self.target = np.asarray(target, dtype=np.float64).copy()
        self.rotvec = np.asarray(rotvec, dtype=np.float64).copy()
        self.tilt_target, self.rise, self.depth = float(tilt_target), float(rise), float(depth)
        self.cap, self.hold_steps, self.max_steps = float(cap), int(hold_steps), int(max_steps)
        self.stall_steps = int(stall_steps)
        self._tilts: list[float] = []
        self.phase = 3
        self.phases: list[int] = []
        self.done = False
        self.reached = False
        self._steps = 0
        self._held = 0
        self._withdrawing = False  # the scoop's hold, the box past tipping: the lip withdraws

    def act(self) -> np.ndarray:
        """The next 7-D absolute action ``[x, y, z, axis-angle (3), gripper]`` (closed).

        Example:
            >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
            >>> env = make_robosuite("tilt", seed=0)
            >>> tilt = TiltUp(env, eef_pose(env)[:3], np.zeros(3))
            >>> a = tilt.act()
            >>> a.shape, float(a[-1])  # target, orientation, gripper closed
            ((7,), 1.0)
            >>> edge, u, n, _, _ = far_end(*box_state(env))
            >>> bool(abs(a[1] - (edge[1] + tilt.depth)) < 1e-3)  # pressed `depth` past the face
            True
        """
        centre, rot, half = box_state(self.env)
        edge, u, n, length, thick = far_end(centre, rot, half)
        if self.scoop and self.mode == "drag" and tilt_angle(rot) >= self.scoop_from:
            at_corner = (self._lip_edge() - edge) @ n < self.scoop_low
            self.mode = "scoop" if at_corner else "plain"
        if self.mode == "scoop":
            return self._scoop(centre, rot, edge, u, n, length, thick)
        return self._drag(centre, rot, edge, n, length, thick)

    def _grew_little(self) -> bool:
        """Whether the tilt grew less than 1 degree over the last ``stall_steps`` steps."""
        k = self.stall_steps
        return len(self._tilts) > k and self._tilts[-1] - self._tilts[-k - 1] < np.radians(1.0)

    def _drag(self, centre, rot, edge, n, length, thick) -> np.ndarray:
        """One drag (or hold) step: the fingers pressed into the far face, their goal rising."""
        if self.phase == 3:
            # the goal keeps rising: OSC's force is proportional to the error, a goal at a fixed
            # offset from the moving face stalls; capped so the fingertips stay on the face
            top = edge[2] + thick * n[2]
            self.target[2] = min(self.target[2] + self.rise, top + self.cap)
            self._steps += 1
            tilt = tilt_angle(rot)
            self._tilts.append(tilt)
            # jammed, or fallen back (flat again: the tilt stays below 3 degrees, so only the
            # drop shows it; tilting on to max_steps wasted up to 120 steps)
            fell = max(self._tilts) > tilt + np.radians(10.0)
            stalled = (tilt > np.radians(3.0) or fell) and self._grew_little()
            stalled &= not (self.scoop and self.mode == "drag")  # slow first degrees: go on
            if tilt >= self.tilt_target or self._steps >= self.max_steps or stalled:
                self.reached = tilt >= self.tilt_target
                self.phase = 4
        else:
            self._held += 1
            self.done = self._held >= self.hold_steps
            if tilt_angle(rot) >= np.arctan2(length, thick):  # tips onto the wall by itself
                self.target[1:] = eef_pose(self.env)[1:3]  # no pressing: the goal is the site
                self.phases.append(self.phase)
                return np.concatenate([self.target, self.rotvec, [1.0]])
        # the far face's y at the goal height (the face is the segment edge + s n, s in [0, t])
        s = float(np.clip((self.target[2] - edge[2]) / max(n[2], 1e-3), 0.0, thick))
        self.target[1] = edge[1] + s * n[1] + self.depth
        self.target[0] += float(np.clip(centre[0] - self.target[0], -0.002, 0.002))
        self.phases.append(self.phase)
        return np.concatenate([self.target, self.rotvec, [1.0]])

    def _lip_edge(self) -> np.ndarray:
        """World position of the lip's outer upper edge (its wedge tip), at the edge's middle."""
        d = self.env.sim.data._data
        return d.geom_xpos[self._lip] + d.geom_xmat[self._lip].reshape(3, 3) @ _LIP_EDGE

    def _scoop(self, centre, rot, edge, u, n, length, thick) -> np.ndarray:
        """One scoop step: the lip's edge under the far bottom corner, pushing along ``n``."""
        site = eef_pose(self.env)
        if self._lip_offset is None:  # the lip's edge in the grip-site frame (fingers closed)
            self._lip_offset = Rotation.from_quat(site[3:]).inv().apply(self._lip_edge() - site[:3])
        tilt = tilt_angle(rot)
        self._steps += 1
        self._tilts.append(tilt)
        if self.phase == 3 and self._grew_little():
            # stalled (the edge sat just above the corner, off the bottom face): back to the drag,
            # whose stall check then ends the tilt, with the drag's hold (still pressing below
            # the tipping angle), and TiltExpert pushes and tilts again
            self.mode = "plain"
            return self._drag(centre, rot, edge, n, length, thick)
        if self.phase == 3:
            end = self.tilt_target
            if self.past_tipping is not None:
                end = min(np.arctan2(length, thick) + self.past_tipping, np.radians(88.0))
            if tilt >= end or self._steps >= self.max_steps:
                self.reached = tilt >= end
                self.phase = 4
        incline = np.radians(LIP_ANGLE)
        pitch = float(np.clip(tilt - incline - self.scoop_pitch_margin, 0.0, self.scoop_max_pitch))
        # at most 3 deg a step and never back (the box tips over fast near its tipping angle and
        # a hand turning that fast drifts sideways), frozen in the hold
        pitch = (
            self._pitch
            if self.phase == 4
            else min(max(pitch, self._pitch), self._pitch + np.radians(3.0))
        )
        self._pitch = pitch
        if self.phase == 4 and tilt >= np.arctan2(length, thick):  # leans on the wall by itself
            # the lip withdraws from the face along -n, from where the hand is (its target is
            # pressed ~1 cm into the box: withdrawing from that, or chasing the pressing goal,
            # left the lip on the face, and the release then dragged the box up or over)
            if not self._withdrawing:
                self.target = site[:3].copy()
                self._withdrawing = True
        else:  # tilting, or holding the box up below its tipping angle
            rot_goal = Rotation.from_rotvec([pitch, 0.0, 0.0]) * self._start_rot  # wall end up
            above = max(incline + pitch - tilt, 0.0)  # the incline above the bottom face's plane
            lip = edge - self.scoop_in * u - (self.scoop_in * np.tan(above) - self.scoop_press) * n
            lip[0] = centre[0]
            # with its top edge on the wall the wall-side bottom edge is at y = wall - t sin(tilt)
            lip[1] += WALL_FACE_Y - thick * np.sin(tilt) - (edge - length * u)[1]
            goal = lip - rot_goal.apply(self._lip_offset)
            # the target keeps up with the box (its far end moves up to ~1 cm/step) + scoop_speed
            prev, self._prev_edge = self._prev_edge, edge
            moved = 0.0 if prev is None else float(np.linalg.norm(edge - prev))
            self.toward(goal, self.scoop_speed + moved)
            self.rotvec = rot_goal.as_rotvec()
        if self.phase == 4:
            self._held += 1
            self.done = self._held >= self.hold_steps
            self.target = self.target - 0.004 * n
        self.phases.append(self.phase)
        return np.concatenate([self.target, self.rotvec, [1.0]])

