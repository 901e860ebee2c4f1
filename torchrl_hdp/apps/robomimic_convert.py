"""A robomimic HDF5 file as a native HDP dataset, labelled by replaying its states.

The converter needs the simulator (:mod:`torchrl_hdp.envs.robomimic_replay` labels each stored
state: fingers, contacts, object pose, absolute actions) and the dataset writer
(:mod:`torchrl_hdp.data`), so it sits above both layers; ``recipes/robomimic_import.py`` is its
command line. The written folder is what ``recipes/robomimic.py`` trains on
(``data.root=<folder>``), with the same per-step keys as the scripted datasets of
``recipes/robomimic_dataset.py``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from torchrl_hdp._io import atomic_path
from torchrl_hdp.envs.robomimic_replay import (
    KEYS,
    TASK_OF_ENV,
    check_hdf5,
    label_robomimic_demo,
    read_env_args,
)

__all__ = ["convert_robomimic_hdf5"]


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
