"""Raw robosuite 1.5.1 access for HDP: construction, finger/contact reading, object point clouds.

Everything here works on a plain robosuite environment (no TorchRL): :class:`RobosuiteEnv
<torchrl_hdp.envs.robosuite.RobosuiteEnv>` and the scripted demonstrators build on it.

Frames and units: MuJoCo's world frame, metres, quaternions **xyzw** (robosuite's observation
convention; MuJoCo itself stores wxyz). "Object" is the task's manipulated object: the cube for
Lift, the can for PickPlaceCan, the square nut for NutAssemblySquare, the box for Tilt
(:mod:`torchrl_hdp.envs.tilt`); its frame is its root body's
frame (``data.xpos`` / ``data.xquat`` of that body, the pose robosuite reports as
``<Object>_pos`` / ``<Object>_quat``). The point clouds are drawn in
:mod:`torchrl_hdp.envs.robosuite_points` (its names import from here too).

Example:
    >>> env = make_robosuite("lift", seed=0)  # doctest: +SKIP
    >>> finger_positions(env).shape  # doctest: +SKIP
    (2, 3)
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import numpy as np

# the surface sampling has its own module; its names stay importable from here
from torchrl_hdp.envs.robosuite_points import (  # noqa: F401  (sample_geom_points: re-exported)
    sample_geom_points,
    sample_object_points,
    transform_points,
)

__all__ = [
    "TASKS",
    "SUPPORTED_ROBOTS",
    "SUPPORTED_CONTROLLERS",
    "make_robosuite",
    "seeded_reset",
    "task_object",
    "object_body_name",
    "object_body_id",
    "object_geom_ids",
    "object_pose",
    "eef_pose",
    "finger_geom_ids",
    "contact_geom_ids",
    "finger_positions",
    "finger_contacts",
    "contacts_from_data",
    "sample_object_points",
    "transform_points",
]

#: our task names -> robosuite environment names
TASKS = {"lift": "Lift", "can": "PickPlaceCan", "square": "NutAssemblySquare", "tilt": "Tilt",
         "movet": "MoveT"}
#: tasks defined in this package (registered with robosuite when first built)
_OWN_TASKS = ("Tilt", "MoveT")
SUPPORTED_ROBOTS = ("Panda",)
SUPPORTED_CONTROLLERS = ("OSC_POSE",)


def _task_env_name(task: str) -> str:
    if task in TASKS:
        return TASKS[task]
    if task in TASKS.values():
        return task
    builtin = sorted(k for k, v in TASKS.items() if v not in _OWN_TASKS)
    own = sorted(k for k, v in TASKS.items() if v in _OWN_TASKS)
    raise ValueError(
        f"unsupported robosuite task {task!r}; supported: {builtin} (robosuite's own) and {own} "
        f"(torchrl_hdp.envs.tilt, .movet) (or the robosuite names {sorted(TASKS.values())})"
    )


def make_robosuite(
    task: str,
    *,
    seed: int | None = None,
    absolute: bool = True,
    horizon: int = 500,
    camera: bool = False,
    camera_names: str | list[str] = "agentview",
    camera_size: int = 84,
    robot: str = "Panda",
    controller: str = "OSC_POSE",
    control_freq: int = 20,
    hard_reset: bool = False,
    fast_control: bool = True,
    **kwargs: Any,
):
    """Build a robosuite environment for one of :data:`TASKS` and reset it.

    The robot is a Panda with robosuite's BASIC composite controller whose right arm is OSC_POSE.
    robosuite's raw action is 7-D: ``[x, y, z, ax, ay, az, gripper]``.

    * ``absolute=True``: ``input_type="absolute"``, ``input_ref_frame="world"``: the first 3 are
      the target position of the grip site (``gripper0_right_grip_site``) in world coordinates,
      metres; the next 3 the site's target orientation as a world-frame rotation vector (radians);
      this is what Diffusion Policy's ``*_abs`` robomimic datasets use.
    * ``absolute=False``: robosuite's default delta actions in [-1, 1] (scaled to +-5 cm and
      +-0.5 rad per step, base frame).

    The gripper entry is -1 open, +1 closed. State only by default: no on-screen or off-screen
    renderer. ``camera=True`` adds off-screen camera observations ``<camera>_image`` of
    ``camera_size`` pixels (robosuite picks ``MUJOCO_GL=egl`` on Linux unless it is set before
    robosuite is imported; images come out vertically flipped, as robosuite renders them).

    ``seed`` seeds the first reset's object placement and robot initial noise (robosuite 1.5.1
    draws both from numpy's global generator; :func:`seeded_reset` seeds it and restores the
    global state afterwards). ``hard_reset=False`` (default) keeps one MuJoCo model across resets
    (robosuite's default, ``True``, rebuilds it every reset and costs ~1 s).

    ``fast_control=True`` (default) installs :mod:`torchrl_hdp.envs.robosuite_fast` on the env:
    the substeps between policy steps (24 of 25 at 20 Hz) compute robosuite's OSC torques in one
    jitted call instead of robosuite's Python controller stack (same arithmetic: the same
    ``data.ctrl``, bit for bit in ``tests/envs/test_robosuite_fast.py``; ~2.5x the raw step
    rate, see ``benchmarks/results/robosuite_env.md``). ``False`` runs robosuite's own controller
    on every substep. A configuration the fast path does not cover (e.g.
    ``lite_physics=False``) raises ``ValueError`` with ``fast_control=True``.

    Raises ``ValueError`` for an unsupported task, robot or controller.

    Example:
        >>> env = make_robosuite("can", seed=0)  # doctest: +SKIP
        >>> env.action_spec[0].shape  # doctest: +SKIP
        (7,)
    """
    env_name = _task_env_name(task)
    if robot not in SUPPORTED_ROBOTS:
        raise ValueError(
            f"unsupported robot {robot!r}: the HDP robosuite tasks support "
            f"{list(SUPPORTED_ROBOTS)} (the finger and contact readers know the Panda's gripper)"
        )
    if controller not in SUPPORTED_CONTROLLERS:
        raise ValueError(
            f"unsupported controller {controller!r}: supported arm controllers are "
            f"{list(SUPPORTED_CONTROLLERS)} (end-effector pose actions, as the paper uses)"
        )
    import robosuite
    from robosuite.controllers import load_composite_controller_config

    if env_name == "Tilt":  # our own task: importing it registers it with robosuite
        import torchrl_hdp.envs.tilt  # noqa: F401
    if env_name == "MoveT":
        import torchrl_hdp.envs.movet_task  # noqa: F401

    cfg = load_composite_controller_config(robot=robot)
    arm = cfg["body_parts"]["right"]
    if arm.get("type") != controller:  # robosuite's default Panda config is OSC_POSE already
        raise ValueError(f"robosuite's {robot} config has arm controller {arm.get('type')!r}")
    if absolute:
        arm["input_type"] = "absolute"
        arm["input_ref_frame"] = "world"
    cams = [camera_names] if isinstance(camera_names, str) else list(camera_names)
    # robosuite 1.5.1 draws model parameters at construction from numpy's global generator (e.g.
    # Lift's cube size): a fixed seed builds the same model in every process, so demos written
    # by worker processes are reproducible
    with _numpy_global_seed(MODEL_SEED):
        env = robosuite.make(
            env_name, robots=robot, controller_configs=cfg, has_renderer=False,
            has_offscreen_renderer=bool(camera), use_camera_obs=bool(camera), use_object_obs=True,
            camera_names=cams, camera_heights=camera_size, camera_widths=camera_size,
            reward_shaping=False, control_freq=control_freq, horizon=horizon, ignore_done=True,
            hard_reset=hard_reset, **kwargs,
        )
    seeded_reset(env, seed)
    if fast_control:
        from torchrl_hdp.envs.robosuite_fast import install_fast_control

        install_fast_control(env)
    return env


#: numpy's global seed while robosuite builds a model (restored afterwards)
MODEL_SEED = 0


@contextlib.contextmanager
def _numpy_global_seed(seed: int | None) -> Iterator[None]:
    if seed is None:
        yield
        return
    state = np.random.get_state()
    np.random.seed(int(seed) % (2**32))
    try:
        yield
    finally:
        np.random.set_state(state)


def seeded_reset(env, seed: int | None) -> dict[str, np.ndarray]:
    """``env.reset()`` with numpy's global generator seeded by ``seed`` (restored afterwards).

    robosuite 1.5.1's placement samplers and robot initialisation noise call ``np.random``
    directly, so this is what makes a seed reproduce the initial object placement. ``None``:
    an unseeded reset. Returns robosuite's observation dict, read a second time: on the reset
    pass, robosuite 1.5.1 computes PickPlace's and NutAssembly's object observables before the
    gripper pose they depend on is in its cache, so its own reset dict has an all-zero
    ``object-state`` for Can and Square.

    Example:
        >>> obs = seeded_reset(env, 3)  # doctest: +SKIP
    """
    with _numpy_global_seed(seed):
        env.reset()
    return env._get_observations(force_update=True)


def task_object(env):
    """The task's manipulated robosuite ``MujocoObject`` (cube / can / square nut / box).

    Example:
        >>> task_object(make_robosuite("lift")).name  # doctest: +SKIP
        'cube'
    """
    name = type(env).__name__
    if name == "Lift":
        return env.cube
    if name == "PickPlaceCan":
        return env.objects[env.object_id]
    if name == "NutAssemblySquare":
        return env.nuts[env.nut_id]
    if name == "Tilt":
        return env.box
    if name == "MoveT":
        return env.tblock
    raise ValueError(
        f"unsupported robosuite environment {name}; supported: {sorted(TASKS.values())}"
    )


def object_body_name(env) -> str:
    """MuJoCo name of the task object's root body (its pose is the object pose).

    Example:
        >>> object_body_name(make_robosuite("can"))  # doctest: +SKIP
        'Can_main'
    """
    return task_object(env).root_body


def object_body_id(env) -> int:
    """MuJoCo body id of :func:`object_body_name`.

    Example:
        >>> object_body_id(make_robosuite("can")) > 0  # doctest: +SKIP
        True
    """
    return int(env.sim.model._model.body(object_body_name(env)).id)


def object_geom_ids(env) -> np.ndarray:
    """Ids of the task object's collision geoms (``obj.contact_geoms``), int array.

    Example:
        >>> len(object_geom_ids(make_robosuite("lift")))  # doctest: +SKIP
        1
    """
    m = env.sim.model._model
    return np.array([m.geom(n).id for n in task_object(env).contact_geoms], dtype=np.int64)


def object_pose(env) -> np.ndarray:
    """Object pose ``(7,)`` = position (m, world) + quaternion xyzw (root body to world).

    Example:
        >>> object_pose(make_robosuite("lift")).shape  # doctest: +SKIP
        (7,)
    """
    d = env.sim.data._data
    b = object_body_id(env)
    w, x, y, z = d.xquat[b]
    return np.array([*d.xpos[b], x, y, z, w], dtype=np.float64)


def eef_pose(env) -> np.ndarray:
    """Grip-site pose ``(7,)`` = position (m, world) + quaternion xyzw.

    This is the frame the OSC_POSE controller tracks (``robot0_eef_pos`` and
    ``robot0_eef_quat_site`` in robosuite 1.5.1; robosuite's ``robot0_eef_quat`` is the hand
    *body*'s orientation, a fixed rotation away).

    Example:
        >>> eef_pose(make_robosuite("lift")).shape  # doctest: +SKIP
        (7,)
    """
    from torchrl_hdp.envs.rotation import matrix_to_quat

    d = env.sim.data._data
    sid = env.robots[0].eef_site_id["right"]
    return np.concatenate([d.site_xpos[sid], matrix_to_quat(d.site_xmat[sid].reshape(3, 3))])


def finger_geom_ids(env, *, pads_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Geom ids of the (left, right) Panda fingers: the fingertip pads, or the whole fingers.

    Example:
        >>> left, right = finger_geom_ids(make_robosuite("lift"))  # doctest: +SKIP
    """
    m = env.sim.model._model
    geoms = env.robots[0].gripper["right"].important_geoms
    suffix = "fingerpad" if pads_only else "finger"
    out = []
    for side in ("left", "right"):
        out.append(np.array([m.geom(n).id for n in geoms[f"{side}_{suffix}"]], dtype=np.int64))
    return out[0], out[1]


def contact_geom_ids(env) -> tuple[np.ndarray, np.ndarray]:
    """The (left, right) finger geoms whose touches count as the finger's contact.

    The fingertip pads on Lift / Can / Square (grasps close the pads on the object); on Tilt the
    whole fingers: its demonstrator pushes, tilts and pinches with the fingers' sides and tips,
    and its pads touch the box only by chance (Move-T too: its pushes use the fingers' outer
    faces). Finger *positions* stay the pads' centres.

    Example:
        >>> left, right = contact_geom_ids(make_robosuite("tilt"))  # doctest: +SKIP
    """
    from .tilt import Tilt

    whole = isinstance(env, Tilt) or type(env).__name__ == "MoveT"
    return finger_geom_ids(env, pads_only=not whole)


def finger_positions(env) -> np.ndarray:
    """Fingertip pad centres ``(2, 3)``, (left, right), world frame, metres.

    The centre of each finger's pad collision geom (``gripper0_right_finger{1,2}_pad_collision``).

    Example:
        >>> finger_positions(make_robosuite("lift")).shape  # doctest: +SKIP
        (2, 3)
    """
    d = env.sim.data._data
    left, right = finger_geom_ids(env)
    return np.stack([d.geom_xpos[left].mean(0), d.geom_xpos[right].mean(0)])


def finger_contacts(env, *, pads_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Per-finger contact with the task object, from MuJoCo's contact list.

    A finger is in contact when MuJoCo's current contact list (``data.contact[:ncon]``) holds a
    pair of one of its geoms (the pad, or the whole finger with ``pads_only=False``) and one of
    the object's collision geoms. Returns ``flags`` (2,) bool (left, right) and ``points`` (2, 3):
    the mean contact position of that finger's pairs, world frame, metres; 0 when not in contact.

    Example:
        >>> flags, points = finger_contacts(make_robosuite("lift"))  # doctest: +SKIP
        >>> flags.tolist()  # doctest: +SKIP
        [False, False]
    """
    fingers = finger_geom_ids(env, pads_only=pads_only)
    return contacts_from_data(env.sim.data._data, fingers, object_geom_ids(env))


def contacts_from_data(
    data, finger_geoms: tuple[np.ndarray, ...], object_geoms: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`finger_contacts` on a raw ``mujoco.MjData`` with the geom ids already looked up.

    ``finger_geoms`` holds one id array per finger; returns ``flags (F,)`` and ``points (F, 3)``.

    Example:
        >>> fingers = finger_geom_ids(env)  # doctest: +SKIP
        >>> d, obj = env.sim.data._data, object_geom_ids(env)  # doctest: +SKIP
        >>> flags, points = contacts_from_data(d, fingers, obj)  # doctest: +SKIP
    """
    nf = len(finger_geoms)
    flags = np.zeros(nf, dtype=bool)
    points = np.zeros((nf, 3), dtype=np.float64)
    ncon = int(data.ncon)
    if ncon == 0:
        return flags, points
    g1, g2 = data.contact.geom1[:ncon], data.contact.geom2[:ncon]
    obj1, obj2 = np.isin(g1, object_geoms), np.isin(g2, object_geoms)
    if not (obj1.any() or obj2.any()):
        return flags, points
    pos = data.contact.pos[:ncon]
    for i, fg in enumerate(finger_geoms):
        hit = (np.isin(g1, fg) & obj2) | (np.isin(g2, fg) & obj1)
        if hit.any():
            flags[i] = True
            points[i] = pos[hit].mean(0)
    return flags, points
