"""Push-T physics on pymunk 7, faithful to the reference task (Diffusion Policy's ``pusht_env``).

This module has no torch dependency: it is the simulator that
:class:`~torchrl_hdp.envs.pusht.PushTEnv` wraps and that the scripted demonstrator
(:mod:`torchrl_hdp.experts.pusht`) uses as its model.

Reference facts reproduced here (see ``shared/REFERENCE.md``):

* 512 x 512 workspace, walls are segments of radius 2 from 5 to 506, zero gravity and
  ``space.damping = 0``. In pymunk, damping is the fraction of velocity *kept* per second, so 0
  means a dynamic body keeps no velocity between steps: the T moves only while it is pushed
  (quasi-static pushing), exactly as in the reference.
* Agent: kinematic circle of radius 15, driven by a PD law towards the action
  (``k_p = 100``, ``k_v = 20``), 100 Hz physics, 10 substeps per action (10 Hz control).
* T block: one body of mass 1, a 120 x 30 bar on top of a 30 x 90 stem (scale 30, length 4),
  centre of gravity = mean of the two shapes' centroids, and the reference's inertia quirk
  (both moments are computed from the *bar's* vertices).
* Friction: the reference sets ``friction = 1`` on the *bodies*, which pymunk ignores (friction
  is a shape property, default 0). Every contact in the reference is therefore frictionless;
  ``shape_friction=0.0`` (our default) reproduces that behaviour.
* Goal pose (256, 256, pi/4); coverage = area(T & goal T) / area(goal T) computed with shapely.
* Reset: ``np.random.RandomState(seed)`` draws agent x, agent y (``randint(50, 450)``),
  block x, block y (``randint(100, 400)``), then angle ``randn() * 2 pi - pi``, in that order, and
  applies them as the reference's evaluation does (gym-pusht's ``_set_state``, Diffusion Policy's
  env with ``legacy=True``): the block's position first, then its angle, which turns the T about
  its centre of gravity (``T_COG``, (0, 45) in its frame), so the body origin ends
  :func:`reference_pose` away from the drawn xy; then one physics step is run.

Two readings of a state ``[ax, ay, bx, by, theta]`` (``convention`` of :meth:`PushTSim.reset_to`):
``"pose"`` places the body origin exactly at ``(bx, by)`` with angle ``theta`` (what an observation
or a dataset records: use it to replay data), ``"reference"`` applies the reference's order (use it
for the reference's reset vectors, e.g. ``reference_initial_state(seed)``).

Block pose convention: ``(x, y)`` is the position of the body *origin* (the middle of the bar's
top edge in the T's frame, local ``(0, 0)``), as in the reference's observation; ``theta`` is the
body angle. Images use the pymunk frame directly (x right, y down), as the reference renders.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pymunk
import shapely
from shapely.geometry import Polygon

WINDOW_SIZE = 512
SIM_HZ = 100
CONTROL_HZ = 10
N_SUBSTEPS = SIM_HZ // CONTROL_HZ
DT = 1.0 / SIM_HZ
K_P = 100.0
K_V = 20.0
AGENT_RADIUS = 15.0
WALL_RADIUS = 2.0
WALL_LO, WALL_HI = 5.0, 506.0
GOAL_POSE = (256.0, 256.0, math.pi / 4)
SUCCESS_THRESHOLD = 0.95

_SCALE, _LENGTH = 30.0, 4.0
# Local vertices exactly as the reference builds them (bar, then stem).
BAR_VERTS: tuple[tuple[float, float], ...] = (
    (-_LENGTH * _SCALE / 2, _SCALE),
    (_LENGTH * _SCALE / 2, _SCALE),
    (_LENGTH * _SCALE / 2, 0.0),
    (-_LENGTH * _SCALE / 2, 0.0),
)
STEM_VERTS: tuple[tuple[float, float], ...] = (
    (-_SCALE / 2, _SCALE),
    (-_SCALE / 2, _LENGTH * _SCALE),
    (_SCALE / 2, _LENGTH * _SCALE),
    (_SCALE / 2, _SCALE),
)
# The T's outline (8 vertices, counter-clockwise in a y-down image), same region as bar U stem.
T_OUTLINE = np.array(
    [(-60, 0), (-60, 30), (-15, 30), (-15, 120), (15, 120), (15, 30), (60, 30), (60, 0)],
    dtype=np.float64,
)
#: Local centre of gravity: mean of the bar's (0, 15) and the stem's (0, 75) centroids.
T_COG = (0.0, 45.0)
#: The 9 keypoints in the T's frame: the 8 outline vertices, then the centre of gravity.
#: (Diffusion Policy samples its 9 block keypoints at random over the T's mask; ours are a fixed,
#: documented set so that datasets and tests are reproducible.)
KEYPOINTS_LOCAL = np.concatenate([T_OUTLINE, np.array([T_COG])], axis=0)
T_AREA = 120.0 * 30.0 + 30.0 * 90.0

AGENT_COLLISION_TYPE = 1
BLOCK_COLLISION_TYPE = 2


def reference_initial_state(seed: int) -> np.ndarray:
    """The reference's initial state ``[agent_x, agent_y, block_x, block_y, theta]`` for ``seed``.

    Example:
        >>> reference_initial_state(0).shape
        (5,)
    """
    rs = np.random.RandomState(seed=seed)
    return np.array(
        [
            rs.randint(50, 450),
            rs.randint(50, 450),
            rs.randint(100, 400),
            rs.randint(100, 400),
            rs.randn() * 2 * np.pi - np.pi,
        ],
        dtype=np.float64,
    )


RESET_CONVENTIONS = ("pose", "reference")


def t_outline_points(spacing: float = 1.0) -> np.ndarray:
    """Points along the T's outline in its own frame, at most ``spacing`` px apart: ``(M, 2)``.

    The Push-T object's point cloud for the authors' distance contact rule (the agent is never
    inside the T, so the nearest outline point is the nearest point of the T, to ``spacing / 2``).

    Example:
        >>> pts = t_outline_points(1.0); pts.shape, bool(np.abs(pts).max() <= 120)
        ((480, 2), True)
    """
    if not (spacing > 0 and math.isfinite(spacing)):
        raise ValueError(f"spacing must be a positive number of px, got {spacing}")
    out = []
    for a, b in zip(T_OUTLINE, np.roll(T_OUTLINE, -1, axis=0)):
        k = max(1, math.ceil(float(np.linalg.norm(b - a)) / spacing))
        out.append(a + (b - a) * (np.arange(k)[:, None] / k))
    return np.concatenate(out, axis=0)


def reference_pose(state: Sequence[float]) -> np.ndarray:
    """The exact block pose ``(x, y, theta)`` the reference reaches from its vector ``state``.

    The reference sets the position ``(bx, by)`` of the un-rotated T (its centre of gravity then at
    ``(bx, by) + T_COG``) and then the angle, which keeps the centre of gravity where it is. So the
    origin is ``(bx, by) + T_COG - R(theta) T_COG`` =
    ``(bx + 45 sin theta, by + 45 (1 - cos theta))``.

    Example:
        >>> np.round(reference_pose([0, 0, 200, 300, np.pi]), 6).tolist()
        [200.0, 390.0, 3.141593]
    """
    bx, by, th = (float(v) for v in state[2:5])
    cx, cy = T_COG
    c, s = math.cos(th), math.sin(th)
    return np.array([bx + cx - (c * cx - s * cy), by + cy - (s * cx + c * cy), th])


def pose_to_world(points: np.ndarray, pose: Sequence[float]) -> np.ndarray:
    """Map points ``(..., 2)`` from the T's frame to the world with ``pose = (x, y, theta)``.

    Example:
        >>> pose_to_world(np.zeros((1, 2)), (10.0, 20.0, 0.3)).tolist()
        [[10.0, 20.0]]
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    pts = np.asarray(points, dtype=np.float64)
    out = np.empty_like(pts)
    out[..., 0] = c * pts[..., 0] - s * pts[..., 1] + x
    out[..., 1] = s * pts[..., 0] + c * pts[..., 1] + y
    return out


