"""The HDP-vs-Diffusion-Policy study: every arm's command, resumable runs, and the report.

Usage::

    python benchmarks/study.py list                   # the arms and their commands
    OMP_NUM_THREADS=1 python benchmarks/study.py run pusht_dp   # one arm, all its seeds
    python benchmarks/study.py keep pusht_dp          # commit-able copies of finished runs
    OMP_NUM_THREADS=1 python benchmarks/study.py analyse pusht_hdp  # Guider error + oracle
    python benchmarks/study.py report                 # benchmarks/results/study.md + plot

Each arm is a recipe run per training seed under ``outputs/study/<arm>_seed<k>`` (re-running a
command resumes from its ``last.pt``); a finished run's ``eval.json`` and ``config.yaml`` are
copied to ``benchmarks/results/study_runs/`` (committed: ``outputs/`` does not outlive the
machine), and ``run`` skips the seeds kept there. ``analyse`` (run by ``run`` after each Push-T
HDP seed, while its checkpoint exists) adds ``analysis.json``: the run's Guider scored on
held-out demos (:func:`guider_error`) and the run scored with oracle contacts
(``benchmarks/bench_oracle.py``). The protocol is the
paper's: 50-seed evaluations at 10 checkpoints of the Actor's training (max and mean of the
last 10) and a final 50-seed evaluation, whose per-test-seed scores are compared paired
(HDP seed k against Diffusion Policy seed k on the same test seeds, pooled over k):
:func:`~torchrl_hdp.eval.stats.paired_comparison`. Run two arms at a time on this 2-core machine.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
from pathlib import Path

try:
    from benchmarks.common import md_row, paired_cells, write_result
except ImportError:  # run as a script
    from common import md_row, paired_cells, write_result

from torchrl_hdp._io import atomic_path
from torchrl_hdp.eval import protocol_summary
from torchrl_hdp.eval.stats import paired_comparison

ROOT = Path(__file__).resolve().parents[1]

OUT = ROOT / "outputs" / "study"
#: finished runs' eval.json + config.yaml, committed: outputs/ does not outlive a machine
KEPT = ROOT / "benchmarks" / "results" / "study_runs"
SEEDS = (0, 1, 2)
DIST = "task.contact_sensing=distance"
CAN = ["data.dataset=ph", "data.n_demos=100", "train.eval_every=800"]
#: arm -> (recipe, arguments); the Push-T `cpu` preset evaluates 50 seeds every 1300 Actor steps.
#: ``method=dp`` is Diffusion Policy (``model.use_guider=false loss.eta=0``, what the kept runs
#: of the DP arms were started with)
ARMS: dict[str, tuple[str, list[str]]] = {
    "pusht_hdp": ("pusht.py", [DIST]),  # the default sensing since 2026-12-21
    "pusht_dp": ("pusht.py", ["method=dp"]),
    "pusht_hdp_collision": ("pusht.py", ["task.contact_sensing=collision"]),  # the old default
    "pusht_hdp_eta0": ("pusht.py", [DIST, "loss.eta=0"]),
    "pusht_hdp_nearest": ("pusht.py", [DIST, "task.contact_scheme=nearest"]),
    "pusht_hdp_paper_noise": ("pusht.py", [DIST, "loss.noise=paper"]),
    "can_hdp": ("robomimic.py", ["task=can", DIST, *CAN]),
    "can_dp": ("robomimic.py", ["task=can", "method=dp", *CAN]),
}
#: the paired comparisons of the report: (A, B)
PAIRS = [("pusht_hdp", "pusht_dp"), ("can_hdp", "can_dp"), ("pusht_hdp", "pusht_hdp_collision"),
         ("pusht_hdp_collision", "pusht_dp"), ("pusht_hdp_eta0", "pusht_hdp"),
         ("pusht_hdp_nearest", "pusht_hdp"), ("pusht_hdp_paper_noise", "pusht_hdp")]


def command(arm: str, seed: int) -> list[str]:
    recipe, extra = ARMS[arm]
    return [sys.executable, str(ROOT / "recipes" / recipe), "preset=cpu", *extra,
            f"train.seed={seed}", "train.progress=false",
            f"train.out_dir={OUT / f'{arm}_seed{seed}'}"]


def run(arm: str, seeds: list[int]) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    for seed in seeds:
        if (KEPT / f"{arm}_seed{seed}" / "eval.json").exists():
            print(f"{arm} seed {seed}: done ({KEPT / f'{arm}_seed{seed}'})", flush=True)
            continue
        cmd = command(arm, seed)
        print(" ".join(cmd[1:]), flush=True)
        subprocess.run(cmd, check=True, cwd=ROOT, env=env)
        keep(arm, seed)
        if analysable(arm):
            analyse(arm, seed)


#: held-out Push-T demos for the Guider's error: data seed 1 (episode seeds 1000+), none of
#: them among the training demos (data seed 0: episode seeds 0..n-1)
HELD_OUT = {"root": ROOT / "outputs" / "data" / "pusht_heldout", "n": 20, "data_seed": 1}


def _bench(name: str):
    """A sibling benchmark module, whether this file runs as a script or as ``benchmarks.study``."""
    import importlib

    try:
        return importlib.import_module(f"benchmarks.{name}")
    except ImportError:
        return importlib.import_module(name)


def analysable(arm: str) -> bool:
    """Push-T arms with a Guider: their Guider's held-out error and oracle contacts are measured."""
    return arm.startswith("pusht") and "method=dp" not in ARMS[arm][1]


