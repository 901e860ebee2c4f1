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

from torchrl_hdp.experts.collect import pusht_demos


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
    eps = pusht_demos(args.root, args.n, seed=args.seed, imperfect=args.imperfect,
                   workers=args.workers, max_steps=args.max_steps)
    # reward is clip(coverage / 0.95, 0, 1) after each action: 1 means success
    ok = sum(float(e["reward"].max()) >= 1.0 for e in eps)
    print(f"{len(eps)} episodes in {args.root}: {ok} reach coverage > 0.95; "
          f"mean length {sum(e.shape[0] for e in eps) / len(eps):.0f} steps")


if __name__ == "__main__":
    main()
