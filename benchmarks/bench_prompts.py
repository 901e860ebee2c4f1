"""Prompt guidance on Push-T: controllability from fixed states, and a simulated supervisor.

    python benchmarks/bench_prompts.py control    [--n 50]      # the paper's prompt figure
    python benchmarks/bench_prompts.py supervisor [--seeds 50]  # the Move-T prompt table shape
    python benchmarks/bench_prompts.py report                   # rebuild results/prompts.md

``control``: from fixed start states, one prompt on the left and one on the right of the
block (the finger position at either end of the T's bar); ``--n`` sampled closed-loop
trajectories (``--steps`` env steps) per prompt; the fraction that passes within τ_f of the
prompt and the mean closest distance, for HDP η = 0.001, HDP η = 0 and Diffusion Policy
(which ignores prompts), plus each policy without a prompt for reference; the trajectories
go to ``docs/images/prompt_guidance.png`` coloured by prompt.
``supervisor``: Push-T score on the test seeds with and without
:class:`~torchrl_hdp.eval.supervisor.PushTSupervisor` (≤ 3 prompts per episode).

Checkpoints (``recipes/pusht.py`` runs) default to ``outputs/pusht_cpu_v2`` (HDP η = 0.001),
``outputs/pusht_cpu_eta0`` (HDP η = 0) and ``outputs/pusht_cpu_v2_dp`` (Diffusion Policy);
missing ones are skipped and said so. Raw results go to ``outputs/bench_prompts/*.json``;
each part rewrites ``benchmarks/results/prompts.md`` from all the raw results present.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from torchrl.envs import SerialEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hdp.envs.history import observation_history
from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.envs.pusht_sim import AGENT_RADIUS, pose_to_world
from torchrl_hdp.eval import evaluate, test_seeds
from torchrl_hdp.eval.prompts import PromptedPolicy, PromptQueue
from torchrl_hdp.eval.supervisor import PushTSupervisor
from torchrl_hdp.recipe import load_policy

try:
    from benchmarks.common import header, write_result
except ImportError:  # run as a script
    from common import header, write_result

ROOT = Path(__file__).resolve().parents[1]

RAW = ROOT / "outputs" / "bench_prompts"
PNG = ROOT / "docs" / "images" / "prompt_guidance.png"
POLICIES = {"HDP η=0.001": "outputs/pusht_cpu_v2", "HDP η=0": "outputs/pusht_cpu_eta0",
            "Diffusion Policy": "outputs/pusht_cpu_v2_dp"}
#: start states [agent x, y, block x, y, theta]: the agent above the T, and below an upside-down T
STATES = {"A": (256.0, 120.0, 256.0, 280.0, 0.0), "B": (256.0, 440.0, 256.0, 200.0, math.pi)}
TAU_F = 7.5


def side_prompts(state: tuple[float, ...]) -> dict[str, list[float]]:
    """Finger positions touching either end of the T's bar (local x = ∓60, mid-height).

    >>> side_prompts(STATES["A"])["left"]
    [181.0, 295.0]
    """
    local = np.array([[-60.0 - AGENT_RADIUS, 15.0], [60.0 + AGENT_RADIUS, 15.0]])
    a, b = pose_to_world(local, state[2:]).tolist()
    left, right = sorted([a, b], key=lambda p: p[0])
    return {"left": [round(v, 1) for v in left], "right": [round(v, 1) for v in right]}


class _Start(PushTEnv):
    """A Push-T env whose every reset is the same given state."""

    def __init__(self, state: tuple[float, ...], **kwargs) -> None:
        super().__init__(**kwargs)
        self.start = list(state)

    def _reset(self, tensordict=None, **kwargs):
        return super()._reset(None, reset_state=self.start)


def rollouts(policy, state, prompt, n: int, steps: int) -> np.ndarray:
    """Agent paths ``(n, steps, 2)`` of ``n`` sampled rollouts from ``state`` with ``prompt``."""
    queue = PromptQueue(num_envs=n, tau_f=TAU_F)
    if prompt is not None:
        queue.push(prompt)
    prompted = PromptedPolicy(policy, queue)
    env = TransformedEnv(SerialEnv(n, [lambda: _Start(state, max_steps=1000)] * n),
                         observation_history(2))
    try:
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            td = env.rollout(steps, prompted, break_when_any_done=False)
    finally:
        env.close()
    return td["agent_pos"].numpy()


def control(args: argparse.Namespace) -> None:
    RAW.mkdir(parents=True, exist_ok=True)
    for name, ckpt in POLICIES.items():
        if args.only and name not in args.only:
            continue
        if not (ROOT / ckpt / "last.pt").exists():
            print(f"skip {name}: no {ckpt}/last.pt")
            continue
        torch.manual_seed(args.seed)
        policy, _ = load_policy(ROOT / ckpt)
        step = torch.load(ROOT / ckpt / "last.pt", weights_only=False, map_location="cpu")["step"]
        out = {"policy": name, "ckpt": ckpt, "train_step": step, "n": args.n,
               "steps": args.steps, "states": {}}
        for sname, state in STATES.items():
            prompts = side_prompts(state)
            rows, paths = {}, {}
            for pname, prompt in [*prompts.items(), ("none", None)]:
                t0 = time.perf_counter()
                ag = rollouts(policy, state, prompt, args.n, args.steps)
                paths[pname] = ag[:, :, :].round(1).tolist()
                for target_name, target in prompts.items():
                    if pname not in (target_name, "none"):
                        continue
                    d = np.hypot(*(ag - np.array(target)).transpose(2, 0, 1)).min(-1)
                    key = target_name if pname != "none" else f"none→{target_name}"
                    rows[key] = {"hit": float((d <= TAU_F).mean()), "closest": float(d.mean()),
                                 "closest_median": float(np.median(d))}
                print(f"{name} state {sname} prompt {pname}: {time.perf_counter() - t0:.0f} s",
                      flush=True)
            out["states"][sname] = {"state": list(state), "prompts": prompts, "rows": rows,
                                    "paths": paths}
        tag = name.replace(" ", "_").replace("=", "").replace("η", "eta")
        (RAW / f"control_{tag}.json").write_text(json.dumps(out))
    plot()
    report()


def plot() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchrl_hdp.envs.pusht_sim import block_polygons

    raws = [json.loads(p.read_text()) for p in sorted(RAW.glob("control_*.json"))]
    order = list(POLICIES)
    raws.sort(key=lambda r: order.index(r["policy"]) if r["policy"] in order else 99)
    if not raws:
        return
    fig, axes = plt.subplots(len(STATES), len(raws), figsize=(3.6 * len(raws), 3.6 * len(STATES)),
                             squeeze=False)
    colours = {"left": "tab:red", "right": "tab:blue"}
    for c, raw in enumerate(raws):
        for r, sname in enumerate(STATES):
            ax = axes[r, c]
            st = raw["states"].get(sname)
            if st is None:
                continue
            for piece in block_polygons(st["state"][2:]):
                ax.fill(piece[:, 0], piece[:, 1], color="0.6", zorder=1)
            for pname, colour in colours.items():
                for path in st["paths"][pname]:
                    p = np.asarray(path)
                    ax.plot(p[:, 0], p[:, 1], color=colour, alpha=0.25, lw=0.8, zorder=2)
                x, y = st["prompts"][pname]
                ax.plot(x, y, "x", color=colour, ms=14, mew=3.5, zorder=4)
                ax.plot(x, y, "x", color="k", ms=14, mew=1.0, zorder=5)
            ax.add_patch(plt.Circle(st["state"][:2], AGENT_RADIUS, color="orange", zorder=3))
            ax.set_xlim(0, 512)
            ax.set_ylim(512, 0)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            rows = st["rows"]
            ax.set_title(f"{raw['policy']}, state {sname}\nwithin τ_f: left "
                         f"{rows['left']['hit']:.0%}, right {rows['right']['hit']:.0%}",
                         fontsize=9)
    fig.suptitle(f"Prompt guidance on Push-T: {raws[0]['n']} sampled trajectories per prompt "
                 f"(cross), coloured by prompt", fontsize=10)
    fig.tight_layout()
    PNG.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(PNG, dpi=110)
    plt.close(fig)


def supervisor(args: argparse.Namespace) -> None:
    RAW.mkdir(parents=True, exist_ok=True)
    seeds = test_seeds(args.seeds)
    runs = [("Diffusion Policy", False), ("HDP η=0.001", False), ("HDP η=0.001", True)]
    if (ROOT / POLICIES["HDP η=0"] / "last.pt").exists() and args.with_eta0:
        runs += [("HDP η=0", False), ("HDP η=0", True)]
    if args.only:
        runs = [r for r in runs if r[0] in args.only]
    if args.no_stall:  # the paper's two triggers only: wall and oscillation
        runs = [r for r in runs if r[1]]
    variant = "wall + oscillation" if args.no_stall else "wall + oscillation + stall"
    for name, supervised in runs:
        ckpt = POLICIES[name]
        if not (ROOT / ckpt / "last.pt").exists():
            print(f"skip {name}: no {ckpt}/last.pt")
            continue
        torch.manual_seed(args.seed)
        policy, cfg = load_policy(ROOT / ckpt)
        t = cfg["task"]
        prompted = PromptedPolicy(policy, PromptQueue(num_envs=None, tau_f=t["tau_f"]))
        # rollouts counted in calls: an auto-reset of all 10 envs at once is not a new rollout
        sup = PushTSupervisor(prompted, seed=args.seed, rollout_steps=t["max_steps"],
                              **({"stall_steps": 0} if args.no_stall else {})
                              ) if supervised else None
        t0 = time.perf_counter()
        def make_env(s: int, max_steps: int = t["max_steps"]) -> PushTEnv:
            return PushTEnv(seed=s, max_steps=max_steps)

        res = evaluate(sup or prompted, make_env, seeds, T_o=t["T_o"],
                       max_steps=t["max_steps"], num_envs=10)
        out = {"policy": name, "ckpt": ckpt, "supervised": supervised,
               "rules": variant if supervised else None, "score": res["score"],
               "success_rate": res["success_rate"], "per_seed": res["per_seed"],
               "seconds": round(time.perf_counter() - t0, 1)}
        if sup is not None:
            out["supervisor"] = sup.summary()
            out["prompts_per_episode"] = sup.prompts_per_episode(first_only=True)
            out["events"] = [list(e) for e in sup.events]
        print(f"{name} supervised={supervised}: score {res['score']:.3f} "
              f"({out['seconds']} s) {out.get('supervisor', '')}", flush=True)
        tag = name.replace(" ", "_").replace("=", "").replace("η", "eta")
        suffix = "_nostall" if supervised and args.no_stall else ""
        (RAW / f"supervisor_{tag}_{int(supervised)}{suffix}.json").write_text(json.dumps(out))
    report()


def report() -> None:
    md = header("Prompt guidance (Push-T)")
    md += ("The tables come from `python benchmarks/bench_prompts.py supervisor`, "
           "`python benchmarks/bench_prompts.py supervisor --no-stall --only 'HDP η=0.001'`, "
           "`python benchmarks/bench_prompts.py supervisor --with-eta0 --only 'HDP η=0'` and "
           "`python benchmarks/bench_prompts.py control` (each run rewrites this file from all "
           "the raw results in `outputs/bench_prompts/`), with `OMP_NUM_THREADS=1` on the "
           "machine above, shared with other jobs (the seconds are not comparable timings).\n\n")
    sup = [json.loads(p.read_text()) for p in sorted(RAW.glob("supervisor_*.json"))]
    if sup:
        n = len(sup[0]["per_seed"])
        md += (f"### Simulated supervisor (the Move-T prompt table's shape), {n} test seeds\n\n"
               "Push-T score = mean over seeds of the episode's max reward; the supervisor "
               "(`torchrl_hdp/eval/supervisor.py`) prompts at most 3 times per episode, choosing "
               "the prompt with the scripted demonstrator's planner. Diffusion Policy cannot "
               "take prompts. `Δ` = the paired per-seed difference to the same policy "
               "unsupervised (mean ± standard error; seeds better / worse by more than 0.05). "
               "`prompts by reason`: what triggered them (wall, oscillation, stall) and how "
               "they ended (reached, agreed = the Guider's contact came within 20 px, touched = "
               "the push began, timeout), over all episodes including those after a `done`.\n\n"
               "| policy | checkpoint | supervisor | score | success | Δ | "
               "prompts / episode (mean, max) | prompts by reason |\n"
               "|---|---|---|---|---|---|---|---|\n")
        plain = {r["policy"]: r for r in sup if not r["supervised"]}
        order = {"Diffusion Policy": 0, "HDP η=0.001": 1, "HDP η=0": 2}
        for r in sorted(sup, key=lambda r: (order.get(r["policy"], 9), r["supervised"],
                                            r.get("rules") or "")):
            s = r.get("supervisor")
            per = r.get("prompts_per_episode", [])
            counts = f"{np.mean(per[:n]) if per else 0:.2f}, {max(per, default=0)}" if s else "–"
            reasons = ", ".join(f"{k} {v}" for k, v in sorted(s["reasons"].items())) if s else "–"
            rules = r.get("rules") or "wall + oscillation + stall"
            delta = "–"
            base = plain.get(r["policy"])
            if s and base is not None and len(base["per_seed"]) == len(r["per_seed"]):
                d = np.array([a["score"] - b["score"] for a, b in zip(r["per_seed"],
                                                                    base["per_seed"])])
                delta = (f"{d.mean():+.3f} ± {d.std(ddof=1) / np.sqrt(len(d)):.3f} "
                         f"({(d > 0.05).sum()} / {(d < -0.05).sum()})")
            md += (f"| {r['policy']} | `{r['ckpt']}` | {('yes: ' + rules) if s else 'no'} | "
                   f"{r['score']:.3f} | {r['success_rate']:.2f} | {delta} | {counts} | "
                   f"{reasons} |\n")
        md += "\n"
    ctl = [json.loads(p.read_text()) for p in sorted(RAW.glob("control_*.json"))]
    if ctl:
        c0 = ctl[0]
        md += (f"### Controllability from fixed states ({c0['n']} sampled trajectories per "
               f"prompt, {c0['steps']} env steps, τ_f = {TAU_F} px)\n\n"
               "Prompts: the finger position at the left / right end of the T's bar. "
               "`hit` = fraction of trajectories passing within τ_f of the prompt; `closest` = "
               "mean closest distance (px). `no prompt` = the same policy unprompted, measured "
               "against the same points.\n\n"
               f"![prompt guidance](../../docs/images/{PNG.name})\n\n"
               "| policy | train step | state | prompt | hit | closest (px) | no prompt: hit | "
               "no prompt: closest |\n|---|---|---|---|---|---|---|---|\n")
        order = list(POLICIES)
        for raw in sorted(ctl, key=lambda r: order.index(r["policy"]) if r["policy"] in order
                          else 9):
            for sname, st in raw["states"].items():
                for side in ("left", "right"):
                    a, b = st["rows"][side], st["rows"][f"none→{side}"]
                    md += (f"| {raw['policy']} | {raw['train_step']} | {sname} | {side} "
                           f"{tuple(st['prompts'][side])} | {a['hit']:.2f} | "
                           f"{a['closest']:.1f} | {b['hit']:.2f} | {b['closest']:.1f} |\n")
        md += "\nStart states `[agent x, y, block x, y, θ]`: " + ", ".join(
            f"{k} = {list(map(lambda v: round(v, 2), s))}" for k, s in STATES.items()) + ".\n"
    print(f"wrote {write_result('prompts', md)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("part", choices=["control", "supervisor", "report"])
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--with-eta0", action="store_true")
    parser.add_argument("--no-stall", action="store_true",
                        help="supervisor: only the wall and oscillation rules")
    parser.add_argument("--only", action="append", choices=list(POLICIES),
                        help="measure only these policies (repeatable)")
    args = parser.parse_args()
    if args.part == "control":
        control(args)
    elif args.part == "supervisor":
        supervisor(args)
    else:
        report()


if __name__ == "__main__":
    main()
