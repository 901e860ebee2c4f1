"""Rerun (rerun-sdk 0.41) recordings of Push-T rollouts and of training curves.

Each function writes one ``.rrd`` file through its own :class:`rerun.RecordingStream` (never the
global one, so several can be written at once from threads or processes), atomically: the data
goes to a temporary file next to the target, which is renamed onto it once complete. Open a file
with ``rerun FILE.rrd``; check one with ``rerun rrd verify FILE.rrd``.

Entity paths of a rollout recording (:func:`log_pusht_rollout`), world coordinates = Push-T
pixels (x right, y down, as the env renders):

==========================  ================  ==================================================
entity                      archetype         what
==========================  ================  ==================================================
``world/workspace``         LineStrips2D      the 512 x 512 workspace outline (static)
``world/goal``              LineStrips2D      the goal T's two pieces (static)
``world/block``             LineStrips2D      the T at each step
``world/agent``             Points2D          the agent, radius 15
``world/trail``             LineStrips2D      the agent's path so far
``world/action``            Points2D          the target position sent at this step
``world/contact/guider``    Points2D          the Guider's predicted objective contact (per plan)
``world/contact/objective`` Points2D          the objective contact the Actor used (per plan;
                                              differs from the Guider's when prompted)
``world/plan/predicted``    LineStrips2D +    the Actor's whole predicted chunk, T_p points
                            Points2D          (``world/plan/predicted/points``), per plan
``world/plan/executed``     Points2D          the T_a actions of it that are executed
``world/prompt``            Points2D          a human prompt (when the rollout has one)
``metrics/reward``          Scalars           reward received for this step's action
``metrics/coverage``        Scalars           coverage after this step's action
``metrics/replanned``       Scalars           1 on the steps where a fresh plan was made
==========================  ================  ==================================================

Everything but the static entities is on the ``step`` sequence timeline, one row per env step
``0 … T-1``. Step ``t`` shows the state the policy observed (``agent_pos``/``block_pose`` at
``t``), the plan in force at ``t`` and the reward/coverage that followed (``("next", …)``).
Per-plan entities are logged on the steps where a fresh plan was made (the ``replanned`` flag
written by :class:`~torchrl_hdp.modules.policy.ChunkExecutor`, else ``counter == 1``,
else every ``T_a`` steps) and persist in the viewer until the next plan.

Training curves (:func:`log_training_curves`): one ``curves/<name>`` ``Scalars`` entity per
scalar CSV (``curves/loss_actor``, ``curves/eval/score``, …), on the same ``step`` timeline
(gradient steps).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from tensordict import TensorDictBase

from ..distributed import is_main
from ._io import atomic_path, episode_length, plan_steps, read_scalar_csvs, to_numpy
from ._pusht import AGENT_RADIUS, GOAL_POSE, WORKSPACE, contact_points, default_block_polygons

__all__ = ["ENTITY_PATHS", "log_pusht_rollout", "log_training_curves"]

ENTITY_PATHS: dict[str, str] = {
    "workspace": "world/workspace",
    "goal": "world/goal",
    "block": "world/block",
    "agent": "world/agent",
    "trail": "world/trail",
    "action": "world/action",
    "guider_contact": "world/contact/guider",
    "objective_contact": "world/contact/objective",
    "plan_predicted": "world/plan/predicted",
    "plan_executed": "world/plan/executed",
    "prompt": "world/prompt",
    "reward": "metrics/reward",
    "coverage": "metrics/coverage",
    "replanned": "metrics/replanned",
}

_COLOURS: dict[str, tuple[int, int, int]] = {
    "workspace": (90, 90, 90),
    "goal": (60, 170, 60),
    "block": (120, 130, 160),
    "agent": (65, 105, 225),
    "trail": (140, 170, 240),
    "action": (230, 40, 40),
    "guider_contact": (0, 190, 210),
    "objective_contact": (255, 140, 0),
    "plan_predicted": (170, 110, 210),
    "plan_executed": (200, 0, 120),
    "prompt": (255, 0, 255),
}


def _closed(poly: Any) -> np.ndarray:
    p = np.asarray(poly, dtype=np.float32).reshape(-1, 2)
    return np.concatenate([p, p[:1]], axis=0)


def _episode(rollout_td: TensorDictBase, episode: int) -> TensorDictBase:
    if rollout_td.batch_dims == 2:
        return rollout_td[episode]
    if rollout_td.batch_dims == 1:
        return rollout_td
    raise ValueError(
        f"expected a rollout TensorDict of shape [n_envs, T] or [T], got {tuple(rollout_td.shape)}"
    )


def _read_episode(
    rollout_td: TensorDictBase, episode: int, stop_at_done: bool
) -> tuple[TensorDictBase, int, set, Callable[[Any], np.ndarray | None]]:
    """One episode of a rollout, its length ``T`` (see ``stop_at_done``), its keys and
    ``opt(key)``: the entry's first ``T`` steps as numpy, ``None`` where the rollout lacks it."""
    ep = _episode(rollout_td, episode)
    T = episode_length(ep, stop_at_done)
    keys = set(ep.keys(True))

    def opt(key: Any) -> np.ndarray | None:
        return to_numpy(ep.get(key)[:T]) if key in keys else None

    return ep, T, keys, opt


