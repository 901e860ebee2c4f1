"""A robomimic HDF5 file as a native HDP dataset, labelled by replaying its MuJoCo states.

A robomimic demo stores ``states`` (the flattened MuJoCo state before each action), ``actions``
and low-dim ``obs``, but none of what HDP trains on: the fingertip pads, which of them touch the
object, where, and the object's point cloud. :func:`label_robomimic_demo` sets each stored state
in a :class:`~torchrl_hdp.envs.robosuite.RobosuiteEnv` (``set_state``: kinematics and the contact
list recomputed with ``mj_forward``, no dynamics) and reads them back;
:func:`convert_robomimic_hdf5` writes the whole file as a native dataset (it needs both the
simulator and the dataset writer, so it lives in ``apps``, above ``envs`` and ``data``);
``recipes/robomimic_import.py`` is its command line, and the folder it writes is what
``recipes/robomimic.py`` trains on (``data.root=<folder>``), with the per-step keys of the
scripted datasets (:mod:`torchrl_hdp.experts.collect`).

Actions become absolute world-frame targets (the paper's and Diffusion Policy's ``*_abs``
representation): an absolute file (robosuite ``input_type="absolute"``, robomimic's
``control_delta: false``) is taken as it is; a delta file (robomimic's default) is converted the
way robosuite's OSC_POSE interprets a delta in its ``"achieved"`` goal mode, from the state it was
given in: position target ``p + R_b s_p`` and orientation target ``R_b exp(s_r) R_b^T R`` with
``(p, R)`` the grip site pose, ``R_b`` the arm base frame (site ``robot0_right_center``) and
``s = clip(a, -1, 1) * output_max`` (5 cm, 0.5 rad by default).

The task and the action type are read from the file's ``data.attrs["env_args"]`` (robomimic's
layout) unless given. A state vector of another size than this robosuite version's model raises
naming the demo and both sizes (robomimic files recorded with other object sets do not replay).
Lift's cube size is drawn by robosuite when the model is built, so a Lift file replays against
this process's cube (robomimic's per-demo ``model_file`` is not loaded): its contact labels can
be off by the size difference (about 1 mm); Can and Square have fixed geometry.

Example:
    >>> from torchrl_hdp.apps.robomimic_convert import delta_to_absolute
    >>> import numpy as np
    >>> eef = np.array([0.1, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])       # position, quaternion xyzw
    >>> a = delta_to_absolute(np.array([1.0, 0, 0, 0, 0, 0, -1]), eef, np.eye(3))
    >>> np.round(a, 3).tolist()
    [0.15, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0]
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from torchrl_hdp._io import atomic_path
from torchrl_hdp.envs.rotation import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    quat_to_matrix,
    robosuite_to_action10,
)

__all__ = [
    "DELTA_OUTPUT_MAX",
    "KEYS",
    "TASK_OF_ENV",
    "check_hdf5",
    "convert_robomimic_hdf5",
    "delta_to_absolute",
    "label_robomimic_demo",
    "read_env_args",
]

#: robosuite's default OSC_POSE delta scaling (default_panda.json ``output_max``): +-5 cm, +-0.5 rad
DELTA_OUTPUT_MAX = (0.05, 0.05, 0.05, 0.5, 0.5, 0.5)
#: the per-step keys written (the scripted datasets' keys, less the demonstrator's own)
KEYS = ("observation", "eef_pose", "gripper_qpos", "object_pose", "object_state", "fingers",
        "in_contact", "contact_point", "action", "action10", "success")
#: robomimic env names and the task each one is here
TASK_OF_ENV = {"Lift": "lift", "PickPlaceCan": "can", "NutAssemblySquare": "square"}


def delta_to_absolute(
    action: np.ndarray,
    eef_pose: np.ndarray,
    base_rotation: np.ndarray,
    output_max: Sequence[float] = DELTA_OUTPUT_MAX,
) -> np.ndarray:
    """robosuite's 7-D delta OSC_POSE action -> the absolute world-frame action it targets.

    ``action`` is ``[dx, dy, dz, ax, ay, az, gripper]`` in [-1, 1] (base frame), ``eef_pose`` the
    grip site's world position + quaternion xyzw at the state the action was given in,
    ``base_rotation`` the arm base frame's world rotation (3, 3). Returns ``[x, y, z, rotvec (3),
    gripper]``: what robosuite's controller in ``"achieved"`` mode sets as its goal (the gripper
    entry is passed through).

    Example:
        >>> eef = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
        >>> a = delta_to_absolute(np.array([0, 0, 0, 0, 0, 1.0, 1]), eef, np.eye(3))
        >>> np.round(a[3:6], 3).tolist()     # 0.5 rad about z
        [0.0, 0.0, 0.5]
    """
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (7,):
        raise ValueError(f"a robosuite delta action has 7 entries, got shape {a.shape}")
    s = np.clip(a[:6], -1.0, 1.0) * np.asarray(output_max, dtype=np.float64)
    rb = np.asarray(base_rotation, dtype=np.float64)
    pos = eef_pose[:3] + rb @ s[:3]
    r = np.asarray(quat_to_matrix(np.asarray(eef_pose[3:7], dtype=np.float64)))
    goal = rb @ np.asarray(axis_angle_to_matrix(s[3:6])) @ rb.T @ r
    return np.concatenate([pos, np.asarray(matrix_to_axis_angle(goal)), a[6:7]])


def check_hdf5(path: str | os.PathLike) -> None:
    """``FileNotFoundError`` / ``ValueError`` naming ``path`` unless it is a readable HDF5 file.

    Example:
        >>> check_hdf5("nope.hdf5")
        Traceback (most recent call last):
        ...
        FileNotFoundError: nope.hdf5: no such file (expected a robomimic HDF5 file)
    """
    import h5py

    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file (expected a robomimic HDF5 file)")
    if not h5py.is_hdf5(path):
        raise ValueError(f"{path}: not an HDF5 file (expected a robomimic HDF5 file with "
                         f"data/demo_i/{{states, actions, obs}})")


def read_env_args(path: str | os.PathLike) -> dict[str, Any]:
    """``{"task", "absolute", "env_name", "robots"}`` from a robomimic file's ``env_args``.

    Understands robosuite <= 1.4 controller configs (``control_delta``) and 1.5's composite ones
    (``body_parts.right.input_type``). Missing or unreadable ``env_args`` gives ``None`` values.

    Example:
        >>> import tempfile, h5py, json
        >>> p = tempfile.mkdtemp() + "/d.hdf5"
        >>> with h5py.File(p, "w") as f:
        ...     f.create_group("data").attrs["env_args"] = json.dumps({"env_name": "PickPlaceCan",
        ...         "env_kwargs": {"controller_configs": {"control_delta": False}}})
        >>> read_env_args(p)["task"], read_env_args(p)["absolute"]
        ('can', True)
    """
    import h5py

    out: dict[str, Any] = {"task": None, "absolute": None, "env_name": None, "robots": None}
    check_hdf5(path)
    with h5py.File(path, "r") as f:
        raw = f["data"].attrs.get("env_args") if "data" in f else None
    if raw is None:
        return out
    try:
        args = json.loads(raw)
    except (TypeError, json.JSONDecodeError):
        return out
    kwargs = args.get("env_kwargs", {})
    out["env_name"] = args.get("env_name")
    out["task"] = TASK_OF_ENV.get(out["env_name"])
    robots = kwargs.get("robots")
    out["robots"] = [robots] if isinstance(robots, str) else robots
    ctrl = kwargs.get("controller_configs") or {}
    if "control_delta" in ctrl:
        out["absolute"] = not bool(ctrl["control_delta"])
    else:
        arm = ctrl.get("body_parts", {}).get("right", {})
        if "input_type" in arm:
            out["absolute"] = arm["input_type"] == "absolute"
    return out


def _base_rotation(env) -> np.ndarray:
    """The arm base frame's world rotation (the Panda's base is welded: the same in every state)."""
    sim = env.robosuite_env.sim
    sid = sim.model.site_name2id("robot0_right_center")  # robosuite's arm base frame site
    return np.array(sim.data.site_xmat[sid]).reshape(3, 3)


def label_robomimic_demo(
    env, states: np.ndarray, actions: np.ndarray, *, absolute: bool, demo: str = "demo",
    final_success: bool | None = None,
) -> dict[str, np.ndarray]:
    """HDP's per-step keys for one demo, from its stored states (see the module docstring).

    ``env`` is a ``RobosuiteEnv`` of the demo's task (``point_cloud=False`` is enough). Step ``t``
    holds the observation of ``states[t]``, the absolute action (``action`` 7-D and ``action10``)
    and ``success`` = robosuite's success check at ``states[t + 1]`` (the last step:
    ``final_success``, else the check at the last state). Float arrays are float32.

    Example:
        >>> from torchrl_hdp.envs.robosuite import RobosuiteEnv  # doctest: +SKIP
        >>> env = RobosuiteEnv("lift", seed=0, point_cloud=False); _ = env.reset()  # doctest: +SKIP
        >>> s = env.get_state()[None]; a = np.zeros((1, 7))  # doctest: +SKIP
        >>> label_robomimic_demo(env, s, a, absolute=False)["fingers"].shape  # doctest: +SKIP
        (1, 2, 3)
    """
    states = np.asarray(states, dtype=np.float64)
    actions = np.asarray(actions, dtype=np.float64)
    sim = env.robosuite_env.sim
    n_state = 1 + sim.model.nq + sim.model.nv
    if states.ndim != 2 or states.shape[1] != n_state:
        raise ValueError(
            f"{demo}: 'states' has shape {states.shape}; this robosuite {env.task!r} model needs "
            f"(T, {n_state}) [time, qpos ({sim.model.nq}), qvel ({sim.model.nv})] (a file recorded "
            "with another robosuite model or object set does not replay)"
        )
    if actions.shape != (len(states), 7):
        raise ValueError(f"{demo}: 'actions' has shape {actions.shape}, expected "
                         f"({len(states)}, 7) (robosuite OSC_POSE: position 3, rotation 3, "
                         "gripper 1)")
    base = None if absolute else _base_rotation(env)
    rows: dict[str, list] = {k: [] for k in KEYS if k != "action10"}
    for t in range(len(states)):
        td = env.set_state(states[t])
        for key in ("observation", "eef_pose", "gripper_qpos", "object_pose", "object_state",
                    "fingers", "in_contact", "contact_point"):
            rows[key].append(td[key].numpy())
        if t > 0:
            rows["success"].append(bool(td["success"].item()))
        a = actions[t]
        if not absolute:
            a = delta_to_absolute(a, td["eef_pose"].numpy().astype(np.float64), base)
        rows["action"].append(a)
    last = bool(env.robosuite_env._check_success()) if final_success is None else final_success
    rows["success"].append(last)
    out = {}
    for k, v in rows.items():
        arr = np.asarray(v)
        out[k] = arr.astype(np.float32) if arr.dtype == np.float64 else arr
    # one batched conversion for the whole demo
    out["action10"] = np.asarray(robosuite_to_action10(np.asarray(rows["action"]))).astype(
        np.float32)
    return out


def convert_robomimic_hdf5(
    path: str | os.PathLike,
    root: str | os.PathLike,
    *,
    task: str | None = None,
    absolute: bool | None = None,
    mode: str = "proficient",
    n_demos: int | None = None,
    n_points: int = 1024,
    log: Callable[[str], None] | None = print,
) -> dict[str, Any]:
    """Write a robomimic HDF5 file as a native HDP dataset in ``root``; returns its ``meta``.

    ``task`` / ``absolute`` default to what the file's ``env_args`` say (an error names what is
    missing). ``mode`` (``"proficient"`` for ph files, ``"multi_human"`` for mh) is recorded so
    ``recipes/robomimic.py dataset=ph|mh data.root=<root>`` accepts the folder. Episodes are
    written atomically; demos already in ``root`` are skipped, so an interrupted conversion
    resumes. ``root/object_points.npy`` holds ``n_points`` points on the object (object frame).

    Example (a file whose ``env_args`` name no task, and no ``task=`` given):
        >>> import tempfile, h5py, numpy as np
        >>> src = tempfile.mkdtemp() + "/demo.hdf5"
        >>> with h5py.File(src, "w") as f:
        ...     f["data/demo_0/actions"] = np.zeros((1, 7))
        >>> convert_robomimic_hdf5(src, tempfile.mkdtemp(), log=None)
        Traceback (most recent call last):
        ...
        ValueError: ...: env_args names env None, not one of [...]; pass task='lift'|'can'|'square'
    """
    from torchrl_hdp.data import import_robomimic_hdf5, write_episode, write_meta
    from torchrl_hdp.data.importers import robomimic_demo_names
    from torchrl_hdp.envs.robosuite import RobosuiteEnv
    from torchrl_hdp.envs.robosuite_sim import sample_object_points

    source = str(path)
    check_hdf5(source)
    info = read_env_args(source)
    task = task or info.get("task")
    absolute = info.get("absolute") if absolute is None else absolute
    if task is None:
        raise ValueError(f"{source}: env_args names env {info.get('env_name')!r}, not one of "
                         f"{sorted(TASK_OF_ENV)}; pass task='lift'|'can'|'square'")
    if absolute is None:
        raise ValueError(f"{source}: env_args does not say whether the actions are absolute or "
                         "delta (controller_configs.control_delta); pass absolute=True|False")
    if mode not in ("proficient", "multi_human"):
        raise ValueError(f"mode must be 'proficient' or 'multi_human', got {mode!r}")
    robots = info.get("robots")
    if robots and list(robots) != ["Panda"]:
        raise ValueError(f"{source}: recorded with robots {robots}; only a single Panda replays")
    episodes = import_robomimic_hdf5(source, obs_keys=[], require_states=True)
    names = robomimic_demo_names(source)  # the importer's order
    if n_demos is not None:
        episodes, names = episodes[:n_demos], names[:n_demos]
    root = Path(root)
    env = RobosuiteEnv(task, seed=0, point_cloud=False, raw_action=True)
    env.reset()
    meta = {
        "task": task, "mode": mode, "n_demos": len(episodes), "source": "robomimic_hdf5",
        "source_file": os.path.abspath(source),
        "source_actions": "absolute" if absolute else "delta", "keys": list(KEYS),
        "quat_order": "xyzw", "object_points": "object_points.npy",
        "action": "robosuite OSC_POSE absolute, world frame: pos, axis-angle, gripper (-1 open, "
        "+1 closed)",
    }  # fmt: skip
    write_meta(root, meta)
    if not (root / "object_points.npy").exists():
        points = sample_object_points(env.robosuite_env, n_points, seed=0).astype(np.float32)
        with atomic_path(root / "object_points.npy") as tmp, open(tmp, "wb") as fh:
            np.save(fh, points)
    t0 = time.perf_counter()
    for i, (ep, name) in enumerate(zip(episodes, names)):
        if (root / "episodes" / f"episode_{i:06d}").exists():
            continue
        final = None
        if "dones" in ep.keys():
            final = bool(ep["dones"][-1])
        elif "rewards" in ep.keys():
            final = bool(ep["rewards"][-1] > 0)
        rows = label_robomimic_demo(env, ep["states"].numpy(), ep["action"].numpy(),
                                    absolute=absolute, demo=f"{source}: data/{name}",
                                    final_success=final)
        write_episode(root, i, rows, overwrite=True)
        if log is not None and (i + 1) % 50 == 0:
            log(f"{root}: {i + 1}/{len(episodes)} demos labelled")
    env.close()
    if log is not None:
        log(f"{root}: {len(episodes)} demos from {source} ({time.perf_counter() - t0:.0f} s)")
    return meta
