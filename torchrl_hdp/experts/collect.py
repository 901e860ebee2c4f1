"""Demonstration collection: scripted experts run in their simulators, episodes written to disk.

:func:`collect_demos` is the loop every robosuite dataset goes through (Lift, Can, Square and
Tilt): attempt ``k`` runs a fresh expert from the initial state of env seed ``base_seed + k``;
failed attempts (no success within ``max_steps``) are dropped, as robomimic's curators dropped
failed demos; every attempt is logged to ``root/attempts.jsonl`` (seed, success, length, wall
seconds, injected misoperations). Attempts run in order until ``n`` demos succeeded (and at
least ``attempts`` were made); an interrupted run resumes where it stopped (a logged attempt is
never rerun) and every episode is written atomically. :func:`robosuite_demos` fills in the
experts, envs and ``meta.json`` of one task; :func:`pusht_demos` writes Push-T's (one episode
per seed, successful or not: the reference keeps them all).

Per robosuite step (the observation *before* the step's action): ``observation`` (13: eef
position + quaternion xyzw + the two fingertip-pad centres), ``eef_pose`` (7), ``gripper_qpos``
(2), ``object_pose`` (7, xyzw), ``object_state``, ``fingers`` (2, 3), ``in_contact`` (2, bool),
``contact_point`` (2, 3), ``action`` (7: robosuite's absolute pos, axis-angle, gripper),
``action10`` (10: pos, 6-D rotation, gripper), ``success`` (after the action),
``expert_phase``, ``seed``; Tilt adds ``object_size`` (3). The object's cloud is stored once in
the object frame (``root/object_points.npy``, 1024 points), or per episode
(:func:`episode_points_path`) when the object changes shape (Tilt's box).

Move-T (:func:`run_movet_demo`) is recorded on :class:`~torchrl_hdp.envs.movet.MoveTEnv` itself
(``terminate_on_success=False``, so the demonstrator's end-zone hold is in the demo), one mode
per dataset (``push`` | ``grasp``); it adds ``action5`` (the task's ``[x, y, z, yaw, gripper]``),
``iou`` and ``stage1_success`` per step, and its cloud is the pre-built T cloud
(:func:`~torchrl_hdp.envs.movet.t_point_cloud`, the env's 700 points).
"""

from __future__ import annotations

import functools
import math
import multiprocessing as mp
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from torchrl_hdp._io import DirectoryLock, die_with_parent
from torchrl_hdp.data import load_dataset, load_meta, write_episode, write_meta
from torchrl_hdp.data.episodes import remove_incomplete_writes
from torchrl_hdp.experts.collect_loop import N_POINTS, collect_demos, episode_points_path
from torchrl_hdp.experts.collect_record import KEYS, MOVET_KEYS, TILT_KEYS, run_movet_demo

__all__ = ["KEYS", "MODE_SEEDS", "MOVET_KEYS", "N_POINTS", "TASK_MAX_STEPS", "base_seed",
           "collect_demos", "contact_args", "episode_points_path", "make_expert", "pusht_demos",
           "robosuite_demos", "run_movet_demo"]


#: the paper's tasks table: 400 steps (Tilt: 200, Move-T: 800 = envs.movet.MAX_STEPS)
TASK_MAX_STEPS = {"lift": 400, "can": 400, "square": 400, "tilt": 200, "movet": 800}
PER_EPISODE_POINTS = ("tilt",)  # tasks whose object changes shape every episode
# phased-contact thresholds for the 3-D tasks (the paper's table), written to meta.json:
# similarity 2 cm / 10 deg, reach tau_f = 4 mm (a quarter of the 16 mm end-effector)
CONTACT = {"T_r": 8, "R": 10.0, "tau_l": 0.02, "tau_r": math.radians(10.0), "tau_f": 0.004}
TASK_T_R = {"tilt": 2}  # the paper's Tilt row: T_r = 2
#: first env seed of a dataset by mode, plus 1000 x data_seed (all below the test seeds 100000+)
MODE_SEEDS = {"proficient": 0, "multi_human": 20000, "push": 40000, "grasp": 60000}
PUSHT_KEYS = ("observation", "action", "agent_pos", "block_pose", "keypoints", "fingers",
              "in_contact", "contact_point", "object_pose", "coverage", "reward", "seed")


