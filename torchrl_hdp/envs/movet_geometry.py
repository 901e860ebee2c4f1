"""The Move-T task's numbers and geometry, without a simulator: the table, the T block, the target
and the end zone (:data:`TARGET_POSE`, :data:`END_ZONE`, ...), the paper's hyper-parameters
(:data:`HORIZONS`, :data:`TAU_L`, ...), the T's footprint and its IoU (:func:`t_polygon`,
:func:`footprint_iou`, shapely polygons), its pre-built point cloud (:func:`t_point_cloud`), and
the task's action layouts (:func:`movet_action_to_robosuite`, :func:`movet_action_to_action10`
and back).

:mod:`torchrl_hdp.envs.movet` describes the task and re-exports every name here;
:mod:`torchrl_hdp.envs.movet_task` builds it in robosuite.

Example:
    >>> round(footprint_iou((0.0, 0.0, 0.0), TARGET_POSE), 3) < IOU_THRESHOLD
    True
"""

from __future__ import annotations

import math

import numpy as np
from shapely import affinity
from shapely.geometry import Polygon

from torchrl_hdp.envs.rotation import down_rotation, matrix_to_rot6d, rot6d_to_matrix

__all__ = [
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
    "down_rotation",  # envs.rotation's, re-exported: the task's orientation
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
