"""The Move-T prompt table (the paper's Tab. "Prompt Guidance Experiment Results in Move-T Task"):
Diffusion Policy, HDP and HDP with a simulated supervisor's prompts on the same test seeds.

    python benchmarks/bench_prompts_movet.py run [--hdp outputs/movet_cpu_push] \
        [--dp outputs/movet_cpu_push_dp] [--seeds 50]
    python benchmarks/bench_prompts_movet.py report    # rebuild benchmarks/results/prompts_movet.md

``run``: both runs are ``recipes/movet.py`` folders trained on the push dataset (HDP, and
``method=dp``); each policy plays the ``--seeds`` test seeds (default 50, the recipe's test
seeds) through :func:`~torchrl_hdp.eval.rollout.evaluate` with the recipe's env
(``MoveTEnv``, 10-D actions, 800 steps), HDP twice: alone, and watched by
:class:`~torchrl_hdp.eval.supervisor_movet.MoveTSupervisor` (at most 3 prompts per episode,
triggered by the T nearing a table edge or the Guider's contacts oscillating; each prompt the
push demonstrator's next contact). The three share each batch's noise stream (``evaluate``
seeds it per batch), so HDP with and without prompts act alike until the first prompt and the
comparison is paired per seed. Per policy: final IoU (the last step's), stage-1 and stage-2
success rates, falls off the table, and for the supervised run the prompts per episode by
trigger and how they ended. Raw results go to ``outputs/bench_prompts_movet/<tag>.json`` and
``report`` writes the page from every raw result there; results of a ``preset=smoke`` run are
listed as a pipeline check, never as numbers.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from torchrl_hdp._io import atomic_path
from torchrl_hdp.eval import evaluate, test_seeds
from torchrl_hdp.eval.prompts import PromptedPolicy
from torchrl_hdp.eval.supervisor_movet import MoveTSupervisor, movet_queue
from torchrl_hdp.recipe import load_policy
from torchrl_hdp.recipe import movet as movet_recipe

try:
    from benchmarks.common import header, raw_results, write_result
except ImportError:  # run as a script
    from common import header, raw_results, write_result

ROOT = Path(__file__).resolve().parents[1]
RAW = ROOT / "outputs" / "bench_prompts_movet"
#: the paper's table (7 real-robot test scenarios, push dataset)
PAPER = {"Diffusion Policy": (0.29, 0.43), "HDP": (0.29, 0.63), "HDP w/ prompts": (0.71, 0.74)}
ORDER = list(PAPER)
COMMAND = ("python benchmarks/bench_prompts_movet.py run --hdp outputs/movet_cpu_push "
           "--dp outputs/movet_cpu_push_dp")


def episode_metrics(episode) -> dict[str, Any]:
    """The recipe's last-step numbers and whether the T fell off the table (the episode
    ends there).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> nxt = TensorDict(iou=torch.tensor([[0.3], [0.1]]), success=torch.zeros(2, 1).bool(),
        ...                  stage1_success=torch.zeros(2, 1).bool(),
        ...                  off_table=torch.tensor([[False], [True]]), batch_size=[2])
        >>> episode_metrics(TensorDict(next=nxt, batch_size=[2]))["fell"]
        True
    """
    out = dict(movet_recipe.episode_metrics(episode))
    out["fell"] = bool(episode["next", "off_table"].any())
    return out


def _load(run: str | Path, want_guider: bool) -> tuple[Any, dict, dict]:
    run = Path(run)
    policy, cfg = load_policy(run)
    if cfg["task"]["name"] != "movet":
        raise SystemExit(f"{run}: a {cfg['task']['name']!r} run; expected a recipes/movet.py run")
    if cfg["data"]["dataset"] != "push":
        raise SystemExit(f"{run}: trained on dataset={cfg['data']['dataset']!r}; the prompt "
                         f"table uses the push dataset (recipes/movet.py dataset=push)")
    if bool(cfg["model"]["use_guider"]) != want_guider:
        want = "HDP (method=hdp)" if want_guider else "Diffusion Policy (method=dp)"
        raise SystemExit(f"{run}: expected a {want} run, got use_guider="
                         f"{cfg['model']['use_guider']}")
    meta = json.loads((run / "eval.json").read_text()) if (run / "eval.json").exists() else {}
    return policy, cfg, meta


def _row(name: str, run: str, cfg: dict, meta: dict, res: dict, seconds: float,
         sup: MoveTSupervisor | None) -> dict[str, Any]:
    per = res["per_seed"]
    out = {"policy": name, "run": str(run), "preset": meta.get("preset", "unknown"),
           "train_steps": meta.get("steps"), "max_steps": None, "per_seed": per,
           **movet_recipe.metrics(per),
           "fall_rate": statistics.fmean(bool(r["fell"]) for r in per),
           "seconds": round(seconds, 1)}
    if sup is not None:
        eps = sup.episodes(first_only=True)
        out["prompts_per_episode"] = [e.used for e in eps]
        out["prompt_reasons"] = [dict(e.reasons) for e in eps]
        out["prompt_ends"] = [dict(e.ends) for e in eps]
        out["supervisor"] = sup.summary()
        out["events"] = [list(e) for e in sup.events]
    return out


def run(args: argparse.Namespace) -> None:
    raw = Path(args.raw)
    raw.mkdir(parents=True, exist_ok=True)
    seeds = test_seeds(args.seeds)
    plan = [("Diffusion Policy", args.dp, False), ("HDP", args.hdp, False),
            ("HDP w/ prompts", args.hdp, True)]
    for name, run_dir, supervised in plan:
        if args.only and name not in args.only:
            continue
        policy, cfg, meta = _load(run_dir, want_guider=name != "Diffusion Policy")
        t = cfg["task"]
        max_steps = int(args.max_steps or t["max_steps"])
        t["max_steps"] = max_steps  # the env's episodes as long as the rollout: one per seed
        make_env, _ = movet_recipe.make_env_fn(OmegaConf.create(cfg))
        prompted = PromptedPolicy(policy, movet_queue())
        sup = MoveTSupervisor(prompted, seed=args.seed, stall_steps=args.stall_steps,
                              rollout_steps=max_steps) if supervised else None
        t0 = time.perf_counter()
        res = evaluate(sup or prompted, make_env, seeds, T_o=t["T_o"], max_steps=max_steps,
                       num_envs=args.num_envs, episode_metrics=episode_metrics)
        row = _row(name, run_dir, cfg, meta, res, time.perf_counter() - t0, sup)
        row["max_steps"] = max_steps
        if sup is not None:
            row["rules"] = "edge + oscillation" + (f" + stall {args.stall_steps}"
                                                   if args.stall_steps else "")
        tag = name.replace(" ", "_").replace("/", "")
        with atomic_path(raw / f"{tag}.json") as tmp:
            tmp.write_text(json.dumps(row))
        print(f"{name}: final IoU {row['final_iou']:.3f}, stage 2 {row['stage2_rate']:.2f}, "
              f"falls {row['fall_rate']:.2f} ({row['seconds']} s)"
              + (f", prompts {row['supervisor']}" if sup else ""), flush=True)
    report(args)


def paired(a: list[dict], b: list[dict]) -> dict[str, Any]:
    """Per-seed differences of ``a`` over ``b`` (same seeds): final IoU (mean ± standard
    error) and stage-2 outcomes gained / lost.

    Example:
        >>> a = [{"seed": 0, "final_iou": 0.9, "final_success": True},
        ...      {"seed": 1, "final_iou": 0.4, "final_success": False}]
        >>> b = [{"seed": 0, "final_iou": 0.5, "final_success": False},
        ...      {"seed": 1, "final_iou": 0.4, "final_success": False}]
        >>> d = paired(a, b); round(d["iou"], 3), round(d["iou_se"], 3), d["gained"], d["lost"]
        (0.2, 0.2, 1, 0)
    """
    if [r["seed"] for r in a] != [r["seed"] for r in b]:
        raise ValueError("paired(): the two results cover different seeds")
    d = np.array([x["final_iou"] - y["final_iou"] for x, y in zip(a, b)])
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")
    won = [bool(x["final_success"]) for x in a]
    was = [bool(y["final_success"]) for y in b]
    return {"iou": float(d.mean()), "iou_se": se,
            "gained": sum(w and not v for w, v in zip(won, was)),
            "lost": sum(v and not w for w, v in zip(won, was))}


def _counts(row: dict) -> tuple[str, str]:
    per = row.get("prompts_per_episode")
    if per is None:
        return "–", "–"
    reasons: dict[str, int] = {}
    for r in row["prompt_reasons"]:
        for k, v in r.items():
            reasons[k] = reasons.get(k, 0) + v
    ends: dict[str, int] = {}
    if "prompt_ends" in row:  # the scored (first) episodes' prompts, as prompts / episode
        for r in row["prompt_ends"]:
            for k, v in r.items():
                ends[k] = ends.get(k, 0) + v
    else:  # an older raw result: every episode's, auto-reset ones after a fall included
        for e in row["events"]:
            if e[3] is None:
                ends[e[2]] = ends.get(e[2], 0) + 1
    n = len(per)
    by = ", ".join(f"{k} {v / n:.2f}" for k, v in sorted(reasons.items())) or "none"
    how = ", ".join(f"{k} {v}" for k, v in sorted(ends.items())) or "–"
    return f"{np.mean(per):.2f}, {max(per, default=0)} ({by})", how


def report(args: argparse.Namespace | None = None) -> Path:
    raw = Path(args.raw) if args is not None else RAW
    rows = raw_results(raw)
    rows.sort(key=lambda r: ORDER.index(r["policy"]) if r["policy"] in ORDER else 9)
    real = [r for r in rows if r["preset"] != "smoke"]
    md = header("Prompt guidance (Move-T)")
    md += ("The paper's Move-T prompt table in simulation: Diffusion Policy, HDP and HDP with "
           "prompts from a simulated supervisor (`torchrl_hdp/eval/supervisor_movet.py`: at "
           "most 3 prompts per episode, when the T nears a table edge moving toward it or the "
           "Guider's contacts oscillate while the T makes no progress; each prompt is the push "
           "demonstrator's next contact), all trained on the push dataset and played on the "
           "same test seeds. Final IoU and success are the last step's (the paper's Move-T "
           "metric); stage 2 also needs the gripper in the end zone; `falls` = episodes that "
           "ended with the T off the table. `Δ vs HDP` = per-seed difference to HDP without "
           "prompts (final IoU mean ± standard error; stage-2 successes gained / lost). "
           "`prompts / episode` = mean, max (per trigger); `ends` = how the prompts ended "
           "(reached, agreed = the Guider's contact came within 3 cm, touched = the push began, "
           "timeout).\n\n")
    if not real:
        md += ("**Not measured yet**: no trained Move-T push runs of the `cpu` preset exist. "
               "Train them (`python recipes/movet.py preset=cpu dataset=push "
               "train.out_dir=outputs/movet_cpu_push` and `python "
               "recipes/movet.py preset=cpu dataset=push method=dp "
               "train.out_dir=outputs/movet_cpu_push_dp`), then run\n\n"
               f"    {COMMAND}\n\n")
        if rows:
            md += ("(The raw results present come from `preset=smoke` runs: a pipeline check, "
                   "whose numbers mean nothing.)\n")
        return _write(md, args)
    n = len(real[0]["per_seed"])
    md += (f"{n} test seeds; runs: " + ", ".join(sorted({f"`{r['run']}` ({r['preset']}, "
                                                          f"{r['train_steps']} steps)"
                                                          for r in real})) + ".\n\n")
    md += ("| policy | stage-2 success | stage-1 success | final IoU | falls | Δ vs HDP | "
           "prompts / episode | ends | paper: stage 2, IoU |\n"
           "|---|---|---|---|---|---|---|---|---|\n")
    base = next((r for r in real if r["policy"] == "HDP"), None)
    for r in real:
        delta = "–"
        if base is not None and r is not base and r["policy"] != "Diffusion Policy":
            d = paired(r["per_seed"], base["per_seed"])
            delta = f"{d['iou']:+.3f} ± {d['iou_se']:.3f}; +{d['gained']} / −{d['lost']}"
        counts, ends = _counts(r)
        p2, piou = PAPER.get(r["policy"], (float("nan"), float("nan")))
        md += (f"| {r['policy']} | {r['stage2_rate']:.2f} | {r['stage1_rate']:.2f} | "
               f"{r['final_iou']:.3f} | {r['fall_rate']:.2f} | {delta} | {counts} | {ends} | "
               f"{p2:.2f}, {piou:.2f} |\n")
    md += ("\nThe paper's numbers come from 7 real-robot scenarios with a human supervisor; "
           "ours from simulated seeds with a rule-based one.\n")
    return _write(md, args)


def _write(md: str, args: argparse.Namespace | None) -> Path:
    page = getattr(args, "page", None)
    if page:
        path = Path(page)
        with atomic_path(path) as tmp:
            tmp.write_text(md)
    else:
        path = write_result("prompts_movet", md)
    print(f"wrote {path}")
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("part", choices=["run", "report"])
    parser.add_argument("--hdp", default="outputs/movet_cpu_push", help="HDP run (dataset=push)")
    parser.add_argument("--dp", default="outputs/movet_cpu_push_dp", help="DP run (method=dp)")
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--num-envs", type=int, default=10)
    parser.add_argument("--max-steps", type=int, default=None,
                        help="rollout limit (default: the run's task.max_steps)")
    parser.add_argument("--stall-steps", type=int, default=0,
                        help="also prompt after this many steps without progress (0: off, the "
                             "paper's two triggers)")
    parser.add_argument("--seed", type=int, default=0, help="the supervisor's planner seed")
    parser.add_argument("--only", action="append", choices=ORDER,
                        help="measure only these rows (repeatable)")
    parser.add_argument("--raw", default=str(RAW), help="folder of the raw results")
    parser.add_argument("--page", default=None,
                        help="write the page here (default benchmarks/results/prompts_movet.md)")
    args = parser.parse_args()
    if args.part == "run":
        run(args)
    else:
        report(args)


if __name__ == "__main__":
    main()
