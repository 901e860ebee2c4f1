"""Generate robomimic-style demonstration datasets (Lift, Can, Square; ph / mh) and Tilt ones
with the scripted demonstrators, in torchrl_hdp's native episode format.

    python recipes/robomimic_dataset.py --task can --mode proficient --n 200 [--workers 2]
    python recipes/robomimic_dataset.py --task square --mode multi_human --n 300
    python recipes/robomimic_dataset.py --task lift --mode proficient --attempts 100
    python recipes/robomimic_dataset.py --task tilt --n 200
    python recipes/robomimic_dataset.py --task lift --rerun 0 --plot ep0.png

The loop is :func:`torchrl_hdp.experts.collect.robosuite_demos` (its docstring lists the keys
stored per step): attempt ``k`` runs the demonstrator from env seed ``base + k`` (``base = 1000
* data_seed``, plus 20000 for multi-human), failed attempts are dropped, every attempt is
logged to ``root/attempts.jsonl`` and an interrupted run resumes where it stopped.
``--rerun EPISODE`` writes ``root/episode_<EPISODE>.rrd`` (the fingers, contact flags, object
cloud, the phased objective contacts before and after Merge, the injected misoperations) and
``--plot`` a PNG timeline (:mod:`torchrl_hdp.viz.demos`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torchrl_hdp.data import load_dataset
from torchrl_hdp.experts.collect import TASK_MAX_STEPS, robosuite_demos


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    # Move-T's push / grasp demos are made by recipes/movet.py (its own modes)
    parser.add_argument("--task", choices=sorted(set(TASK_MAX_STEPS) - {"movet"}), required=True)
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
        from torchrl_hdp.viz.demos import log_episode_rerun, plot_episode_contacts

        print(log_episode_rerun(root, args.rerun, args.rerun_out, points=args.rerun_points))
        if args.plot:
            print(plot_episode_contacts(root, args.rerun, args.plot))
        return
    n = args.n if args.n is not None else (200 if short == "ph" else 300)
    recs = robosuite_demos(root, args.task, args.mode, n, attempts=args.attempts,
                           data_seed=args.seed, workers=min(2, args.workers),
                           max_steps=args.max_steps)
    first = [recs[k] for k in range(min(args.attempts, len(recs))) if k in recs]
    rate = sum(r["success"] for r in first) / max(1, len(first))
    eps = load_dataset(root)
    print(f"{len(eps)} demos in {root}; success over the first {len(first)} seeds {rate:.2%}")


if __name__ == "__main__":
    main()
