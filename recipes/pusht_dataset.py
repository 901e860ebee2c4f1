"""Write N scripted Push-T demonstrations in torchrl_hdp's native format.

    python recipes/pusht_dataset.py --root outputs/data/pusht --n 200 [--imperfect] [--workers 2]

Episode i starts from the reference initial state of seed ``base + i``
(``base = 1000 * data_seed``, far from the test seeds 100000+). Episodes are
written one by one, atomically, by a pool of worker processes: re-running the
command after an interruption writes only the missing episodes, and a given
(seed, i) always gives the same episode.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
from pathlib import Path

from tqdm.auto import tqdm

from torchrl_hdp._io import DirectoryLock, die_with_parent
from torchrl_hdp.data import load_dataset, load_meta, write_episode, write_meta
from torchrl_hdp.data.episodes import remove_incomplete_writes

KEEP = ("observation", "action", "agent_pos", "block_pose", "keypoints", "fingers",
        "in_contact", "contact_point", "object_pose", "coverage", "reward", "seed")


def _episode_dir(root: Path, i: int) -> Path:
    return root / "episodes" / f"episode_{i:06d}"


def _work(job: tuple[str, int, int, bool, int]) -> tuple[int, int, float]:
    from torchrl_hdp.experts.pusht import PushTExpert

    root, i, data_seed, imperfect, max_steps = job
    expert = PushTExpert(seed=data_seed, imperfect=imperfect)
    ep = expert.run_episode(seed=1000 * data_seed + i, max_steps=max_steps)
    ep = ep.select(*KEEP)
    write_episode(root, i, ep)
    return i, ep.shape[0], float(ep["reward"].max())


def generate(
    root: str | Path, n: int = 200, *, seed: int = 0, imperfect: bool = False,
    workers: int = 2, max_steps: int = 300, progress: bool = True,
) -> list:
    """Make sure ``root`` holds episodes 0 … n−1, writing the missing ones; return them all."""
    root = Path(root).expanduser()
    if 1000 * seed + n > 100_000:
        raise ValueError(f"data seed {seed} with n={n} would overlap the test seeds 100000+")
    meta = {
        "task": "pusht", "n_demos": n, "data_seed": seed, "imperfect": imperfect,
        "expert": "torchrl_hdp.experts.pusht.PushTExpert", "max_steps": max_steps,
        "keys": list(KEEP), "contact": {"n_fingers": 1, "layout": "[x, y, flag]"},
        # seeded starts in the reference's order (position, then angle); demos written before
        # that change have no "reset" entry and started elsewhere
        "reset": "reference",
    }
    old, missing = _plan(root, n, meta)
    if old == meta and not missing:  # complete: read only (a read-only dataset works)
        return load_dataset(root)[:n]
    # one writer at a time; a second run waits, then finds the episodes written
    with DirectoryLock(root, "dataset (data.root)").acquire(wait=True, on_wait="Push-T demos"):
        old, missing = _plan(root, n, meta)
        remove_incomplete_writes(root)
        if old != meta:
            write_meta(root, meta)
        jobs = [(str(root), i, seed, imperfect, max_steps) for i in missing]
        if jobs:
            bar = tqdm(total=len(jobs), disable=not progress, desc=f"Push-T demos -> {root}")
            if workers > 1 and len(jobs) > 1:
                ctx = mp.get_context("spawn")
                with ctx.Pool(min(workers, len(jobs)), initializer=die_with_parent) as pool:
                    for _ in pool.imap_unordered(_work, jobs):
                        bar.update(1)
            else:
                for job in jobs:
                    _work(job)
                    bar.update(1)
            bar.close()
    return load_dataset(root)[:n]


def _plan(root: Path, n: int, meta: dict) -> tuple[dict | None, list[int]]:
    """``(meta.json as on disk or None, missing episode indices)``; ``meta`` gets its n_demos.

    A folder of another task or generator setting is a ``SystemExit`` naming the key.
    """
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
    return old, [i for i in range(n) if not _episode_dir(root, i).exists()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", default="outputs/data/pusht")
    parser.add_argument("--n", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--imperfect", action="store_true")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--max-steps", type=int, default=300)
    args = parser.parse_args()
    eps = generate(args.root, args.n, seed=args.seed, imperfect=args.imperfect,
                   workers=args.workers, max_steps=args.max_steps)
    # reward is clip(coverage / 0.95, 0, 1) after each action: 1 means success
    ok = sum(float(e["reward"].max()) >= 1.0 for e in eps)
    print(f"{len(eps)} episodes in {args.root}: {ok} reach coverage > 0.95; "
          f"mean length {sum(e.shape[0] for e in eps) / len(eps):.0f} steps")


if __name__ == "__main__":
    main()
