"""Generate robomimic-style demonstration datasets (Lift, Can, Square; ph / mh) with the scripted
demonstrators of :mod:`torchrl_hdp.experts.robosuite`, and Tilt ones with
:mod:`torchrl_hdp.experts.tilt`, in torchrl_hdp's native episode format.

    python recipes/robomimic_dataset.py --task can --mode proficient --n 200 [--workers 2]
    python recipes/robomimic_dataset.py --task square --mode multi_human --n 300
    python recipes/robomimic_dataset.py --task lift --mode proficient --attempts 100
    python recipes/robomimic_dataset.py --task tilt --n 200

Attempt ``k`` runs the demonstrator from the initial state of env seed ``base + k`` (``base =
1000 * data_seed``, plus 20000 for multi-human, so ph and mh never share initial states and both
stay far below the test seeds 100000+). Failed attempts (no success within ``max_steps``) are
dropped, as robomimic's curators dropped failed demos; every attempt, failed or not, is logged to
``root/attempts.jsonl`` (seed, success, length, wall seconds, injected misoperations), which is
where the demonstrator success rates come from. Attempts run in order until ``n`` demos succeeded
(and at least ``attempts`` were made); an interrupted run resumes where it stopped: a logged
attempt is never rerun, and every episode is written atomically.

Per step (the observation *before* the step's action, robosuite's raw 7-D absolute action, keys
named as :class:`~torchrl_hdp.envs.robosuite.RobosuiteEnv`'s):

``observation`` (13) eef position + quaternion xyzw + the two fingertip-pad centres;
``eef_pose`` (7); ``gripper_qpos`` (2); ``object_pose`` (7, xyzw); ``object_state`` (robosuite's
``object-state``); ``fingers`` (2, 3); ``in_contact`` (2, bool); ``contact_point`` (2, 3);
``action`` (7: position, axis-angle, gripper, absolute, world frame); ``action10`` (10: position,
6-D rotation, gripper, the paper's layout); ``success`` (after the action); ``expert_phase``
(:data:`~torchrl_hdp.experts.robosuite.PHASE_NAMES`); ``seed``.

The object's point cloud is stored once, ``root/object_points.npy`` (1024 points on its collision
geoms, object frame; the Can and Square objects never change shape): the world cloud at step ``t``
is ``transform_points(object_points, object_pose[t])`` (:mod:`torchrl_hdp.envs.robosuite_sim`).
Tilt's box has another size every episode: its episodes also hold ``object_size`` (3, the box's
full size, metres) and each has its own cloud, ``root/object_points/episode_<k>.npy`` (1024 points
on that episode's box, object frame, drawn as :class:`~torchrl_hdp.envs.robosuite.RobosuiteEnv`
draws them at a reset), written before the episode itself.

``--rerun EPISODE`` writes ``root/episode_<EPISODE>.rrd``: the fingers, contact flags, object
point cloud, the phased objective contacts before and after Merge and the injected misoperations.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import shutil
import time
from pathlib import Path

import numpy as np

from torchrl_hdp._io import DirectoryLock, atomic_path, die_with_parent
from torchrl_hdp.data import load_dataset, load_meta, write_episode, write_meta
from torchrl_hdp.data.episodes import remove_incomplete_writes

# the paper's tasks table: 400 steps (Tilt: 200)
TASK_MAX_STEPS = {"lift": 400, "can": 400, "square": 400, "tilt": 200}
PER_EPISODE_POINTS = ("tilt",)  # tasks whose object changes shape every episode
N_POINTS = 1024
# phased-contact thresholds for the 3-D tasks (the paper's table): similarity 2 cm / 10 deg,
# reach tau_f = 4 mm (a quarter of the 16 mm end-effector); T_r = 8, R = 10
CONTACT = {"T_r": 8, "R": 10.0, "tau_l": 0.02, "tau_r": math.radians(10.0), "tau_f": 0.004}
TASK_T_R = {"tilt": 2}  # the paper's Tilt row: T_r = 2


def contact_args(task: str) -> dict:
    """The phased-contact thresholds of ``task`` (:data:`CONTACT`, with Tilt's T_r).

    Example:
        >>> contact_args("tilt")["T_r"], contact_args("can")["T_r"]
        (2, 8)
    """
    return dict(CONTACT, T_r=TASK_T_R.get(task, CONTACT["T_r"]))


def _dataset_task(root: Path) -> tuple[str, dict[int, str]]:
    """A generated folder's task (``meta.json``, read once) and its demonstrator's phase names."""
    from torchrl_hdp.experts import robosuite as rs_experts
    from torchrl_hdp.experts import tilt as tilt_experts

    task = str(load_meta(root).get("task", ""))
    return task, (tilt_experts if task == "tilt" else rs_experts).PHASE_NAMES
KEYS = ("observation", "eef_pose", "gripper_qpos", "object_pose", "object_state", "fingers",
        "in_contact", "contact_point", "action", "action10", "success", "expert_phase", "seed")
TILT_KEYS = (*KEYS, "object_size")

_WORKER: dict = {}


def base_seed(data_seed: int, mode: str) -> int:
    """First env seed of a dataset: ``1000 * data_seed`` (+ 20000 for multi-human).

    Example:
        >>> base_seed(0, "multi_human")
        20000
    """
    return 1000 * int(data_seed) + (20000 if mode == "multi_human" else 0)


def _env(task: str, max_steps: int):
    from torchrl_hdp.envs.robosuite_sim import make_robosuite

    key = (task, max_steps)
    if _WORKER.get("key") != key:
        _WORKER["env"] = make_robosuite(task, seed=0, horizon=max_steps + 10)
        _WORKER["key"] = key
    return _WORKER["env"]


def run_demo(env, expert, seed: int, max_steps: int) -> tuple[dict, bool]:
    """One demonstrator episode from env seed ``seed``: (per-step arrays, success).

    The episode stops at the first step whose action makes the task succeed (robomimic's demos
    end there too), or after ``max_steps``.

    Example:
        >>> run_demo.__name__
        'run_demo'
    """
    from torchrl_hdp.envs.robosuite_sim import (
        contact_geom_ids,
        contacts_from_data,
        finger_geom_ids,
        object_body_id,
        object_geom_ids,
        seeded_reset,
    )
    from torchrl_hdp.envs.rotation import matrix_to_quat, robosuite_to_action10

    obs = seeded_reset(env, seed)
    expert.reset(env, seed)
    d = env.sim.data._data
    fingers_g, obj_g = finger_geom_ids(env), object_geom_ids(env)
    touch_g = contact_geom_ids(env)  # the pads; the whole fingers on Tilt
    body, site = object_body_id(env), env.robots[0].eef_site_id["right"]
    sized = hasattr(env, "box_size")  # Tilt: the box's size of this episode, every step
    rows: dict[str, list] = {k: [] for k in (TILT_KEYS if sized else KEYS)}
    success = False
    for _ in range(max_steps):
        flags, points = contacts_from_data(d, touch_g, obj_g)
        fingers = np.stack([d.geom_xpos[g].mean(0) for g in fingers_g])
        eef = np.concatenate([d.site_xpos[site], matrix_to_quat(d.site_xmat[site].reshape(3, 3))])
        w, x, y, z = d.xquat[body]
        rows["observation"].append(np.concatenate([eef, fingers.reshape(-1)]))
        rows["eef_pose"].append(eef)
        rows["gripper_qpos"].append(np.array(obs["robot0_gripper_qpos"]))
        rows["object_pose"].append(np.array([*d.xpos[body], x, y, z, w]))
        rows["object_state"].append(np.array(obs["object-state"]))
        rows["fingers"].append(fingers)
        rows["in_contact"].append(flags.copy())
        rows["contact_point"].append(points.copy())
        if sized:
            rows["object_size"].append(np.array(env.box_size))
        action = expert.act(env)
        rows["action"].append(action)
        rows["action10"].append(robosuite_to_action10(action))
        obs, _, _, _ = env.step(action)
        # TiltExpert: only the pinch's lift counts (not the lip carrying the box in the tilt)
        success = bool(env._check_success()) and getattr(expert, "grasping", True)
        rows["success"].append(success)
        rows["expert_phase"].append(expert.phase[-1])
        rows["seed"].append(seed)
        if success:
            break
    out = {}
    for k, v in rows.items():
        arr = np.asarray(v)
        if arr.dtype == np.float64:
            arr = arr.astype(np.float32)
        out[k] = arr
    return out, success


def make_expert(task: str, mode: str, seed: int):
    """The demonstrator of ``task``: :class:`~torchrl_hdp.experts.tilt.TiltExpert` for Tilt,
    else :class:`~torchrl_hdp.experts.robosuite.RobosuiteExpert`.

    Example:
        >>> type(make_expert("tilt", "proficient", 0)).__name__
        'TiltExpert'
    """
    if task == "tilt":
        from torchrl_hdp.experts.tilt import TiltExpert

        return TiltExpert(mode=mode, seed=seed)
    from torchrl_hdp.experts.robosuite import RobosuiteExpert

    return RobosuiteExpert(task, mode=mode, seed=seed)


def episode_points_path(root: str | Path, k: int) -> Path:
    """Where a per-episode object cloud lives (tasks of :data:`PER_EPISODE_POINTS`).

    Example:
        >>> episode_points_path("data", 3).as_posix()
        'data/object_points/episode_000003.npy'
    """
    return Path(root) / "object_points" / f"episode_{k:06d}.npy"


def _save_npy(path: Path, array: np.ndarray) -> None:
    """``np.save`` through a temp file and a rename: never a half-written file."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, array)


def _work(job: tuple) -> dict:
    from torchrl_hdp.envs.robosuite_sim import sample_object_points

    root, task, mode, k, seed, data_seed, max_steps = job
    env = _env(task, max_steps)
    expert = make_expert(task, mode, data_seed)
    t0 = time.perf_counter()
    ep, ok = run_demo(env, expert, seed, max_steps)
    seconds = time.perf_counter() - t0
    if ok:
        if task in PER_EPISODE_POINTS:  # object frame: the size alone fixes it (seeded as a reset)
            pts = sample_object_points(env, N_POINTS, seed=seed).astype(np.float32)
            _save_npy(episode_points_path(root, k), pts)
        write_episode(root, k, ep, overwrite=True)
    return {"attempt": k, "seed": seed, "success": ok, "length": int(len(ep["action"])),
            "seconds": round(seconds, 3), "retries": expert.retries,
            "misoperations": [list(m) for m in expert.misoperations]}


def read_attempts(root: str | Path) -> dict[int, dict]:
    """``attempt -> record`` from ``root/attempts.jsonl`` (a torn last line is ignored).

    Example:
        >>> import tempfile
        >>> read_attempts(tempfile.mkdtemp())
        {}
    """
    path = Path(root) / "attempts.jsonl"
    out: dict[int, dict] = {}
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        out[int(rec["attempt"])] = rec
    return out


def _object_points(task: str, max_steps: int) -> np.ndarray:
    from torchrl_hdp.envs.robosuite_sim import sample_object_points

    return sample_object_points(_env(task, max_steps), N_POINTS, seed=0).astype(np.float32)


def generate(
    root: str | Path,
    task: str,
    mode: str = "proficient",
    n: int = 200,
    *,
    attempts: int = 0,
    data_seed: int = 0,
    workers: int = 2,
    max_steps: int | None = None,
    log=print,
) -> dict[int, dict]:
    """Make sure ``root`` holds the first ``n`` successful demos (and ``attempts`` attempts).

    ``n = 0``: just make ``attempts`` attempts and keep every successful one.

    Returns every attempt record (see :func:`read_attempts`). Raises ``SystemExit`` when
    ``root/meta.json`` names another task / mode / seed / step limit.

    Example:
        >>> import tempfile
        >>> recs = generate(tempfile.mkdtemp(), "lift", n=1, workers=1, log=None)  # doctest: +SKIP
        >>> sum(r["success"] for r in recs.values())  # doctest: +SKIP
        1
    """
    from torchrl_hdp.experts.robosuite import canonical_task

    task = task.lower()
    if task not in PER_EPISODE_POINTS:
        canonical_task(task)
    if mode not in ("proficient", "multi_human"):
        raise ValueError(f"mode must be 'proficient' or 'multi_human', got {mode!r}")
    max_steps = int(max_steps or TASK_MAX_STEPS[task])
    root = Path(root)
    base = base_seed(data_seed, mode)
    per_episode = task in PER_EPISODE_POINTS
    expert = type(make_expert(task, mode, data_seed))  # an unknown mode raises here
    meta = {
        "task": task, "mode": mode, "n_demos": n, "data_seed": data_seed, "max_steps": max_steps,
        "base_seed": base, "expert": f"{expert.__module__}.{expert.__name__}",
        "keys": list(TILT_KEYS if per_episode else KEYS), "action": "robosuite OSC_POSE "
        "absolute, world frame: pos, axis-angle, gripper (-1 open, +1 closed)",
        "quat_order": "xyzw",
        "object_points": "object_points/episode_<k>.npy" if per_episode else "object_points.npy",
        "contact": dict(contact_args(task), n_fingers=2,
                        layout="[finger_1 xyz, finger_2 xyz, flag_1, flag_2]"),
    }  # fmt: skip
    old = _check_meta(root, meta)
    points = root / "object_points.npy"
    if old == meta and (per_episode or points.exists()) and _complete(read_attempts(root), n,
                                                                     attempts):
        return read_attempts(root)  # complete: read only (a read-only dataset works)
    # one writer at a time; a second run waits, then continues from what the first wrote
    with DirectoryLock(root, "dataset (data.root)").acquire(wait=True, on_wait="demos"):
        remove_incomplete_writes(root)
        if _check_meta(root, meta) != meta:
            write_meta(root, meta)
        if not per_episode and not (root / "object_points.npy").exists():
            _save_npy(root / "object_points.npy", _object_points(task, max_steps))
        done = read_attempts(root)
        fresh: set[int] = set()  # attempts finished by this call
        t_start = time.perf_counter()
        ctx = mp.get_context("spawn")
        pool = ctx.Pool(workers, initializer=die_with_parent) if workers > 1 else None
        try:
            with open(root / "attempts.jsonl", "a") as log_file:
                while True:
                    # attempts run in order: the contiguous prefix of logged attempts is what counts
                    prefix = 0
                    while prefix in done:
                        prefix += 1
                    ok_prefix = sum(done[k]["success"] for k in range(prefix))
                    if ok_prefix >= n and prefix >= attempts:
                        break
                    rate = max(0.5, ok_prefix / prefix) if prefix else 1.0
                    want = max(attempts - prefix, math.ceil((n - ok_prefix) / rate), 1)
                    stop = prefix + min(want, 4 * max(1, workers))
                    wave = [k for k in range(prefix, stop) if k not in done]
                    jobs = [(str(root), task, mode, k, base + k, data_seed, max_steps)
                            for k in wave]
                    results = pool.imap_unordered(_work, jobs) if pool else map(_work, jobs)
                    for rec in results:
                        done[rec["attempt"]] = rec
                        fresh.add(rec["attempt"])
                        log_file.write(json.dumps(rec) + "\n")
                        log_file.flush()
                        if log is not None:
                            ok = sum(r["success"] for r in done.values())
                            log(f"{task}-{mode} attempt {rec['attempt']} seed {rec['seed']}: "
                                f"{'ok' if rec['success'] else 'FAILED'} {rec['length']} steps "
                                f"{rec['seconds']:.1f}s  [{ok} ok / {len(done)}]")
        finally:
            if pool is not None:
                pool.terminate()
                pool.join()
        _trim(root, done, n, fresh)
        if log is not None:
            log(f"{root}: {n} demos kept; this run {time.perf_counter() - t_start:.0f}s")
        return done


def _check_meta(root: Path, meta: dict) -> dict | None:
    """``root/meta.json`` (None if absent); another task / mode / seed is a ``SystemExit``."""
    if not (root / "meta.json").exists():
        return None
    try:
        old = load_meta(root)
    except ValueError as err:
        raise SystemExit(str(err)) from None
    for key in ("task", "mode", "data_seed", "max_steps"):
        if old.get(key) != meta[key]:
            raise SystemExit(f"{root}: meta.json names {key}={old.get(key)!r}, this run "
                             f"wants {meta[key]!r}; use another --root")
    meta["n_demos"] = max(meta["n_demos"], int(old.get("n_demos", 0)))
    return old


def _complete(done: dict[int, dict], n: int, attempts: int) -> bool:
    """Whether the contiguous prefix of logged attempts holds ``n`` successes and ``attempts``."""
    prefix = 0
    while prefix in done:
        prefix += 1
    return sum(done[k]["success"] for k in range(prefix)) >= n and prefix >= attempts


def _trim(root: Path, done: dict[int, dict], n: int, fresh: set[int]) -> None:
    """Drop this run's surplus episodes (workers overshoot ``n``); never an older one.

    A call asking for fewer demos than the folder already holds keeps them all:
    readers take the first ``n``.
    """
    if n <= 0:
        return
    kept = 0
    for k in sorted(done):
        if not done[k]["success"]:
            continue
        kept += 1
        if kept > n and k in fresh:
            path = root / "episodes" / f"episode_{k:06d}"
            if path.exists():
                shutil.rmtree(path)
            episode_points_path(root, k).unlink(missing_ok=True)


# ------------------------------------------------------------------------- phased contacts


def merge_counts(ep, **contact) -> dict:
    """Subgoal counts of one episode before Merge (Algorithm 2's contact changes) and after.

    ``ep`` holds ``fingers``, ``in_contact`` and ``object_pose``. Returns ``recorded``,
    ``merged`` (subgoals kept) and ``removed``.

    Example:
        >>> import numpy as np
        >>> ep = {"fingers": np.zeros((4, 2, 3)), "in_contact": np.zeros((4, 2), bool),
        ...       "object_pose": np.tile([0, 0, 0, 0, 0, 0, 1.0], (4, 1))}
        >>> merge_counts(ep)
        {'recorded': 0, 'merged': 0, 'removed': 0}
    """
    from torchrl_hdp.data.contacts import phased_objective_contacts

    flags = np.asarray(ep["in_contact"]).astype(bool)
    prev = np.vstack([np.zeros((1, flags.shape[1]), bool), flags[:-1]])
    recorded = int((flags != prev).any(axis=1).sum())
    args = dict(CONTACT, **contact)
    lab = phased_objective_contacts(np.asarray(ep["fingers"]), flags, np.asarray(ep["object_pose"]),
                                    **args)
    merged = int(len(lab.subgoal_steps))
    return {"recorded": recorded, "merged": merged, "removed": recorded - merged}


def log_episode_rerun(
    root: str | Path, episode: int, path: str | Path | None = None, *, points: int | None = None
) -> Path:
    """Write one generated episode as a rerun 0.41 ``.rrd`` (atomic) and return its path.

    Entities (``step`` timeline): ``world/object`` (the object pose, a ``Transform3D``) with its
    point cloud ``world/object/points`` (static, object frame),
    ``world/fingers`` (red when touching), ``world/eef`` (grip site; its whole path is the static
    ``world/eef_path``), ``world/contact/recorded``
    (every contact-change subgoal's contact, Algorithm 2), ``world/contact/merged`` (those that
    survive Merge), ``world/contact/objective`` (the objective contact ``C_t``),
    ``metrics/in_contact``, ``metrics/misoperation`` and the text log ``events``. ``points``:
    draw only the first ``points`` of the object's cloud (a smaller file).

    Example:
        >>> log_episode_rerun.__name__
        'log_episode_rerun'
    """
    import rerun as rr
    from tensordict import TensorDict

    from torchrl_hdp.data.contacts import phased_objective_contacts

    root = Path(root)
    saved = TensorDict.load_memmap(str(root / "episodes" / f"episode_{episode:06d}"))
    td = {k: v.numpy() for k, v in saved.items()}
    rec_info = read_attempts(root).get(episode, {})
    task, phase_names = _dataset_task(root)
    per_episode = task in PER_EPISODE_POINTS
    pts_file = episode_points_path(root, episode) if per_episode else root / "object_points.npy"
    pts = np.load(pts_file)[:points]
    flags = td["in_contact"].astype(bool)
    lab = phased_objective_contacts(td["fingers"], flags, td["object_pose"],
                                    **contact_args(task))
    prev = np.vstack([np.zeros((1, 2), bool), flags[:-1]])
    recorded = np.flatnonzero((flags != prev).any(axis=1))
    kept = set(int(s) for s in lab.subgoal_steps)
    out = Path(path) if path is not None else root / f"episode_{episode:06d}.rrd"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".tmp-{out.name}")
    stream = rr.RecordingStream("torchrl_hdp_robomimic_dataset")
    stream.save(str(tmp))
    misop = np.zeros(len(flags))
    events: dict[int, list[str]] = {}
    phases = td["expert_phase"]
    for t in range(len(flags)):
        if t == 0 or phases[t] != phases[t - 1]:
            events.setdefault(t, []).append(f"phase: {phase_names[int(phases[t])]}")
    for kind, a, b in rec_info.get("misoperations", []):
        b = len(flags) - 1 if b < 0 else b
        if kind != "overshoot":
            misop[a : b + 1] = 1.0
        events.setdefault(a, []).append(f"misoperation {kind}: steps {a}-{b}")
    for s in recorded:
        state = "kept by Merge" if int(s) in kept else "REMOVED by Merge"
        events.setdefault(int(s), []).append(
            f"contact change at step {s}: {flags[s].tolist()} ({state})")
    eef = td["eef_pose"][:, :3]
    stream.log("world/eef_path", rr.LineStrips3D([eef], radii=0.001), static=True)
    # the cloud is logged once in the object frame; the object's pose moves it every step
    stream.log("world/object/points", rr.Points3D(pts, radii=0.002, colors=[180, 180, 200]),
               static=True)
    for t in range(len(flags)):
        stream.set_time("step", sequence=t)
        pose = td["object_pose"][t]
        stream.log("world/object", rr.Transform3D(translation=pose[:3],
                                                  quaternion=rr.Quaternion(xyzw=pose[3:7])))
        col = [[220, 40, 40] if f else [40, 120, 220] for f in flags[t]]
        stream.log("world/fingers", rr.Points3D(td["fingers"][t], radii=0.008, colors=col))
        stream.log("world/eef", rr.Points3D(eef[t : t + 1], radii=0.004, colors=[250, 250, 250]))
        c = lab.objective_contact[t]
        on = c[6:8] > 0.5
        stream.log("world/contact/objective",
                   rr.Points3D(c[:6].reshape(2, 3)[on], radii=0.006, colors=[40, 200, 60]))
        past = recorded[recorded <= t]
        for name, sel in (("recorded", past), ("merged", [s for s in past if int(s) in kept])):
            p = [td["fingers"][s][flags[s]] for s in sel]
            p = np.concatenate(p) if p and any(len(x) for x in p) else np.zeros((0, 3))
            stream.log(f"world/contact/{name}", rr.Points3D(p, radii=0.004,
                       colors=[250, 150, 0] if name == "recorded" else [0, 200, 200]))
        stream.log("metrics/in_contact", rr.Scalars(float(flags[t].sum())))
        stream.log("metrics/misoperation", rr.Scalars(misop[t]))
        stream.log("metrics/phase", rr.Scalars(float(td["expert_phase"][t])))
        if t in events:
            stream.log("events", rr.TextLog("; ".join(events[t])))
    stream.flush()
    del stream
    os.replace(tmp, out)
    return out


