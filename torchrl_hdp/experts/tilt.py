"""Scripted Tilt demonstrator from simulator ground truth: push to the wall, tip up, pinch, lift.

The Tilt task (:mod:`torchrl_hdp.envs.tilt`) is solved in four stages: **push** the box to the
wall, **tilt** it up against the wall, **pinch** it, **lift** it. Each stage is a closed-loop
controller that recomputes its goal from the box's ground-truth pose and size every step and
writes an *absolute* OSC_POSE action (world-frame grip-site position, axis-angle orientation,
gripper ``-1`` open / ``+1`` closed, ``0`` hold), the 7-D raw action of an env built with
``make_robosuite("tilt", absolute=True)``.

:class:`PushToWall` (phases approach, descend, push): the gripper points down, **closed**, its
finger axis along world y, so the two fingers form one compact point pusher. It pushes the box's
near (-y) boundary on the line through the box centre (x = centre x) in +y, the goal a few
millimetres inside the boundary and re-aimed every step; pushing through the centre translates the
box; once its leading corner touches the wall the push moves half the face's half-length toward
the trailing end, which turns the box about the corner until its face lies flat on the wall. The
fingertip height is chosen per box so that the hand clears the box's top (the Panda hand is ~3 cm
above the grip site) and the finger meshes clear the table (they reach ~1.1 cm below the site).
Measured while building it: an open gripper as a line pusher aligned 6 of 20 boxes; the closed
point pusher through the centre 39 of 40 but needed up to 220 steps; with the trailing-end push at
the wall, 20 of 20 in 40-57 steps. When the box is flush but the right fingertip's lip has ridden
onto its top face (thin boxes), the push starts over from behind the box (``max_reseats``).

:class:`TiltUp` (phases tilt, hold) lifts the box's far (robot-side) end: first by friction,
the *drag* (the closed fingers stay pressed ``depth`` into the far face while their height goal
rises ``rise`` per step, re-aimed every step at the face and capped ``cap`` above the far top
edge); then, once the far end is a few degrees up and if the lip's edge is at the far bottom
corner (thin boxes), by the *scoop*: the Tilt gripper's wedge lip
(:data:`~torchrl_hdp.envs.tilt.LIP_POS`) slides under the bottom face and pushes the box up along
its thin axis, which turns it about its wall-side end with no friction needed at the finger (the
drag's push along the far face turns it only by friction: thin boxes jammed at 40-60 degrees).
Past ``atan(length / thickness)`` the box tips over onto the wall by itself and comes to rest
**upright** (tilt ~90 degrees), standing on its former wall-side end face, its top face leaning
on the wall, its bottom face toward the robot, which needs no support. In the ``hold`` after the
drag, a box past that angle is no longer pressed (pressing on flung thick boxes off); after the
scoop the lip withdraws from where the hand is. Short boxes (< 12 cm across the wall, < 4.1 cm
thick) are pushed with the fingers at their lowest so that they scoop (``PushToWall(low_below,
low_thinner)``): pushed higher, the lip and the wall carried them flat up the wall.

:class:`PinchLift` (phases release, reach, insert, close, lift) grasps the upright box across
its exposed top edge (the far bottom edge of the flat box): the hand rises off the box, turns to
:func:`pinch_frame` (closing axis 60 degrees up from the wall's normal, approach 30 degrees below
horizontal toward the wall), opens half-way, moves in until the grip site is 1 cm inside the edge,
and closes: the upper finger presses down on the top end face, the lower one on the robot-side
face (at 45 degrees, the earlier frame, the upper finger's lip reached the wall behind thin
boxes: on 14 thin, short upright boxes 45 / 55 / 65 degrees lifted 0 / 12 / 14; at 70 degrees the
hand reaches the table). It then lifts 6 mm and pulls 1 mm away from the wall per step. The
slanted contacts need friction above 1: the Tilt env gives the finger meshes the pads' friction 2
(:data:`~torchrl_hdp.envs.tilt.FINGER_FRICTION`).

:class:`TiltExpert` chains the three with :class:`RobosuiteExpert
<torchrl_hdp.experts.robosuite.RobosuiteExpert>`'s interface (``reset`` / ``act`` / ``phase``).

Measured (``benchmarks/results/tilt.md``; success: the env's flag while the pinch closes or
lifts, :attr:`TiltExpert.grasping`): seeds 0..99, on which the benchmark runs, 97 of 100, 87
within the paper's 200 steps; every design choice was made on seeds 0..299 (285 of 300); seeds
300..799, which none looked at, 469 of 500 (94 %), 423 within 200 steps. Every push ends flush
(on the Tilt env's smooth table and wall, :data:`~torchrl_hdp.envs.tilt.TABLE_FRICTION`). The
simulation is chaotic at this level (a lip moved by under a micrometre changes a seed's outcome),
so variants within a few successes of each other are not told apart by 100 seeds. Where it still
fails: a lip that rides onto a thin box's top face on every push; a drag or scoop that jams at
55-60 degrees; a thick box pushed high that the lip and the wall carry up the wall, which falls.
``benchmarks/results/tilt.md`` lists what was tried, this round and the previous one, with numbers.

Example:
    >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
    >>> env = make_robosuite("tilt", seed=2)
    >>> push = PushToWall(env)
    >>> while not push.done:
    ...     _ = env.step(push.act())
    >>> push.done, PUSH_PHASES[push.phases[-1]]
    (True, 'push')
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from torchrl_hdp.envs.robosuite_sim import eef_pose
from torchrl_hdp.envs.tilt import LIP_ANGLE, LIP_HALF_SIZE, TABLE_TOP_Z, WALL_FACE_Y

__all__ = [
    "PushToWall",
    "TiltUp",
    "TiltExpert",
    "box_state",
    "yaw_residual",
    "tilt_angle",
    "far_end",
    "pinch_frame",
    "lip_geom_id",
    "PinchLift",
    "PUSH_PHASES",
    "PINCH_PHASES",
    "THIN_PINCH",
    "THICK_PINCH",
    "TILT_PHASES",
    "PHASE_NAMES",
]

#: phase names of :class:`PushToWall`, in order
PUSH_PHASES = ("approach", "descend", "push")
#: phase names of :class:`PinchLift`, in order
PINCH_PHASES = ("release", "reach", "insert", "close", "lift")
#: phase names of :class:`TiltExpert`, in order (its ``phase`` entries index this)
TILT_PHASES = (*PUSH_PHASES, "tilt", "hold", *PINCH_PHASES)
#: ``expert_phase`` code -> name, as :data:`torchrl_hdp.experts.robosuite.PHASE_NAMES`
PHASE_NAMES = dict(enumerate(TILT_PHASES))
_CLOSE = TILT_PHASES.index("close")  # phases from here on grasp the box
#: :class:`PinchLift` settings for boxes thinner than ``TiltExpert(thin=...)``: shallower, a
#: narrower opening and the grasp moved 3 mm toward the robot-side face, so that the upper finger
#: (and its lip) stays off the wall behind the box's 2-3.5 cm top face (measured with the earlier
#: box lip and 45-degree pinch: a 6 mm shift lifted 73 of 100 boxes, 3 mm 74)
THIN_PINCH = {"depth": 0.006, "open_steps": 3, "shift": -0.003}
#: :class:`PinchLift` settings for the other boxes: the grasp 6 mm toward the robot-side face, so
#: that the wedge lip stays off the wall (0 / 3 / 6 mm: 3 / 5 / 6 of 10 thick misses lifted, with
#: the 45-degree pinch)
THICK_PINCH = {"shift": -0.006}
#: :class:`PinchLift` settings for boxes thinner than ``TiltExpert(thinnest=...)`` (2.5 cm): the
#: :data:`THIN_PINCH` at 65 degrees, so that the upper finger's lip clears the wall behind the
#: 2-2.5 cm top face (at 60 degrees it hit the wall on 3 of 23 such boxes of seeds 0..299, and
#: 65 degrees for all thin boxes lost 2 thicker ones)
THINNEST_PINCH = {**THIN_PINCH, "angle": np.radians(65.0)}
_HAND_ABOVE_SITE = 0.02  # site height = box top - this, so the hand (~3 cm up) clears the box
_MIN_SITE_HEIGHT = 0.015  # the finger meshes reach ~1.1 cm below the grip site
_LIP_ON_TOP = 0.004  # lip centre this close below the box top (or above): it is on the top face
_LIP_EDGE = np.array([0.0, LIP_HALF_SIZE[1], LIP_HALF_SIZE[2]])  # the wedge's edge, geom frame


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


def lip_geom_id(env) -> int:
    """MuJoCo id of the Tilt gripper's lip geom (:data:`~torchrl_hdp.envs.tilt.LIP_POS`).

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> env = make_robosuite("tilt", seed=0)
        >>> env.sim.model._model.geom(lip_geom_id(env)).name
        'gripper0_right_finger2_lip_collision'
    """
    m = env.sim.model._model
    names = (m.geom(i).name or "" for i in range(m.ngeom))
    return next(i for i, name in enumerate(names) if name.endswith("finger2_lip_collision"))


def _down(yaw: float) -> np.ndarray:
    """Gripper pointing down (z = -world z), finger axis (x) at ``yaw`` in the xy-plane."""
    x = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.stack([x, np.cross(z, x), z], axis=1)


class PushToWall:
    """Push the box flat against the wall with the closed fingers as a point pusher.

    Call :meth:`act` once per control step until :attr:`done`. Done when the box's face is within
    ``tol`` of the wall and its yaw residual is below ``yaw_tol`` (:attr:`flush` true) with the
    fingertip's lip below the box's top (else it re-approaches from behind, :attr:`reseats`), or
    after ``max_push_steps`` push steps (:attr:`flush` false). :attr:`phases` holds the phase index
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
        standoff: how far (m) behind the box's near boundary the fingers come down (0.05 made
            more pushes flush with the Tilt lip, 92 vs 86 of 100, but fewer tasks succeed, 51 vs
            57 of 100; both with the table and wall at friction 1).
        max_reseats: when the box is flush but the lip has ridden onto its top face (it cannot
            drag the far face up from there), go back up and push again, at most this often.
        low_below / low_thinner: boxes shorter than ``low_below`` (m) across the wall and
            thinner than ``low_thinner`` are pushed with the fingers at their lowest, so that the
            lip sits at the far bottom corner and :class:`TiltUp` can scoop. Pushed higher, short
            thick boxes were wedged between the lip and the wall and carried up it, flat (the
            lip's line contact sits low on the far face, the wall's friction is 0.3 and a short
            box has little lever against it), until they tipped over the 15 cm wall's top. Of
            the 143 boxes of seeds 0..299 at least 3.6 cm thick, 138 were lifted with these
            limits, 133 with none pushed low, 131 with every short one low (the lip then carries
            4.2-4.5 cm boxes off the table, and they fall), 132 with all boxes low (the long ones
            jam).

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
        self.rotvec = Rotation.from_matrix(_down(np.pi / 2)).as_rotvec()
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
        behind = np.array([centre[0], near - self.standoff, 0.0])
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
            top = centre[2] + float(np.abs(rot[2]) @ half)
            lip_z = float(self.env.sim.data._data.geom_xpos[self._lip][2])
            if self.flush and lip_z > top - _LIP_ON_TOP and self.reseats < self.max_reseats:
                # the lip rode onto the top face (thin boxes): come down behind the box again
                self.done = self.flush = False
                self.phase = 0
                self.reseats += 1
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
    while the tilt is below ``target``, then ``hold`` for ``hold_steps``: the goal height frozen
    and the finger still pressed, or, once the box is past its tipping angle ``atan(length /
    thickness)``, the goal on the measured grip site: the finger stops pressing and the box settles
    against the wall (pressing on flung 3 thick short boxes of seeds 0..39 off the table once they
    stood upright). :attr:`reached` says whether the tilt got to ``target`` within ``max_steps``
    tilt steps; :attr:`phases` holds 3 (tilt) / 4 (hold) per action
    (:data:`TILT_PHASES`).

    **Scoop** (``scoop=True``): once the drag has lifted the far end ``scoop_from``, if the lip's
    outer edge (:data:`~torchrl_hdp.envs.tilt.LIP_POS`, a wedge) is at the far bottom corner
    (within ``scoop_low`` of the bottom face's plane: thin boxes, whose push runs the fingers at
    their lowest), the edge slides ``scoop_in`` under the bottom face and pushes the box up along
    its thin axis ``n`` (``scoop_press`` into the face), which turns it about its wall-side end
    with no friction needed at the finger (the drag pushes along the far face, which only friction
    turns: thin boxes jammed at 40-60 degrees). The goal also pulls the box's wall-side end back to
    where it would be with its top edge on the wall (it slides away otherwise), and past the lip's
    incline angle plus ``scoop_pitch_margin`` the hand turns its wall-side end up (at most
    ``scoop_max_pitch``) so that it clears the wall. The scoop runs to ``past_tipping`` beyond the
    box's tipping angle (88 degrees at most) when that is set, else to ``tilt_target``; in its
    ``hold`` the lip withdraws along ``-n`` from where the hand is once the box is past its tipping
    angle (below it, the lip holds the box up). Otherwise (the lip higher on the far face, thicker
    boxes) the drag goes on as before.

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
        stall_steps: give up tilting (and hold) when the tilt, above 3 degrees or 10 degrees
            below its highest so far (fallen back flat), has grown less than 1 degree over this
            many steps (a jammed box: :class:`TiltExpert` starts over).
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
        >>> env = make_robosuite("tilt", seed=3)
        >>> push = PushToWall(env)
        >>> while not push.done:
        ...     _ = env.step(push.act())
        >>> tilt = TiltUp(env, push.target, push.rotvec)
        >>> while not tilt.done:
        ...     _ = env.step(tilt.act())
        >>> TILT_PHASES[tilt.phases[0]], TILT_PHASES[tilt.phases[-1]], len(tilt.phases) > 20
        ('tilt', 'hold', True)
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
        stall_steps: int = 15,
        scoop: bool = True,
        scoop_from: float = np.radians(6.0),
        scoop_low: float = 0.002,
        scoop_in: float = 0.008,
        scoop_press: float = 0.006,
        scoop_speed: float = 0.004,
        scoop_pitch_margin: float = np.radians(15.0),
        scoop_max_pitch: float = np.radians(50.0),
        past_tipping: float | None = None,
    ) -> None:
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
            step = goal - self.target
            dist = float(np.linalg.norm(step))
            # the target keeps up with the box (its far end moves up to ~1 cm/step) + scoop_speed
            prev, self._prev_edge = self._prev_edge, edge
            moved = 0.0 if prev is None else float(np.linalg.norm(edge - prev))
            speed = self.scoop_speed + moved
            self.target = goal if dist <= speed else self.target + step / dist * speed
            self.rotvec = rot_goal.as_rotvec()
        if self.phase == 4:
            self._held += 1
            self.done = self._held >= self.hold_steps
            self.target = self.target - 0.004 * n
        self.phases.append(self.phase)
        return np.concatenate([self.target, self.rotvec, [1.0]])


