"""Scripted robosuite demonstrators: success rates, episode lengths, generation time, and the
phased-contact Merge counts on the generated datasets.

    python recipes/robomimic_dataset.py --task can --mode proficient --n 200   # (each dataset)
    python -m benchmarks.bench_robosuite_experts [--data outputs/data] [--seeds 100]

Reads ``<data>/<task>_<ph|mh>/attempts.jsonl`` (every demonstrator attempt, failed or not) and
the episodes kept there, and writes ``benchmarks/results/robosuite_experts.md``:

* success rate over the first ``--seeds`` attempts (env seeds ``base … base + seeds - 1``),
  episode length of the successful ones, wall seconds per attempt, steps per second;
* per dataset: demos kept, and the phased objective contacts (Algorithm 1, REFERENCE.md's 3-D
  thresholds 2 cm / 10 deg): subgoals recorded (steps where a finger's contact flag changes),
  subgoals left after Merge, how many Merge removed, and for the injected misoperations (touch,
  failed grasp) how many made contact and how many of those Merge removed entirely.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import numpy as np

from benchmarks.common import header, write_result

HERE = Path(__file__).resolve().parent
DATASETS = [("lift", "ph"), ("lift", "mh"), ("can", "ph"), ("can", "mh"), ("square", "ph"),
            ("square", "mh")]
TARGET = {"ph": 200, "mh": 300}


def _misop_removal(ep: dict, subgoals: np.ndarray, misops: list) -> tuple[int, int]:
    """(contact misoperations, those without any subgoal surviving Merge inside them)."""
    flags = ep["in_contact"].astype(bool)
    prev = np.vstack([np.zeros((1, flags.shape[1]), bool), flags[:-1]])
    changes = np.flatnonzero((flags != prev).any(axis=1))
    touched = removed = 0
    for kind, a, b in misops:
        if kind == "overshoot":
            continue
        b = len(flags) - 1 if b < 0 else b
        inside = changes[(changes >= a) & (changes <= b + 1)]
        if not inside.size:
            continue
        touched += 1
        removed += not np.any((subgoals >= a) & (subgoals <= b + 1))
    return touched, removed


def summarise(root: Path, seeds: int) -> dict | None:
    """Numbers for one dataset folder (None if it has no attempts yet)."""
    from torchrl_hdp.data.contacts import phased_objective_contacts
    from torchrl_hdp.experts import collect as rd
    from torchrl_hdp.experts.collect_loop import read_attempts
    from torchrl_hdp.viz.demos import merge_counts

    recs = read_attempts(root)
    if not recs:
        return None
    first = [recs[k] for k in range(seeds) if k in recs]
    ok = [r for r in first if r["success"]]
    all_recs = list(recs.values())
    secs = sum(r["seconds"] for r in all_recs)
    steps = sum(r["length"] for r in all_recs)
    out = {
        "attempted_first": len(first), "success_first": len(ok),
        "len_mean": statistics.mean(r["length"] for r in ok) if ok else float("nan"),
        "len_min": min((r["length"] for r in ok), default=0),
        "len_max": max((r["length"] for r in ok), default=0),
        "attempts": len(all_recs), "successes": sum(r["success"] for r in all_recs),
        "seconds": secs, "sec_per_attempt": secs / len(all_recs), "steps_per_s": steps / secs,
        "misop_eps": sum(bool(r["misoperations"]) for r in ok),
    }
    eps_dir = root / "episodes"
    kept = sorted(p for p in eps_dir.iterdir() if p.name.startswith("episode_")) \
        if eps_dir.is_dir() else []
    from tensordict import TensorDict

    rec_n = merged_n = touched = removed = 0
    for path in kept:
        k = int(path.name.split("_")[1])
        td = TensorDict.load_memmap(str(path))
        ep = {key: td[key].numpy() for key in ("fingers", "in_contact", "object_pose")}
        counts = merge_counts(ep)
        rec_n += counts["recorded"]
        merged_n += counts["merged"]
        lab = phased_objective_contacts(ep["fingers"], ep["in_contact"].astype(bool),
                                        ep["object_pose"], **rd.CONTACT)
        t, r = _misop_removal(ep, lab.subgoal_steps, recs.get(k, {}).get("misoperations", []))
        touched += t
        removed += r
    out.update(kept=len(kept), recorded=rec_n, merged=merged_n, removed=rec_n - merged_n,
               misop_touched=touched, misop_removed=removed)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default="outputs/data")
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--out", default=None, help="write here instead of benchmarks/results")
    args = parser.parse_args()
    rows = {}
    for task, short in DATASETS:
        res = summarise(Path(args.data) / f"{task}_{short}", args.seeds)
        if res is not None:
            rows[(task, short)] = res
    md = header("Scripted robosuite demonstrators (Lift, Can, Square)")
    md += ("Demonstrators: `torchrl_hdp/experts/robosuite.py` (`RobosuiteExpert`), Panda + "
           "OSC_POSE absolute actions, 20 Hz, at most 400 steps (the paper's tasks table); an "
           "episode ends at robosuite's first `_check_success()`. Datasets: "
           "`python recipes/robomimic_dataset.py --task T --mode M` (2 worker processes, "
           "`OMP_NUM_THREADS=1`, on the shared 2-core machine, with other jobs running: times "
           "are wall seconds under that load). Targets: proficient >= 95 %, multi-human >= 80 % "
           f"over {args.seeds} seeds.\n\n")
    md += ("| task | mode | seeds | success | length mean (min-max) | s / attempt | "
           "steps / s (per worker) | successful eps with a misoperation |\n"
           "|---|---|---|---|---|---|---|---|\n")
    for (task, short), r in rows.items():
        rate = r["success_first"] / max(1, r["attempted_first"])
        md += (f"| {task} | {short} | {r['attempted_first']} | {rate:.0%} "
               f"({r['success_first']}/{r['attempted_first']}) | {r['len_mean']:.0f} "
               f"({r['len_min']}-{r['len_max']}) | {r['sec_per_attempt']:.1f} | "
               f"{r['steps_per_s']:.0f} | {r['misop_eps']} |\n")
    md += ("\nDatasets and phased objective contacts (Record = steps where a finger's contact "
           "flag changes; Merge removes a subgoal whose object pose is within 2 cm / 10 deg of "
           "the next one's):\n\n"
           "| dataset | demos kept / target | attempts (ok) | generation wall s (sum over "
           "attempts) | subgoals recorded | after Merge | removed by Merge | contact "
           "misoperations | of those removed entirely |\n"
           "|---|---|---|---|---|---|---|---|---|\n")
    for (task, short), r in rows.items():
        target = TARGET[short] if task != "lift" else "-"
        md += (f"| {task}_{short} | {r['kept']} / {target} | {r['attempts']} ({r['successes']}) "
               f"| {r['seconds']:.0f} | {r['recorded']} | {r['merged']} | {r['removed']} | "
               f"{r['misop_touched']} | {r['misop_removed']} |\n")
    if args.out:
        path = Path(args.out)
        path.write_text(md)
    else:
        path = write_result("robosuite_experts", md)
    print(md)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