def _policy_outputs(ep: TensorDictBase, opt: Callable, T: int, T_o: int, T_a: int) -> tuple:
    """``(action, plan, executed chunk, Guider's contact, objective contact, plan steps)`` of an
    episode (``None`` where missing); without ``action_chunk`` the executed chunk is
    ``plan[T_o-1 : T_o-1+T_a]``."""
    action, plan, chunk = opt("action"), opt("action_plan"), opt("action_chunk")
    if chunk is None and plan is not None:
        chunk = plan[:, T_o - 1:T_o - 1 + T_a]
    return (action, plan, chunk, opt("guider_contact"), opt("objective_contact"),
            plan_steps(ep, T, T_a))  # fmt: skip


def _recording(application_id: str, recording_id: str | None) -> rr.RecordingStream:
    return rr.RecordingStream(
        application_id,
        recording_id=recording_id,
        make_default=False,
        make_thread_default=False,
        send_properties=True,
    )


def _finish(rec: rr.RecordingStream) -> None:
    rec.flush()
    rec.disconnect()


@contextmanager
def _rrd_file(
    path: str | os.PathLike, application_id: str, recording_id: str | None,
    blueprint: rrb.Blueprint,
) -> Iterator[rr.RecordingStream]:
    """A recording saved to ``path`` atomically, flushed and closed even if logging fails.

    Under ``torchrun`` only rank 0 writes the file (the others log into a disabled recording).
    """
    if not is_main():
        yield rr.RecordingStream(application_id, recording_id=recording_id,
                                 default_enabled=False)
        return
    with atomic_path(path, suffix=".rrd") as tmp:
        rec = _recording(application_id, recording_id)
        rec.save(tmp, default_blueprint=blueprint)
        try:
            yield rec
        finally:
            _finish(rec)


def _scene_and_metrics(scene: rrb.View, metrics_name: str) -> rrb.Blueprint:
    """The rollout layout: the scene (``world``) beside the time series (``metrics``)."""
    return rrb.Blueprint(
        rrb.Horizontal(scene, rrb.TimeSeriesView(origin="metrics", name=metrics_name),
                       column_shares=[3, 2]),
        collapse_panels=True,
    )


