"""What our own robosuite tasks (Tilt, Move-T) share: one object on a table, a sparse reward.

:class:`TableTask` is a mixin placed before robosuite's ``ManipulationEnv``
(``class Tilt(TableTask, ManipulationEnv)``): a mixin, not a ``ManipulationEnv`` subclass,
because robosuite registers every such subclass as a task by its class name. It holds the
constructor's robosuite arguments (passed on with the task's own defaults), the robot placed at
the table's edge and the task model built around one object, the object's pose observables
and the sparse reward.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import mujoco
import numpy as np
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.observables import Observable, sensor
from robosuite.utils.transform_utils import convert_quat

__all__ = ["TableTask"]


class TableTask:
    """Mixin of a robosuite table task with one free object and a sparse success reward.

    The constructor takes ``use_object_obs``, ``reward_scale`` and ``reward_shaping`` (kept as
    attributes, as robosuite's ``Lift`` does) and passes every other keyword to
    ``ManipulationEnv`` over :attr:`robosuite_defaults`, the defaults the task sets. A subclass
    builds its arena and object in ``_load_model`` and hands them to :meth:`_table_model`, looks
    the object up in the compiled model in :meth:`_object_references` and reports it through
    :meth:`_object_observables`.

    Example:
        >>> import robosuite
        >>> from torchrl_hdp.envs.tilt import Tilt  # a TableTask; importing registers "Tilt"
        >>> env = robosuite.make("Tilt", robots="Panda", has_renderer=False,
        ...                      has_offscreen_renderer=False, use_camera_obs=False)
        >>> obs = env.reset()
        >>> [k for k in obs if "box" in k], env.horizon, env.reward()
        (['box_pos', 'box_quat', 'box_size', 'gripper_to_box_pos'], 200, 0.0)
    """

    #: ``ManipulationEnv`` keyword defaults of the task (a subclass extends them)
    robosuite_defaults: ClassVar[dict[str, Any]] = {
        "base_types": "default",
        "initialization_noise": "default",
    }

    def __init__(
        self,
        robots: Any,
        *,
        use_object_obs: bool = True,
        reward_scale: float | None = 1.0,
        reward_shaping: bool = False,
        **kwargs: Any,
    ) -> None:
        self.use_object_obs = use_object_obs
        self.reward_scale, self.reward_shaping = reward_scale, reward_shaping
        super().__init__(robots=robots, **{**self.robosuite_defaults, **kwargs})

    def _table_model(self, arena: Any, obj: Any) -> None:
        """Mount the robot at the table's edge and build ``self.model`` from ``arena``, ``obj``."""
        robot_model = self.robots[0].robot_model
        robot_model.set_base_xpos(robot_model.base_xpos_offset["table"](arena.table_full_size[0]))
        arena.set_origin([0, 0, 0])
        self.model = ManipulationTask(
            mujoco_arena=arena,
            mujoco_robots=[robot.robot_model for robot in self.robots],
            mujoco_objects=obj,
        )

    def _setup_references(self) -> None:
        """robosuite's references, then the task's own (:meth:`_object_references`)."""
        super()._setup_references()
        self._object_references(self.sim.model._model)

    def _object_references(self, m: mujoco.MjModel) -> None:
        """Keep the ids the task reads of the compiled MuJoCo model ``m`` (its object's body,
        joints, geoms), after robosuite's own references."""
        raise NotImplementedError

    def _object_observables(
        self,
        observables: OrderedDict,
        name: str,
        body_id: int,
        extra: Sequence[Callable] = (),
    ) -> OrderedDict:
        """Add ``{name}_pos``, ``{name}_quat`` (xyzw) of body ``body_id``, the ``extra`` sensors
        and ``gripper_to_{name}_pos`` to ``observables`` (modality ``object``), in that order;
        ``observables`` as they are without ``use_object_obs``."""
        if not self.use_object_obs:
            return observables
        modality = "object"

        @sensor(modality=modality)
        def pos(obs_cache):
            return np.array(self.sim.data.body_xpos[body_id])

        @sensor(modality=modality)
        def quat(obs_cache):
            return convert_quat(np.array(self.sim.data.body_xquat[body_id]), to="xyzw")

        pos.__name__, quat.__name__ = f"{name}_pos", f"{name}_quat"
        sensors = [pos, quat, *extra]
        arm_prefixes = self._get_arm_prefixes(self.robots[0], include_robot_name=False)
        full_prefixes = self._get_arm_prefixes(self.robots[0])
        sensors += [
            self._get_obj_eef_sensor(full, f"{name}_pos", f"{arm}gripper_to_{name}_pos", modality)
            for arm, full in zip(arm_prefixes, full_prefixes)
        ]
        for s in sensors:
            observables[s.__name__] = Observable(
                name=s.__name__, sensor=s, sampling_rate=self.control_freq
            )
        return observables

    def reward(self, action: np.ndarray | None = None) -> float:
        """Sparse: ``reward_scale`` (1 if ``None``) on success, else 0.

        Example:
            >>> env = make_robosuite("tilt", seed=0)  # doctest: +SKIP
            >>> env.reward()  # doctest: +SKIP
            0.0
        """
        if not self._check_success():
            return 0.0
        return 1.0 if self.reward_scale is None else float(self.reward_scale)
