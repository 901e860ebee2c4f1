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
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical

from torchrl_hdp.envs import movet_geometry
from torchrl_hdp.envs import robosuite_sim as rs
from torchrl_hdp.envs.movet_geometry import *  # noqa: F403  (re-exported: the task's numbers)
from torchrl_hdp.envs.movet_geometry import (
    CONTROL_FREQ,
    MAX_STEPS,
    N_POINTS,
    action10_to_movet_action,
    movet_action_to_robosuite,
    t_point_cloud,
)
from torchrl_hdp.envs.movet_task import MoveT
from torchrl_hdp.envs.robosuite import ABS_POS_HIGH, ABS_POS_LOW, RobosuiteEnv

__all__ = ["MoveT", "MoveTEnv", *movet_geometry.__all__]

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
