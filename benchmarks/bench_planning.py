"""Planning speed settings of HDPPolicy: batch-1 latency side by side, and each one's Push-T score.

Latency (paper-size Push-T nets, batch 1, CPU; a few minutes)::

    OMP_NUM_THREADS=1 python -m benchmarks.bench_planning [--repeats 15] [--compile] [--quick]

Every setting is one HDPPolicy over copies of the same weights, timed in interleaved rounds (one
call of each per round, so load changes hit all alike): median (min-max) of the wall time and
of the thread's CPU time (``time.thread_time``: on a loaded machine it leaves out the time the
thread waited for a core), and the per-round ratio to the default. ``--compile`` adds the
``plan_compile`` setting (its compile time is printed; minutes cold on a 2-core CPU).

Scores (150 Push-T episodes = 3 checkpoints x 50 test seeds, paired per seed with the default)::

    OMP_NUM_THREADS=1 python -m benchmarks.bench_planning score \\
        outputs/pusht_cpu_cl outputs/pusht_cpu_s1 outputs/pusht_cpu_s2 [--seeds 50] \\
        [--settings fp16 int8 ...]

(``recipes/pusht.py`` runs of the ``cpu`` preset, training seeds 0, 1, 2; the compiled
settings are scored only when named: minutes of compiling per checkpoint.)

Each run folder is only read (``load_policy``). Raw results go to
``benchmarks/results/planning_raw/*.json`` (kept: the page rebuilds anywhere); both modes
rebuild ``benchmarks/results/planning.md`` from every raw result there and the reading in
``results/planning_notes.md`` (``--quick``: tiny nets, prints only, writes nothing).
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

try:
    from benchmarks.common import machine_line, md_row, paired_cells, write_result
except ImportError:  # run as a script
    from common import machine_line, md_row, paired_cells, write_result

from torchrl_hdp import Actor, Guider, HDPPolicy, SamplerConfig

ROOT = Path(__file__).resolve().parents[1]
RAW = ROOT / "benchmarks" / "results" / "planning_raw"  # kept: the page rebuilds anywhere

#: setting -> (Actor plan_weights, plan_compile, Guider DDIM steps, Actor DDIM steps); a DDIM
#: count of None keeps that module's DDPM over all its K steps
SETTINGS: dict[str, tuple[str, bool, int | None, int | None]] = {
    "default": ("fp32", False, None, None),
    "fp16": ("fp16", False, None, None),
    "int8": ("int8", False, None, None),
    "guider_ddim10": ("fp32", False, 10, None),
    "guider_ddim10+fp16": ("fp16", False, 10, None),
    "guider_ddim50": ("fp32", False, 50, None),
    "guider_ddim50+fp16": ("fp16", False, 50, None),
    "guider_ddim25+fp16": ("fp16", False, 25, None),
    "actor_ddim5": ("fp32", False, None, 5),
    "actor_ddim5+fp16": ("fp16", False, None, 5),
    "actor_ddim5+fp16+guider_ddim50": ("fp16", False, 50, 5),
    "compiled": ("fp32", True, None, None),
    "fp16+compiled": ("fp16", True, None, None),
}
DESCRIPTION = {
    "per-call plan": "plans built at every call (before this change)",
    "default": "fp32, plans built once (`plan_weights=fp32`)",
    "fp16": "Actor UNet weights fp16 (`plan_weights=fp16`)",
    "int8": "Actor UNet weights int8, dynamic activations (`plan_weights=int8`)",
    "guider_ddim10": "Guider DDIM 10 of K=100, fp32",
    "guider_ddim10+fp16": "Guider DDIM 10 + Actor fp16",
    "guider_ddim50": "Guider DDIM 50 of K=100, fp32 (`model.guider_ddim=50`)",
    "guider_ddim50+fp16": "Guider DDIM 50 + Actor fp16",
    "guider_ddim25+fp16": "Guider DDIM 25 + Actor fp16",
    "actor_ddim5": "Actor DDIM 5 of K=10, fp32 (`model.actor_ddim=5`)",
    "actor_ddim5+fp16": "Actor DDIM 5 + Actor fp16",
    "actor_ddim5+fp16+guider_ddim50": "Actor DDIM 5 + Actor fp16 + Guider DDIM 50",
    "compiled": "fp32, `plan_compile=True`: both chains compiled (inductor)",
    "fp16+compiled": "Actor fp16 + `plan_compile=True`: the Guider's chain compiled, the "
                     "Actor's fp16 chain eager",
}
SCORED = ["fp16", "int8", "guider_ddim10", "guider_ddim10+fp16", "guider_ddim50",
          "guider_ddim50+fp16", "guider_ddim25+fp16", "actor_ddim5", "actor_ddim5+fp16",
          "actor_ddim5+fp16+guider_ddim50"]
#: the latency table's rows, in order
TIMED = ["default", "per-call plan", *SCORED]


def apply_setting(planner: HDPPolicy, name: str) -> HDPPolicy:
    """Set ``planner``'s modules to setting ``name`` (in place) and return it.

    >>> p = HDPPolicy(Guider(4, 3, hidden_dims=(8,), num_diffusion_steps=20),
    ...               Actor(4, 2, 3, down_dims=(8, 16)), T_a=4)
    >>> apply_setting(p, "guider_ddim10").guider.sampler.num_inference_steps
    10
    """
    if name not in SETTINGS:
        raise ValueError(f"unknown setting {name!r}; valid settings: {list(SETTINGS)}")
    weights, compile_, guider_ddim, actor_ddim = SETTINGS[name]
    planner.actor.set_plan(weights, compile_)
    planner.actor.sampler = _sampler(actor_ddim)
    if planner.guider is not None:
        planner.guider.set_plan("fp32", compile_)
        planner.guider.sampler = _sampler(guider_ddim)
    return planner


def _sampler(ddim: int | None) -> SamplerConfig:
    return SamplerConfig("ddim", ddim) if ddim is not None else SamplerConfig()


# -- latency -------------------------------------------------------------------------------------
def _policies(quick: bool, names: list[str]) -> dict[str, HDPPolicy]:
    torch.manual_seed(0)
    guider = Guider(20, 3, 2, hidden_dims=(64, 64) if quick else (1024, 512, 256),
                    num_diffusion_steps=100).eval()
    actor = Actor(20, 2, 3, 2, 16, down_dims=(16, 32) if quick else (128, 256, 512),
                  num_diffusion_steps=10).eval()
    out = {}
    for name in names:
        g, a = copy.deepcopy(guider), copy.deepcopy(actor)
        p = HDPPolicy(g, a, T_a=8)
        if name == "per-call plan":
            g.plans = a.plans = None  # the path before plans were kept
        else:
            apply_setting(p, name)
        out[name] = p
    return out


def measure(quick: bool = False, repeats: int = 15, compile_: bool = False) -> dict:
    """Per setting: wall and CPU ms (median, min, max), the median per-round CPU-time ratio to
    the default, the first call's seconds (a compile's time), and the max difference of its
    plan from the default's for one seeded call.

    Example:
        >>> r = measure(quick=True, repeats=2)  # doctest: +SKIP
        >>> r["settings"]["default"]["ratio"]  # doctest: +SKIP
        1.0
    """
    names = list(TIMED)
    if compile_:
        names += ["compiled", "fp16+compiled"]
    policies = _policies(quick, names)
    td = TensorDict(observation=torch.randn(1, 2, 20, generator=torch.Generator().manual_seed(0)),
                    batch_size=[1])
    calls: dict[str, Callable[[], object]] = {
        n: (lambda p=p: p(td.clone())) for n, p in policies.items()}
    res: dict[str, dict] = {n: {} for n in names}
    with torch.inference_mode():
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            ref = policies["default"](td.clone())["action_plan"]
            for n, p in policies.items():
                t0 = time.perf_counter()
                plan = p(td.clone())["action_plan"]
                res[n]["first_call_s"] = time.perf_counter() - t0
                res[n]["max_diff"] = float((plan - ref).abs().max())
        with set_exploration_type(ExplorationType.RANDOM):
            for fn in calls.values():  # warm-up
                fn()
            wall: dict[str, list[float]] = {n: [] for n in names}
            cpu: dict[str, list[float]] = {n: [] for n in names}
            for _ in range(repeats):
                for n, fn in calls.items():
                    w0, c0 = time.perf_counter(), time.thread_time()
                    fn()
                    cpu[n].append((time.thread_time() - c0) * 1e3)
                    wall[n].append((time.perf_counter() - w0) * 1e3)
    for n in names:
        ratios = [c / d for c, d in zip(cpu[n], cpu["default"])]
        res[n].update(wall=_stats(wall[n]), cpu=_stats(cpu[n]), ratio=statistics.median(ratios))
    return {"machine": machine_line(), "date": time.strftime("%Y-%m-%d"), "repeats": repeats,
            "quick": quick, "settings": res}


def _stats(ms: list[float]) -> tuple[float, float, float]:
    return statistics.median(ms), min(ms), max(ms)


def latency_section(lat: dict) -> str:
    """The latency table of :func:`measure`'s result."""
    md = ("### Batch-1 latency, Push-T paper size (Guider MLP 1024-512-256 DDPM 100 + Actor "
          "UNet (128, 256, 512) DDPM 10)\n\n"
          f"- measured {lat['date']} on {lat['machine']}; {lat['repeats']} interleaved rounds"
          f"{' (tiny nets, --quick)' if lat['quick'] else ''}\n"
          "- CPU ms is the thread's CPU time (`time.thread_time`), wall ms the elapsed time: on "
          "a loaded machine the wall time also holds the waits for a core. The ratio is the "
          "median per-round CPU-time ratio to the default (< 1: faster).\n"
          "- max |Δ plan| is the largest difference from the default's action plan for one "
          "seeded call (DETERMINISTIC exploration: the same noise); first call s includes "
          "building the plans (and compiling)\n\n"
          "| setting | CPU ms, median (min–max) | wall ms, median (min–max) | ratio to default | "
          "max \\|Δ plan\\| | first call s |\n|---|---|---|---|---|---|\n")
    for n, r in lat["settings"].items():
        c, w = r["cpu"], r["wall"]
        md += (f"| {DESCRIPTION.get(n, n)} | {c[0]:.1f} ({c[1]:.1f}–{c[2]:.1f}) | "
               f"{w[0]:.1f} ({w[1]:.1f}–{w[2]:.1f}) | {r['ratio']:.2f} | {r['max_diff']:.1e} | "
               f"{r['first_call_s']:.1f} |\n")
    return md + "\n"