def pinch_frame(
    u: np.ndarray, n: np.ndarray, flip: bool = False, angle: float = np.pi / 4
) -> np.ndarray:
    """Gripper rotation (columns: closing axis, third axis, approach) for the far-edge pinch.

    ``flip`` turns it 180 degrees about the approach (the closing axis reversed).

    ``u`` and ``n`` are :func:`far_end`'s axes. The closing axis (gripper x, from the left to the
    right finger) is ``cos(angle) n + sin(angle) u`` and the approach (gripper z)
    ``sin(angle) n - cos(angle) u``, both in the plane across the far bottom edge: the right finger
    lands on the far end face, the left one on the bottom face. At ``angle`` 45 degrees the approach
    is the edge's inward bisector, each finger at 45 degrees to its face; larger angles press the
    right finger more squarely on the end face. On the upright box (tilt 90 degrees: ``u`` up,
    ``n`` toward the wall) the fingers point ``90 - angle`` degrees down toward the wall.

    Example:
        >>> r = pinch_frame(np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
        >>> r[:, 2].round(3).tolist(), r[:, 0].round(3).tolist()
        ([0.0, 0.707, -0.707], [0.0, 0.707, 0.707])
        >>> pinch_frame(np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]), angle=np.pi / 3)[
        ...     :, 0].round(3).tolist()
        [0.0, 0.5, 0.866]
    """
    a = np.sin(angle) * n - np.cos(angle) * u
    a = a / np.linalg.norm(a)
    c = np.cos(angle) * n + np.sin(angle) * u
    c = c / np.linalg.norm(c)
    if flip:
        c = -c
    return np.stack([c, np.cross(a, c), a], axis=1)