def contact_args(task: str) -> dict:
    """The phased-contact thresholds of a robosuite ``task`` (Tilt's T_r is 2; Move-T's are
    :mod:`torchrl_hdp.envs.movet`'s, with ``final_contact``: the last finger positions are the
    stage-2 objective contact).

    Example:
        >>> contact_args("tilt")["T_r"], contact_args("can")["T_r"]
        (2, 8)
        >>> contact_args("movet")["tau_f"], contact_args("movet")["final_contact"]
        (0.0075, True)
    """
    if task == "movet":
        from torchrl_hdp.envs import movet_geometry as movet

        return {"T_r": movet.HORIZONS["T_r"], "R": movet.REWARD_MAX, "tau_l": movet.TAU_L,
                "tau_r": movet.TAU_R, "tau_f": movet.TAU_F, "final_contact": True}
    return dict(CONTACT, T_r=TASK_T_R.get(task, CONTACT["T_r"]))


def base_seed(data_seed: int, mode: str) -> int:
    """First env seed of a dataset: ``1000 * data_seed`` plus the mode's :data:`MODE_SEEDS`
    (20000 for multi-human, 40000 / 60000 for Move-T's push / grasp), so two modes never share
    initial states; all stay far below the test seeds 100000+.

    Example:
        >>> base_seed(0, "multi_human"), base_seed(1, "grasp")
        (20000, 61000)
    """
    return 1000 * int(data_seed) + MODE_SEEDS.get(mode, 0)



def make_expert(task: str, mode: str, seed: int, imperfect: bool = False):
    """The demonstrator of a robosuite ``task``: ``TiltExpert`` for Tilt, ``MoveTExpert`` for
    Move-T (``mode`` push | grasp, ``imperfect`` its misoperations), else ``RobosuiteExpert``.

    Example:
        >>> type(make_expert("tilt", "proficient", 0)).__name__
        'TiltExpert'
        >>> make_expert("movet", "grasp", 0, imperfect=True).imperfect
        True
    """
    if task == "movet":
        from torchrl_hdp.envs.movet_geometry import HORIZONS
        from torchrl_hdp.experts.movet import MoveTExpert

        # hold 2 T_r + 2 steps (the expert's default: T_r + 2): the arm settles for ~9 steps
        # after reaching the end zone (measured), so the last T_r steps, the stage-2 objective
        # contact (final_contact), are still
        return MoveTExpert(mode, imperfect=imperfect, seed=seed, max_steps=TASK_MAX_STEPS[task],
                           hold_steps=2 * HORIZONS["T_r"] + 2)
    if task == "tilt":
        from torchrl_hdp.experts.tilt import TiltExpert

        return TiltExpert(mode=mode, seed=seed)
    from torchrl_hdp.experts.robosuite import RobosuiteExpert

    return RobosuiteExpert(task, mode=mode, seed=seed)


def _robosuite_env(task: str, max_steps: int):
    from torchrl_hdp.envs.robosuite_sim import make_robosuite

    return make_robosuite(task, seed=0, horizon=max_steps + 10)


def _movet_env(max_steps: int):
    from torchrl_hdp.envs.movet import MoveTEnv

    # raw: the expert's own 7-D action; no success termination: the end-zone hold is recorded
    return MoveTEnv(seed=0, action_layout="raw", point_cloud=False, max_steps=max_steps,
                    terminate_on_success=False)


def _movet_points(n: int) -> np.ndarray:
    from torchrl_hdp.envs.movet_geometry import t_point_cloud

    return t_point_cloud(n, seed=0)  # MoveTEnv's own cloud (seed 0) at its n_points = n



