"""The Tilt task (HDP paper §VII-A-2) as a robosuite 1.5.1 environment.

A box too large to grasp from above lies on a table next to a fixed wall. The robot has to push it
to the wall, tilt it up against the wall and pinch it from the side, then lift it.

Geometry (world frame, metres), following the official implementation's ``ManipulationGrasp``
environment and its ``TableWallArenaY`` arena:

* table: full size 0.7 x 0.7 x 0.05, top at z = 0.8, centred at the origin in x and y;
* wall: a fixed box of half-size (0.35, 0.025, 0.075) on the table's +y edge, centred at
  y = 0.325, so its face is the plane **y = 0.30** and it rises 0.15 above the table top;
* box: robosuite's ``BoxObject``, whose ``size`` is a **half-size**; as in the official code the
  ranges are half-sizes, so the half-size is uniform in [0.04, 0.08] x [0.04, 0.08] x
  [0.01, 0.025], i.e. the **full size** is 8-16 cm x 8-16 cm x 2-5 cm. The smallest side (8 cm)
  already equals the Panda gripper's full aperture, which is what makes the box "too large to grasp
  from above"; the thickness (2-5 cm) can be pinched once the box is tilted;
* box pose: centre x uniform in [-0.05, 0.05], y uniform in [0.05, 0.15] (0.15-0.25 m from the
  wall face), resting flat on the table, yaw uniform in [-pi/6, pi/6] (the official +-0.523 rad);
  density 100 kg/m^3, friction 1. The table top and the wall are smooth: sliding friction 0.4 and
  0.3 (:data:`TABLE_FRICTION`, :data:`WALL_FRICTION`, e.g. laminate panels), with MuJoCo contact
  priority over the box's 1 (MuJoCo otherwise takes the larger of the two geoms' friction). Measured
  with the demonstrator (:mod:`torchrl_hdp.experts.tilt`, seeds 0..99): at friction 1 the pushed
  box stalls before the wall (flush 86 of 100) and the tilt jams; at 0.4 / 0.3 every push ends flush
  and 73 of 100 tasks succeed (66 with the table at 0.4 and the wall at 1; the demonstrator
  without its later retry and pinch change). Box, table and wall contacts are stiffer than
  robosuite's default (:data:`CONTACT_SOLREF`, :data:`CONTACT_SOLIMP`; the official
  code also stiffens the box, ``solimp=[1, 1, 0.001]``): with the defaults a box pushed against
  the wall sinks 5-9 mm into it, with these 0.1-0.2 mm.

The box size changes **every reset without rebuilding the model**: the box is compiled at the
largest half-size and :meth:`Tilt.set_box_half_size` writes the sampled one into the compiled
model (collision and visual ``geom_size``, bounding radius and box, body mass and inertia for the
density, then ``mj_setConst``), so ``hard_reset=False`` resets stay cheap. Everything reading
``model.geom_size`` (the object point cloud of :func:`~torchrl_hdp.envs.robosuite_sim.
sample_object_points`, contacts) sees the current size. The size is not part of MuJoCo's state
vector: a replayed ``[time, qpos, qvel]`` state needs :meth:`Tilt.set_box_half_size` with the size
the episode had (reported as the ``box_size`` observation, full sizes).

Robot: the Panda with its own parallel gripper (robosuite's default), with two changes made at
model load (:func:`_tilt_gripper`), both for the scripted demonstrator
(:mod:`torchrl_hdp.experts.tilt`); the official implementation uses a custom finger gripper:

* the finger bodies' collision meshes (``gripper0_right_finger{1,2}_collision``) get the pads'
  sliding friction, 2 instead of 1 (:data:`FINGER_FRICTION`). The demonstrator grasps the upright
  box across its top edge with the closing axis at 45 degrees to both faces, and the contacts are
  on the meshes' tips (they reach ~1 cm beyond the pads): at friction 1 the 45-degree contacts
  sit on the friction cone and slipped (0 of 5 lifts in a scratch run), at 2 (cone half-angle 63
  degrees) 8 of 8 held;
* a **lip** on the right finger's tip (``gripper0_right_finger2_lip_collision``): a wedge, a 1.2
  mm plate 1.8 cm wide sticking out to 2.0 cm beyond the finger's outer face, away from the other
  finger, at the fingertip, sloping :data:`LIP_ANGLE` (20 deg) back up toward the finger
  (:data:`LIP_POS`, :data:`LIP_HALF_SIZE`, :data:`LIP_QUAT`, friction 2). While the closed fingers
  push and tilt the box, its outer upper edge is what touches the far face, at its bottom, and
  once the far end is lifted a few degrees that edge slides under the bottom face (the
  demonstrator's scoop). In scratch runs of the demonstrator on seeds 0..29 a 6 mm box lip (the
  earlier design) brought 22 of 30 boxes upright, no lip 17 of 30; the wedge with the scoop 97 of
  seeds 0..99 (the box lip: 83).

The fingers keep robosuite's geom names and the lip is added to the gripper's
``important_geoms["right_finger"]``, so :func:`~torchrl_hdp.envs.robosuite_sim.finger_contacts`
and the HDP contact readers see it; the 13-D proprioception is that of the other robosuite tasks.
The full aperture (7.9 cm between the pads; the lip is outside) stays below the box's smallest
side (8 cm), so the flat box cannot be grasped from above, and pinches the 2-5 cm thickness.

Success: the box is *lifted* - its lowest corner more than ``lift_clearance`` (default 0.05 m)
above the table top and no contact between the box and the table or the wall (so a box resting on
top of the wall or leaning on it is not lifted) - for ``hold_steps`` (default 5) consecutive
control steps. The reward is sparse: ``reward_scale`` on success, else 0.

Seeding: like robosuite's own tasks, the size, pose and robot noise are drawn from numpy's global
generator at reset; :func:`~torchrl_hdp.envs.robosuite_sim.seeded_reset` makes a seed reproduce
them. ``make_robosuite("tilt", ...)`` and ``RobosuiteEnv("tilt", ...)`` build this environment.

Example:
    >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
    >>> env = make_robosuite("tilt", seed=0)
    >>> bool(((env.box_size >= 0.02) & (env.box_size <= 0.16)).all())
    True
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, ClassVar

import mujoco
import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.objects import BoxObject
from robosuite.utils.mjcf_utils import CustomMaterial
from robosuite.utils.observables import sensor

# the arena, the gripper and the geometry have their own module; their names import from here
from torchrl_hdp.envs import tilt_models
from torchrl_hdp.envs.table_task import TableTask
from torchrl_hdp.envs.tilt_models import (  # noqa: F401  (re-exported)
    BOX_HALF_SIZE_RANGE,
    BOX_X_RANGE,
    BOX_Y_RANGE,
    BOX_YAW_RANGE,
    CONTACT_SOLIMP,
    CONTACT_SOLREF,
    FINGER_FRICTION,
    LIP_ANGLE,
    LIP_HALF_SIZE,
    LIP_POS,
    LIP_QUAT,
    TABLE_FRICTION,
    TABLE_FULL_SIZE,
    TABLE_TOP_Z,
    WALL_CENTER_Y,
    WALL_FACE_Y,
    WALL_FRICTION,
    WALL_HALF_SIZE,
    TableWallArena,
    _tilt_gripper,
)

__all__ = ["Tilt", *tilt_models.__all__]


class Tilt(TableTask, ManipulationEnv):
    """The Tilt task: push a large flat box to a wall, tilt it up, pinch it from the side, lift.

    See the module docstring for the geometry, the randomisation and the success test. The
    constructor takes robosuite's usual ``ManipulationEnv`` arguments as keywords (passed on by
    :class:`~torchrl_hdp.envs.table_task.TableTask`, ``horizon`` 200 by default) plus:

    Args:
        box_half_size_range: ``(low, high)`` half-size bounds (m), sampled uniformly per axis.
        box_x_range / box_y_range: ranges of the box centre (m, world = table frame in x, y).
        box_yaw_range: range of the box's yaw (rad).
        table_friction / wall_friction: the table top's / the wall's friction (sliding,
            torsional, rolling), used against the box (contact priority).
        box_density / box_friction: box material (kg/m^3, sliding friction).
        lift_clearance: how far the box's lowest corner must be above the table top (m).
        hold_steps: consecutive lifted control steps before success.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> env = make_robosuite("tilt", seed=0, hold_steps=3)  # builds Tilt(..., hold_steps=3)
        >>> env.hold_steps, env.lifted_steps, env.box_lifted(), env._check_success()
        (3, 0, False, False)
    """

    robosuite_defaults: ClassVar[dict[str, Any]] = {**TableTask.robosuite_defaults, "horizon": 200}

    def __init__(
        self,
        robots: Any,
        *,
        table_full_size: tuple[float, float, float] = TABLE_FULL_SIZE,
        table_friction: tuple[float, float, float] = TABLE_FRICTION,
        wall_friction: tuple[float, float, float] = WALL_FRICTION,
        box_half_size_range: tuple = BOX_HALF_SIZE_RANGE,
        box_x_range: tuple[float, float] = BOX_X_RANGE,
        box_y_range: tuple[float, float] = BOX_Y_RANGE,
        box_yaw_range: tuple[float, float] = BOX_YAW_RANGE,
        box_density: float = 100.0,
        box_friction: float = 1.0,
        lift_clearance: float = 0.05,
        hold_steps: int = 5,
        **kwargs: Any,
    ) -> None:
        low, high = (np.asarray(b, dtype=np.float64) for b in box_half_size_range)
        if low.shape != (3,) or high.shape != (3,) or (low <= 0).any() or (low > high).any():
            raise ValueError(
                f"box_half_size_range must be two 3-vectors with 0 < low <= high, got "
                f"{box_half_size_range}"
            )
        if int(hold_steps) < 1:
            raise ValueError(f"hold_steps must be >= 1, got {hold_steps}")
        self.table_full_size = table_full_size
        self.table_friction = table_friction
        self.wall_friction = wall_friction
        self.table_offset = np.array((0.0, 0.0, TABLE_TOP_Z))
        self.box_half_size_low, self.box_half_size_high = low, high
        self.box_x_range, self.box_y_range = tuple(box_x_range), tuple(box_y_range)
        self.box_yaw_range = tuple(box_yaw_range)
        self.box_density, self.box_friction = float(box_density), float(box_friction)
        self.lift_clearance, self.hold_steps = float(lift_clearance), int(hold_steps)
        self._box_half_size = high.copy()
        self._lifted_steps = 0
        super().__init__(robots, **kwargs)

    # ------------------------------------------------------------------ model
    def _load_model(self) -> None:
        super()._load_model()
        arena = TableWallArena(
            table_full_size=self.table_full_size, table_friction=self.table_friction,
            table_offset=tuple(self.table_offset), wall_friction=self.wall_friction,
        )  # fmt: skip
        _tilt_gripper(self.robots[0])
        redwood = CustomMaterial(
            texture="WoodRed", tex_name="redwood", mat_name="redwood_mat",
            tex_attrib={"type": "cube"},
            mat_attrib={"texrepeat": "1 1", "specular": "0.4", "shininess": "0.1"},
        )  # fmt: skip
        # Compiled at the largest size; set_box_half_size shrinks it in the compiled model.
        self.box = BoxObject(
            name="box", size=self.box_half_size_high.tolist(), density=self.box_density,
            friction=[self.box_friction, 5e-3, 1e-4], rgba=[1, 0, 0, 1], material=redwood,
            solref=list(CONTACT_SOLREF), solimp=list(CONTACT_SOLIMP),
        )  # fmt: skip
        self._table_model(arena, self.box)

    def _object_references(self, m: mujoco.MjModel) -> None:
        """The box's body and geoms, the table's and the wall's collision geoms."""
        self.box_body_id = int(m.body(self.box.root_body).id)
        self._box_geom_ids = [int(m.geom(n).id) for n in (*self.box.contact_geoms,
                                                         *self.box.visual_geoms)]  # fmt: skip
        self._box_collision_ids = np.array([m.geom(n).id for n in self.box.contact_geoms])
        self._arena_geom_ids = np.array([m.geom("table_collision").id,
                                         m.geom("wall_collision").id])  # fmt: skip

    def _setup_observables(self) -> OrderedDict:
        @sensor(modality="object")
        def box_size(obs_cache):
            return self.box_size

        return self._object_observables(super()._setup_observables(), "box", self.box_body_id,
                                        [box_size])

    # ------------------------------------------------------------------ box size
    @property
    def box_half_size(self) -> np.ndarray:
        """The current box half-size ``(3,)`` (m), a copy.

        Example:
            >>> env = make_robosuite("tilt", seed=1)  # doctest: +SKIP
            >>> env.box_half_size.shape  # doctest: +SKIP
            (3,)
        """
        return self._box_half_size.copy()

    @property
    def box_size(self) -> np.ndarray:
        """The current box full size ``(3,)`` (m): 2 x :attr:`box_half_size`."""
        return 2.0 * self.box_half_size

    def set_box_half_size(self, half_size: np.ndarray) -> None:
        """Resize the box in the compiled model (collision + visual geoms, mass, inertia).

        ``half_size`` must lie within the compiled (largest) size; the box keeps its pose, the
        caller places it (a smaller box in the same pose floats or sinks slightly until the next
        step). Raises ``ValueError`` outside ``(0, box_half_size_range[1]]``.

        Example:
            >>> env = make_robosuite("tilt", seed=0)  # doctest: +SKIP
            >>> env.set_box_half_size([0.05, 0.06, 0.02])  # doctest: +SKIP
        """
        h = np.asarray(half_size, dtype=np.float64).reshape(-1)
        if (
            h.shape != (3,)
            or not np.isfinite(h).all()
            or (h <= 0).any()
            or (h > self.box_half_size_high + 1e-12).any()
        ):
            raise ValueError(
                f"box half-size must be 3 positive numbers <= {self.box_half_size_high.tolist()} "
                f"(the compiled size), got {np.asarray(half_size).tolist()}"
            )
        m, d = self.sim.model._model, self.sim.data._data
        for g in self._box_geom_ids:
            m.geom_size[g] = h
            m.geom_rbound[g] = float(np.linalg.norm(h))
            m.geom_aabb[g] = [0.0, 0.0, 0.0, *h]
        b = self.box_body_id
        mass = self.box_density * 8.0 * float(np.prod(h))
        m.body_mass[b] = mass
        m.body_inertia[b] = mass / 3.0 * np.array([h[1] ** 2 + h[2] ** 2, h[0] ** 2 + h[2] ** 2,
                                                   h[0] ** 2 + h[1] ** 2])  # fmt: skip
        # Recompute the constants derived from masses (invweight0, actuator_acc0, ...). It uses
        # `d` as scratch at qpos0, so keep the current state.
        qpos, qvel, act = d.qpos.copy(), d.qvel.copy(), d.act.copy()
        mujoco.mj_setConst(m, d)
        d.qpos[:], d.qvel[:], d.act[:] = qpos, qvel, act
        mujoco.mj_forward(m, d)
        self._box_half_size = h

    def _sample_box(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Half-size, centre and yaw from numpy's global generator (robosuite's convention)."""
        half = np.random.uniform(self.box_half_size_low, self.box_half_size_high)
        x = np.random.uniform(*self.box_x_range)
        y = np.random.uniform(*self.box_y_range)
        yaw = float(np.random.uniform(*self.box_yaw_range))
        pos = np.array([x, y, self.table_offset[2] + half[2]])
        return half, pos, yaw

    def _reset_internal(self) -> None:
        super()._reset_internal()
        self._lifted_steps = 0
        if self.deterministic_reset:
            return
        half, pos, yaw = self._sample_box()
        self.set_box_half_size(half)
        quat_wxyz = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        self.sim.data.set_joint_qpos(self.box.joints[0], np.concatenate([pos, quat_wxyz]))
        self.sim.data.set_joint_qvel(self.box.joints[0], np.zeros(6))

    # ------------------------------------------------------------------ success
    def box_lowest_height(self) -> float:
        """Height of the box's lowest corner above the table top (m).

        Example:
            >>> env = make_robosuite("tilt", seed=0)  # doctest: +SKIP
            >>> round(env.box_lowest_height(), 3)  # doctest: +SKIP
            0.0
        """
        d = self.sim.data._data
        r = d.xmat[self.box_body_id].reshape(3, 3)
        z_min = d.xpos[self.box_body_id][2] - float(np.abs(r[2]) @ self._box_half_size)
        return float(z_min - self.table_offset[2])

    def box_touches_arena(self) -> bool:
        """Whether MuJoCo's contact list holds a (box, table or wall) pair.

        Example:
            >>> env = make_robosuite("tilt", seed=0)  # doctest: +SKIP
            >>> env.box_touches_arena()  # doctest: +SKIP
            True
        """
        d = self.sim.data._data
        n = int(d.ncon)
        if n == 0:
            return False
        g1, g2 = d.contact.geom1[:n], d.contact.geom2[:n]
        box1, box2 = np.isin(g1, self._box_collision_ids), np.isin(g2, self._box_collision_ids)
        arena1, arena2 = np.isin(g1, self._arena_geom_ids), np.isin(g2, self._arena_geom_ids)
        return bool(((box1 & arena2) | (box2 & arena1)).any())

    def box_lifted(self) -> bool:
        """Lifted now: lowest corner above ``lift_clearance`` and not touching table or wall.

        Example:
            >>> env = make_robosuite("tilt", seed=0)  # doctest: +SKIP
            >>> env.box_lifted()  # doctest: +SKIP
            False
        """
        return self.box_lowest_height() > self.lift_clearance and not self.box_touches_arena()

    @property
    def lifted_steps(self) -> int:
        """Consecutive control steps (up to now) with :meth:`box_lifted` true.

        Example:
            >>> env = make_robosuite("tilt", seed=0)  # doctest: +SKIP
            >>> env.lifted_steps  # doctest: +SKIP
            0
        """
        return self._lifted_steps

    def _post_action(self, action):
        # Count once per control step, before reward() reads _check_success().
        self._lifted_steps = self._lifted_steps + 1 if self.box_lifted() else 0
        return super()._post_action(action)

    def _check_success(self) -> bool:
        """The box has been lifted for ``hold_steps`` consecutive control steps."""
        return self._lifted_steps >= self.hold_steps

    def visualize(self, vis_settings: dict) -> None:
        """robosuite's visualisation plus the gripper-to-box indicator.

        Example:
            >>> env.visualize({"grippers": False, "robots": False, "env": False})  # doctest: +SKIP
        """
        super().visualize(vis_settings=vis_settings)
        if vis_settings["grippers"]:
            self._visualize_gripper_to_target(gripper=self.robots[0].gripper, target=self.box)
