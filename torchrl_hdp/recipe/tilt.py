"""What Tilt adds to the robosuite tasks' parts: how far each test episode got.

Tilt's success (the box lifted, free of table and wall) is all or nothing, so a learning curve of
success alone is zeros until the policy does everything. The stages before it are read from each
test episode's ``object_pose`` and ``object_state`` (no extra env observation, no change to the
demos), per seed (:func:`episode_metrics`, ``evaluate``'s hook) and as rates / means
(:func:`metrics`), in ``eval.json`` and in every periodic evaluation's log:

* ``max_tilt_deg``: the largest tilt of the box over the episode, the angle between its thin axis
  (body z: the box is placed flat with its body z up, ``Tilt._reset_internal``) and the vertical,
  folded to [0, 90] degrees like the demonstrator's ``tilt_angle`` (0 flat, 90 on its edge);
* ``wall_gap_mm`` / ``at_wall``: the smallest distance of the box's wall-side extent from the wall
  face (``WALL_FACE_Y``; the box's corners from its pose and size) and whether it came within
  :data:`AT_WALL_TOL` (5 mm) of it;
* ``upright``: ``max_tilt_deg`` reached :data:`UPRIGHT_DEG`, the tilt the demonstrator needs
  before it pinches (``TiltExpert``'s ``min_pinch_tilt``, 75 degrees; the bench's "upright");
* ``success``: the env's flag, as for every task.

Everything else (demos, clouds, envs, drawings) is :mod:`torchrl_hdp.recipe.robosuite`'s.
"""

from __future__ import annotations

import math
import statistics
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_hdp.envs.rotation import quat_to_matrix
from torchrl_hdp.envs.tilt import WALL_FACE_Y
from torchrl_hdp.experts.tilt import MIN_PINCH_TILT
from torchrl_hdp.recipe.robosuite import (
    OBSERVATION_KEYS,
    describe,
    load_episodes,
    make_env_fn,
    noise_bound,
    visualise,
)
from torchrl_hdp.recipe.robosuite import TABLE as ROBOSUITE_TABLE

__all__ = ["AT_WALL_TOL", "BOX_SIZE", "OBSERVATION_KEYS", "TABLE", "UPRIGHT_DEG", "describe",
           "episode_metrics", "load_episodes", "make_env_fn", "metrics", "noise_bound",
           "tilt_deg", "visualise", "wall_gap"]

#: the demonstrator pinches a box tilted at least this much (degrees): "upright"
UPRIGHT_DEG = math.degrees(MIN_PINCH_TILT)
#: m: a box whose wall-side extent comes this close to the wall face reached it (the pushed box
#: rests on it within ~0.2 mm, envs/tilt.py; the margin covers the 2 ms the observation lags)
AT_WALL_TOL = 0.005
#: where the box's full size sits in Tilt's ``object_state`` (envs/tilt.py's sensors, in order:
#: box_pos 3, box_quat 4, box_size 3, gripper_to_box_pos 3)
BOX_SIZE = slice(7, 10)
TABLE = (*ROBOSUITE_TABLE, ("at wall", "at_wall_rate", ".2f"),
         ("upright", "upright_rate", ".2f"), ("max tilt (deg)", "max_tilt_deg", ".1f"))


def tilt_deg(quat_xyzw: torch.Tensor) -> torch.Tensor:
    """The box's tilt (degrees, ``(...)``): the angle between its body z axis and the vertical,
    folded to [0, 90] (a box on its other face is flat again).

    Example:
        >>> half = math.sin(math.radians(30) / 2), math.cos(math.radians(30) / 2)
        >>> tilt_deg(torch.tensor([[0.0, 0.0, 0.0, 1.0], [half[0], 0.0, 0.0, half[1]]])).tolist()
        [0.0, 30.0...]
    """
    cos = quat_to_matrix(quat_xyzw)[..., 2, 2].abs().clamp(max=1.0)
    return torch.rad2deg(torch.acos(cos))


def wall_gap(object_pose: torch.Tensor, box_size: torch.Tensor) -> torch.Tensor:
    """How far (m, ``(...)``) the box's wall-side extent is from the wall face: ``WALL_FACE_Y``
    minus the largest y of its corners, from the pose ``(..., 7)`` (position, quaternion xyzw)
    and the full size ``(..., 3)``; 0 touching, negative pressed into it.

    Example:
        >>> pose = torch.tensor([0.0, 0.2, 0.82, 0.0, 0.0, 0.0, 1.0])  # flat, unrotated
        >>> round(float(wall_gap(pose, torch.tensor([0.1, 0.12, 0.04]))), 6)  # 0.30 - 0.26
        0.04
    """
    rot = quat_to_matrix(object_pose[..., 3:7])
    extent = (rot[..., 1, :].abs() * (box_size / 2)).sum(-1)  # the corners' largest y - centre
    return WALL_FACE_Y - (object_pose[..., 1] + extent)


def episode_metrics(episode: TensorDictBase) -> dict[str, Any]:
    """How far one test episode got (``evaluate``'s ``episode_metrics`` hook): ``max_tilt_deg``,
    ``wall_gap_mm`` (the smallest :func:`wall_gap`), ``at_wall`` (within :data:`AT_WALL_TOL`) and
    ``upright`` (``max_tilt_deg >= UPRIGHT_DEG``), from the ``next`` ``object_pose`` and
    ``object_state`` (the box's size) of its ``[T]`` steps.

    Example:
        >>> from tensordict import TensorDict
        >>> pose = torch.tensor([[0.0, 0.2, 0.82, 0.0, 0.0, 0.0, 1.0],     # flat, 4 cm off
        ...                      [0.0, 0.24, 0.82, 0.0, 0.0, 0.0, 1.0]])   # flat, at the wall
        >>> state = torch.zeros(2, 13)
        >>> state[:, 7:10] = torch.tensor([0.1, 0.12, 0.04])
        >>> ep = TensorDict({"next": {"object_pose": pose, "object_state": state}}, [2])
        >>> episode_metrics(ep)
        {'max_tilt_deg': 0.0, 'wall_gap_mm': 0.0, 'at_wall': True, 'upright': False}
    """
    pose = episode["next", "object_pose"]
    size = episode["next", "object_state"][..., BOX_SIZE]
    tilt = float(tilt_deg(pose[..., 3:7]).max())
    gap = float(wall_gap(pose, size).min())
    return {"max_tilt_deg": round(tilt, 3), "wall_gap_mm": round(1000 * gap, 3),
            "at_wall": gap <= AT_WALL_TOL, "upright": tilt >= UPRIGHT_DEG}


def metrics(per_seed: list[dict]) -> dict[str, float]:
    """Tilt's progress over the test seeds: ``at_wall_rate``, ``upright_rate`` and the mean
    ``max_tilt_deg`` of :func:`episode_metrics`' rows (``success_rate`` is every task's).

    Example:
        >>> metrics([{"at_wall": True, "upright": True, "max_tilt_deg": 80.0},
        ...          {"at_wall": True, "upright": False, "max_tilt_deg": 10.0},
        ...          {"at_wall": False, "upright": False, "max_tilt_deg": 0.0},
        ...          {"at_wall": True, "upright": False, "max_tilt_deg": 30.0}])
        {'at_wall_rate': 0.75, 'upright_rate': 0.25, 'max_tilt_deg': 30.0}
    """
    return {"at_wall_rate": statistics.fmean(bool(r["at_wall"]) for r in per_seed),
            "upright_rate": statistics.fmean(bool(r["upright"]) for r in per_seed),
            "max_tilt_deg": round(statistics.fmean(r["max_tilt_deg"] for r in per_seed), 3)}