def robosuite_demos(
    root: str | Path, task: str, mode: str = "proficient", n: int = 200, *, attempts: int = 0,
    data_seed: int = 0, workers: int = 2, max_steps: int | None = None,
    imperfect: bool = False, log: Callable[[str], None] | None = print,
) -> dict[int, dict]:
    """:func:`collect_demos` for a robosuite ``task`` (lift, can, square, tilt: ``mode``
    ``proficient`` | ``multi_human``; movet: ``mode`` ``push`` | ``grasp``, ``imperfect`` its
    misoperations): its expert, simulator, seeds and ``meta.json``.

    Example:
        >>> recs = robosuite_demos("d", "lift", n=1, workers=1, log=None)  # doctest: +SKIP
        >>> sum(r["success"] for r in recs.values())  # doctest: +SKIP
        1
        >>> robosuite_demos("d", "movet", "proficient", n=1)
        Traceback (most recent call last):
        ...
        ValueError: movet demos: mode must be one of ('push', 'grasp'), got 'proficient'
    """
    from torchrl_hdp.experts.robosuite import canonical_task

    task = task.lower()
    movet = task == "movet"
    modes = ("push", "grasp") if movet else ("proficient", "multi_human")
    if mode not in modes:
        raise ValueError(f"{task} demos: mode must be one of {modes}, got {mode!r}")
    if imperfect and not movet:
        raise ValueError(f"imperfect=True is Move-T's option; {task} has mode='multi_human'")
    if task not in (*PER_EPISODE_POINTS, "movet"):
        canonical_task(task)
    max_steps = int(max_steps or TASK_MAX_STEPS[task])
    per_episode = task in PER_EPISODE_POINTS
    expert = type(make_expert(task, mode, data_seed))  # an unknown mode raises here
    keys = MOVET_KEYS if movet else TILT_KEYS if per_episode else KEYS
    meta = {
        "task": task, "mode": mode, "n_demos": n, "data_seed": data_seed, "max_steps": max_steps,
        "base_seed": base_seed(data_seed, mode), "expert": f"{expert.__module__}.{expert.__name__}",
        "keys": list(keys), "action": "robosuite OSC_POSE "
        "absolute, world frame: pos, axis-angle, gripper (-1 open, +1 closed)",
        "quat_order": "xyzw",
        "object_points": "object_points/episode_<k>.npy" if per_episode else "object_points.npy",
        "contact": dict(contact_args(task), n_fingers=2,
                        layout="[finger_1 xyz, finger_2 xyz, flag_1, flag_2]"),
    }  # fmt: skip
    extra: dict[str, Any] = {}
    if movet:
        from torchrl_hdp.envs.movet_geometry import CONTROL_FREQ
        from torchrl_hdp.envs.movet_geometry import N_POINTS as T_POINTS

        meta.update(imperfect=bool(imperfect), control_freq=CONTROL_FREQ,
                    action5="[x, y, z, yaw, gripper] (MoveTEnv's yaw layout)",
                    recorded_on="MoveTEnv(terminate_on_success=False)")
        extra = dict(runner=run_movet_demo,
                     object_points=functools.partial(_movet_points, T_POINTS))
        env_fn = functools.partial(_movet_env, max_steps)
    else:
        env_fn = functools.partial(_robosuite_env, task, max_steps)
    expert_fn = functools.partial(make_expert, task, mode, data_seed, bool(imperfect))
    return collect_demos(expert_fn, env_fn, n, root, workers, meta=meta, attempts=attempts,
                         first_seed=meta["base_seed"], max_steps=max_steps, log=log, **extra)



# --------------------------------------------------------------------------------- Push-T


def _pusht_work(job: tuple[str, int, int, bool, int]) -> tuple[int, int, float]:
    from torchrl_hdp.experts.pusht import PushTExpert

    root, i, data_seed, imperfect, max_steps = job
    ep = PushTExpert(seed=data_seed, imperfect=imperfect).run_episode(
        seed=1000 * data_seed + i, max_steps=max_steps)
    ep = ep.select(*PUSHT_KEYS)
    write_episode(root, i, ep)
    return i, ep.shape[0], float(ep["reward"].max())