def held_out_buffer(run: Path, windows: int = 1024, demos: dict | None = None):
    """The held-out demos (``HELD_OUT``, or ``demos``: the same keys) as a replay buffer of
    ``windows``-sized batches, labelled by ``run``'s own ``task`` settings (sensing, scheme) and
    normalised by its normaliser; with the run's loaded policy."""
    import math

    from torchrl_hdp.data import PhasedContacts, make_replay_buffer
    from torchrl_hdp.envs.pusht_sim import t_outline_points
    from torchrl_hdp.experts.collect import pusht_demos
    from torchrl_hdp.recipe import load_policy
    from torchrl_hdp.recipe.parts import sense_contacts

    policy, cfg = load_policy(run)
    t = cfg["task"]
    demos = HELD_OUT if demos is None else demos
    episodes = pusht_demos(demos["root"], demos["n"], seed=demos["data_seed"],
                           max_steps=t["max_steps"], progress=False)
    keep_keys = ("observation", "action", "fingers", "in_contact", "object_pose")
    episodes = [e.select(*keep_keys) for e in episodes]
    episodes = sense_contacts(episodes, t["contact_sensing"], t_outline_points(1.0),
                              radius=t["finger_radius"], margin=t["contact_margin"])
    labeller = PhasedContacts(T_r=t["T_r"], R=t["R"], tau_l=t["tau_l"],
                              tau_r=math.radians(t["tau_r_deg"]), tau_f=t["tau_f"],
                              scheme=t["contact_scheme"])
    rb = make_replay_buffer(episodes, T_o=t["T_o"], T_p=t["T_p"], T_r=t["T_r"],
                            batch_size=windows, storage="tensor", seed=12345,
                            transforms=[labeller, policy.normaliser],
                            observation_keys=("observation",))
    return rb, policy


def guider_error(run: Path, k: int = 8, windows: int = 1024, guider=None) -> dict[str, float]:
    """A trained run's EMA Guider (or ``guider``, one trained in the run's normalised space) on
    windows of the held-out demos (:func:`held_out_buffer`): flag accuracy, median position
    error (px) of one sample and of the best of ``k``."""
    held_out_error = _bench("bench_guider").held_out_error
    rb, policy = held_out_buffer(run, windows)
    guider = policy.planner.guider if guider is None else guider
    return held_out_error(guider, rb.sample(), policy.normaliser, k)