def plot_episode_contacts(root: str | Path, episode: int, path: str | Path) -> Path:
    """PNG timeline of one episode: finger contact flags, the injected misoperations (shaded),
    the recorded contact changes (red x: removed by Merge, green o: kept) and how far the object
    has moved from its initial pose.

    Example:
        >>> plot_episode_contacts.__name__
        'plot_episode_contacts'
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from tensordict import TensorDict

    from torchrl_hdp.data.contacts import phased_objective_contacts

    root = Path(root)
    td = TensorDict.load_memmap(str(root / "episodes" / f"episode_{episode:06d}"))
    flags = td["in_contact"].numpy().astype(bool)
    pose = td["object_pose"].numpy()
    task, phase_names = _dataset_task(root)
    lab = phased_objective_contacts(td["fingers"].numpy(), flags, pose, **contact_args(task))
    prev = np.vstack([np.zeros((1, 2), bool), flags[:-1]])
    recorded = np.flatnonzero((flags != prev).any(axis=1))
    kept = np.isin(recorded, lab.subgoal_steps)
    fig = Figure(figsize=(9, 3.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111)
    colours = {"touch": "tab:orange", "failed_grasp": "tab:purple", "overshoot": "tab:gray"}
    for kind, a, b in read_attempts(root).get(episode, {}).get("misoperations", []):
        b = len(flags) - 1 if b < 0 else b
        ax.axvspan(a, b, color=colours.get(kind, "tab:gray"), alpha=0.15, label=kind)
    steps = np.arange(len(flags))
    part = "finger" if task == "tilt" else "pad"  # Tilt counts the whole fingers' contacts
    ax.step(steps, flags[:, 0] + 0.02, where="post", label=f"left {part} in contact")
    ax.step(steps, flags[:, 1] * 0.96, where="post", label=f"right {part} in contact")
    if "expert_phase" in td.keys():  # the demonstrator's phases, named at their first step
        phase = td["expert_phase"].numpy()
        for t in np.flatnonzero(np.r_[True, phase[1:] != phase[:-1]]):
            ax.axvline(t, color="0.7", lw=0.6, ls="--")
            ax.text(t + 0.5, -0.04, phase_names[int(phase[t])], fontsize=6, rotation=90,
                    va="bottom", color="0.35")
    moved = np.linalg.norm(pose[:, :3] - pose[0, :3], axis=1)
    ax.plot(steps, np.clip(moved / 0.1, 0, 1.2), "k:", label="object moved (/10 cm)")
    ax.plot(recorded[~kept], np.full((~kept).sum(), 1.1), "rx", ms=8, label="removed by Merge")
    ax.plot(recorded[kept], np.full(kept.sum(), 1.1), "go", ms=7, label="kept by Merge")
    ax.set_xlabel("step")
    ax.set_ylim(-0.05, 1.25)
    ax.set_title(f"{root.name} episode {episode}: phased-contact Merge")
    ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=sorted(TASK_MAX_STEPS), required=True)
    parser.add_argument("--mode", choices=["proficient", "multi_human"], default="proficient")
    parser.add_argument("--root", default=None,
                        help="default outputs/data/<task>_<ph|mh>")
    parser.add_argument("--n", type=int, default=None, help="demos to keep (ph 200, mh 300)")
    parser.add_argument("--attempts", type=int, default=100,
                        help="make at least this many attempts (the success-rate seeds)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument("--rerun", type=int, default=None, help="write this episode's .rrd")
    parser.add_argument("--rerun-out", default=None, help="where (default root/episode_N.rrd)")
    parser.add_argument("--rerun-points", type=int, default=None, help="object points drawn")
    parser.add_argument("--plot", default=None, help="with --rerun: also a PNG timeline here")
    args = parser.parse_args()
    short = "ph" if args.mode == "proficient" else "mh"
    root = Path(args.root or f"outputs/data/{args.task}_{short}")
    if args.rerun is not None:
        print(log_episode_rerun(root, args.rerun, args.rerun_out, points=args.rerun_points))
        if args.plot:
            print(plot_episode_contacts(root, args.rerun, args.plot))
        return
    n = args.n if args.n is not None else (200 if short == "ph" else 300)
    recs = generate(root, args.task, args.mode, n, attempts=args.attempts, data_seed=args.seed,
                    workers=min(2, args.workers), max_steps=args.max_steps)
    first = [recs[k] for k in range(min(args.attempts, len(recs))) if k in recs]
    rate = sum(r["success"] for r in first) / max(1, len(first))
    eps = load_dataset(root)
    print(f"{len(eps)} demos in {root}; success over the first {len(first)} seeds {rate:.2%}")


if __name__ == "__main__":
    main()
