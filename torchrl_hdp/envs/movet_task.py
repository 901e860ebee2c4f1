"""The Move-T task in robosuite: :class:`MoveT`, the model (table, T block, target and end-zone
plates), its reset and the metrics read from the simulator state (the T's pose, IoU, resting,
fallen, gripper in the end zone, the two stages).

:mod:`torchrl_hdp.envs.movet` describes the task (geometry, metrics, control) and re-exports
:class:`MoveT`; the numbers and shapes it uses live in :mod:`torchrl_hdp.envs.movet_geometry`.
Importing this module registers ``"MoveT"`` with robosuite.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Any, ClassVar

import mujoco
import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.objects import CompositeObject
from robosuite.utils.mjcf_utils import array_to_string, new_geom

from torchrl_hdp.envs.movet_geometry import (
    CONTROL_FREQ,
    END_ZONE,
    FALL_DEPTH,
    IOU_THRESHOLD,
    MAX_INITIAL_IOU,
    MAX_STEPS,
    T_BAR,
    T_DENSITY,
    T_FRICTION,
    T_HALF_HEIGHT,
    T_STEM,
    T_X_RANGE,
    T_Y_RANGE,
    TABLE_FRICTION,
    TABLE_FULL_SIZE,
    TABLE_TOP_Z,
    TARGET_POSE,
    footprint_iou,
)
from torchrl_hdp.envs.table_task import TableTask

__all__ = ["MoveT"]

#: resting: origin within this of its resting height (m) and z-axis within ~8 deg of vertical
_REST_HEIGHT_TOL = 0.005
_REST_COS = 0.99


def _flat_geom(name: str, half: tuple, pos: tuple, yaw: float, rgba: str):
    """A visual-only plate 1 mm thick lying on the table top (table-body frame)."""
    quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    return new_geom(name, "box", array_to_string((*half, 0.0005)), pos=array_to_string(pos),
                    quat=array_to_string(quat), group=1, contype="0", conaffinity="0",
                    rgba=rgba)  # fmt: skip


class MoveT(TableTask, ManipulationEnv):
    """The Move-T task: push or carry a T block onto its target, then move the gripper into the
    end zone (see :mod:`torchrl_hdp.envs.movet` for geometry, reset, metrics and control).

    The constructor takes robosuite's usual ``ManipulationEnv`` arguments as keywords (passed on
    by :class:`~torchrl_hdp.envs.table_task.TableTask`, at the paper's 5 Hz and 800 steps by
    default) plus ``target_pose``, ``end_zone``, ``t_x_range`` / ``t_y_range`` and
    ``max_initial_iou``.
    Build it through ``make_robosuite("movet", control_freq=CONTROL_FREQ)`` or
    :class:`~torchrl_hdp.envs.movet.MoveTEnv`.

    Example:
        >>> import robosuite
        >>> import torchrl_hdp.envs.movet_task  # registers "MoveT" with robosuite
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

    def _object_references(self, m: mujoco.MjModel) -> None:
        """The T's body and the addresses of its free joint in ``qpos`` / ``qvel``."""
        self.tblock_body_id = int(m.body(self.tblock.root_body).id)
        self._t_qadr = int(m.jnt_qposadr[m.joint(self.tblock.joints[0]).id])
        self._t_vadr = int(m.jnt_dofadr[m.joint(self.tblock.joints[0]).id])

    def _setup_observables(self) -> OrderedDict:
        return self._object_observables(super()._setup_observables(), "tblock", self.tblock_body_id)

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
