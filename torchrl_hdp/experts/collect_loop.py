"""The demo-collection loop (:func:`collect_demos`), generic over tasks: seeded attempts, in worker
processes or not, logged to ``root/attempts.jsonl``, resumable, episodes written atomically, the
surplus of a run trimmed; :func:`read_attempts` reads the log back.

:mod:`torchrl_hdp.experts.collect` describes the loop, fills in each task's expert, simulator and
``meta.json`` (:func:`~torchrl_hdp.experts.collect.robosuite_demos`), and re-exports every
public name here.

Example:
    >>> episode_points_path("data", 3).as_posix()
    'data/object_points/episode_000003.npy'
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import pickle
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from torchrl_hdp._io import DirectoryLock, atomic_path, die_with_parent
from torchrl_hdp.data import load_meta, write_episode, write_meta
from torchrl_hdp.data.episodes import remove_incomplete_writes
from torchrl_hdp.experts.collect_record import run_demo

__all__ = ["N_POINTS", "collect_demos", "episode_points_path", "read_attempts"]

N_POINTS = 1024

_WORKER: dict = {}  # a worker's simulator, kept across attempts (building one takes seconds)


def episode_points_path(root: str | Path, k: int) -> Path:
    """Where episode ``k``'s own object cloud lives (an object that changes shape).

    Example:
        >>> episode_points_path("data", 3).as_posix()
        'data/object_points/episode_000003.npy'
    """
    return Path(root) / "object_points" / f"episode_{k:06d}.npy"



def _env(make_env: Callable[[], Any]):
    """This process's simulator of ``make_env`` (built once, then reused by every attempt)."""
    key = pickle.dumps(make_env)
    if _WORKER.get("key") != key:
        _WORKER["env"] = make_env()
        _WORKER["key"] = key
    return _WORKER["env"]



def _save_npy(path: Path, array: np.ndarray) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, array)


def _work(job: tuple) -> dict:
    from torchrl_hdp.envs.robosuite_sim import sample_object_points

    root, expert_fn, env_fn, runner, k, seed, max_steps, per_episode = job
    env = _env(env_fn)
    expert = expert_fn()
    t0 = time.perf_counter()
    ep, ok = runner(env, expert, seed, max_steps)
    seconds = time.perf_counter() - t0
    if ok:
        if per_episode:  # object frame: the size alone fixes it (seeded as a reset)
            pts = sample_object_points(env, N_POINTS, seed=seed).astype(np.float32)
            _save_npy(episode_points_path(root, k), pts)
        write_episode(root, k, ep, overwrite=True)
    rec = {"attempt": k, "seed": seed, "success": ok, "length": int(len(ep["action"])),
           "seconds": round(seconds, 3), "retries": expert.retries,
           "misoperations": [list(m) for m in expert.misoperations]}
    if expert.failure:  # the script gave up, and said why
        rec["failure"] = expert.failure
    return rec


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


def _prefix(done: dict[int, dict]) -> tuple[int, int]:
    """(length, successes) of the contiguous prefix of logged attempts: what counts."""
    prefix = 0
    while prefix in done:
        prefix += 1
    return prefix, sum(done[k]["success"] for k in range(prefix))