def pusht_demos(
    root: str | Path, n: int = 200, *, seed: int = 0, imperfect: bool = False,
    workers: int = 2, max_steps: int = 300, progress: bool = True,
) -> list:
    """Make sure ``root`` holds Push-T episodes 0 … n−1 (writing the missing ones); return them.

    Episode ``i`` starts from the reference initial state of seed ``1000 * seed + i`` (far from
    the test seeds 100000+); a given (seed, i) always gives the same episode. A folder of
    another task or generator setting is a ``SystemExit`` naming the key.

    Example:
        >>> eps = pusht_demos("outputs/data/pusht_smoke", 2, max_steps=16)  # doctest: +SKIP
        >>> len(eps), eps[0]["action"].shape[-1]  # doctest: +SKIP
        (2, 2)
    """
    from tqdm.auto import tqdm

    root = Path(root).expanduser()
    if 1000 * seed + n > 100_000:
        raise ValueError(f"data seed {seed} with n={n} would overlap the test seeds 100000+")
    meta = {
        "task": "pusht", "n_demos": n, "data_seed": seed, "imperfect": imperfect,
        "expert": "torchrl_hdp.experts.pusht.PushTExpert", "max_steps": max_steps,
        "keys": list(PUSHT_KEYS), "contact": {"n_fingers": 1, "layout": "[x, y, flag]"},
        # seeded starts in the reference's order (position, then angle); demos written before
        # that change have no "reset" entry and started elsewhere
        "reset": "reference",
    }
    old, missing = _pusht_plan(root, n, meta)
    if old == meta and not missing:  # complete: read only (a read-only dataset works)
        return load_dataset(root)[:n]
    # one writer at a time; a second run waits, then finds the episodes written
    with DirectoryLock(root, "dataset (data.root)").acquire(wait=True, on_wait="Push-T demos"):
        old, missing = _pusht_plan(root, n, meta)
        remove_incomplete_writes(root)
        if old != meta:
            write_meta(root, meta)
        jobs = [(str(root), i, seed, imperfect, max_steps) for i in missing]
        if jobs:
            bar = tqdm(total=len(jobs), disable=not progress, desc=f"Push-T demos -> {root}")
            if workers > 1 and len(jobs) > 1:
                ctx = mp.get_context("spawn")
                with ctx.Pool(min(workers, len(jobs)), initializer=die_with_parent) as pool:
                    for _ in pool.imap_unordered(_pusht_work, jobs):
                        bar.update(1)
            else:
                for job in jobs:
                    _pusht_work(job)
                    bar.update(1)
            bar.close()
    return load_dataset(root)[:n]


def _pusht_plan(root: Path, n: int, meta: dict) -> tuple[dict | None, list[int]]:
    """``(meta.json as on disk or None, missing episode indices)``; ``meta`` gets its n_demos."""
    old = None
    if (root / "meta.json").exists():
        # never mix demos of another task or another generator setting into one folder
        try:
            old = load_meta(root)
        except ValueError as err:
            raise SystemExit(str(err)) from None
        for key in ("task", "data_seed", "imperfect", "max_steps", "reset"):
            if key == "reset" and old.get(key) is None:
                raise SystemExit(f"{root}: these demos predate the reference's seeded starts "
                                 f"(meta.json has no 'reset' entry); delete {root} to "
                                 f"regenerate them, or use another data.root")
            if old.get(key) != meta[key]:
                raise SystemExit(f"{root}: meta.json names {key}={old.get(key)!r}, this run "
                                 f"wants {meta[key]!r}; use another data.root (or delete "
                                 f"{root} to regenerate it)")
        meta["n_demos"] = max(meta["n_demos"], int(old.get("n_demos", 0)))
    return old, [i for i in range(n) if not (root / "episodes" / f"episode_{i:06d}").exists()]