def analyse(arm: str, seed: int) -> Path:
    """``analysis.json`` of a finished Push-T HDP run (its checkpoint must still be in outputs/):
    the Guider's held-out error and the oracle benchmark's per-test-seed scores."""
    from torchrl_hdp.eval import write_json

    score = _bench("bench_oracle").score

    src, dst = OUT / f"{arm}_seed{seed}", KEPT / f"{arm}_seed{seed}"
    out = {"guider": guider_error(src)}
    print(f"{arm} seed {seed}: Guider held-out {out['guider']}", flush=True)
    out["oracle"] = score(src, 50, 0)
    out["oracle"].pop("run")
    dst.mkdir(parents=True, exist_ok=True)
    write_json(out, dst / "analysis.json")
    return dst / "analysis.json"


def keep(arm: str, seed: int) -> Path:
    """Copy a finished run's eval.json and config.yaml under ``KEPT`` (atomically)."""
    src, dst = OUT / f"{arm}_seed{seed}", KEPT / f"{arm}_seed{seed}"
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("config.yaml", "eval.json"):
        with atomic_path(dst / name) as tmp:
            tmp.write_bytes((src / name).read_bytes())
    return dst


def load(arm: str) -> list[dict]:
    """The finished runs of ``arm`` (their eval.json), in seed order."""
    runs = []
    for seed in SEEDS:
        path = run_dir(arm, seed) / "eval.json"
        if path.exists():
            runs.append({"seed": seed, **json.loads(path.read_text())})
    return runs


def run_dir(arm: str, seed: int) -> Path:
    """Where a finished run's eval.json and config.yaml are: the kept copy, else outputs/."""
    kept = KEPT / f"{arm}_seed{seed}"
    return kept if (kept / "eval.json").exists() else OUT / f"{arm}_seed{seed}"


def pretrain_steps(arm: str, seed: int) -> int:
    """The Guider + Critic steps before the Actor's of a run (none without Guider and Critic)."""
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(run_dir(arm, seed) / "config.yaml")
    trains_first = cfg.model.use_guider or cfg.loss.eta > 0
    return int(cfg.train.pretrain_steps) if trains_first and cfg.train.schedule == "sequential" \
        else 0


def _scores(run: dict, success: bool) -> list[float]:
    key = "success" if success else "score"
    return [float(r[key]) for r in run["per_seed"]]


def report(plot: bool = True) -> str:
    # the title and commands RESULTS.md showed by hand, so that a report keeps them
    md = ("# The study: HDP vs Diffusion Policy over training seeds (`cpu` preset, "
          f"{datetime.date.today().isoformat()})\n\n")
    md += ("Commands: `python benchmarks/study.py list` (each arm: `python recipes/pusht.py "
           "preset=cpu [overrides] train.seed=K`, K = 0, 1, 2; Diffusion Policy: `method=dp`; "
           "Can-ph: `python recipes/robomimic.py preset=cpu task=can data.dataset=ph "
           "data.n_demos=100 train.eval_every=800`); runs: `OMP_NUM_THREADS=1 python "
           "benchmarks/study.py run ARM`; report: `python benchmarks/study.py report`; machine: "
           "the 2-core AMD EPYC, 1 thread a run, two runs at a time next to test jobs.\n\n")
    md += ("Protocol: the `cpu` presets, training seeds 0, 1, 2; 50-seed evaluations at 10 "
           "checkpoints of the Actor's training (max and mean of the last 10) and a final "
           "50-seed evaluation (test seeds 100000..100049). Commands: "
           "`python benchmarks/study.py list`.\n\n")
    md += ("| arm | seeds done | final score (mean, range) | max | mean of last 10 |\n"
           "|---|---|---|---|---|\n")
    for arm in ARMS:
        runs = load(arm)
        if not runs:
            md += f"| {arm} | 0 | | | |\n"
            continue
        key = "success_rate" if arm.startswith("can") else "score"
        finals = [r[key] for r in runs]
        hist = [[p[key] for p in r["periodic"]] + [r[key]] for r in runs]
        summ = protocol_summary(hist)
        md += (f"| {arm} | {len(runs)} ({', '.join(str(r['seed']) for r in runs)}) | "
               f"{sum(finals) / len(finals):.3f} ({min(finals):.3f}–{max(finals):.3f}) | "
               f"{summ['max']:.3f} | {summ['last']:.3f} |\n")
    md += ("\nPaired per test seed, pooled over the training seeds both arms have finished "
           "(A − B; Can: success 0/1):\n\n| A | B | seeds | pairs | A | B | A − B (± s.e.) | "
           "per seed | wins / ties / losses | sign test p |\n" + "|---" * 10 + "|\n")
    for a, b in PAIRS:
        ra, rb = {r["seed"]: r for r in load(a)}, {r["seed"]: r for r in load(b)}
        common = sorted(set(ra) & set(rb))
        if not common:
            continue
        success = a.startswith("can")
        c = paired_comparison([_scores(ra[s], success) for s in common],
                              [_scores(rb[s], success) for s in common])
        md += md_row(a, b, len(common), c["n"], *paired_cells(c, per_run=True))
    md += analysis_table()
    md += ablation_table()
    notes = ROOT / "benchmarks" / "results" / "study_notes.md"
    if notes.exists():  # what the numbers alone do not say: which code ran, what is missing
        md += "\n" + notes.read_text()
    if plot:
        path = plot_curves()
        if path is not None:
            md += f"\n![50-seed score against Actor step](../../docs/images/{path.name})\n"
    return md


