"""The Tilt box's geometry, read from MuJoCo each step: pose, yaw on the wall, tilt, far end.

The stages recompute every goal from these (closed loop): the box's centre, rotation and size
(:func:`box_state`), how far its yaw is from a face parallel to the wall (:func:`yaw_residual`),
how far its thin axis is from vertical (:func:`tilt_angle`), its far (robot-side) bottom edge and
tilt frame (:func:`far_end`), and the gripper frame of the edge pinch (:func:`pinch_frame`).

Example:
    >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
    >>> centre, rot, half = box_state(make_robosuite("tilt", seed=0))
    >>> round(tilt_angle(rot), 3)  # the episode starts with the box flat on the table
    0.0
"""

from __future__ import annotations

import numpy as np

__all__ = ["box_state", "yaw_residual", "tilt_angle", "far_end", "pinch_frame", "lip_geom_id"]


def box_state(env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Box centre ``(3,)``, rotation matrix ``(3, 3)`` (box to world) and half-size ``(3,)``.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> from torchrl_hdp.envs.tilt import TABLE_TOP_Z
        >>> c, r, h = box_state(make_robosuite("tilt", seed=0))
        >>> r.shape, h.shape
        ((3, 3), (3,))
        >>> bool(abs(c[2] - h[2] - TABLE_TOP_Z) < 1e-3)  # flat: its bottom face on the table
        True
    """
    d = env.sim.data._data
    b = env.box_body_id
    return d.xpos[b].copy(), d.xmat[b].reshape(3, 3).copy(), env.box_half_size


def yaw_residual(rot: np.ndarray) -> float:
    """How far (rad, >= 0) the box's yaw is from having a face parallel to the wall.

    Example:
        >>> def yawed(deg):
        ...     c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
        ...     return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        >>> [round(float(np.degrees(yaw_residual(yawed(d)))), 6) for d in (0, 30, 80, 180)]
        [0.0, 30.0, 10.0, 0.0]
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


def tilt_angle(rot: np.ndarray) -> float:
    """Angle (rad) of the box's thin axis (its local z) from vertical: 0 flat, pi/2 on edge.

    Example:
        >>> on_edge = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # about x
        >>> round(tilt_angle(np.eye(3)), 6), round(float(np.degrees(tilt_angle(on_edge))), 6)
        (0.0, 90.0)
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

