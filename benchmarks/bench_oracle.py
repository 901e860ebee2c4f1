"""Oracle contacts on Push-T: a trained HDP scored with its Guider and with the demonstrator's
planned next contact instead (:class:`~torchrl_hdp.eval.oracle.PushTOracle`), paired per test seed.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_oracle.py RUN [RUN ...] [--seeds 50]

Each ``RUN`` is a ``recipes/pusht.py`` HDP run (``config.yaml`` + ``last.pt``; EMA weights). The
gap between the two scores is what the Guider's contacts cost; the oracle's score is the upper
bound of the hand-off. The same checkpoint is also scored with the Guider's sample handed over
raw (``round_contacts=False``): what the authors' rounding and masking change; and with the
medoid of 8 Guider samples handed over (``guider_samples=8``): a mode instead of one draw.
Raw results go to
``outputs/bench_oracle/*.json``, the table to ``benchmarks/results/oracle.md`` (rebuilt from
every raw result present).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

try:
    from benchmarks.common import header, md_row, paired_diff, write_result
except ImportError:  # run as a script
    from common import header, md_row, paired_diff, write_result

from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.eval import evaluate, test_seeds, write_json
from torchrl_hdp.eval.oracle import PushTOracle
from torchrl_hdp.eval.stats import paired_comparison
from torchrl_hdp.recipe import load_policy

ROOT = Path(__file__).resolve().parents[1]

RAW = ROOT / "outputs" / "bench_oracle"


def score(run: Path, n_seeds: int, seed: int) -> dict:
    policy, cfg = load_policy(run)
    t = cfg["task"]
    seeds = test_seeds(n_seeds)
    out = {"run": str(run), "seeds": seeds}
    for name in ("guider", "raw", "oracle", "medoid8"):
        torch.manual_seed(seed)
        # raw: the Guider's sample handed over as sampled (no rounding, no masking)
        policy.planner.round_contacts = name != "raw"
        # medoid8: the medoid of 8 Guider samples (a mode of its distribution, not one draw)
        policy.planner.guider_samples = 8 if name == "medoid8" else 1
        actor = (PushTOracle(policy, seed=seed) if name == "oracle" else policy).multistep()
        t0 = time.perf_counter()
        out[name] = rollout_scores(actor, t, seeds)
        out[f"{name}_seconds"] = round(time.perf_counter() - t0, 1)
        print(f"{run} {name}: {sum(out[name]) / len(seeds):.3f} ({out[f'{name}_seconds']} s)",
              flush=True)
    return out


def rollout_scores(actor, task: dict, seeds: list[int]) -> list[float]:
    """Per-test-seed Push-T scores of ``actor`` (a multistep policy), 10 envs at a time."""
    res = evaluate(actor, lambda s: PushTEnv(seed=s, max_steps=task["max_steps"]), seeds,
                   T_o=task["T_o"], max_steps=task["max_steps"], num_envs=10)
    return [r["score"] for r in res["per_seed"]]


def report() -> str:
    rows = [json.loads(p.read_text()) for p in sorted(RAW.glob("*.json"))]
    md = header("Oracle contacts (Push-T)")
    md += ("*Guider*: the Guider's sample rounded and masked (the authors' hand-off, the "
           "default); *raw*: handed over as sampled; *oracle*: the demonstrator's next contact.\n\n"
           "| run | test seeds | Guider | raw | oracle | oracle − Guider (± s.e., sign p) | "
           "Guider − raw (± s.e., sign p) |\n|---|---|---|---|---|---|---|\n")
    groups = [(r["run"], [r]) for r in rows]
    if len(rows) > 1:
        groups.append((f"pooled ({len(rows)} runs)", rows))
    for name, rs in groups:
        if not all("raw" in r for r in rs):
            continue
        o = paired_comparison([r["oracle"] for r in rs], [r["guider"] for r in rs])
        g = paired_comparison([r["guider"] for r in rs], [r["raw"] for r in rs])
        md += md_row(name, o["n"], f"{o['mean_b']:.3f}", f"{g['mean_b']:.3f}",
                     f"{o['mean_a']:.3f}", paired_diff(o, p=True), paired_diff(g, p=True))
    return md


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="*", help="recipes/pusht.py HDP runs")
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    RAW.mkdir(parents=True, exist_ok=True)
    for run in args.runs:
        result = score(Path(run), args.seeds, args.seed)
        write_json(result, RAW / f"{Path(run).name}.json")
    md = report()
    print(md)
    print(write_result("oracle", md))


if __name__ == "__main__":
    main()