# -- scores -------------------------------------------------------------------------------------
def score(run: Path, n_seeds: int, seed: int, settings: list[str]) -> dict:
    """Push-T scores per test seed of ``run``'s checkpoint, the default then each setting."""
    from torchrl_hdp.envs.pusht import PushTEnv
    from torchrl_hdp.eval import evaluate, test_seeds
    from torchrl_hdp.recipe import load_policy

    policy, cfg = load_policy(run)  # reads the run folder, writes nothing there
    t = cfg["task"]
    seeds = test_seeds(n_seeds)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=ROOT).stdout.strip()
    out = {"run": str(run), "seeds": seeds, f"commit_{'_'.join(settings)}": commit,
           "date": time.strftime("%Y-%m-%d"), "machine": machine_line()}
    for name in ["default", *settings]:
        apply_setting(policy.planner, name)
        torch.manual_seed(seed)
        t0 = time.perf_counter()
        res = evaluate(policy.multistep(), lambda s: PushTEnv(seed=s, max_steps=t["max_steps"]),
                       seeds, T_o=t["T_o"], max_steps=t["max_steps"], num_envs=10)
        out[name] = [r["score"] for r in res["per_seed"]]
        out[f"{name}_seconds"] = round(time.perf_counter() - t0, 1)
        print(f"{run} {name}: {res['score']:.3f} ({out[f'{name}_seconds']} s)", flush=True)
    return out