class PinchLift:
    """Grasp the upright box across its exposed top edge and lift it off the table and the wall.

    Starts from :class:`TiltUp`'s end state with the box tipped up against the wall (tilt near 90
    degrees: it stands on its former wall-side end, its top face leaning on the wall, its bottom
    face toward the robot, and stays there by itself), the closed fingers on its top. Call
    :meth:`act` until :attr:`done`; every goal is recomputed from the box pose each step. Phases
    (:data:`TILT_PHASES` codes 5-9): ``release`` (the closed hand rises ``release_rise`` per step
    and moves 3 mm/step away from the wall, off the box), ``reach`` (the hand turns to
    :func:`pinch_frame` over ``turn_steps`` and moves, half open, to ``standoff`` outside the far
    edge along the bisector), ``insert`` (along the bisector to ``depth`` inside the edge, at
    ``approach_speed``), ``close`` (``close_steps`` steps of the closing command: one finger on the
    top face, one on the robot-side face, 45 degrees to each), ``lift`` (``lift_speed`` up and
    ``pull`` away from the wall per step for ``lift_steps``, then hold). :attr:`done` after
    ``hold_steps`` more steps.

    Args:
        env: the raw robosuite Tilt env (absolute OSC_POSE actions).
        target: the grip-site target to start from (m, world; TiltUp's last target).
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
        angle: the :func:`pinch_frame` angle (rad; 60 degrees: see the module docstring).

    Example:
        >>> PINCH_PHASES
        ('release', 'reach', 'insert', 'close', 'lift')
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

    @property
    def phase_name(self) -> str:
        """The current phase's name (:data:`PINCH_PHASES`).

        Example:
            >>> TILT_PHASES[5]
            'release'
        """
        return TILT_PHASES[self.phase]

    def _next(self) -> None:
        self.phase += 1
        self._k = 0

    def _toward(self, goal: np.ndarray, speed: float) -> float:
        step = goal - self.target
        dist = float(np.linalg.norm(step))
        self.target = goal.copy() if dist <= speed else self.target + step / dist * speed
        return dist

    def _across(self, goal: np.ndarray, frame: np.ndarray) -> float:
        """Distance of the measured grip site from ``goal`` across the edge (edge axis removed)."""
        err = eef_pose(self.env)[:3] - goal
        return float(np.linalg.norm(err - (err @ frame[:, 1]) * frame[:, 1]))

    def act(self) -> np.ndarray:
        """The next 7-D absolute action ``[x, y, z, axis-angle (3), gripper]``.

        Example:
            >>> PinchLift.act.__name__
            'act'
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
                self._toward(goal, self.speed)
                # done on the *measured* grip site (the arm lags its target by centimetres), in
                # the plane across the edge: along the edge any point of it will do
                if alpha >= 1.0 and self._across(goal, frame) < self.reach_tol:
                    self._next()
            else:
                self.rotvec = Rotation.from_matrix(frame).as_rotvec()
                goal = edge + self.depth * frame[:, 2] + self.shift * frame[:, 0]
                arrived = self._toward(goal, self.approach_speed) <= self.approach_speed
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


