"""Object poses of the contact labels: validation, rotations, distance, similarity (eq. 411).

SE(2) poses are ``(x, y, theta)``; SE(3) poses are ``(x, y, z, qx, qy, qz, qw)``
(``quat_order="xyzw"``, robosuite's) or ``(x, y, z, qw, qx, qy, qz)`` (``"wxyz"``).
"""

from __future__ import annotations

import numpy as np

from torchrl_hdp._rotation import unit_quat_to_matrix

__all__ = ["canonical_pose", "pose_distance", "pose_similarity"]


def canonical_pose(object_pose: np.ndarray, quat_order: str = "xyzw", *, key: str = "object_pose"):
    """Validate object poses and return them with quaternions in xyzw order.

    ``(N, 3)`` arrays are SE(2) ``(x, y, theta)`` and are returned unchanged;
    ``(N, 7)`` arrays are SE(3) position + unit quaternion. Raises ``ValueError``
    naming ``key`` for NaN/inf, a wrong shape, an unknown ``quat_order`` or a
    non-unit quaternion.

    Example:
        >>> import numpy as np
        >>> canonical_pose(np.array([[0, 0, 0, 1.0, 0, 0, 0]]), "wxyz")[0, 3:].tolist()
        [0.0, 0.0, 0.0, 1.0]
    """
    pose = np.asarray(object_pose, dtype=np.float64)
    if pose.ndim != 2 or pose.shape[1] not in (3, 7):
        raise ValueError(
            f"{key!r}: expected shape (N, 3) for SE(2) (x, y, theta) or (N, 7) for SE(3) "
            f"(xyz + quaternion), got {tuple(pose.shape)}"
        )
    if not np.all(np.isfinite(pose)):
        raise ValueError(f"{key!r}: contains NaN or inf")
    if pose.shape[1] == 3:
        return pose
    if quat_order not in ("xyzw", "wxyz"):
        raise ValueError(
            f"{key!r}: unknown quaternion convention quat_order={quat_order!r}; "
            "use 'xyzw' (robosuite) or 'wxyz'"
        )
    if quat_order == "wxyz":
        pose = np.concatenate([pose[:, :3], pose[:, 4:7], pose[:, 3:4]], axis=1)
    norm = np.linalg.norm(pose[:, 3:], axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > 1e-3)
    if bad.size:
        raise ValueError(
            f"{key!r}: quaternion at step {int(bad[0])} has norm {norm[bad[0]]:.4f}, expected a "
            f"unit quaternion ({quat_order}); is the convention or the slice wrong?"
        )
    pose = pose.copy()
    pose[:, 3:] /= norm[:, None]
    return pose


def _rotations(pose: np.ndarray) -> np.ndarray:
    """(N, D, D) rotation matrices of canonical poses (SE(2) or SE(3) xyzw)."""
    if pose.shape[-1] == 3:
        c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
        return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    return unit_quat_to_matrix(pose[..., 3:7])  # canonical_pose made them unit


def pose_distance(pose_a: np.ndarray, pose_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation distance and true rotation angle between canonical poses.

    For SE(2) the angle is the wrapped difference ``|wrap(theta_a - theta_b)|``;
    for SE(3) it is the angle of the relative rotation, ``2 acos(|<q_a, q_b>|)``
    (the authors' code compares half of it). Broadcasts over leading dims.

    Example:
        >>> import numpy as np
        >>> dl, dr = pose_distance(np.array([0, 0, 3.1]), np.array([0, 0, -3.1]))
        >>> round(float(dr), 4)
        0.0832
    """
    pose_a, pose_b = np.asarray(pose_a, np.float64), np.asarray(pose_b, np.float64)
    if pose_a.shape[-1] == 3:
        dl = np.linalg.norm(pose_a[..., :2] - pose_b[..., :2], axis=-1)
        diff = pose_a[..., 2] - pose_b[..., 2]
        dr = np.abs(np.arctan2(np.sin(diff), np.cos(diff)))
        return dl, dr
    dl = np.linalg.norm(pose_a[..., :3] - pose_b[..., :3], axis=-1)
    dot = np.abs(np.sum(pose_a[..., 3:] * pose_b[..., 3:], axis=-1))
    dr = 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))
    return dl, dr


def pose_similarity(pose_a, pose_b, tau_l: float, tau_r: float) -> np.ndarray:
    """Eq. 411: ``rho = 1`` if ``dl < tau_l`` and ``dr < tau_r`` else 0 (bool array).

    ``tau_r`` is in radians; poses are canonical (see :func:`canonical_pose`).

    Example:
        >>> import numpy as np
        >>> bool(pose_similarity(np.array([0, 0, 0.0]), np.array([1, 0, 0.0]), 2.0, 0.1))
        True
    """
    dl, dr = pose_distance(pose_a, pose_b)
    return (dl < tau_l) & (dr < tau_r)


def _check_finite(name: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        where = tuple(int(i) for i in bad)
        raise ValueError(f"{name!r}: contains NaN or inf (first at index {where})")
