"""Push-T's scene for the 2-D drawings (the plots and the rerun recordings): the goal pose, the
workspace, the agent's radius, the T's polygons and the points of a 2-D contact."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["AGENT_RADIUS", "GOAL_POSE", "WORKSPACE", "contact_points", "default_block_polygons"]

#: Push-T's goal pose (x, y, theta) and workspace side (REFERENCE.md)
GOAL_POSE: tuple[float, float, float] = (256.0, 256.0, math.pi / 4)
WORKSPACE = 512.0
AGENT_RADIUS = 15.0


def default_block_polygons(pose: Sequence[float]) -> list[np.ndarray]:
    """Push-T's T at ``pose``: two ``(4, 2)`` polygons (``PushTEnv.block_polygons``)."""
    from torchrl_hdp.envs.pusht_sim import block_polygons  # lazy: pymunk only when needed

    return block_polygons(pose)


def contact_points(contact: np.ndarray) -> np.ndarray:
    """Finite points in contact, ``(K, 2)``, of a 2-D contact vector.

    Push-T's ``[x, y, flag]``, or ``[x_1, y_1, …, x_F, y_F, flag_1, …, flag_F]`` for F fingers.

    Example:
        >>> contact_points(np.array([10.0, 20.0, 1.0])).tolist()
        [[10.0, 20.0]]
    """
    c = contact.reshape(-1)
    if c.size == 3:
        pts, flags = c[:2].reshape(1, 2), c[2:]
    else:
        n = c.size // 3
        pts, flags = c[: 2 * n].reshape(n, 2), c[2 * n:]
    keep = np.isfinite(pts).all(-1) & ((flags > 0.5) if flags.size == len(pts) else True)
    return pts[keep]