class TiltExpert:
    """The Tilt demonstrator: :class:`PushToWall`, :class:`TiltUp` to upright, :class:`PinchLift`.

    Same interface as :class:`~torchrl_hdp.experts.robosuite.RobosuiteExpert`: :meth:`reset` after
    each ``env.reset()``, :meth:`act` every step, :attr:`phase` the phase code of every action
    (:data:`PHASE_NAMES`), :attr:`retries` (how often the push and tilt started over) and
    :attr:`misoperations` (always empty: the proficient operator only). The tilt runs to
    ``tilt_target`` (default 80 degrees; the box then tips onto the wall by itself) or until it
    stalls, and holds ``hold_steps``; if the box is then below ``min_pinch_tilt`` (fallen back or
    jammed) the push and tilt start over, at most ``max_retries`` times (on seeds 0..99 one retry
    lifted 2 more boxes, both after step 200), then the pinch is not tried (:attr:`upright` false)
    and the expert is done. After the lift it keeps the last action. The env is the raw robosuite
    env; through :class:`~torchrl_hdp.envs.robosuite.RobosuiteEnv` pass its ``robosuite_env`` and
    step with ``robosuite_to_action10(action)``.

    Args:
        mode: only ``"proficient"``.
        seed: unused (the script has no randomness); kept for the recipe's signature.
        max_push_steps: passed to :class:`PushToWall`.
        min_pinch_tilt: tilt (rad) below which the pinch is not tried.
        tilt_kwargs: passed to :class:`TiltUp` (defaults: 80 degrees, hold 6 steps).
        pinch_kwargs: passed to :class:`PinchLift` (over :data:`THIN_PINCH` for thin boxes).
        thin: boxes thinner than this (m, full size) get :data:`THIN_PINCH`, others
            :data:`THICK_PINCH`.
        thinnest: boxes thinner than this get :data:`THINNEST_PINCH` instead.
        push_standoff: passed to :class:`PushToWall` as ``standoff``.
        push_kwargs: more :class:`PushToWall` arguments (e.g. ``{"low_below": 0.0}``: every box
            pushed at its thickness's height).
        max_retries: how often a box not upright after the tilt is pushed and tilted again.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> env = make_robosuite("tilt", seed=1)
        >>> expert = TiltExpert()
        >>> expert.reset(env, 1)
        >>> success = False
        >>> for _ in range(200):
        ...     _ = env.step(expert.act(env))
        ...     success |= env._check_success() and expert.grasping
        >>> PHASE_NAMES[expert.phase[0]], len(expert.phase), expert.retries <= expert.max_retries
        ('approach', 200, True)
    """

    def __init__(
        self,
        mode: str = "proficient",
        seed: int = 0,
        *,
        max_push_steps: int = 100,
        min_pinch_tilt: float = np.radians(75.0),
        tilt_kwargs: dict | None = None,
        pinch_kwargs: dict | None = None,
        thin: float = 0.036,
        thinnest: float = 0.025,
        push_standoff: float = 0.03,
        push_kwargs: dict | None = None,
        max_retries: int = 1,
    ) -> None:
        if mode != "proficient":
            raise ValueError(f"TiltExpert has only mode='proficient', got {mode!r}")
        self.mode, self.seed = mode, int(seed)
        self.max_push_steps = int(max_push_steps)
        self.min_pinch_tilt = float(min_pinch_tilt)
        self.tilt_kwargs = {"tilt_target": np.radians(80.0), "hold_steps": 6,
                            "past_tipping": np.radians(4.0), **(tilt_kwargs or {})}  # fmt: skip
        self.pinch_kwargs = dict(pinch_kwargs or {})
        self.thin, self.thinnest = float(thin), float(thinnest)
        self.push_standoff = float(push_standoff)
        self.push_kwargs = dict(push_kwargs or {})
        self.max_retries = int(max_retries)
        self.phase: list[int] = []
        self.retries = 0
        self.misoperations: list[tuple[str, int, int]] = []
        self.push: PushToWall | None = None
        self.tilt: TiltUp | None = None
        self.pinch: PinchLift | None = None
        self.upright = False
        self._gave_up = False
        self._env = None
        self._last: np.ndarray | None = None

    @property
    def done(self) -> bool:
        """Whether the script has finished (it then repeats its last action).

        Example:
            >>> TiltExpert().done
            False
        """
        return self._gave_up or (self.pinch is not None and self.pinch.done)

    @property
    def grasping(self) -> bool:
        """Whether the last action was one of the pinch's ``close`` or ``lift``.

        The env's success flag (box > 5 cm up, free of table and wall) counts as a demonstrated
        success only then: now and then the lip alone carries a box off the table for a few
        steps during the push or the tilt (2 of seeds 0..99), which is not the task.

        Example:
            >>> TiltExpert().grasping
            False
        """
        return bool(self.phase) and self.phase[-1] >= _CLOSE

    def _new_push(self, env) -> PushToWall:
        kwargs = {"max_push_steps": self.max_push_steps, "standoff": self.push_standoff}
        return PushToWall(env, **{**kwargs, **self.push_kwargs})

    def reset(self, env, episode_seed: int | None = None) -> None:
        """Start a new episode on ``env`` (already reset).

        Example:
            >>> TiltExpert().reset.__name__
            'reset'
        """
        if type(env).__name__ != "Tilt":
            raise ValueError(f"TiltExpert needs a Tilt env, got {type(env).__name__}")
        self.push = self._new_push(env)  # raises on relative actions
        self.tilt = None
        self.pinch = None
        self.upright = False
        self.retries = 0
        self._gave_up = False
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
        if self.done:
            action = self._last
            self.phase.append(self.phase[-1])
        elif not self.push.done:
            action = self.push.act()
            self.phase.append(self.push.phases[-1])
        elif self.tilt is None or not self.tilt.done:
            if self.tilt is None:
                self.tilt = TiltUp(env, self.push.target, self.push.rotvec, **self.tilt_kwargs)
            action = self.tilt.act()
            self.phase.append(self.tilt.phases[-1])
        else:
            if self.pinch is None:
                _, rot, half = box_state(env)
                self.upright = tilt_angle(rot) >= self.min_pinch_tilt
                if not self.upright and self.retries < self.max_retries:  # push and tilt again
                    self.retries += 1
                    self.push = self._new_push(env)
                    self.push.target = self.tilt.target.copy()  # go on from the last goal
                    self.tilt = None
                    return self.act(env)
                if not self.upright:  # fallen back or stalled: nothing to grasp
                    self._gave_up = True
                    self.phase.append(self.phase[-1])
                    self._last = self._last if self._last is not None else self.tilt.act()
                    return self._last.copy()
                thick = 2 * half[2]  # keep the upper finger off the wall
                if thick < self.thinnest:
                    preset = THINNEST_PINCH
                elif thick < self.thin:
                    preset = THIN_PINCH
                else:
                    preset = THICK_PINCH
                kwargs = {**preset, **self.pinch_kwargs}
                self.pinch = PinchLift(env, self.tilt.target, self.tilt.rotvec, **kwargs)
            action = self.pinch.act()
            self.phase.append(self.pinch.phases[-1])
        self._last = action.copy()
        return action