def analysis_table() -> str:
    """Per run: final score, the Guider's held-out error, and the oracle benchmark's scores."""
    rows, pooled = [], {}
    for arm in ARMS:
        for seed in SEEDS:
            path = KEPT / f"{arm}_seed{seed}" / "analysis.json"
            if not path.exists():
                continue
            a = json.loads(path.read_text())
            final = json.loads((KEPT / f"{arm}_seed{seed}" / "eval.json").read_text())["score"]
            g, o = a["guider"], a["oracle"]
            mean = {k: sum(o[k]) / len(o[k]) if k in o else float("nan")
                    for k in ("guider", "raw", "oracle", "medoid8")}
            rows.append(f"| {arm} | {seed} | {final:.3f} | {g['flag_acc']:.3f} "
                        f"({g['contact_share']:.2f}) | {g['pos_err_median']:.1f} | "
                        f"{g['pos_err_best_median']:.1f} | {mean['guider']:.3f} | "
                        f"{mean['raw']:.3f} | {mean['oracle']:.3f} | {mean['medoid8']:.3f} |")
            pooled.setdefault(arm, []).append(o)
    if not rows:
        return ""
    md = ("\nPer run (``study.py analyse``): the Guider on 1024 windows of 20 held-out demos "
          "(flag accuracy, with the labels' contact share; median position error in px of one "
          "sample and of the best of 8), and the same checkpoint re-scored on the 50 test seeds "
          "with its Guider, the raw hand-off, oracle contacts and the medoid of 8 Guider samples "
          "(`bench_oracle.py`):\n\n"
          "| arm | seed | final | flag acc. (share) | pos. err. | best of 8 | Guider | raw | "
          "oracle | medoid of 8 |\n" + "|---" * 10 + "|\n" + "\n".join(rows) + "\n")
    md += "\n| arm | runs | oracle − Guider (± s.e.) | sign p |\n|---|---|---|---|\n"
    for arm, os_ in pooled.items():
        c = paired_comparison([o["oracle"] for o in os_], [o["guider"] for o in os_])
        md += md_row(arm, len(os_), *paired_cells(c, means="", record=False))
    return md