def log_pusht_rollout(
    rollout_td: TensorDictBase,
    path: str | os.PathLike,
    *,
    episode: int = 0,
    block_polygons_fn: Callable[[Sequence[float]], Sequence[Any]] | None = None,
    goal_pose: Sequence[float] = GOAL_POSE,
    T_o: int = 2,
    T_a: int = 8,
    stop_at_done: bool = True,
    application_id: str = "torchrl_hdp",
    recording_id: str | None = None,
) -> Path:
    """Write one Push-T episode of a rollout to a ``.rrd`` file (entities: module docstring).

    Args:
        rollout_td: an ``env.rollout(...)`` TensorDict, shape ``[n_envs, T]`` or ``[T]``, with
            ``agent_pos``, ``block_pose`` and ``("next", "reward" | "coverage")``; optionally
            ``action``, ``action_plan``, ``action_chunk``, ``guider_contact``,
            ``objective_contact`` (``[x, y, flag]``), ``prompt``, ``replanned``/``counter``
            (a rollout of ``policy.multistep()`` carries the planner's outputs, e.g.
            ``evaluate(..., return_rollouts=True)["rollouts"]``). Missing optional entries
            are skipped.
        path: the ``.rrd`` file to write (folders are created; written atomically).
        episode: which env of a batched rollout.
        block_polygons_fn: ``pose -> [polygon (K, 2), ...]`` in world coordinates; default
            Push-T's T (``torchrl_hdp.envs.pusht_sim.block_polygons``, =
            ``PushTEnv.block_polygons``).
        goal_pose: the goal's pose (Push-T: ``(256, 256, pi/4)``).
        T_o, T_a: horizons, used only when ``action_chunk`` is missing (executed =
            ``action_plan[T_o-1 : T_o-1+T_a]``) and to place plans when the rollout has no
            ``replanned``/``counter`` entry.
        stop_at_done: log only up to the first ``done`` (the episode the paper scores; envs
            auto-reset after it); ``False`` logs all ``T`` steps.
        application_id, recording_id: rerun's ids (recording id: random by default).

    Returns the path written.

    Example:
        >>> import tempfile, pathlib
        >>> from torchrl_hdp.envs.pusht import PushTEnv
        >>> td = PushTEnv(seed=0).rollout(5)
        >>> out = log_pusht_rollout(td, pathlib.Path(tempfile.mkdtemp()) / "ep0.rrd")
        >>> out.suffix, out.stat().st_size > 0
        ('.rrd', True)
    """
    polys = block_polygons_fn or default_block_polygons
    ep, T, keys, opt = _read_episode(rollout_td, episode, stop_at_done)
    missing = [k for k in ("agent_pos", "block_pose") if k not in keys]
    if missing:
        raise KeyError(
            f"log_pusht_rollout: the rollout lacks {missing} (has {sorted(map(str, keys))})"
        )
    agent = to_numpy(ep.get("agent_pos")[:T].reshape(T, 2))
    block = to_numpy(ep.get("block_pose")[:T].reshape(T, 3))
    reward, coverage, prompt = opt(("next", "reward")), opt(("next", "coverage")), opt("prompt")
    action, plan, chunk, g_contact, o_contact, plan_steps = _policy_outputs(ep, opt, T, T_o, T_a)

    E, C = ENTITY_PATHS, _COLOURS
    blueprint = _scene_and_metrics(rrb.Spatial2DView(origin="world", name="Push-T"),
                                   "reward / coverage")
    with _rrd_file(path, application_id, recording_id, blueprint) as rec:
        ws = WORKSPACE
        rec.log(E["workspace"], rr.LineStrips2D(
            [[[0, 0], [ws, 0], [ws, ws], [0, ws], [0, 0]]], colors=[C["workspace"]]),
            static=True)
        rec.log(E["goal"], rr.LineStrips2D(
            [_closed(p) for p in polys(goal_pose)], colors=[C["goal"]], radii=1.5,
            labels=["goal"]), static=True)
        for name, colour in (("reward", (230, 160, 20)), ("coverage", (60, 170, 60))):
            rec.log(E[name], rr.SeriesLines(colors=[colour], names=[name]), static=True)
        for t in range(T):
            rec.set_time("step", sequence=t)
            rec.log(E["block"], rr.LineStrips2D(
                [_closed(p) for p in polys(block[t].tolist())], colors=[C["block"]],
                radii=1.5))
            rec.log(E["agent"], rr.Points2D(
                agent[t:t + 1], radii=AGENT_RADIUS, colors=[C["agent"]]))
            rec.log(E["trail"], rr.LineStrips2D(
                [agent[:t + 1]], colors=[C["trail"]], radii=1.0))
            if action is not None and np.isfinite(action[t]).all():
                rec.log(E["action"], rr.Points2D(
                    action[t].reshape(1, 2), radii=3.0, colors=[C["action"]]))
            if plan_steps[t]:
                _log_plan(rec, t, plan, chunk, g_contact, o_contact)
            if prompt is not None and np.isfinite(prompt[t]).all():
                rec.log(E["prompt"], rr.Points2D(
                    prompt[t].reshape(-1, prompt.shape[-1])[:, :2], radii=8.0,
                    colors=[C["prompt"]], labels=["prompt"]))
            if reward is not None:
                rec.log(E["reward"], rr.Scalars(float(reward[t].reshape(-1)[0])))
            if coverage is not None:
                rec.log(E["coverage"], rr.Scalars(float(coverage[t].reshape(-1)[0])))
            rec.log(E["replanned"], rr.Scalars(float(plan_steps[t])))
    return Path(path)


