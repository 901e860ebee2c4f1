"""Rotation math on the ground floor: imported by ``data`` (contact labels) and ``envs`` alike.

It imports nothing of the package, so the two independent layers share one formula instead of
two copies. Conventions are robosuite's (see :mod:`torchrl_hdp.envs.rotation`, which builds the
other conversions on top): quaternions are **xyzw** (scalar last) and matrices act on column
vectors, ``v_world = R @ v_local``.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch

__all__ = ["unit_quat_to_matrix"]

Array = TypeVar("Array", torch.Tensor, np.ndarray)


def unit_quat_to_matrix(quat: Array) -> Array:
    """Rotation matrices ``(..., 3, 3)`` of **unit** quaternions ``(..., 4)`` in xyzw order.

    The quaternion is used as given (no normalisation: callers that accept any norm divide
    first, as :func:`torchrl_hdp.envs.rotation.quat_to_matrix` does). Works on a
    ``torch.Tensor`` or a ``numpy.ndarray`` and returns the same kind and dtype.

    Example:
        >>> import numpy as np
        >>> h = np.sqrt(0.5)
        >>> unit_quat_to_matrix(np.array([0.0, 0.0, h, h])).round(6) + 0.0  # 90 deg about z
        array([[ 0., -1.,  0.],
               [ 1.,  0.,  0.],
               [ 0.,  0.,  1.]])
    """
    x, y, z, w = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    entries = (
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    )  # fmt: skip
    stack = torch.stack if isinstance(quat, torch.Tensor) else np.stack
    return stack(entries, -1).reshape(*quat.shape[:-1], 3, 3)