def ablation_table(base: str = "pusht_hdp") -> str:
    """Each analysed ablation against ``base`` on every 50-seed evaluation the two share.

    One evaluation is good to about ±0.05, so the final score alone can mislead: the same pair is
    also compared on the re-scored checkpoints (``analyse``: Guider, oracle contacts) and on the
    mean of the final and the re-scored Guider evaluation per test seed.
    """
    def evals(arm: str, seed: int) -> dict[str, list[float]] | None:
        d = KEPT / f"{arm}_seed{seed}"
        if not (d / "analysis.json").exists():
            return None
        o = json.loads((d / "analysis.json").read_text())["oracle"]
        final = _scores(json.loads((d / "eval.json").read_text()), success=False)
        return {"final": final, "Guider": o["guider"], "oracle": o["oracle"],
                "final and Guider averaged": [(a + b) / 2 for a, b in zip(final, o["guider"])]}

    rows = []
    for arm in ARMS:
        if arm == base or not analysable(arm):
            continue
        pairs = [(evals(arm, s), evals(base, s)) for s in SEEDS]
        pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
        if not pairs:
            continue
        for name in pairs[0][0]:
            c = paired_comparison([a[name] for a, _ in pairs], [b[name] for _, b in pairs])
            rows.append(md_row(arm, len(pairs), name, *paired_cells(c, record=False)))
    if not rows:
        return ""
    return (f"\nAblations against `{base}` on each evaluation of the same checkpoints (paired per "
            "test seed over the seeds both have analysed; one 50-seed evaluation is good to "
            "about ±0.05):\n\n| arm | seeds | evaluation | arm | "
            f"{base} | difference (± s.e.) | sign p |\n" + "|---" * 7 + "|\n" + "".join(rows))


def plot_curves() -> Path | None:
    """50-seed score against Actor step: mean and range over seeds, one colour per arm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(6, 3.5))
    drawn = False
    for arm in ("pusht_hdp", "pusht_dp", "pusht_hdp_collision", "pusht_hdp_eta0",
                "pusht_hdp_nearest"):
        runs = load(arm)
        if not runs:
            continue
        curves = []
        for r in runs:
            curves.append({int(p["step"]) - pretrain_steps(arm, r["seed"]): p["score"]
                           for p in r["periodic"]})
        steps = sorted(set.intersection(*(set(c) for c in curves)))
        if not steps:
            continue
        y = np.array([[c[s] for s in steps] for c in curves])
        ax.plot(steps, y.mean(0), label=f"{arm} ({len(runs)} seeds)")
        ax.fill_between(steps, y.min(0), y.max(0), alpha=0.2)
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel("Actor step")
    ax.set_ylabel("Push-T score (50 test seeds)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = ROOT / "docs" / "images" / "study_pusht.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list")
    p_run = sub.add_parser("run")
    p_run.add_argument("arm", choices=sorted(ARMS))
    p_run.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    p_keep = sub.add_parser("keep", help="copy finished runs of outputs/study under KEPT")
    p_keep.add_argument("arm", choices=sorted(ARMS))
    p_keep.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    p_an = sub.add_parser("analyse", help="Guider held-out error + oracle of finished runs")
    p_an.add_argument("arm", choices=sorted(a for a in ARMS if analysable(a)))
    p_an.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    sub.add_parser("report")
    args = parser.parse_args(argv)
    if args.cmd == "list":
        for arm in ARMS:
            print(f"{arm}: OMP_NUM_THREADS=1 " + " ".join(command(arm, 0)[1:]).replace(
                "train.seed=0", "train.seed=K").replace("_seed0", "_seedK"))
    elif args.cmd == "run":
        run(args.arm, args.seeds)
    elif args.cmd == "analyse":
        for seed in args.seeds:
            if (OUT / f"{args.arm}_seed{seed}" / "last.pt").exists():
                print(analyse(args.arm, seed))
    elif args.cmd == "keep":
        for seed in args.seeds:
            if (OUT / f"{args.arm}_seed{seed}" / "eval.json").exists():
                print(keep(args.arm, seed))
    else:
        md = report()
        print(md)
        print(write_result("study", md))


if __name__ == "__main__":
    main()
