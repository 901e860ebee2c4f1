"""Move-T demonstrators: stage-1 / stage-2 success over seeds, final IoU, lengths, time.

    nice -n 5 python -m benchmarks.bench_movet_experts [--seeds 100] [--modes push grasp]
        [--imperfect both|no|yes] [--log outputs/movet_experts.jsonl [more logs ...]]
        [--report]

Each configuration (mode x imperfect) runs env seeds ``0 .. seeds-1`` with
:class:`~torchrl_hdp.experts.movet.MoveTExpert` (expert seed 0) on ``make_robosuite("movet")``
at the paper's 5 Hz, until the script is done (end zone held) or 800 steps; the scores are the
task's, at the **last** step: stage 2 (IoU > 0.8, T resting, gripper in the end zone), stage 1,
IoU. Every episode is appended to the JSONL log as it finishes, and
``benchmarks/results/movet_experts.md`` is rewritten after each one, so a run cut short still
reports the count it reached and the total attempted. A log from an earlier run is resumed;
further ``--log`` files (other processes' runs) are read too, and ``--report`` only rewrites the
table from the logs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from benchmarks.common import header, write_result

TARGET = 0.9


def run_episode(env, expert, seed: int, max_steps: int) -> dict:
    """One demonstration; the scores at its last step."""
    from torchrl_hdp.envs.robosuite_sim import seeded_reset

    seeded_reset(env, seed)
    expert.reset(env, seed)
    t0 = time.perf_counter()
    steps = 0
    while not expert.done and steps < max_steps:
        env.step(expert.act(env))
        steps += 1
        if env.t_off_table():
            break
    return {
        "seed": seed, "steps": steps, "iou": round(env.iou(), 4),
        "stage1": env.stage1_success(), "stage2": env.stage2_success(),
        "off_table": env.t_off_table(), "done": expert.done, "retries": expert.retries,
        "misoperations": [list(m) for m in expert.misoperations],
        "seconds": round(time.perf_counter() - t0, 2),
    }


def _table(rows: list[dict], configs: list[tuple[str, bool]], seeds: int) -> str:
    md = ("| mode | imperfect | attempted / planned | stage-2 success | stage-1 success | "
          "final IoU mean (min) | off table | length mean (min-max) | s / episode | "
          "episodes with a misoperation |\n|---|---|---|---|---|---|---|---|---|---|\n")
    for mode, imp in configs:
        rs = [r for r in rows if r["mode"] == mode and r["imperfect"] == imp]
        if not rs:
            md += f"| {mode} | {'yes' if imp else 'no'} | 0 / {seeds} |" + " - |" * 7 + "\n"
            continue
        n = len(rs)
        s2 = sum(r["stage2"] for r in rs)
        s1 = sum(r["stage1"] for r in rs)
        ious = [r["iou"] for r in rs]
        lens = [r["steps"] for r in rs]
        md += (f"| {mode} | {'yes' if imp else 'no'} | {n} / {seeds} | {s2 / n:.0%} ({s2}/{n}) "
               f"| {s1 / n:.0%} ({s1}/{n}) | {statistics.mean(ious):.3f} ({min(ious):.3f}) | "
               f"{sum(r['off_table'] for r in rs)} | {statistics.mean(lens):.0f} "
               f"({min(lens)}-{max(lens)}) | {statistics.mean(r['seconds'] for r in rs):.1f} | "
               f"{sum(bool(r['misoperations']) for r in rs)} |\n")
    return md


def _write(rows: list[dict], configs, seeds: int, when: str) -> Path:
    md = header("Move-T scripted demonstrators (push mode, grasp mode)")
    md += (f"{when}. Demonstrator: `torchrl_hdp/experts/movet.py` (`MoveTExpert`, "
           "expert seed 0), env `make_robosuite(\"movet\", control_freq=5)` (the paper's 5 Hz, "
           "at most 800 steps), env seeds 0 .. planned - 1. Scores at the episode's last step "
           "(the paper's Move-T metric): stage 2 = IoU > 0.8 with the T resting and the gripper "
           "in the end zone. Target: stage-2 success >= 90 % per mode. `nice -n 5`, "
           "`OMP_NUM_THREADS=1` processes on the shared 2-core machine while two trainings "
           "and other jobs ran: times are wall seconds under that load.\n\n")
    md += _table(rows, configs, seeds)
    fails = [r for r in rows if not r["stage2"]]
    if fails:
        md += "\nFailed episodes: " + ", ".join(
            f"{r['mode']}{'/imperfect' if r['imperfect'] else ''} seed {r['seed']} (IoU "
            f"{r['iou']:.3f}, {r['steps']} steps{', off the table' if r['off_table'] else ''})"
            for r in fails
        ) + ".\n"
    return write_result("movet_experts", md)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--modes", nargs="+", default=["push", "grasp"])
    parser.add_argument("--imperfect", choices=["both", "no", "yes"], default="both")
    parser.add_argument("--log", nargs="+", default=["outputs/movet_experts.jsonl"],
                        help="episodes are appended to the first; all are read")
    parser.add_argument("--report", action="store_true", help="only rewrite the table")
    args = parser.parse_args()
    from torchrl_hdp.envs.movet import CONTROL_FREQ, MAX_STEPS
    from torchrl_hdp.envs.robosuite_sim import make_robosuite
    from torchrl_hdp.experts.movet import MoveTExpert

    imps = {"both": [False, True], "no": [False], "yes": [True]}[args.imperfect]
    configs = [(m, i) for i in imps for m in args.modes]
    logs = [Path(p) for p in args.log]
    log = logs[0]
    log.parent.mkdir(parents=True, exist_ok=True)
    rows = [json.loads(x) for p in logs if p.exists() for x in p.read_text().splitlines()
            if x.strip()]  # fmt: skip
    unique: dict[tuple, dict] = {}  # an episode run by two processes counts once
    for r in rows:
        unique.setdefault((r["mode"], r["imperfect"], r["seed"]), r)
    rows = list(unique.values())
    seen = set(unique)
    now = time.strftime("%Y-%m-%d %H:%M")
    if args.report:
        logs_md = ", ".join(f"`{p.as_posix()}`" for p in logs)
        print(f"wrote {_write(rows, configs, args.seeds, f'Table of the logs {logs_md} ({now})')}")
        return
    started = f"Run started {now}"
    env = make_robosuite("movet", seed=0, control_freq=CONTROL_FREQ, horizon=MAX_STEPS)
    for mode, imp in configs:
        expert = MoveTExpert(mode, imperfect=imp, seed=0)
        for seed in range(args.seeds):
            if (mode, imp, seed) in seen:
                continue
            rec = {"mode": mode, "imperfect": imp, **run_episode(env, expert, seed, MAX_STEPS)}
            rows.append(rec)
            with open(log, "a") as fh:
                fh.write(json.dumps(rec) + "\n")
            path = _write(rows, configs, args.seeds, started)
            print(json.dumps(rec), flush=True)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