def _log_plan(
    rec: rr.RecordingStream, t: int, plan: np.ndarray | None, chunk: np.ndarray | None,
    g_contact: np.ndarray | None, o_contact: np.ndarray | None,
) -> None:
    E, C = ENTITY_PATHS, _COLOURS
    _log_contacts(rec, E, C, rr.Points2D, contact_points, t,
                  {"guider_contact": (g_contact, 9.0), "objective_contact": (o_contact, 6.0)})
    if plan is not None and np.isfinite(plan[t]).all():
        pts = plan[t].reshape(-1, 2)
        rec.log(E["plan_predicted"], rr.LineStrips2D([pts], colors=[C["plan_predicted"]],
                                                     radii=1.0))
        rec.log(E["plan_predicted"] + "/points", rr.Points2D(
            pts, radii=2.5, colors=[C["plan_predicted"]]))
    if chunk is not None and np.isfinite(chunk[t]).all():
        rec.log(E["plan_executed"], rr.Points2D(
            chunk[t].reshape(-1, 2), radii=4.0, colors=[C["plan_executed"]]))


def _log_contacts(
    rec: rr.RecordingStream, E: dict[str, str], C: dict[str, tuple[int, int, int]],
    points_type: Callable, points_of: Callable[[np.ndarray], np.ndarray], t: int,
    contacts: dict[str, tuple[np.ndarray | None, float]],
) -> None:
    """Log step ``t`` of each ``name: (contacts, radius)`` as ``points_type`` points (``points_of``
    a contact: its flagged fingers), labelled by the name's first word; a contact without
    flagged fingers clears its entity, a missing one (``None``) is skipped."""
    for name, (contact, radius) in contacts.items():
        if contact is None:
            continue
        pts = points_of(contact[t])
        if len(pts):
            rec.log(E[name], points_type(pts, radii=radius, colors=[C[name]],
                                         labels=[name.split("_")[0]] * len(pts)))
        else:
            rec.log(E[name], rr.Clear(recursive=False))


def log_training_curves(
    csv_dir: str | os.PathLike,
    path: str | os.PathLike,
    *,
    application_id: str = "torchrl_hdp",
    recording_id: str | None = None,
    prefix: str = "curves",
) -> Path:
    """Write every scalar CSV of a run (TorchRL ``CSVLogger``) to a ``.rrd`` file.

    Each CSV ``<name>.csv`` (lines ``step,value``; see
    :func:`~torchrl_hdp.viz._io.read_scalar_csvs`) becomes the ``Scalars`` entity
    ``<prefix>/<name>`` on the ``step`` timeline, sent as columns (one chunk per curve).
    ``csv_dir`` is the run's ``logs/hdp/scalars`` folder or any folder above it. Raises
    ``FileNotFoundError`` when no CSV is found.

    Example:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (d / "loss_actor.csv").write_text("0,1.0\\n10,0.5\\n")
        >>> log_training_curves(d, d / "curves.rrd").name
        'curves.rrd'
    """
    curves = read_scalar_csvs(csv_dir)
    if not curves:
        raise FileNotFoundError(f"no scalar CSV under {csv_dir}")
    blueprint = rrb.Blueprint(rrb.TimeSeriesView(origin=prefix, name="training curves"),
                              collapse_panels=True)
    with _rrd_file(path, application_id, recording_id, blueprint) as rec:
        for name, (steps, values) in curves.items():
            entity = f"{prefix}/{name}"
            rec.log(entity, rr.SeriesLines(names=[name]), static=True)
            rec.send_columns(
                entity,
                indexes=[rr.TimeColumn("step", sequence=steps)],
                columns=rr.Scalars.columns(scalars=values),
            )
    return Path(path)
