"""The Move-T task (HDP paper §VIII-A, "Move-T Task") in simulation, on robosuite 1.5.1 (stock).

The paper's real-robot Move-T extends Push-T: a parallel gripper instead of a cylinder, two
operation modes (push the T, or grasp and carry it), and two stages - first bring the T block onto
its target pose, then move the gripper into an end zone. Its IoU is measured at the **last** step,
not maximised over the episode.

Geometry (world frame, metres; the T is Push-T's T at 4 cm per Push-T "scale" unit of 30 px):

* table: robosuite's ``TableArena``, full size 0.6 x 0.8 x 0.05, top at z = 0.8, centred at the
  origin in x and y (the Panda is mounted on its -x edge, base at x = -0.46). Its top has sliding
  friction 0.5 and contact priority over the T (:data:`TABLE_FRICTION`), so a pushed T slides;
* T block (``tblock``, one body, two box geoms): a 16 x 4 cm **bar** on top of a 4 x 12 cm
  **stem**, 3 cm thick, density 400 kg/m^3 (134 g), friction 1 against the fingers. Its body frame
  sits at the middle of the bar's lower edge (where the stem joins): the bar spans x in [-0.08,
  0.08], y in [0, 0.04], the stem x in [-0.02, 0.02], y in [-0.12, 0]; z is vertical. Both widths
  (4 cm) fit the Panda's 8 cm aperture, so the bar or the stem can be grasped from above;
* target: T pose ``(x, y, yaw) = (0, 0, pi/4)`` (:data:`TARGET_POSE`, Push-T's goal angle), drawn
  on the table as a flat green T (visual only);
* end zone: the square of half-side 4 cm around ``(x, y) = (-0.15, 0.27)`` (:data:`END_ZONE`),
  drawn as a flat blue square; the gripper is in it when the grip site's ``(x, y)`` is;
* reset: the T lies flat at ``x ~ U(-0.1, 0.15)``, ``y ~ U(-0.25, 0.25)``, ``yaw ~ U(-pi, pi)``,
  redrawn while its IoU with the target exceeds 0.2 (:data:`MAX_INITIAL_IOU`: every episode needs
  real work), from numpy's global generator as robosuite's own tasks
  (:func:`~torchrl_hdp.envs.robosuite_sim.seeded_reset` makes a seed reproduce it).

Metrics, all computed from the current state (:class:`MoveT` methods; the TorchRL env reports
them every step, and the task's score is their value at the last step):

* ``iou``: area(T footprint ∩ target footprint) / area(∪), the footprints being the T's outline
  moved by its planar pose ``(x, y, yaw)`` (shapely polygons; :func:`footprint_iou`);
* stage 1 (:meth:`MoveT.stage1_success`): ``iou > 0.8`` (:data:`IOU_THRESHOLD`, the paper's) and
  the T resting on the table (flat, not lifted: a T held above the target does not count);
* stage 2 (:meth:`MoveT.stage2_success`, robosuite's ``_check_success``): stage 1 and the gripper
  in the end zone;
* off the table (:meth:`MoveT.t_off_table`): the T's origin more than 2 cm below the table top;
  the TorchRL env then ends the episode (``terminated``), a failure.

Control (:data:`CONTROL_FREQ`, the paper's 5 Hz): each action holds for 0.2 s (100 physics
steps of 2 ms) through robosuite's OSC_POSE controller in absolute, world-frame mode. The task's
action is **5-D** ``[x, y, z, yaw, gripper]`` (the paper: 3-D translation, rotation about the
vertical axis, gripper closure): the grip site's target position, its target orientation
"pointing down, fingers' closing axis at ``yaw``" (:func:`down_rotation`; yaw 0 = closing axis
along world +x, the Panda's home pose is yaw = pi/2) and the gripper command (-1 open, +1 closed).
:func:`movet_action_to_robosuite` gives robosuite's 7-D ``[x, y, z, axis-angle, gripper]``;
:func:`movet_action_to_action10` / :func:`action10_to_movet_action` map to and from the paper's
10-D ``Pos+6DRot+Close`` layout (its Move-T row; the other robosuite tasks' Actor) by the 6-D
rotation of :func:`down_rotation` and back by the closing axis's heading.

Hyper-parameters of the paper's Move-T row (Tab. "Hyperparameters for Tasks"), the defaults a
recipe reads: :data:`HORIZONS` (T_o 2, T_p 16, T_a 8, T_r 8), :data:`TAU_L` 0.002 m,
:data:`TAU_R` 1 deg, :data:`TAU_F` 0.0075 m, :data:`END_EFFECTOR_SIZE` 0.03 m, :data:`REWARD_MAX`
10; from its task table :data:`MAX_STEPS` 800 and :data:`N_POINTS` 700 object points.

Example:
    >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
    >>> env = make_robosuite("movet", seed=0, control_freq=CONTROL_FREQ)
    >>> env.iou() <= MAX_INITIAL_IOU, env.stage2_success()
    (True, False)
    >>> env.set_t_pose(*TARGET_POSE)
    >>> round(env.iou(), 6), env.stage1_success()
    (1.0, True)
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Any, ClassVar

import mujoco
import numpy as np
import torch
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.objects import CompositeObject
from robosuite.utils.mjcf_utils import array_to_string, new_geom
from shapely import affinity
from shapely.geometry import Polygon
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical

from torchrl_hdp.envs import robosuite_sim as rs
from torchrl_hdp.envs.robosuite import ABS_POS_HIGH, ABS_POS_LOW, RobosuiteEnv
from torchrl_hdp.envs.rotation import matrix_to_rot6d, rot6d_to_matrix
from torchrl_hdp.envs.table_task import TableTask

__all__ = [
    "MoveT",
    "MoveTEnv",
    "TABLE_FULL_SIZE",
    "TABLE_TOP_Z",
    "TABLE_FRICTION",
    "T_BAR",
    "T_STEM",
    "T_HALF_HEIGHT",
    "T_OUTLINE",
    "T_AREA",
    "TARGET_POSE",
    "END_ZONE",
    "T_X_RANGE",
    "T_Y_RANGE",
    "MAX_INITIAL_IOU",
    "IOU_THRESHOLD",
    "FALL_DEPTH",
    "CONTROL_FREQ",
    "MAX_STEPS",
    "N_POINTS",
    "HORIZONS",
    "TAU_L",
    "TAU_R",
    "TAU_F",
    "END_EFFECTOR_SIZE",
    "REWARD_MAX",
    "t_polygon",
    "footprint_iou",
    "yaw_of_quat",
    "t_point_cloud",
    "down_rotation",
    "movet_action_to_robosuite",
    "robosuite_to_movet_action",
    "movet_action_to_action10",
    "action10_to_movet_action",
]

TABLE_FULL_SIZE = (0.6, 0.8, 0.05)
TABLE_TOP_Z = 0.8
#: sliding / torsional / rolling friction of the table top (contact priority over the T's 1)
TABLE_FRICTION = (0.5, 5e-3, 1e-4)
#: the T's two boxes in its body frame: (centre x, centre y, half x, half y), metres
T_BAR = (0.0, 0.02, 0.08, 0.02)
T_STEM = (0.0, -0.06, 0.02, 0.06)
T_HALF_HEIGHT = 0.015
T_DENSITY = 400.0
T_FRICTION = 1.0
#: the T's footprint outline in its body frame (counter-clockwise), metres
T_OUTLINE = (
    (-0.08, 0.0), (-0.02, 0.0), (-0.02, -0.12), (0.02, -0.12), (0.02, 0.0), (0.08, 0.0),
    (0.08, 0.04), (-0.08, 0.04),
)  # fmt: skip
#: footprint area, m^2: 0.16 x 0.04 + 0.04 x 0.12
T_AREA = 0.0112
#: target pose of the T: (x, y, yaw), world frame
TARGET_POSE = (0.0, 0.0, math.pi / 4)
#: end zone of the gripper: (centre x, centre y, half side), the grip site's xy must be inside
END_ZONE = (-0.15, 0.27, 0.04)
T_X_RANGE = (-0.1, 0.15)
T_Y_RANGE = (-0.25, 0.25)
#: a reset redraws the T while its IoU with the target is above this
MAX_INITIAL_IOU = 0.2
#: stage-1 success: IoU above this (the paper's 0.8)
IOU_THRESHOLD = 0.8
#: the T has fallen off the table when its origin is this far below the table top (m)
FALL_DEPTH = 0.02
#: resting: origin within this of its resting height (m) and z-axis within ~8 deg of vertical
_REST_HEIGHT_TOL = 0.005
_REST_COS = 0.99
#: the paper's 5 Hz (an action every 0.2 s)
CONTROL_FREQ = 5
#: the paper's task table: max rollout steps and object points
MAX_STEPS = 800
N_POINTS = 700
#: the paper's Move-T hyper-parameters (Tab. "Hyperparameters for Tasks")
HORIZONS = {"T_o": 2, "T_p": 16, "T_a": 8, "T_r": 8}
TAU_L = 0.002
TAU_R = math.radians(1.0)
TAU_F = 0.0075
END_EFFECTOR_SIZE = 0.03
REWARD_MAX = 10.0

_T_POLY = Polygon(T_OUTLINE)


def t_polygon(pose: tuple[float, float, float] | np.ndarray) -> Polygon:
    """The T's footprint (shapely polygon, metres) at planar pose ``(x, y, yaw)``.

    Example:
        >>> round(t_polygon((0.3, -0.1, 1.0)).area, 6)
        0.0112
        >>> t_polygon((0.0, 0.0, math.pi)).bounds  # turned half a turn: the stem points up
        (-0.08, -0.04, 0.08, 0.12)
    """
    x, y, yaw = (float(v) for v in pose)
    poly = affinity.rotate(_T_POLY, yaw, origin=(0.0, 0.0), use_radians=True)
    return affinity.translate(poly, x, y)


def footprint_iou(
    pose: tuple[float, float, float] | np.ndarray,
    target: tuple[float, float, float] | np.ndarray = TARGET_POSE,
) -> float:
    """IoU of the T's footprints at two planar poses ``(x, y, yaw)``: area(∩) / area(∪).

    Example:
        >>> footprint_iou(TARGET_POSE)
        1.0
        >>> # 4 cm along the bar: the bars keep 12 x 4 = 48 cm^2, the stems only touch
        >>> round(footprint_iou((0.04, 0.0, 0.0), (0.0, 0.0, 0.0)), 4)  # 48 / (224 - 48)
        0.2727
    """
    a, b = t_polygon(pose), t_polygon(target)
    inter = a.intersection(b).area
    return float(inter / (a.area + b.area - inter))


def yaw_of_quat(quat_xyzw: np.ndarray) -> float:
    """Heading (rad) of a body's x-axis in the world's xy-plane, from its quaternion xyzw.

    Example:
        >>> round(yaw_of_quat(np.array([0.0, 0.0, math.sin(0.3), math.cos(0.3)])), 6)
        0.6
    """
    x, y, z, w = (float(v) for v in quat_xyzw)
    # first column of the rotation matrix: (1 - 2(y^2 + z^2), 2(xy + wz), ...)
    return math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


def t_point_cloud(n: int = N_POINTS, seed: int = 0) -> np.ndarray:
    """The pre-built T cloud: ``n`` points uniform on the T's outer surface, its body frame.

    Top and bottom faces (the footprint, area-weighted over the bar and the stem) and the eight
    side faces (the outline's edges times the thickness); the face where the stem meets the bar is
    inside the T and gets none. The paper moves one such cloud by the pose ICP finds; the env moves
    it by the simulated pose. ``(n, 3)`` float64, metres.

    Example:
        >>> pts = t_point_cloud(700)
        >>> pts.shape, bool((np.abs(pts[:, 2]) <= T_HALF_HEIGHT + 1e-12).all())
        ((700, 3), True)
        >>> from shapely.geometry import Point
        >>> all(t_polygon((0, 0, 0)).buffer(1e-9).covers(Point(p)) for p in pts[:, :2].tolist())
        True
    """
    if int(n) < 1:
        raise ValueError(f"t_point_cloud needs n >= 1 points, got {n}")
    rng = np.random.default_rng(seed)
    outline = np.asarray(T_OUTLINE)
    edges = np.roll(outline, -1, axis=0) - outline
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    h = 2.0 * T_HALF_HEIGHT
    rects = (T_BAR, T_STEM)
    rect_areas = np.array([4 * r[2] * r[3] for r in rects])
    # faces: top (bar, stem), bottom (bar, stem), then the 8 sides
    areas = np.concatenate([rect_areas, rect_areas, lengths * h])
    face = rng.choice(len(areas), size=int(n), p=areas / areas.sum())
    u, v = rng.uniform(-1.0, 1.0, (2, int(n)))
    out = np.empty((int(n), 3))
    for k in range(len(areas)):
        sel = face == k
        if k < 4:
            cx, cy, hx, hy = rects[k % 2]
            out[sel, 0] = cx + u[sel] * hx
            out[sel, 1] = cy + v[sel] * hy
            out[sel, 2] = T_HALF_HEIGHT if k < 2 else -T_HALF_HEIGHT
        else:
            e = k - 4
            s = (u[sel] + 1.0) / 2.0
            out[sel, :2] = outline[e] + s[:, None] * edges[e]
            out[sel, 2] = v[sel] * T_HALF_HEIGHT
    return out


def down_rotation(yaw: float | np.ndarray) -> np.ndarray:
    """The grip site's orientation pointing down with the fingers' closing axis at ``yaw``.

    Columns: x = (cos yaw, sin yaw, 0) (the closing axis), y = z x x, z = (0, 0, -1) (the
    approach axis, down). ``(..., 3, 3)``.

    Example:
        >>> down_rotation(0.0).round(6).tolist()
        [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
    """
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s, z = np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)
    cols = [np.stack([c, s, z], -1), np.stack([s, -c, z], -1), np.stack([z, z, z - 1.0], -1)]
    return np.stack(cols, -1)


def _check_action(a: np.ndarray, n: int, what: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape[-1] != n:
        raise ValueError(f"{what} must have last dimension {n}, got shape {tuple(a.shape)}")
    return a


def _yaw_action(a: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``[x, y, z, yaw, gripper]`` from an action ``a`` (position first, gripper last) and its
    orientation ``r`` (..., 3, 3): yaw is the heading of the closing axis (``r``'s first column)."""
    yaw = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return np.concatenate([a[..., :3], yaw[..., None], a[..., -1:]], -1)


def movet_action_to_robosuite(action: np.ndarray) -> np.ndarray:
    """5-D Move-T action ``[x, y, z, yaw, gripper]`` -> robosuite's 7-D absolute OSC_POSE one.

    Example:
        >>> movet_action_to_robosuite(np.array([0.1, 0.0, 0.9, 0.0, 1.0])).round(6).tolist()
        [0.1, 0.0, 0.9, 3.141593, 0.0, 0.0, 1.0]
    """
    a = _check_action(action, 5, "a Move-T action [x, y, z, yaw, gripper]")
    # down_rotation(yaw) = 2 u u^T - I: half a turn about the horizontal u at heading yaw / 2
    half = a[..., 3] / 2.0
    rotvec = math.pi * np.stack([np.cos(half), np.sin(half), np.zeros_like(half)], -1)
    return np.concatenate([a[..., :3], rotvec, a[..., 4:5]], -1)


def robosuite_to_movet_action(action: np.ndarray) -> np.ndarray:
    """robosuite's 7-D absolute action -> 5-D ``[x, y, z, yaw, gripper]`` (yaw of the x-axis).

    Exact for orientations of :func:`down_rotation`; others are projected on their closing axis's
    heading.

    Example:
        >>> a5 = np.array([0.1, -0.2, 0.9, 2.5, -1.0])
        >>> bool(np.allclose(robosuite_to_movet_action(movet_action_to_robosuite(a5)), a5))
        True
    """
    from torchrl_hdp.envs.rotation import axis_angle_to_matrix

    a = _check_action(action, 7, "a robosuite action [x, y, z, axis-angle, gripper]")
    return _yaw_action(a, axis_angle_to_matrix(a[..., 3:6]))


def movet_action_to_action10(action: np.ndarray) -> np.ndarray:
    """5-D Move-T action -> the paper's 10-D ``[x, y, z, r6d (6), gripper]``.

    Example:
        >>> movet_action_to_action10(np.array([0.1, 0.0, 0.9, 0.0, 1.0])).round(6).tolist()
        [0.1, 0.0, 0.9, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0]
    """
    a = _check_action(action, 5, "a Move-T action [x, y, z, yaw, gripper]")
    return np.concatenate([a[..., :3], matrix_to_rot6d(down_rotation(a[..., 3])), a[..., 4:5]], -1)


def action10_to_movet_action(action: np.ndarray) -> np.ndarray:
    """10-D ``[x, y, z, r6d, gripper]`` -> 5-D Move-T action: the yaw is the heading of the
    orthonormalised 6-D rotation's first column (the closing axis), tilt is dropped.

    Example:
        >>> a5 = np.array([0.1, -0.2, 0.9, -1.0, 1.0])
        >>> bool(np.allclose(action10_to_movet_action(movet_action_to_action10(a5)), a5))
        True
    """
    a = _check_action(action, 10, "a 10-D action [x, y, z, r6d (6), gripper]")
    return _yaw_action(a, rot6d_to_matrix(a[..., 3:9]))


# ----------------------------------------------------------------------------- robosuite task


def _flat_geom(name: str, half: tuple, pos: tuple, yaw: float, rgba: str):
    """A visual-only plate 1 mm thick lying on the table top (table-body frame)."""
    quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    return new_geom(name, "box", array_to_string((*half, 0.0005)), pos=array_to_string(pos),
                    quat=array_to_string(quat), group=1, contype="0", conaffinity="0",
                    rgba=rgba)  # fmt: skip


class MoveT(TableTask, ManipulationEnv):
    """The Move-T task: push or carry a T block onto its target, then move the gripper into the
    end zone (see the module docstring for geometry, reset, metrics and control).

    The constructor takes robosuite's usual ``ManipulationEnv`` arguments as keywords (passed on
    by :class:`~torchrl_hdp.envs.table_task.TableTask`, at the paper's 5 Hz and 800 steps by
    default) plus ``target_pose``, ``end_zone``, ``t_x_range`` / ``t_y_range`` and
    ``max_initial_iou``.
    Build it through ``make_robosuite("movet", control_freq=CONTROL_FREQ)`` or :class:`MoveTEnv`.

    Example:
        >>> import robosuite
        >>> import torchrl_hdp.envs.movet  # registers "MoveT" with robosuite
        >>> env = robosuite.make("MoveT", robots="Panda", has_renderer=False,
        ...                      has_offscreen_renderer=False, use_camera_obs=False)
        >>> obs = env.reset()
        >>> obs["tblock_pos"].shape, env._check_success()
        ((3,), False)
    """

    robosuite_defaults: ClassVar[dict[str, Any]] = {
        **TableTask.robosuite_defaults, "control_freq": CONTROL_FREQ, "horizon": MAX_STEPS,
    }  # fmt: skip

    def __init__(
        self,
        robots: Any,
        *,
        target_pose: tuple[float, float, float] = TARGET_POSE,
        end_zone: tuple[float, float, float] = END_ZONE,
        t_x_range: tuple[float, float] = T_X_RANGE,
        t_y_range: tuple[float, float] = T_Y_RANGE,
        max_initial_iou: float = MAX_INITIAL_IOU,
        **kwargs: Any,
    ) -> None:
        if len(tuple(target_pose)) != 3 or len(tuple(end_zone)) != 3 or end_zone[2] <= 0:
            raise ValueError(
                f"target_pose must be (x, y, yaw) and end_zone (x, y, half side > 0), got "
                f"{target_pose} and {end_zone}"
            )
        if not 0.0 <= float(max_initial_iou) < 1.0:
            raise ValueError(f"max_initial_iou must be in [0, 1), got {max_initial_iou}")
        self.table_offset = np.array((0.0, 0.0, TABLE_TOP_Z))
        self.target_pose = tuple(float(v) for v in target_pose)
        self.end_zone = tuple(float(v) for v in end_zone)
        self.t_x_range, self.t_y_range = tuple(t_x_range), tuple(t_y_range)
        self.max_initial_iou = float(max_initial_iou)
        super().__init__(robots, **kwargs)

    # ------------------------------------------------------------------ model
    def _load_model(self) -> None:
        super()._load_model()
        arena = TableArena(table_full_size=TABLE_FULL_SIZE, table_friction=TABLE_FRICTION,
                           table_offset=tuple(self.table_offset))  # fmt: skip
        arena.table_collision.set("priority", "1")
        top = arena.table_half_size[2] + 0.0005  # table-body frame: its centre is half a top down
        tx, ty, tyaw = self.target_pose
        c, s = math.cos(tyaw), math.sin(tyaw)
        for part, (cx, cy, hx, hy) in (("bar", T_BAR), ("stem", T_STEM)):
            pos = (tx + c * cx - s * cy, ty + s * cx + c * cy, top)
            arena.table_body.append(_flat_geom(f"target_{part}_visual", (hx, hy), pos, tyaw,
                                               "0.2 0.8 0.3 1"))  # fmt: skip
        ex, ey, eh = self.end_zone
        arena.table_body.append(_flat_geom("end_zone_visual", (eh, eh), (ex, ey, top), 0.0,
                                           "0.2 0.4 0.9 1"))  # fmt: skip
        half_y = 0.12  # bounding box symmetric about the body origin (the bar-stem junction)
        self.tblock = CompositeObject(
            name="tblock", total_size=(0.08, half_y, T_HALF_HEIGHT),
            geom_types=["box", "box"],
            geom_sizes=[(T_BAR[2], T_BAR[3], T_HALF_HEIGHT), (T_STEM[2], T_STEM[3], T_HALF_HEIGHT)],
            geom_locations=[(T_BAR[0], T_BAR[1], 0.0), (T_STEM[0], T_STEM[1], 0.0)],
            geom_names=["bar", "stem"], geom_rgbas=[(0.85, 0.3, 0.2, 1)] * 2,
            geom_frictions=[(T_FRICTION, 5e-3, 1e-4)] * 2, density=T_DENSITY,
            locations_relative_to_center=True,
        )  # fmt: skip
        self._table_model(arena, self.tblock)

    def _setup_references(self) -> None:
        super()._setup_references()
        m = self.sim.model._model
        self.tblock_body_id = int(m.body(self.tblock.root_body).id)
        self._t_qadr = int(m.jnt_qposadr[m.joint(self.tblock.joints[0]).id])
        self._t_vadr = int(m.jnt_dofadr[m.joint(self.tblock.joints[0]).id])

    def _setup_observables(self) -> OrderedDict:
        observables = super()._setup_observables()
        if not self.use_object_obs:
            return observables
        return self._object_observables(observables, "tblock", self.tblock_body_id)

    # ------------------------------------------------------------------ state
    def _sample_t_pose(self) -> tuple[float, float, float]:
        """A start pose from numpy's global generator, redrawn while too close to the target."""
        for _ in range(1000):
            pose = (float(np.random.uniform(*self.t_x_range)),
                    float(np.random.uniform(*self.t_y_range)),
                    float(np.random.uniform(-math.pi, math.pi)))  # fmt: skip
            if footprint_iou(pose, self.target_pose) <= self.max_initial_iou:
                return pose
        raise RuntimeError("MoveT could not draw a start pose away from the target")

    def _reset_internal(self) -> None:
        super()._reset_internal()
        if self.deterministic_reset:
            return
        self.set_t_pose(*self._sample_t_pose(), forward=False)

    def set_t_pose(self, x: float, y: float, yaw: float, z: float | None = None, *,
                   forward: bool = True) -> None:  # fmt: skip
        """Put the T at ``(x, y)`` with heading ``yaw``, flat, at rest (``z`` default: resting on
        the table); kinematics and contacts are recomputed (``forward``).

        Example:
            >>> env = make_robosuite("movet", seed=0)  # doctest: +SKIP
            >>> env.set_t_pose(0.05, 0.0, 0.0); env.t_pose2d()  # doctest: +SKIP
            (0.05, 0.0, 0.0)
        """
        z = TABLE_TOP_Z + T_HALF_HEIGHT if z is None else float(z)
        d = self.sim.data._data
        a, v = self._t_qadr, self._t_vadr
        d.qpos[a : a + 7] = [x, y, z, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        d.qvel[v : v + 6] = 0.0
        if forward:
            mujoco.mj_forward(self.sim.model._model, d)

    def t_pose2d(self) -> tuple[float, float, float]:
        """The T's planar pose ``(x, y, yaw)``: its origin's xy and its x-axis's heading.

        Example:
            >>> env = make_robosuite("movet", seed=0)  # doctest: +SKIP
            >>> len(env.t_pose2d())  # doctest: +SKIP
            3
        """
        d = self.sim.data._data
        b = self.tblock_body_id
        r = d.xmat[b].reshape(3, 3)
        return float(d.xpos[b][0]), float(d.xpos[b][1]), math.atan2(r[1, 0], r[0, 0])

    def iou(self) -> float:
        """IoU of the T's footprint with the target's (:func:`footprint_iou`).

        Example:
            >>> env = make_robosuite("movet", seed=0)  # doctest: +SKIP
            >>> env.iou() <= MAX_INITIAL_IOU  # doctest: +SKIP
            True
        """
        return footprint_iou(self.t_pose2d(), self.target_pose)

    def t_resting(self) -> bool:
        """The T lies flat on the table: origin within 5 mm of its resting height, z-axis within
        ~8 deg of vertical (not lifted, not tipped).

        Example:
            >>> env = make_robosuite("movet", seed=0)  # doctest: +SKIP
            >>> env.t_resting()  # doctest: +SKIP
            True
        """
        d = self.sim.data._data
        b = self.tblock_body_id
        dz = abs(float(d.xpos[b][2]) - (TABLE_TOP_Z + T_HALF_HEIGHT))
        return dz < _REST_HEIGHT_TOL and float(d.xmat[b][8]) > _REST_COS

    def t_off_table(self) -> bool:
        """The T has fallen: its origin more than :data:`FALL_DEPTH` below the table top.

        Example:
            >>> env = make_robosuite("movet", seed=0)  # doctest: +SKIP
            >>> env.t_off_table()  # doctest: +SKIP
            False
        """
        return float(self.sim.data._data.xpos[self.tblock_body_id][2]) < TABLE_TOP_Z - FALL_DEPTH

    def gripper_in_end_zone(self) -> bool:
        """The grip site's ``(x, y)`` lies in the end-zone square.

        Example:
            >>> env = make_robosuite("movet", seed=0)  # doctest: +SKIP
            >>> env.gripper_in_end_zone()  # doctest: +SKIP
            False
        """
        p = self.sim.data._data.site_xpos[self.robots[0].eef_site_id["right"]]
        ex, ey, eh = self.end_zone
        return abs(float(p[0]) - ex) <= eh and abs(float(p[1]) - ey) <= eh

    def stage1_success(self) -> bool:
        """Stage 1: the T rests on the table with IoU above :data:`IOU_THRESHOLD`.

        Example:
            >>> env = make_robosuite("movet", seed=0)  # doctest: +SKIP
            >>> env.stage1_success()  # doctest: +SKIP
            False
        """
        return self.t_resting() and self.iou() > IOU_THRESHOLD

    def stage2_success(self) -> bool:
        """Stage 2: stage 1 and the gripper in the end zone.

        Example:
            >>> env = make_robosuite("movet", seed=0)  # doctest: +SKIP
            >>> env.stage2_success()  # doctest: +SKIP
            False
        """
        return self.stage1_success() and self.gripper_in_end_zone()

    def _check_success(self) -> bool:
        """Stage 2 (the task done)."""
        return self.stage2_success()


# ----------------------------------------------------------------------------- TorchRL env

_LAYOUTS = ("yaw", "10d", "raw")


class MoveTEnv(RobosuiteEnv):
    """Move-T as a TorchRL ``EnvBase``: :class:`~torchrl_hdp.envs.robosuite.RobosuiteEnv`'s keys
    plus the task's metrics, at the paper's 5 Hz with its 800-step limit.

    Keys as ``RobosuiteEnv`` (``observation`` 13-D proprioception, ``object_pose``, ``fingers``,
    ``in_contact``, ``contact_point``, ``point_cloud``, ``success`` = stage 2, ...), with:

    * ``object_pose``: the T's body pose; ``object_state`` (10,): its position, quaternion xyzw and
      the gripper-to-T vector (robosuite's ``object-state``);
    * ``point_cloud`` (``n_points``, 3): the pre-built cloud :func:`t_point_cloud` (the same for
      every episode) moved by the T's pose;
    * ``in_contact`` / ``contact_point``: any part of a finger (pad or body) touching the T: the
      push mode pushes with the closed fingers' outer faces and tips;
    * ``iou`` (1,) float, ``stage1_success`` (1,) bool, ``off_table`` (1,) bool.

    ``terminated`` when the T falls off the table (failure) or, with ``terminate_on_success``
    (default), at stage-2 success: the task ends once the gripper is in the end zone. The score
    of an episode is its last step's ``iou`` / ``stage1_success`` / ``success``. Demonstrations
    (:class:`~torchrl_hdp.experts.movet.MoveTExpert` holds the gripper in the end zone for the
    last T_r steps, the stage-2 objective contact) are recorded with
    ``terminate_on_success=False`` or on the raw robosuite env.

    Args:
        seed: seed of the first reset (see ``RobosuiteEnv``).
        action_layout: ``"yaw"`` (default) the task's 5-D ``[x, y, z, yaw, gripper]``; ``"10d"``
            the paper's ``[x, y, z, r6d, gripper]`` (projected on yaw,
            :func:`action10_to_movet_action`); ``"raw"`` robosuite's 7-D absolute action.
        point_cloud / n_points: report the cloud, its size (paper: 700).
        max_steps: truncation (paper: 800).
        control_freq: actions per second (paper: 5).
        terminate_on_success: end the episode at stage-2 success.
        **kwargs: ``RobosuiteEnv`` / ``robosuite.make`` arguments (``camera``, ``device``, ...).

    Example:
        >>> env = MoveTEnv(seed=0, n_points=64)
        >>> td = env.rollout(2)
        >>> td["next", "point_cloud"].shape, td["action"].shape, bool(td["next", "iou"].max() < 1)
        (torch.Size([2, 64, 3]), torch.Size([2, 5]), True)
    """

    def __init__(
        self,
        *,
        seed: int | None = None,
        action_layout: str = "yaw",
        point_cloud: bool = True,
        n_points: int = N_POINTS,
        max_steps: int = MAX_STEPS,
        control_freq: int = CONTROL_FREQ,
        terminate_on_success: bool = True,
        **kwargs: Any,
    ) -> None:
        if action_layout not in _LAYOUTS:
            raise ValueError(f"action_layout must be one of {_LAYOUTS}, got {action_layout!r}")
        if "absolute" in kwargs and not kwargs["absolute"]:
            raise ValueError("MoveTEnv takes absolute actions only (absolute=False given)")
        kwargs.pop("absolute", None)
        # read by _make_specs, which RobosuiteEnv.__init__ calls
        self._layout, self._terminate_on_success = action_layout, bool(terminate_on_success)
        super().__init__(
            "movet", seed=seed, absolute=True, raw_action=action_layout == "raw",
            point_cloud=point_cloud, n_points=n_points, max_steps=max_steps,
            control_freq=control_freq, **kwargs,
        )  # fmt: skip
        self._cloud = t_point_cloud(self.n_points, seed=0) if self.use_point_cloud else None

    @property
    def action_layout(self) -> str:
        """``"yaw"``, ``"10d"`` or ``"raw"`` (see the class docstring).

        Example:
            >>> MoveTEnv(seed=0, point_cloud=False).action_layout
            'yaw'
        """
        return self._layout

    def _make_specs(self, camera_size: int) -> None:
        super()._make_specs(camera_size)
        f32 = torch.float32
        if self._layout == "yaw":
            low = torch.tensor([*ABS_POS_LOW, -math.pi, -1.0], dtype=f32)
            high = torch.tensor([*ABS_POS_HIGH, math.pi, 1.0], dtype=f32)
            self.action_spec = Bounded(low, high, shape=(5,), dtype=f32)
        obs = self.observation_spec
        obs["iou"] = Bounded(0.0, 1.0, shape=(1,), dtype=f32)
        obs["stage1_success"] = Categorical(2, shape=(1,), dtype=torch.bool)
        obs["off_table"] = Categorical(2, shape=(1,), dtype=torch.bool)

    def _observe(self, obs: dict[str, np.ndarray], extra: tuple | None = None) -> TensorDictBase:
        td = super()._observe(obs, extra)
        env = self.robosuite_env
        iou, stage1, off = env.iou(), env.stage1_success(), env.t_off_table()
        dev = td.device
        td.set("iou", torch.tensor([iou], dtype=torch.float32, device=dev))
        td.set("stage1_success", torch.tensor([stage1], device=dev))
        td.set("off_table", torch.tensor([off], device=dev))
        if extra is not None:
            term = off or (self._terminate_on_success and bool(td.get("success")))
            td.set("terminated", torch.tensor([term], device=dev))
            td.set("done", torch.tensor([term or bool(extra[1])], device=dev))
        return td

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        obs = rs.seeded_reset(self.robosuite_env, self._reset_seed(tensordict, kwargs))
        self._ep.step_count = 0
        self._ep.points_local = self._cloud
        return self._observe(obs)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        a = action.detach().to("cpu", torch.float64).reshape(-1).numpy()
        n = {"yaw": 5, "10d": 10, "raw": 7}[self._layout]
        if a.shape[0] != n or not np.isfinite(a).all():
            raise ValueError(
                f"MoveTEnv(action_layout={self._layout!r}) needs {n} finite action entries, got "
                f"{a.tolist()}"
            )
        if self._layout == "10d":
            a = action10_to_movet_action(a)
        a7 = a if self._layout == "raw" else movet_action_to_robosuite(a)
        obs, reward, _, _ = self.robosuite_env.step(a7)
        ep = self._ep
        ep.step_count += 1
        return self._observe(obs, (float(reward), ep.step_count >= self.max_steps))
