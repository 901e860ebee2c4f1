"""Scripted Tilt demonstrator from simulator ground truth: push to the wall, tilt up (no lift yet).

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

After the push, :class:`TiltUp` (phases tilt, hold) lifts the box's far (robot-side) end by
friction: the closed fingers stay pressed ``depth`` into the far face while their height goal rises
``rise`` per step, re-aimed every step at the face's current position and capped ``cap`` above the
far top edge (the fingertips, ~1 cm below the grip site, stay on the face). The box pivots on its
wall-side bottom edge, which slides back from the wall while its top edge leans on it. Once the
tilt (the angle of the box's thin axis from vertical) reaches ``target``, the goal height is frozen
and the pressed finger holds the box up; the box comes to rest 5-15 degrees past ``target`` (the
friction drag overshoots). :class:`TiltExpert` chains the two with :class:`RobosuiteExpert
<torchrl_hdp.experts.robosuite.RobosuiteExpert>`'s interface (``reset`` / ``act`` / ``phase``).

Not solved: pinch and lift. Measured while trying (scratch scripts, numbers in
``benchmarks/results/tilt.md``): sweeping on past ~60 degrees flips most boxes to 90 degrees (flat
on the wall) or lets them fall back; a box released at a stable lean (past ``atan(length /
thickness)``) leaves a wedge between its top face and the wall that the 1.5 cm fingertip fits only
for thick boxes; re-orienting the closed fingers end-on to the far face (closing axis along the
box's normal) keeps the box up, but opening them then moves the lower finger away while the upper
one stays stuck on the far face by friction, so the fingers never straddle the box.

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

__all__ = [
    "PushToWall",
    "TiltUp",
    "TiltExpert",
    "box_state",
    "yaw_residual",
    "tilt_angle",
    "far_end",
    "PUSH_PHASES",
    "TILT_PHASES",
    "PHASE_NAMES",
]

#: phase names of :class:`PushToWall`, in order
PUSH_PHASES = ("approach", "descend", "push")
#: phase names of :class:`TiltExpert`, in order (its ``phase`` entries index this)
TILT_PHASES = (*PUSH_PHASES, "tilt", "hold")
#: ``expert_phase`` code -> name, as :data:`torchrl_hdp.experts.robosuite.PHASE_NAMES`
PHASE_NAMES = dict(enumerate(TILT_PHASES))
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


def tilt_angle(rot: np.ndarray) -> float:
    """Angle (rad) of the box's thin axis (its local z) from vertical: 0 flat, pi/2 on edge.

    Example:
        >>> round(tilt_angle(np.eye(3)), 6)
        0.0
    """
    return float(np.arccos(min(1.0, abs(float(rot[2, 2])))))


def far_end(
    centre: np.ndarray, rot: np.ndarray, half: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """The pushed box's far (robot-side) bottom edge point and its tilt frame.

    Returns ``(edge, u, n, length, thickness)``: ``u`` is the box's horizontal axis across the wall
    (the one not along world x), pointing from the wall side to the far end (-y while flat, up
    when tilted); ``n`` its thin axis, the top face's normal (up while flat, toward the wall when
    tilted); ``edge`` the point of the far bottom edge in the box's x = 0 plane; ``length`` and
    ``thickness`` the full sizes along ``u`` and ``n``.

    Example:
        >>> e, u, n, length, thick = far_end(np.zeros(3), np.eye(3), np.array([0.06, 0.05, 0.02]))
        >>> e.round(3).tolist(), u.tolist(), n.tolist(), round(length, 3), round(thick, 3)
        ([0.0, -0.05, -0.02], [-0.0, -1.0, -0.0], [0.0, 0.0, 1.0], 0.1, 0.04)
    """
    kx = int(np.argmax(np.abs(rot[0, :2])))  # the box axis along the wall (world x)
    ku = 1 - kx
    u = rot[:, ku] * (1.0 if rot[2, ku] - rot[1, ku] >= 0 else -1.0)
    n = rot[:, 2] * (1.0 if rot[1, 2] + rot[2, 2] >= 0 else -1.0)
    edge = centre + half[ku] * u - half[2] * n
    return edge, u, n, float(2 * half[ku]), float(2 * half[2])


class TiltUp:
    """Tilt the pushed box up against the wall by dragging its far face up with the fingers.

    Starts from :class:`PushToWall`'s end state (closed fingers pointing down, pressed on the far
    face) and continues its commanded target. Call :meth:`act` until :attr:`done`: phase ``tilt``
    while the tilt is below ``target``, then ``hold`` (goal height frozen, the finger still
    pressed) for ``hold_steps``. :attr:`reached` says whether the tilt got to ``target`` within
    ``max_steps`` tilt steps; :attr:`phases` holds 3 (tilt) / 4 (hold) per action
    (:data:`TILT_PHASES`).

    Args:
        env: the raw robosuite Tilt env (absolute OSC_POSE actions).
        target: position of the grip site to start from (m, world; PushToWall's last target).
        rotvec: gripper orientation (axis-angle, world).
        tilt_target: tilt (rad) at which the height goal stops rising.
        rise: height-goal increase per step (m).
        depth: how far beyond the far face the goal is, along world y (m; the pressing force).
        cap: the height goal stays at most this far above the far top edge (m).
        hold_steps: steps of ``hold``.
        max_steps: give up tilting (and hold) after this many ``tilt`` steps.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> env = make_robosuite("tilt", seed=3)
        >>> push = PushToWall(env)
        >>> while not push.done:
        ...     _ = env.step(push.act())
        >>> tilt = TiltUp(env, push.target, push.rotvec)
        >>> while not tilt.done:
        ...     _ = env.step(tilt.act())
        >>> tilt.reached, bool(np.degrees(tilt_angle(box_state(env)[1])) > 40)
        (True, True)
    """

    def __init__(
        self,
        env,
        target: np.ndarray,
        rotvec: np.ndarray,
        *,
        tilt_target: float = np.radians(45.0),
        rise: float = 0.003,
        depth: float = 0.007,
        cap: float = 0.008,
        hold_steps: int = 20,
        max_steps: int = 120,
    ) -> None:
        self.env = env
        self.target = np.asarray(target, dtype=np.float64).copy()
        self.rotvec = np.asarray(rotvec, dtype=np.float64).copy()
        self.tilt_target, self.rise, self.depth = float(tilt_target), float(rise), float(depth)
        self.cap, self.hold_steps, self.max_steps = float(cap), int(hold_steps), int(max_steps)
        self.phase = 3
        self.phases: list[int] = []
        self.done = False
        self.reached = False
        self._steps = 0
        self._held = 0

    @property
    def phase_name(self) -> str:
        """The current phase's name (``"tilt"`` or ``"hold"``).

        Example:
            >>> TILT_PHASES[3]
            'tilt'
        """
        return TILT_PHASES[self.phase]

    def act(self) -> np.ndarray:
        """The next 7-D absolute action ``[x, y, z, axis-angle (3), gripper]`` (closed).

        Example:
            >>> TiltUp.act.__name__
            'act'
        """
        centre, rot, half = box_state(self.env)
        edge, u, n, _, thick = far_end(centre, rot, half)
        if self.phase == 3:
            # the goal keeps rising: OSC's force is proportional to the error, a goal at a fixed
            # offset from the moving face stalls; capped so the fingertips stay on the face
            top = edge[2] + thick * n[2]
            self.target[2] = min(self.target[2] + self.rise, top + self.cap)
            self._steps += 1
            if tilt_angle(rot) >= self.tilt_target or self._steps >= self.max_steps:
                self.reached = tilt_angle(rot) >= self.tilt_target
                self.phase = 4
        else:
            self._held += 1
            self.done = self._held >= self.hold_steps
        # the far face's y at the goal height (the face is the segment edge + s n, s in [0, t])
        s = float(np.clip((self.target[2] - edge[2]) / max(n[2], 1e-3), 0.0, thick))
        self.target[1] = edge[1] + s * n[1] + self.depth
        self.target[0] += float(np.clip(centre[0] - self.target[0], -0.002, 0.002))
        self.phases.append(self.phase)
        return np.concatenate([self.target, self.rotvec, [1.0]])


class TiltExpert:
    """The Tilt demonstrator so far: :class:`PushToWall`, then :class:`TiltUp` (no pinch, no lift).

    Same interface as :class:`~torchrl_hdp.experts.robosuite.RobosuiteExpert`: :meth:`reset` after
    each ``env.reset()``, :meth:`act` every step, :attr:`phase` the phase code of every action
    (:data:`PHASE_NAMES`), :attr:`retries` and :attr:`misoperations` (always 0 and empty: the
    proficient operator only). After the hold it keeps the last action. The env is the raw
    robosuite env; through :class:`~torchrl_hdp.envs.robosuite.RobosuiteEnv` pass its
    ``robosuite_env`` and step with ``robosuite_to_action10(action)``.

    Args:
        mode: only ``"proficient"``.
        seed: unused (the script has no randomness); kept for the recipe's signature.
        **tilt_kwargs: passed to :class:`TiltUp`.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> env = make_robosuite("tilt", seed=1)
        >>> expert = TiltExpert()
        >>> expert.reset(env, 1)
        >>> for _ in range(150):
        ...     _ = env.step(expert.act(env))
        >>> [PHASE_NAMES[p] for p in sorted(set(expert.phase))]
        ['approach', 'descend', 'push', 'tilt', 'hold']
    """

    def __init__(self, mode: str = "proficient", seed: int = 0, **tilt_kwargs) -> None:
        if mode != "proficient":
            raise ValueError(f"TiltExpert has only mode='proficient', got {mode!r}")
        self.mode, self.seed = mode, int(seed)
        self.tilt_kwargs = tilt_kwargs
        self.phase: list[int] = []
        self.retries = 0
        self.misoperations: list[tuple[str, int, int]] = []
        self.push: PushToWall | None = None
        self.tilt: TiltUp | None = None
        self._env = None
        self._last: np.ndarray | None = None

    @property
    def done(self) -> bool:
        """Whether the script has finished (it then repeats its last action).

        Example:
            >>> TiltExpert().done
            False
        """
        return self.tilt is not None and self.tilt.done

    def reset(self, env, episode_seed: int | None = None) -> None:
        """Start a new episode on ``env`` (already reset).

        Example:
            >>> TiltExpert().reset.__name__
            'reset'
        """
        if type(env).__name__ != "Tilt":
            raise ValueError(f"TiltExpert needs a Tilt env, got {type(env).__name__}")
        self.push = PushToWall(env)  # raises on relative actions
        self.tilt = None
        self.phase = []
        self._env = env
        self._last = None

    def act(self, env) -> np.ndarray:
        """The next 7-D absolute action for ``env``.

        Example:
            >>> TiltExpert().act.__name__
            'act'
        """
        if self.push is None or env is not self._env:
            self.reset(env)
        if not self.push.done:
            action = self.push.act()
            self.phase.append(self.push.phases[-1])
        elif not self.done:
            if self.tilt is None:
                self.tilt = TiltUp(env, self.push.target, self.push.rotvec, **self.tilt_kwargs)
            action = self.tilt.act()
            self.phase.append(self.tilt.phases[-1])
        else:
            action = self._last
            self.phase.append(4)
        self._last = action.copy()
        return action
