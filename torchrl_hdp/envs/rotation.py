"""Rotation conversions: quaternion (xyzw) <-> matrix <-> 6-D rotation <-> axis-angle.

Conventions (robosuite's):

* quaternions are **xyzw** (scalar last), unit norm; :func:`matrix_to_quat` returns the one with
  ``w >= 0``;
* rotation matrices act on column vectors, ``v_world = R @ v_local``;
* the 6-D rotation (Zhou et al., "On the Continuity of Rotation Representations", CVPR 2019) is
  the first two *columns* of the matrix, column 0 then column 1: ``[R00, R10, R20, R01, R11, R21]``;
  going back, Gram-Schmidt orthonormalises them and the third column is their cross product;
* axis-angle is a rotation vector ``angle * axis`` with ``angle`` in ``[0, pi]`` (robosuite's OSC
  absolute orientation input, scipy's ``as_rotvec``).

The paper's action (Tab. "Hyperparameters for Tasks", RepPred ``Pos+6DRot+Close``) is 10-D:
``[x, y, z, r6d (6), gripper]``; robosuite's OSC_POSE action is 7-D: ``[x, y, z, axis-angle (3),
gripper]`` (gripper -1 open, +1 closed). :func:`action10_to_robosuite` and
:func:`robosuite_to_action10` convert between them.

Every function takes a ``torch.Tensor`` or a ``numpy.ndarray`` with any leading batch shape and
returns the same kind (numpy inputs are computed in float64 and returned in the input's float
dtype).

Example:
    >>> import numpy as np
    >>> q = np.array([0.0, 0.0, np.sin(0.25), np.cos(0.25)])  # 0.5 rad about z
    >>> bool(np.allclose(rot6d_to_quat(quat_to_rot6d(q)), q))
    True
    >>> a7 = np.array([0.1, 0.0, 1.0, 0.0, 0.0, 0.5, -1.0])
    >>> bool(np.allclose(action10_to_robosuite(robosuite_to_action10(a7)), a7))
    True
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import torch

from torchrl_hdp._rotation import unit_quat_to_matrix

__all__ = [
    "quat_to_matrix",
    "matrix_to_quat",
    "matrix_to_rot6d",
    "rot6d_to_matrix",
    "quat_to_rot6d",
    "rot6d_to_quat",
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "quat_to_axis_angle",
    "axis_angle_to_quat",
    "action10_to_robosuite",
    "robosuite_to_action10",
    "down_rotation",
]

Array = TypeVar("Array", torch.Tensor, np.ndarray)


class _Torch:
    """The few array operations the conversions need, for torch tensors."""

    stack = staticmethod(lambda xs, axis: torch.stack(xs, dim=axis))
    cat = staticmethod(lambda xs, axis: torch.cat(xs, dim=axis))
    norm = staticmethod(lambda x: torch.linalg.vector_norm(x, dim=-1, keepdim=True))
    where, atan2, sin, cos = torch.where, torch.atan2, torch.sin, torch.cos
    cross = staticmethod(lambda a, b: torch.linalg.cross(a, b, dim=-1))
    take_row = staticmethod(
        lambda m, i: torch.gather(m, -2, i[..., None].expand(*i.shape, m.shape[-1])).squeeze(-2)
    )
    argmax = staticmethod(lambda x: x.argmax(-1, keepdim=True))
    dot = staticmethod(lambda a, b: (a * b).sum(-1, keepdim=True))


class _Numpy:
    """The same operations for numpy arrays (a torch call per op costs more than the math)."""

    stack = staticmethod(lambda xs, axis: np.stack(xs, axis=axis))
    cat = staticmethod(lambda xs, axis: np.concatenate(xs, axis=axis))
    norm = staticmethod(lambda x: np.linalg.norm(x, axis=-1, keepdims=True))
    where, atan2, sin, cos = np.where, np.arctan2, np.sin, np.cos
    cross = staticmethod(lambda a, b: np.cross(a, b))
    take_row = staticmethod(lambda m, i: np.take_along_axis(m, i[..., None], axis=-2)[..., 0, :])
    argmax = staticmethod(lambda x: x.argmax(-1)[..., None])
    dot = staticmethod(lambda a, b: (a * b).sum(-1, keepdims=True))


def _array_api(fn: Callable[..., Array]) -> Callable[..., Array]:
    """Run ``fn(x, xp)`` with ``xp`` the torch or numpy operations matching ``x``.

    numpy inputs are computed in float64 and returned in their own float dtype (float64 for
    integer inputs).
    """

    @functools.wraps(fn)
    def wrapper(x):
        if isinstance(x, torch.Tensor):
            return fn(x, _Torch)
        arr = np.asarray(x)
        dtype = arr.dtype if np.issubdtype(arr.dtype, np.floating) else np.float64
        return fn(arr.astype(np.float64, copy=False), _Numpy).astype(dtype, copy=False)

    return wrapper


def _check_last(x: torch.Tensor, n: int, what: str) -> None:
    if x.shape[-1] != n:
        raise ValueError(f"{what} must have last dimension {n}, got shape {tuple(x.shape)}")


@_array_api
def quat_to_matrix(quat: Array, xp=_Torch) -> Array:
    """Rotation matrix ``(..., 3, 3)`` of a quaternion ``(..., 4)`` **xyzw** (normalised first).

    Example:
        >>> quat_to_matrix(torch.tensor([0.0, 0.0, 0.0, 1.0]))
        tensor([[1., 0., 0.],
                [0., 1., 0.],
                [0., 0., 1.]])
    """
    _check_last(quat, 4, "quaternion")
    return unit_quat_to_matrix(quat / xp.norm(quat))


@_array_api
def matrix_to_quat(matrix: Array, xp=_Torch) -> Array:
    """Quaternion ``(..., 4)`` **xyzw** with ``w >= 0`` of a rotation matrix ``(..., 3, 3)``.

    Shepperd's method: the largest of ``w, x, y, z`` is computed from the trace, the others from
    off-diagonal sums, so it is accurate for every rotation (including 180 degrees).

    Example:
        >>> matrix_to_quat(torch.eye(3))
        tensor([0., 0., 0., 1.])
    """
    if matrix.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrix must be (..., 3, 3), got shape {tuple(matrix.shape)}")
    m = matrix
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # four candidates, each exact where its own component is the largest (rows: x, y, z, w)
    cands = xp.stack(
        [
            xp.stack([1 + m00 - m11 - m22, m01 + m10, m02 + m20, m21 - m12], -1),
            xp.stack([m01 + m10, 1 - m00 + m11 - m22, m12 + m21, m02 - m20], -1),
            xp.stack([m02 + m20, m12 + m21, 1 - m00 - m11 + m22, m10 - m01], -1),
            xp.stack([m21 - m12, m02 - m20, m10 - m01, 1 + m00 + m11 + m22], -1),
        ],
        -2,
    )  # (..., 4, 4); candidate i has 4 q_i * q
    diag = xp.stack([cands[..., i, i] for i in range(4)], -1)
    q = xp.take_row(cands, xp.argmax(diag))
    q = q / xp.norm(q)
    return xp.where(q[..., 3:4] < 0, -q, q)


@_array_api
def matrix_to_rot6d(matrix: Array, xp=_Torch) -> Array:
    """6-D rotation ``(..., 6)``: the matrix's first two columns, column 0 then column 1.

    Example:
        >>> matrix_to_rot6d(torch.eye(3))
        tensor([1., 0., 0., 0., 1., 0.])
    """
    if matrix.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrix must be (..., 3, 3), got shape {tuple(matrix.shape)}")
    return xp.cat([matrix[..., :, 0], matrix[..., :, 1]], -1)


@_array_api
def rot6d_to_matrix(rot6d: Array, xp=_Torch) -> Array:
    """Rotation matrix ``(..., 3, 3)`` from a 6-D rotation by Gram-Schmidt (Zhou et al., eq. 16).

    ``b1 = a1 / |a1|``, ``b2 = normalise(a2 - (b1 . a2) b1)``, ``b3 = b1 x b2``; the columns of
    the result are ``b1, b2, b3``. Any 6 numbers with non-parallel halves give a rotation.

    Example:
        >>> rot6d_to_matrix(torch.tensor([2.0, 0.0, 0.0, 1.0, 3.0, 0.0]))
        tensor([[1., 0., 0.],
                [0., 1., 0.],
                [0., 0., 1.]])
    """
    _check_last(rot6d, 6, "6-D rotation")
    a1, a2 = rot6d[..., :3], rot6d[..., 3:]
    b1 = a1 / xp.norm(a1)
    b2 = a2 - xp.dot(b1, a2) * b1
    b2 = b2 / xp.norm(b2)
    return xp.stack([b1, b2, xp.cross(b1, b2)], -1)


@_array_api
def quat_to_axis_angle(quat: Array, xp=_Torch) -> Array:
    """Rotation vector ``(..., 3)`` (angle in ``[0, pi]`` times unit axis) of a quaternion xyzw.

    Example:
        >>> quat_to_axis_angle(torch.tensor([0.0, 0.0, 1.0, 0.0]))  # 180 degrees about z
        tensor([0.0000, 0.0000, 3.1416])
    """
    _check_last(quat, 4, "quaternion")
    q = quat / xp.norm(quat)
    q = xp.where(q[..., 3:4] < 0, -q, q)
    v, w = q[..., :3], q[..., 3:4]
    s = xp.norm(v)
    angle = 2 * xp.atan2(s, w)
    # angle / s -> 2 / w as s -> 0 (second-order series keeps float64 precision near identity)
    small = s < 1e-8
    scale = xp.where(small, 2 / w * (1 - s * s / (3 * w * w)), angle / xp.where(small, 1.0, s))
    return v * scale


@_array_api
def axis_angle_to_quat(axis_angle: Array, xp=_Torch) -> Array:
    """Quaternion ``(..., 4)`` xyzw with ``w >= 0`` of a rotation vector ``(..., 3)``.

    Example:
        >>> axis_angle_to_quat(torch.tensor([0.0, 0.0, 0.0]))
        tensor([0., 0., 0., 1.])
    """
    _check_last(axis_angle, 3, "axis-angle")
    angle = xp.norm(axis_angle)
    half = angle / 2
    small = angle < 1e-8
    # sin(angle / 2) / angle -> 1/2 - angle^2 / 48 as angle -> 0
    k = xp.where(small, 0.5 - angle * angle / 48, xp.sin(half) / xp.where(small, 1.0, angle))
    q = xp.cat([axis_angle * k, xp.cos(half)], -1)
    return xp.where(q[..., 3:4] < 0, -q, q)


def axis_angle_to_matrix(axis_angle: Array) -> Array:
    """Rotation matrix ``(..., 3, 3)`` of a rotation vector ``(..., 3)`` (Rodrigues, via quat).

    Example:
        >>> import math
        >>> m = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2]))
        >>> m[:, 0].round(decimals=6).abs().tolist()  # x axis -> y axis
        [0.0, 1.0, 0.0]
    """
    return quat_to_matrix(axis_angle_to_quat(axis_angle))


def matrix_to_axis_angle(matrix: Array) -> Array:
    """Rotation vector ``(..., 3)`` with angle in ``[0, pi]`` of a rotation matrix ``(..., 3, 3)``.

    Example:
        >>> matrix_to_axis_angle(torch.eye(3))
        tensor([0., 0., 0.])
    """
    return quat_to_axis_angle(matrix_to_quat(matrix))


def quat_to_rot6d(quat: Array) -> Array:
    """6-D rotation ``(..., 6)`` of a quaternion ``(..., 4)`` xyzw.

    Example:
        >>> quat_to_rot6d(torch.tensor([0.0, 0.0, 0.0, 1.0]))
        tensor([1., 0., 0., 0., 1., 0.])
    """
    return matrix_to_rot6d(quat_to_matrix(quat))


def rot6d_to_quat(rot6d: Array) -> Array:
    """Quaternion ``(..., 4)`` xyzw, ``w >= 0``, of a 6-D rotation ``(..., 6)``.

    Example:
        >>> rot6d_to_quat(torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]))
        tensor([0., 0., 0., 1.])
    """
    return matrix_to_quat(rot6d_to_matrix(rot6d))


def _split_action(a: Array, n: int, what: str) -> tuple[Array, Array, Array]:
    if a.shape[-1] != n:
        raise ValueError(f"{what} action must have last dimension {n}, got shape {tuple(a.shape)}")
    return a[..., :3], a[..., 3 : n - 1], a[..., n - 1 :]


def _cat(parts: list, like: Array) -> Array:
    return (_Torch if isinstance(like, torch.Tensor) else _Numpy).cat(parts, -1)


def action10_to_robosuite(action10: Array) -> Array:
    """Paper action ``(..., 10)`` = ``[pos 3, rot6d 6, gripper 1]`` -> robosuite ``(..., 7)``.

    The output is robosuite's OSC_POSE action ``[pos 3, axis-angle 3, gripper 1]`` (positions in
    metres, in the controller's reference frame; gripper copied through).

    Example:
        >>> a10 = torch.tensor([0.1, 0.2, 0.9, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0])
        >>> action10_to_robosuite(a10)
        tensor([ 0.1000,  0.2000,  0.9000,  0.0000,  0.0000,  0.0000, -1.0000])
    """
    pos, r6, grip = _split_action(action10, 10, "10-D")
    return _cat([pos, matrix_to_axis_angle(rot6d_to_matrix(r6)), grip], action10)


def robosuite_to_action10(action7: Array) -> Array:
    """robosuite action ``(..., 7)`` = ``[pos 3, axis-angle 3, gripper 1]`` -> paper ``(..., 10)``.

    Example:
        >>> robosuite_to_action10(torch.tensor([0.1, 0.2, 0.9, 0.0, 0.0, 0.0, 1.0])).shape
        torch.Size([10])
    """
    pos, aa, grip = _split_action(action7, 7, "7-D")
    return _cat([pos, matrix_to_rot6d(axis_angle_to_matrix(aa)), grip], action7)


def down_rotation(yaw: float | np.ndarray) -> np.ndarray:
    """The grip site's orientation pointing down with the fingers' closing axis at ``yaw``.

    Columns: x = (cos yaw, sin yaw, 0) (the closing axis), y = z x x, z = (0, 0, -1) (the
    approach axis, down). ``(..., 3, 3)``, numpy float64 (the tabletop experts' and Move-T's
    commanded orientation).

    Example:
        >>> down_rotation(0.0).round(6).tolist()
        [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
    """
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s, z = np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)
    cols = [np.stack([c, s, z], -1), np.stack([s, -c, z], -1), np.stack([z, z, z - 1.0], -1)]
    return np.stack(cols, -1)
