"""Rerun (rerun-sdk 0.41) recordings of robosuite rollouts in 3-D (Lift / Can / Square).

The house style of :mod:`torchrl_hdp.viz.rerun_log`: one :class:`rerun.RecordingStream` per file
(never the global one), written atomically (a temporary file renamed onto the target). Open a
file with ``rerun FILE.rrd``; check one with ``rerun rrd verify FILE.rrd``.

Entity paths of :func:`log_robosuite_rollout` (world frame, metres):

==========================  ================  ==================================================
entity                      archetype         what
==========================  ================  ==================================================
``world/object``            Points3D          the object's point cloud at this step (last frame
                                              of the observation window)
``world/object/frame``      Arrows3D          the object pose's x / y / z axes (5 cm)
``world/fingers``           Points3D          the two fingertip pads, red while touching
``world/eef``               Points3D          the end-effector (grip site)
``world/trail``             LineStrips3D      the end-effector's path so far
``world/action``            Points3D          the target position sent at this step
``world/contact/guider``    Points3D          the Guider's objective contact (per plan)
``world/contact/objective`` Points3D          the contact the Actor used (per plan)
``world/plan/predicted``    LineStrips3D +    the Actor's predicted end-effector trajectory,
                            Points3D          T_p target positions (per plan)
``world/plan/executed``     Points3D          the T_a of them that are executed
``metrics/success``         Scalars           robosuite's success flag after this step
``metrics/reward``          Scalars           reward for this step's action
``metrics/in_contact``      Scalars           fingers touching the object (0, 1, 2)
``metrics/gripper``         Scalars           the gripper command sent (-1 open, +1 closed)
``metrics/replanned``       Scalars           1 on the steps where a fresh plan was made
==========================  ================  ==================================================

Everything is on the ``step`` sequence timeline, one row per env step ``0 … T-1``, up to the
first ``done`` by default (the episode the success rate scores). Contacts are the 8-D layout
``[finger_1 xyz, finger_2 xyz, flag_1, flag_2]``: only flagged fingers are drawn.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from tensordict import TensorDictBase

from ..envs.rotation import quat_to_matrix
from ._io import to_numpy
from .rerun_log import _COLOURS as _COLOURS_2D
from .rerun_log import (
    ENTITY_PATHS,
    _log_contacts,
    _policy_outputs,
    _read_episode,
    _rrd_file,
    _scene_and_metrics,
)

__all__ = ["ENTITY_PATHS_3D", "contact_points_3d", "log_robosuite_rollout"]

ENTITY_PATHS_3D: dict[str, str] = {
    # the same names as the 2-D Push-T recordings where the thing is the same
    **{k: ENTITY_PATHS[k] for k in ("trail", "action", "guider_contact", "objective_contact",
                                    "plan_predicted", "plan_executed", "reward", "replanned")},
    **{k: f"world/{k}" for k in ("object", "fingers", "eef")},
    "object_frame": "world/object/frame",
    **{k: f"metrics/{k}" for k in ("success", "in_contact", "gripper")},
}

#: the 2-D logger's colours for the shared entities (plans, contacts, trail, action) + 3-D ones
_COLOURS: dict[str, tuple[int, int, int]] = {
    **_COLOURS_2D,
    "object": (170, 175, 200),
    "finger": (40, 120, 220),
    "finger_touching": (220, 40, 40),
    "eef": _COLOURS_2D["agent"],
}


def contact_points_3d(contact: np.ndarray, n_fingers: int = 2) -> np.ndarray:
    """Flagged finger positions ``(K, 3)`` of a 3-D contact ``[F x xyz, F flags]``.

    Example:
        >>> c = np.array([0.5, 0.25, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
        >>> contact_points_3d(c).tolist()
        [[0.5, 0.25, 1.0]]
    """
    c = np.asarray(contact, dtype=np.float32).reshape(-1)
    if c.size != 4 * n_fingers:
        raise ValueError(f"a 3-D contact of {n_fingers} fingers has {4 * n_fingers} entries, "
                         f"got {c.size}")
    pts, flags = c[: 3 * n_fingers].reshape(n_fingers, 3), c[3 * n_fingers:]
    return pts[np.isfinite(pts).all(-1) & (flags > 0.5)]


def log_robosuite_rollout(
    rollout_td: TensorDictBase,
    path: str | os.PathLike,
    *,
    episode: int = 0,
    T_o: int = 2,
    T_a: int = 8,
    max_points: int | None = 256,
    stop_at_done: bool = True,
    application_id: str = "torchrl_hdp",
    recording_id: str | None = None,
    static: Mapping[str, Any] | None = None,
    series: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Write one robosuite episode of a rollout to a ``.rrd`` file (entities: module docstring).

    Args:
        rollout_td: an ``env.rollout(...)`` TensorDict of
            :class:`~torchrl_hdp.envs.robosuite.RobosuiteEnv` (shape ``[n_envs, T]`` or
            ``[T]``) with ``fingers`` and ``eef_pose`` (or ``observation``, whose first 3 entries
            of the last frame are the end-effector position); optionally ``point_cloud``
            (``(N, 3)`` or a window ``(T_o, N, 3)``), ``object_pose``, ``in_contact``,
            ``action``, ``action_plan``, ``action_chunk``, ``guider_contact``,
            ``objective_contact``, ``replanned``/``counter`` and ``("next", "reward" |
            "success")`` (e.g. ``evaluate(..., return_rollouts=True)["rollouts"]``: the
            executor keeps the planner's outputs). Missing optional entries are skipped. Actions are
            absolute: their first 3 entries are target positions in the world frame.
        path: the ``.rrd`` file to write (folders are created; written atomically).
        episode: which env of a batched rollout.
        T_o, T_a: horizons, used when ``action_chunk`` is missing (executed =
            ``action_plan[T_o-1 : T_o-1+T_a]``) and to place plans without a ``replanned`` flag.
        max_points: draw at most this many points of the cloud per step (``None``: all).
        stop_at_done: log only up to the first ``done``; ``False`` logs all ``T`` steps.
        application_id, recording_id: rerun's ids (recording id: random by default).
        static: a task's fixed scene, ``entity path -> rerun archetype`` logged once (e.g.
            Move-T's target and end zone).
        series: a task's extra per-step numbers, ``name -> (T,)`` array of this episode, drawn
            as ``metrics/<name>`` (e.g. Move-T's IoU).

    Returns the path written.

    Example:
        >>> import tempfile, pathlib, torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict(fingers=torch.rand(5, 2, 3), eef_pose=torch.rand(5, 7),
        ...                 point_cloud=torch.rand(5, 64, 3), batch_size=[5])
        >>> out = log_robosuite_rollout(td, pathlib.Path(tempfile.mkdtemp()) / "ep.rrd")
        >>> out.suffix, out.stat().st_size > 0
        ('.rrd', True)
    """
    ep, T, keys, opt = _read_episode(rollout_td, episode, stop_at_done)
    if "fingers" not in keys or not ({"eef_pose", "observation"} & keys):
        raise KeyError("log_robosuite_rollout: the rollout needs 'fingers' and 'eef_pose' (or "
                       f"'observation'); it has {sorted(map(str, keys))}")
    fingers = to_numpy(ep.get("fingers")[:T]).reshape(T, -1, 3)
    if "eef_pose" in keys:
        eef = to_numpy(ep.get("eef_pose")[:T])[..., :3].reshape(T, 3)
    else:
        obs = to_numpy(ep.get("observation")[:T])
        eef = (obs[:, -1] if obs.ndim == 3 else obs)[:, :3]
    cloud = opt("point_cloud")
    if cloud is not None:
        cloud = cloud[:, -1] if cloud.ndim == 4 else cloud  # the window's latest frame
        if max_points is not None:
            cloud = cloud[:, :max_points]
    pose = opt("object_pose")
    if pose is not None and pose.ndim == 3:
        pose = pose[:, -1]
    rots = quat_to_matrix(pose[:, 3:7].astype(np.float64)) if pose is not None else None
    flags = opt("in_contact")
    reward, success = opt(("next", "reward")), opt(("next", "success"))
    action, plan, chunk, g_contact, o_contact, plan_steps = _policy_outputs(ep, opt, T, T_o, T_a)

    E, C = ENTITY_PATHS_3D, _COLOURS
    blueprint = _scene_and_metrics(rrb.Spatial3DView(origin="world", name="robosuite"),
                                   "success / contacts")
    with _rrd_file(path, application_id, recording_id, blueprint) as rec:
        for name in ("success", "reward", "in_contact", "gripper", "replanned"):
            rec.log(E[name], rr.SeriesLines(names=[name]), static=True)
        for entity, archetype in (static or {}).items():
            rec.log(entity, archetype, static=True)
        extra = {name: np.asarray(v, dtype=np.float64).reshape(-1)
                 for name, v in (series or {}).items()}
        for name in extra:
            rec.log(f"metrics/{name}", rr.SeriesLines(names=[name]), static=True)
        for t in range(T):
            rec.set_time("step", sequence=t)
            if cloud is not None:
                rec.log(E["object"], rr.Points3D(cloud[t], radii=0.002,
                                                 colors=[C["object"]]))
            if pose is not None:
                rot = rots[t]
                rec.log(E["object_frame"], rr.Arrows3D(
                    origins=np.repeat(pose[t:t + 1, :3], 3, 0), vectors=0.05 * rot.T,
                    colors=[(230, 50, 50), (50, 200, 50), (50, 90, 230)]))
            touching = (flags[t].reshape(-1) > 0.5 if flags is not None
                        else np.zeros(len(fingers[t]), bool))
            rec.log(E["fingers"], rr.Points3D(
                fingers[t], radii=0.008,
                colors=[C["finger_touching"] if f else C["finger"] for f in touching]))
            rec.log(E["eef"], rr.Points3D(eef[t:t + 1], radii=0.01, colors=[C["eef"]]))
            rec.log(E["trail"], rr.LineStrips3D([eef[:t + 1]], radii=0.002,
                                                colors=[C["trail"]]))
            if action is not None and np.isfinite(action[t]).all():
                rec.log(E["action"], rr.Points3D(action[t, :3].reshape(1, 3), radii=0.006,
                                                 colors=[C["action"]]))
                rec.log(E["gripper"], rr.Scalars(float(action[t, -1])))
            if plan_steps[t]:
                _log_plan(rec, t, plan, chunk, g_contact, o_contact, fingers.shape[1])
            if reward is not None:
                rec.log(E["reward"], rr.Scalars(float(reward[t].reshape(-1)[0])))
            if success is not None:
                rec.log(E["success"], rr.Scalars(float(success[t].reshape(-1)[0])))
            rec.log(E["in_contact"], rr.Scalars(float(touching.sum())))
            rec.log(E["replanned"], rr.Scalars(float(plan_steps[t])))
            for name, values in extra.items():
                if t < len(values):
                    rec.log(f"metrics/{name}", rr.Scalars(float(values[t])))
    return Path(path)


def _log_plan(
    rec: rr.RecordingStream, t: int, plan: np.ndarray | None, chunk: np.ndarray | None,
    g_contact: np.ndarray | None, o_contact: np.ndarray | None, n_fingers: int,
) -> None:
    E, C = ENTITY_PATHS_3D, _COLOURS
    _log_contacts(rec, E, C, rr.Points3D, lambda c: contact_points_3d(c, n_fingers), t,
                  {"guider_contact": (g_contact, 0.012), "objective_contact": (o_contact, 0.008)})
    if plan is not None and np.isfinite(plan[t]).all():
        pts = plan[t][:, :3]
        rec.log(E["plan_predicted"], rr.LineStrips3D([pts], radii=0.002,
                                                     colors=[C["plan_predicted"]]))
        rec.log(E["plan_predicted"] + "/points", rr.Points3D(pts, radii=0.004,
                                                             colors=[C["plan_predicted"]]))
    if chunk is not None and np.isfinite(chunk[t]).all():
        rec.log(E["plan_executed"], rr.Points3D(chunk[t][:, :3], radii=0.006,
                                                colors=[C["plan_executed"]]))