def collect_demos(
    expert: Callable[[], Any], make_env: Callable[[], Any], n: int, root: str | Path,
    workers: int = 2, *, meta: dict, attempts: int = 0, first_seed: int = 0,
    max_steps: int = 400, log: Callable[[str], None] | None = print,
    runner: Callable[..., tuple[dict, bool]] = run_demo,
    object_points: Callable[[], np.ndarray] | None = None,
) -> dict[int, dict]:
    """Make sure ``root`` holds the first ``n`` successful demos (and ``attempts`` attempts).

    ``expert()`` builds a fresh demonstrator and ``make_env()`` the simulator (both picklable,
    e.g. ``functools.partial`` of module functions: ``workers > 1`` runs them in spawned
    processes). ``meta`` is ``meta.json``'s content; a folder whose ``meta.json`` names another
    ``task`` / ``mode`` / ``data_seed`` / ``max_steps`` is a ``SystemExit`` naming the key.
    Its ``object_points`` entry says where the object cloud goes (``<k>``: one per episode).
    ``runner(env, expert, seed, max_steps)`` records one episode (:func:`run_demo`, or
    :func:`run_movet_demo`); ``object_points()`` gives the dataset's object-frame cloud (default:
    sampled from ``make_env()``'s simulator).
    ``n = 0``: just make ``attempts`` attempts and keep every successful one. Returns every
    attempt record (:func:`read_attempts`).

    Example:
        >>> recs = collect_demos(functools.partial(make_expert, "lift", "proficient", 0),
        ...                      functools.partial(_robosuite_env, "lift", 400), 1, "d",
        ...                      1, meta={"task": "lift"})  # doctest: +SKIP
        >>> sum(r["success"] for r in recs.values())  # doctest: +SKIP
        1
    """
    root = Path(root)
    per_episode = "<k>" in str(meta.get("object_points", ""))
    old = _check_meta(root, meta)
    if old == meta and (per_episode or (root / "object_points.npy").exists()) and _complete(
            read_attempts(root), n, attempts):
        return read_attempts(root)  # complete: read only (a read-only dataset works)
    # one writer at a time; a second run waits, then continues from what the first wrote
    with DirectoryLock(root, "dataset (data.root)").acquire(wait=True, on_wait="demos"):
        remove_incomplete_writes(root)
        if _check_meta(root, meta) != meta:
            write_meta(root, meta)
        if not per_episode and not (root / "object_points.npy").exists():
            from torchrl_hdp.envs.robosuite_sim import sample_object_points

            pts = (object_points() if object_points is not None
                   else sample_object_points(_env(make_env), N_POINTS, seed=0))
            _save_npy(root / "object_points.npy", pts.astype(np.float32))
        done = read_attempts(root)
        fresh: set[int] = set()  # attempts finished by this call
        t_start = time.perf_counter()
        pool = (mp.get_context("spawn").Pool(workers, initializer=die_with_parent)
                if workers > 1 else None)
        try:
            with open(root / "attempts.jsonl", "a") as log_file:
                while True:
                    prefix, ok_prefix = _prefix(done)
                    if ok_prefix >= n and prefix >= attempts:
                        break
                    rate = max(0.5, ok_prefix / prefix) if prefix else 1.0
                    want = max(attempts - prefix, math.ceil((n - ok_prefix) / rate), 1)
                    stop = prefix + min(want, 4 * max(1, workers))
                    jobs = [(str(root), expert, make_env, runner, k, first_seed + k,
                             max_steps, per_episode) for k in range(prefix, stop)
                            if k not in done]
                    results = pool.imap_unordered(_work, jobs) if pool else map(_work, jobs)
                    for rec in results:
                        done[rec["attempt"]] = rec
                        fresh.add(rec["attempt"])
                        log_file.write(json.dumps(rec) + "\n")
                        log_file.flush()
                        if log is not None:
                            ok = sum(r["success"] for r in done.values())
                            log(f"{meta.get('task')}-{meta.get('mode')} attempt "
                                f"{rec['attempt']} seed {rec['seed']}: "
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
    for key in ("task", "mode", "imperfect", "data_seed", "max_steps"):
        if old.get(key) != meta.get(key):
            raise SystemExit(f"{root}: meta.json names {key}={old.get(key)!r}, this run "
                             f"wants {meta.get(key)!r}; use another --root")
    meta["n_demos"] = max(meta.get("n_demos", 0), int(old.get("n_demos", 0)))
    return old


def _complete(done: dict[int, dict], n: int, attempts: int) -> bool:
    prefix, ok = _prefix(done)
    return ok >= n and prefix >= attempts


def _trim(root: Path, done: dict[int, dict], n: int, fresh: set[int]) -> None:
    """Drop this run's surplus episodes (workers overshoot ``n``); never an older one: a call
    asking for fewer demos than the folder holds keeps them all (readers take the first ``n``)."""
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