def scores_section(rows: list[dict]) -> str:
    """The paired score table over every raw score result."""
    if not rows:
        return ("### Scores\n\nNot measured yet: `python -m benchmarks.bench_planning score "
                "RUN ...` (see the module docstring).\n")
    from torchrl_hdp.eval.stats import paired_comparison

    runs = ", ".join(Path(r["run"]).name for r in rows)
    when = sorted({f"{r['date']} on {r['machine']}" for r in rows if "date" in r})
    md = ("### Scores: Push-T, paired per test seed with the default\n\n"
          f"- measured {'; '.join(when) or '(date not recorded)'}, with the code of commits "
          f"{', '.join(sorted({v for r in rows for k, v in r.items() if k.startswith('commit')}))}"
          " (the planning changes between them keep the numbers: tests)\n"
          f"- checkpoints: {runs}; {len(rows[0]['seeds'])} test seeds each\n\n"
          "| setting | episodes | default | setting | setting − default (± s.e.) | "
          "wins / ties / losses | sign p |\n|---|---|---|---|---|---|---|\n")
    names = [n for n in SETTINGS if n != "default" and all(n in r for r in rows)]
    for n in names:
        c = paired_comparison([r[n] for r in rows], [r["default"] for r in rows])
        md += md_row(DESCRIPTION[n], c["n"], *paired_cells(c, means="ba"))
    return md