def world_to_pose(points: np.ndarray, pose: Sequence[float]) -> np.ndarray:
    """Inverse of :func:`pose_to_world`: world points ``(..., 2)`` into the T's frame.

    Example:
        >>> world_to_pose(np.array([[10.0, 20.0]]), (10.0, 20.0, 0.3)).tolist()
        [[0.0, 0.0]]
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    pts = np.asarray(points, dtype=np.float64)
    dx, dy = pts[..., 0] - x, pts[..., 1] - y
    out = np.empty_like(pts)
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    return out


def t_polygon(pose: Sequence[float]) -> Polygon:
    """The T at ``pose`` as a shapely polygon (world frame).

    Example:
        >>> round(t_polygon((256, 256, 0.0)).area)
        6300
    """
    return Polygon(pose_to_world(T_OUTLINE, pose))


_GOAL_POLY = t_polygon(GOAL_POSE)
shapely.prepare(_GOAL_POLY)
# Farthest point of the T from its centre of gravity (a stem corner): beyond twice this distance
# between the two centres of gravity the T and the goal cannot overlap.
_T_RADIUS = float(np.max(np.hypot(T_OUTLINE[:, 0] - T_COG[0], T_OUTLINE[:, 1] - T_COG[1])))
_OUTLINE_LIST = [(float(x), float(y)) for x, y in T_OUTLINE]


def _outline_world(pose: Sequence[float]) -> list[tuple[float, float]]:
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    return [(c * u - s * v + x, s * u + c * v + y) for u, v in _OUTLINE_LIST]


def _cog_world(pose: Sequence[float]) -> tuple[float, float]:
    th = float(pose[2])
    c, s = math.cos(th), math.sin(th)
    return (
        c * T_COG[0] - s * T_COG[1] + float(pose[0]),
        s * T_COG[0] + c * T_COG[1] + float(pose[1]),
    )


def coverage_of(pose: Sequence[float], goal_pose: Sequence[float] = GOAL_POSE) -> float:
    """Coverage = area(T at ``pose`` & T at ``goal_pose``) / area(goal T), the reference metric.

    Computed with shapely (polygon intersection); poses whose bounding circles are disjoint
    return 0 without calling shapely.

    Example:
        >>> round(coverage_of((256.0, 256.0, math.pi / 4)), 9)
        1.0
    """
    gp = tuple(float(v) for v in goal_pose)
    goal = _GOAL_POLY if gp == GOAL_POSE else t_polygon(gp)
    (x1, y1), (x2, y2) = _cog_world(pose), _cog_world(gp)
    if math.hypot(x1 - x2, y1 - y2) >= 2.0 * _T_RADIUS:
        return 0.0
    poly = shapely.polygons(_outline_world(pose))
    return float(shapely.intersection(poly, goal).area / T_AREA)


def block_polygons(pose: Sequence[float]) -> list[np.ndarray]:
    """The T's two convex pieces (bar, stem) at ``pose``, each ``(4, 2)`` in the world frame.

    Example:
        >>> [p.shape for p in block_polygons((256, 256, 0.0))]
        [(4, 2), (4, 2)]
    """
    return [pose_to_world(np.array(v), pose) for v in (BAR_VERTS, STEM_VERTS)]


class PushTSim:
    """The Push-T simulator: pymunk space, PD-driven agent, T block, contact recording.

    ``step(action)`` runs the 10 physics substeps of one control step. Agent-block contacts are
    read from pymunk's own ``post_solve`` collision callback (``space.on_collision``): after a
    step, ``touched`` is True if the agent touched the block in *any* of the substeps, and
    ``contact_point`` is the *last* contact point reported, on the block's surface (world frame).

    Args:
        shape_friction: friction of the agent's and the block's shapes. ``0.0`` is the
            reference's effective value (see the module docstring).

    Example:
        >>> sim = PushTSim()
        >>> sim.reset_to([100.0, 100.0, 256.0, 300.0, 0.0])
        >>> sim.step((120.0, 100.0))
        >>> sim.agent_pos[0] > 100.0
        True
    """

    def __init__(self, shape_friction: float = 0.0) -> None:
        self.shape_friction = float(shape_friction)
        self.touched = False
        self.contact_point: tuple[float, float] | None = None
        self.n_contact_points = 0
        self._cov_pose: tuple[float, float, float] | None = None
        self._cov = 0.0
        self._build()

    # ------------------------------------------------------------------ construction
    def _build(self) -> None:
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 0.0
        walls = [
            ((WALL_LO, WALL_HI), (WALL_LO, WALL_LO)),
            ((WALL_LO, WALL_LO), (WALL_HI, WALL_LO)),
            ((WALL_HI, WALL_LO), (WALL_HI, WALL_HI)),
            ((WALL_LO, WALL_HI), (WALL_HI, WALL_HI)),
        ]
        space.add(*[pymunk.Segment(space.static_body, a, b, WALL_RADIUS) for a, b in walls])

        agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        agent.position = (256.0, 400.0)
        agent_shape = pymunk.Circle(agent, AGENT_RADIUS)
        agent_shape.friction = self.shape_friction
        agent_shape.collision_type = AGENT_COLLISION_TYPE
        space.add(agent, agent_shape)

        mass = 1.0
        # Reference quirk: the stem's inertia is also computed from the bar's vertices.
        inertia1 = pymunk.moment_for_poly(mass, vertices=BAR_VERTS)
        inertia2 = pymunk.moment_for_poly(mass, vertices=BAR_VERTS)
        shape1 = pymunk.Poly(None, BAR_VERTS)
        shape2 = pymunk.Poly(None, STEM_VERTS)
        block = pymunk.Body(mass, inertia1 + inertia2)
        for shape in (shape1, shape2):
            shape.body = block
            shape.friction = self.shape_friction
            shape.collision_type = BLOCK_COLLISION_TYPE
        block.center_of_gravity = (shape1.center_of_gravity + shape2.center_of_gravity) / 2
        block.position = (256.0, 300.0)
        block.angle = 0.0
        space.add(block, shape1, shape2)

        space.on_collision(AGENT_COLLISION_TYPE, BLOCK_COLLISION_TYPE, post_solve=self._on_contact)
        self.space, self.agent, self.block = space, agent, block
        self.agent_shape, self.block_shapes = agent_shape, (shape1, shape2)

    def _on_contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        # on_collision(agent, block): shapes[0] is the agent, so point_b lies on the block.
        points = arbiter.contact_point_set.points
        if points:
            self.touched = True
            self.n_contact_points += len(points)
            p = points[-1].point_b
            self.contact_point = (p.x, p.y)

    # ------------------------------------------------------------------ state
    def reset_to(self, state: Sequence[float], convention: str = "pose") -> None:
        """Rebuild the space, apply ``[ax, ay, bx, by, theta]`` and run one physics step.

        ``convention="pose"``: the block's origin lands exactly on ``(bx, by)`` (angle set first);
        ``"reference"``: position first, then angle, as the reference's reset does (the origin ends
        at :func:`reference_pose`). See the module docstring.

        Example:
            >>> sim = PushTSim(); sim.reset_to([100, 100, 256, 300, 0.5]); sim.block_pose[0]
            256.0
            >>> sim.reset_to([100, 100, 256, 300, np.pi / 2], "reference")
            >>> [round(v, 6) for v in sim.block_pose[:2]]
            [301.0, 345.0]
        """
        if convention not in RESET_CONVENTIONS:
            raise ValueError(f"convention must be one of {RESET_CONVENTIONS}, got {convention!r}")
        self._build()
        self.agent.position = (float(state[0]), float(state[1]))
        # pymunk's angle setter turns the body about its centre of gravity, moving the origin
        if convention == "pose":
            self.block.angle = float(state[4])
            self.block.position = (float(state[2]), float(state[3]))
        else:
            self.block.position = (float(state[2]), float(state[3]))
            self.block.angle = float(state[4])
        self.space.step(DT)  # the reference runs one physics step to let the state take effect
        self.touched = False
        self.contact_point = None
        self.n_contact_points = 0

    def set_full_state(self, state: Sequence[float]) -> None:
        """Teleport to ``[ax, ay, avx, avy, bx, by, theta, bvx, bvy, bw]`` without a physics step.

        Used by the planner to simulate candidates from an exact copy of the current state.

        Example:
            >>> sim = PushTSim(); sim.set_full_state(sim.get_full_state())
            >>> len(sim.get_full_state())
            10
        """
        self.agent.position = (state[0], state[1])
        self.agent.velocity = (state[2], state[3])
        self.block.angle = state[6]
        self.block.position = (state[4], state[5])
        self.block.velocity = (state[7], state[8])
        self.block.angular_velocity = state[9]

    def get_full_state(self) -> list[float]:
        """``[ax, ay, avx, avy, bx, by, theta, bvx, bvy, bw]`` (see :meth:`set_full_state`).

        Example:
            >>> len(PushTSim().get_full_state())
            10
        """
        a, b = self.agent, self.block
        ap, av, bp, bv = a.position, a.velocity, b.position, b.velocity
        return [ap.x, ap.y, av.x, av.y, bp.x, bp.y, b.angle, bv.x, bv.y, b.angular_velocity]

    @property
    def agent_pos(self) -> tuple[float, float]:
        """Agent centre ``(x, y)``.

        Example:
            >>> PushTSim().agent_pos
            (256.0, 400.0)
        """
        p = self.agent.position
        return (p.x, p.y)

    @property
    def block_pose(self) -> tuple[float, float, float]:
        """Block ``(x, y, theta)`` with the raw (unwrapped) pymunk angle.

        Example:
            >>> PushTSim().block_pose
            (256.0, 300.0, 0.0)
        """
        p = self.block.position
        return (p.x, p.y, self.block.angle)

    # ------------------------------------------------------------------ dynamics
    def step(self, action: Sequence[float]) -> None:
        """Run one control step (10 substeps of PD control + physics) towards ``action``.

        Example:
            >>> sim = PushTSim(); sim.step((256.0, 420.0)); sim.agent_pos[1] > 400
            True
        """
        ax, ay = float(action[0]), float(action[1])
        agent, space = self.agent, self.space
        self.touched = False
        self.contact_point = None
        self.n_contact_points = 0
        kp_dt, kv_dt = K_P * DT, K_V * DT
        p, v = agent.position, agent.velocity
        px, py, vx, vy = p.x, p.y, v.x, v.y
        for _ in range(N_SUBSTEPS):
            # Reference PD law: acc = k_p (target - p) + k_v (0 - v); v += acc dt.
            vx = vx + kp_dt * (ax - px) - kv_dt * vx
            vy = vy + kp_dt * (ay - py) - kv_dt * vy
            agent.velocity = (vx, vy)
            space.step(DT)
            # A kinematic body is integrated as p += v dt (nothing pushes it back); tracking it
            # here gives the same doubles as reading agent.position, without the getter's cost.
            px = px + vx * DT
            py = py + vy * DT

    def coverage(self) -> float:
        """Reference coverage of the current block pose.

        Example:
            >>> 0.0 <= PushTSim().coverage() <= 1.0
            True
        """
        pose = self.block_pose
        if pose != self._cov_pose:  # the block is often still: cache the last value
            self._cov_pose, self._cov = pose, coverage_of(pose)
        return self._cov
