"""robosuite tasks (Lift, PickPlaceCan, NutAssemblySquare, Tilt) as a TorchRL environment, for HDP.

A Panda with robosuite's OSC_POSE controller; raw robosuite access (construction, fingers,
contacts, point clouds) lives in :mod:`torchrl_hdp.envs.robosuite_sim`. World frame, metres,
quaternions **xyzw**.

Observation keys (float32 unless said; F = 2 fingers, left then right):

==================  ============  ==================================================================
key                 shape         meaning
==================  ============  ==================================================================
``observation``     (13,)         the paper's proprioception: eef position (3), eef quaternion xyzw
                                  (4), then the two fingertip pad centres (2 x 3, left then right)
``eef_pose``        (7,)          grip site position + quaternion xyzw (the frame OSC_POSE tracks;
                                  robosuite's ``robot0_eef_pos`` / ``robot0_eef_quat_site``)
``gripper_qpos``    (2,)          finger joint positions (robosuite's ``robot0_gripper_qpos``)
``object_pose``     (7,)          object root-body position + quaternion xyzw
``object_state``    (K,)          robosuite's ``object-state`` vector (Lift 10, Can 14, Square 14),
                                  what Diffusion Policy's low-dim robomimic policies read
``fingers``         (2, 3)        fingertip pad centres (= ``observation[7:13]``)
``in_contact``      (2,) bool     the finger's pad (Tilt: any part of the finger) touches the
                                  object, from MuJoCo's contact list
``contact_point``   (2, 3)        mean contact position of that finger's pairs; 0 when not touching
``point_cloud``     (N, 3)        N points on the object's collision geoms, world frame (only with
                                  ``point_cloud=True``); sampled once per reset in the object frame
                                  and moved rigidly with ``object_pose`` every step, so point ``i``
                                  is the same material point all episode
``success``         (1,) bool     robosuite's ``_check_success()``
``<cam>_image``     (H, W, 3) u8  ``camera=True``: robosuite's off-screen image, flipped upright
==================  ============  ==================================================================

All poses are MuJoCo's kinematics as robosuite leaves them after a step (robosuite 1.5's
``lite_physics`` ends on ``mj_step2``, so positions and the contact list are those of the last
physics substep's ``mj_step1``, 2 ms before the integrated state), the same numbers robosuite's own
observations report.

``reward`` is robosuite's sparse reward (1 on success, else 0); ``terminated`` = success;
``truncated`` after ``max_steps``; ``done`` = terminated or truncated.

Actions (``absolute=True``, the default): 10-D ``[x, y, z, r6d (6), gripper]`` (the paper's
Pos+6DRot+Close: target grip-site position in the world frame, its target orientation as the first
two columns of the rotation matrix, gripper -1 open / +1 closed), converted with
:func:`~torchrl_hdp.envs.rotation.action10_to_robosuite`; ``raw_action=True`` takes robosuite's own
7-D ``[x, y, z, axis-angle (3), gripper]``. With ``absolute=False`` the same layouts carry
robosuite's delta inputs (each in [-1, 1], scaled by the controller to +-5 cm and +-0.5 rad; the
6-D part is then the delta rotation, identity = no change). The action spec's position bounds are
a box around the table; actions are not clipped, non-finite ones raise ``ValueError``.

Seeding: ``seed`` (or ``env.set_seed(s)``) makes the next reset the placement for seed ``s`` and
the following resets ``s + 1, s + 2, ...``; a ``"reset_seed"`` entry in the reset TensorDict (or
``env.reset(reset_seed=...)``) picks one explicitly. The point cloud's sampling is seeded by the
same seed.

Only ``robot="Panda"`` with ``controller="OSC_POSE"`` is supported; others raise ``ValueError``.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_hdp.envs import robosuite_sim as rs
from torchrl_hdp.envs.rotation import action10_to_robosuite

__all__ = ["RobosuiteEnv"]

#: action position bounds for absolute actions, world frame (m): a box over the table
ABS_POS_LOW = (-0.5, -0.5, 0.75)
ABS_POS_HIGH = (0.5, 0.5, 1.4)


class _EpisodeState:
    __slots__ = ("step_count", "points_local", "device", "fingers", "contact_fingers",
                 "obj_geoms", "obj_body", "eef_site", "closed")  # fmt: skip

    def __init__(self) -> None:
        self.closed = False
        self.step_count = 0
        self.points_local: np.ndarray | None = None
        self.device: torch.device | None = None


class RobosuiteEnv(EnvBase):
    """A robosuite manipulation task (Panda, OSC_POSE) as a TorchRL ``EnvBase`` with HDP's keys.

    See the module docstring for the observation keys, the action layouts and the seeding.
    ``batch_size`` is ``[]``; batch with ``SerialEnv``/``ParallelEnv``.

    Args:
        task: ``"lift"``, ``"can"``, ``"square"`` or ``"tilt"`` (or robosuite's names ``"Lift"``,
            ``"PickPlaceCan"``, ``"NutAssemblySquare"``, ``"Tilt"``; Tilt is
            :mod:`torchrl_hdp.envs.tilt`, its point cloud follows the box size of each reset).
        seed: seed of the first reset (``None``: a random one). ``set_seed`` overrides it.
        absolute: absolute (world-frame) pose actions, else robosuite's delta actions.
        raw_action: robosuite's 7-D axis-angle action instead of the paper's 10-D one.
        point_cloud: report ``point_cloud``.
        n_points: points in the cloud (paper: 1024).
        camera: add off-screen camera images (robosuite renders with EGL on headless Linux).
        camera_names / camera_size: robosuite cameras and their square image size.
        max_steps: steps before ``truncated`` (the paper's Can/Square: 400).
        robot / controller: only ``"Panda"`` / ``"OSC_POSE"``; anything else raises ``ValueError``.
        fast_control: run the substeps between policy steps through
            :mod:`~torchrl_hdp.envs.robosuite_fast` (robosuite's OSC arithmetic in one jitted
            call, the same ``data.ctrl``); ``False``: robosuite's own Python controller.
        device: torch device of the outputs.
        **robosuite_kwargs: passed to ``robosuite.make``.

    Example:
        >>> env = RobosuiteEnv("lift", seed=0, n_points=256)
        >>> td = env.rollout(2)
        >>> td["next", "point_cloud"].shape, td["next", "observation"].shape
        (torch.Size([2, 256, 3]), torch.Size([2, 13]))
    """

    def __init__(
        self,
        task: str,
        *,
        seed: int | None = None,
        absolute: bool = True,
        raw_action: bool = False,
        point_cloud: bool = True,
        n_points: int = 1024,
        camera: bool = False,
        camera_names: str | list[str] = "agentview",
        camera_size: int = 84,
        max_steps: int = 400,
        robot: str = "Panda",
        controller: str = "OSC_POSE",
        fast_control: bool = True,
        device: torch.device | str | None = "cpu",
        **robosuite_kwargs: Any,
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([]))
        if int(max_steps) < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if point_cloud and int(n_points) < 1:
            raise ValueError(f"n_points must be >= 1, got {n_points}")
        self.task = task
        self.absolute = bool(absolute)
        self.raw_action = bool(raw_action)
        self.use_point_cloud = bool(point_cloud)
        self.n_points = int(n_points)
        self.max_steps = int(max_steps)
        self.camera_names = [camera_names] if isinstance(camera_names, str) else list(camera_names)
        self.use_camera = bool(camera)
        self._next_seed = int(np.random.SeedSequence().entropy % (2**31)) if seed is None else seed
        #: the wrapped robosuite environment (``robosuite_sim`` helpers take it)
        self.robosuite_env = sim = rs.make_robosuite(
            task, seed=0, absolute=absolute, horizon=self.max_steps, camera=camera,
            camera_names=self.camera_names, camera_size=camera_size, robot=robot,
            controller=controller, fast_control=fast_control, **robosuite_kwargs,
        )  # fmt: skip
        # Per-step state lives in a plain object (nn.Module.__setattr__ is slow, see PushTEnv).
        ep = self._ep = _EpisodeState()
        ep.fingers = rs.finger_geom_ids(sim)  # positions: the pad centres
        ep.contact_fingers = rs.contact_geom_ids(sim)  # contacts (the whole fingers on Tilt)
        ep.obj_geoms = rs.object_geom_ids(sim)
        ep.obj_body = rs.object_body_id(sim)
        ep.eef_site = sim.robots[0].eef_site_id["right"]
        self._object_state_dim = int(sim._get_observations()["object-state"].shape[0])
        self._make_specs(camera_size)
        ep.device = self.device

    # ------------------------------------------------------------------ specs
    def _make_specs(self, camera_size: int) -> None:
        f32 = torch.float32
        obs = dict(
            observation=Unbounded(shape=(13,), dtype=f32),
            eef_pose=Unbounded(shape=(7,), dtype=f32),
            gripper_qpos=Unbounded(shape=(2,), dtype=f32),
            object_pose=Unbounded(shape=(7,), dtype=f32),
            object_state=Unbounded(shape=(self._object_state_dim,), dtype=f32),
            fingers=Unbounded(shape=(2, 3), dtype=f32),
            in_contact=Categorical(2, shape=(2,), dtype=torch.bool),
            contact_point=Unbounded(shape=(2, 3), dtype=f32),
            success=Categorical(2, shape=(1,), dtype=torch.bool),
        )
        if self.use_point_cloud:
            obs["point_cloud"] = Unbounded(shape=(self.n_points, 3), dtype=f32)
        if self.use_camera:
            for cam in self.camera_names:
                obs[f"{cam}_image"] = Bounded(
                    0, 255, shape=(camera_size, camera_size, 3), dtype=torch.uint8
                )
        self.observation_spec = Composite(**obs, shape=())
        rot = 3 if self.raw_action else 6
        if self.absolute:
            low = [*ABS_POS_LOW, *([-math.pi] * 3 if self.raw_action else [-1.0] * 6), -1.0]
            high = [*ABS_POS_HIGH, *([math.pi] * 3 if self.raw_action else [1.0] * 6), 1.0]
        else:
            low, high = [-1.0] * (4 + rot), [1.0] * (4 + rot)
        self.action_spec = Bounded(
            torch.tensor(low, dtype=f32), torch.tensor(high, dtype=f32), shape=(4 + rot,),
            dtype=f32,
        )  # fmt: skip
        self.reward_spec = Bounded(0.0, 1.0, shape=(1,), dtype=f32)
        flag = Categorical(2, shape=(1,), dtype=torch.bool)
        self.done_spec = Composite(
            {k: flag.clone() for k in ("done", "terminated", "truncated")}, shape=()
        )

    # ------------------------------------------------------------------ seeding / state
    @property
    def step_count(self) -> int:
        """Steps taken in the current episode.

        Example:
            >>> env = RobosuiteEnv("lift", seed=0, point_cloud=False); _ = env.reset()
            >>> env.step_count
            0
        """
        return self._ep.step_count

    @property
    def object_points(self) -> np.ndarray | None:
        """The current episode's point cloud in the object frame, ``(N, 3)`` float64 metres.

        Example:
            >>> env = RobosuiteEnv("lift", seed=0, n_points=8); _ = env.reset()
            >>> env.object_points.shape
            (8, 3)
        """
        return self._ep.points_local

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self._next_seed = int(seed)

    def _observe(self, obs: dict[str, np.ndarray], extra: tuple | None = None) -> TensorDictBase:
        """Output TensorDict; ``extra = (reward, truncated)`` after a step."""
        ep, env = self._ep, self.robosuite_env
        d = env.sim.data._data
        b = ep.obj_body
        flags, points = rs.contacts_from_data(d, ep.contact_fingers, ep.obj_geoms)
        left, right = ep.fingers
        fingers = np.stack([d.geom_xpos[left].mean(0), d.geom_xpos[right].mean(0)])
        eef_pos = d.site_xpos[ep.eef_site]
        wxyz = np.empty(4)
        mujoco.mju_mat2Quat(wxyz, d.site_xmat[ep.eef_site])
        eef_quat = wxyz[[1, 2, 3, 0]] if wxyz[0] >= 0 else -wxyz[[1, 2, 3, 0]]
        w, x, y, z = d.xquat[b]
        pose = np.array([*d.xpos[b], x, y, z, w])
        success = bool(env._check_success())
        # One float buffer, cut into views (see PushTEnv._observe).
        # Layout: observation 0:13 | eef_pose 13:20 | gripper 20:22 | object_pose 22:29 |
        # fingers 29:35 | contact_point 35:41 | reward 41 | object_state 42:
        f = np.concatenate([
            eef_pos, eef_quat, fingers.reshape(-1), eef_pos, eef_quat,
            obs["robot0_gripper_qpos"], pose, fingers.reshape(-1), points.reshape(-1),
            [0.0 if extra is None else extra[0]], obs["object-state"],
        ]).astype(np.float32)  # fmt: skip
        terminated = success if extra is not None else False
        truncated = extra[1] if extra is not None else False
        bools = np.array([flags[0], flags[1], success, terminated, truncated,
                          terminated or truncated])  # fmt: skip
        fn = torch.from_numpy
        out = {
            "observation": fn(f[0:13]),
            "eef_pose": fn(f[13:20]),
            "gripper_qpos": fn(f[20:22]),
            "object_pose": fn(f[22:29]),
            "fingers": fn(f[29:35].reshape(2, 3)),
            "contact_point": fn(f[35:41].reshape(2, 3)),
            "object_state": fn(f[42:]),
            "in_contact": fn(bools[0:2]),
            "success": fn(bools[2:3]),
            "terminated": fn(bools[3:4]),
            "truncated": fn(bools[4:5]),
            "done": fn(bools[5:6]),
        }
        if extra is not None:
            out["reward"] = fn(f[41:42])
        if self.use_point_cloud:
            r = d.xmat[b].reshape(3, 3)
            out["point_cloud"] = fn((ep.points_local @ r.T + d.xpos[b]).astype(np.float32))
        if self.use_camera:
            for cam in self.camera_names:
                out[f"{cam}_image"] = fn(np.ascontiguousarray(obs[f"{cam}_image"][::-1]))
        dev = ep.device
        if dev is not None and dev.type != "cpu":
            out = {k: v.to(dev) for k, v in out.items()}
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=dev)

    def _reset_seed(self, tensordict: TensorDictBase | None, kwargs: dict) -> int:
        """This reset's seed: ``reset_seed`` (keyword or entry), else the next of ``set_seed``'s."""
        seed = kwargs.pop("reset_seed", None)
        if seed is None and tensordict is not None and "reset_seed" in tensordict.keys():
            seed = tensordict.get("reset_seed")
        if seed is None:
            seed = self._next_seed
            self._next_seed += 1
        return int(torch.as_tensor(seed).reshape(-1)[0])

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        seed = self._reset_seed(tensordict, kwargs)
        obs = rs.seeded_reset(self.robosuite_env, seed)
        ep = self._ep
        ep.step_count = 0
        if self.use_point_cloud:
            ep.points_local = rs.sample_object_points(
                self.robosuite_env, self.n_points, seed=seed
            )
        return self._observe(obs)

    def get_state(self) -> np.ndarray:
        """The flattened MuJoCo state ``[time, qpos, qvel]`` (robomimic's ``states`` layout).

        Example:
            >>> env = RobosuiteEnv("lift", seed=0, point_cloud=False); _ = env.reset()
            >>> env.get_state().ndim
            1
        """
        return self.robosuite_env.sim.get_state().flatten()

    def set_state(self, state: np.ndarray | torch.Tensor) -> TensorDictBase:
        """Set the flattened MuJoCo state (e.g. one row of a robomimic ``states`` array).

        Kinematics and the contact list are recomputed (``mj_forward``); the step counter and the
        episode's point cloud (object frame) are kept. Returns the observation TensorDict of the
        new state. A state of the wrong size raises ``ValueError``.

        Example:
            >>> env = RobosuiteEnv("lift", seed=0, point_cloud=False); _ = env.reset()
            >>> s = env.get_state()
            >>> env.set_state(s)["observation"].shape
            torch.Size([13])
        """
        sim = self.robosuite_env.sim
        flat = np.asarray(torch.as_tensor(state).detach().cpu(), dtype=np.float64).reshape(-1)
        n = 1 + sim.model.nq + sim.model.nv
        if flat.shape[0] != n or not np.isfinite(flat).all():
            raise ValueError(
                f"RobosuiteEnv.set_state needs {n} finite numbers [time, qpos ({sim.model.nq}), "
                f"qvel ({sim.model.nv})] for task {self.task!r}, got {flat.shape[0]}"
            )
        sim.set_state_from_flattened(flat)
        sim.forward()
        return self._observe(self.robosuite_env._get_observations(force_update=True))

    # ------------------------------------------------------------------ step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        a = action.detach().to("cpu", torch.float64).reshape(-1).numpy()
        n = 7 if self.raw_action else 10
        if a.shape[0] != n:
            raise ValueError(
                f"RobosuiteEnv({'raw_action=True' if self.raw_action else '10-D'}) action must "
                f"have {n} entries, got shape {tuple(action.shape)}"
            )
        if not np.isfinite(a).all():
            raise ValueError(f"RobosuiteEnv action must be finite, got {a.tolist()}")
        a7 = a if self.raw_action else action10_to_robosuite(a)
        obs, reward, _, _ = self.robosuite_env.step(a7)
        ep = self._ep
        ep.step_count += 1
        return self._observe(obs, (float(reward), ep.step_count >= self.max_steps))

    # ------------------------------------------------------------------ helpers
    def render(self, camera: str | None = None) -> np.ndarray:
        """An upright uint8 ``(H, W, 3)`` image of ``camera`` (needs ``camera=True``).

        Example:
            >>> env = RobosuiteEnv("lift", seed=0, camera=True)  # doctest: +SKIP
            >>> env.render().shape  # doctest: +SKIP
            (84, 84, 3)
        """
        if not self.use_camera:
            raise ValueError("RobosuiteEnv.render needs camera=True (an off-screen renderer)")
        cam = camera or self.camera_names[0]
        obs = self.robosuite_env._get_observations(force_update=True)
        return np.ascontiguousarray(obs[f"{cam}_image"][::-1])

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Close the robosuite environment (its renderer) and the TorchRL env.

        Example:
            >>> RobosuiteEnv("lift", seed=0, point_cloud=False).close()
        """
        ep = self.__dict__.get("_ep")
        if ep is not None and not ep.closed:
            ep.closed = True
            self.robosuite_env.close()
        super().close(raise_if_closed=raise_if_closed)