#: the settings that run the default's chains (Guider DDPM over all K, Actor DDPM over all K):
#: only the weights' format or the compiling differ
DEFAULT_CHAINS = ["default", "fp16", "int8", "compiled", "fp16+compiled"]
TARGET_MS, STRETCH_MS = 40.0, 25.0
NOTES = ROOT / "benchmarks" / "results" / "planning_notes.md"


def targets_section(lat: dict, rows: list[dict]) -> str:
    """The issue's targets: the fastest setting of default quality (the default's chains, and
    a score measured within two standard errors of the default's) against 40 and 25 ms."""
    from torchrl_hdp.eval.stats import paired_comparison

    ok = {"default": "the default"}
    for n in DEFAULT_CHAINS[1:]:
        if n in lat["settings"] and rows and all(n in r for r in rows):
            c = paired_comparison([r[n] for r in rows], [r["default"] for r in rows])
            if abs(c["mean_diff"]) <= 2 * c["se"]:
                ok[n] = f"{c['mean_diff']:+.3f} ± {c['se']:.3f} over {c['n']} episodes"
    best = min(ok, key=lambda n: lat["settings"][n]["cpu"][0])
    ms = lat["settings"][best]["cpu"][0]
    md = ("### Targets\n\nDefault quality: the default's chains (Guider DDPM 100, Actor DDPM "
          "10), the score paired within two standard errors of the default's.\n\n"
          "| plan | setting | CPU ms (median) | score − default | target | met |\n"
          "|---|---|---|---|---|---|\n")
    for label, target in (("default-quality plan, batch 1", TARGET_MS),
                          ("default-quality plan, batch 1 (stretch)", STRETCH_MS)):
        md += (f"| {label} | {DESCRIPTION.get(best, best)} | {ms:.1f} | {ok[best]} | "
               f"≤ {target:.0f} ms | {'yes' if ms <= target else 'no'} |\n")
    return md + "\n"


def report() -> str:
    """``planning.md`` from the raw results in ``results/planning_raw/`` and the reading in
    ``results/planning_notes.md``."""
    md = ("## Planning speed settings (bench_planning)\n\n"
          "- commands: latency `python -m benchmarks.bench_planning --repeats 15 --compile`; "
          "scores `python -m benchmarks.bench_planning score RUN ...` (the runs named below; "
          "the compiled setting with `--settings fp16+compiled`); this page "
          "`python -m benchmarks.bench_planning report` from the raw results in "
          "`results/planning_raw/`\n- each section says when and where it was measured\n\n")
    lat_path = RAW / "latency.json"
    lat = json.loads(lat_path.read_text()) if lat_path.exists() else None
    rows = [json.loads(p.read_text()) for p in sorted(RAW.glob("scores_*.json"))]
    if lat is not None:
        md += targets_section(lat, rows) + latency_section(lat)
    md += scores_section(rows)
    if NOTES.exists():
        md += "\n" + NOTES.read_text()
    return md


def main(argv: list[str] | None = None) -> None:
    """Latency (default) or ``score RUN ...``; see the module docstring."""
    from torchrl_hdp.eval import write_json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", nargs="?", default="latency",
                        choices=("latency", "score", "report"))
    parser.add_argument("runs", nargs="*", help="score: recipes/pusht.py HDP run folders")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--compile", action="store_true", help="latency: add plan_compile")
    parser.add_argument("--quick", action="store_true", help="tiny nets, print only")
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--settings", nargs="+", default=SCORED, choices=list(SETTINGS)[1:],
                        help="score: the settings (default: all but the compiled ones)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.mode == "report":
        print(write_result("planning", report()))
        return
    if args.mode == "latency":
        if args.runs:
            parser.error("latency mode takes no run folders (did you mean `score`?)")
        lat = measure(args.quick, 3 if args.quick else args.repeats, args.compile)
        if args.quick:
            print(latency_section(lat))
            return
        write_json(lat, RAW / "latency.json")
    else:
        if not args.runs:
            parser.error("score mode needs at least one run folder")
        for run in args.runs:
            result = score(Path(run), args.seeds, args.seed, args.settings)
            raw = RAW / f"scores_{Path(run).name}.json"
            if raw.exists():  # settings scored before on the same seeds are kept
                kept = json.loads(raw.read_text())
                if kept.get("seeds") == result["seeds"]:
                    result = {**kept, **result}
            write_json(result, raw)
    md = report()
    print(md)
    print(write_result("planning", md))


if __name__ == "__main__":
    main()
