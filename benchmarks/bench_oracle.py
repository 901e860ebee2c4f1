"""Oracle contacts on Push-T: a trained HDP scored with its Guider and with the demonstrator's
planned next contact instead (:class:`~torchrl_hdp.eval.oracle.PushTOracle`), paired per test seed.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_oracle.py RUN [RUN ...] [--seeds 50]

Each ``RUN`` is a ``recipes/pusht.py`` HDP run (``config.yaml`` + ``last.pt``; EMA weights). The
gap between the two scores is what the Guider's contacts cost; the oracle's score is the upper
bound of the hand-off. Raw results go to ``outputs/bench_oracle/*.json``, the table to
``benchmarks/results/oracle.md`` (rebuilt from every raw result present).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
sys.path.insert(0, str(ROOT))
from pusht_prompt import load_policy  # noqa: E402

from benchmarks.common import header, write_result  # noqa: E402
from torchrl_hdp.envs.pusht import PushTEnv  # noqa: E402
from torchrl_hdp.eval import evaluate, test_seeds, write_json  # noqa: E402
from torchrl_hdp.eval.oracle import PushTOracle  # noqa: E402
from torchrl_hdp.eval.stats import paired_comparison  # noqa: E402

RAW = ROOT / "outputs" / "bench_oracle"


def score(run: Path, n_seeds: int, seed: int) -> dict:
    policy, cfg = load_policy(run)
    t = cfg["task"]
    seeds = test_seeds(n_seeds)
    out = {"run": str(run), "seeds": seeds}
    for name in ("guider", "oracle"):
        torch.manual_seed(seed)
        actor = (policy if name == "guider" else PushTOracle(policy, seed=seed)).multistep()
        t0 = time.perf_counter()
        res = evaluate(actor, lambda s: PushTEnv(seed=s, max_steps=t["max_steps"]), seeds,
                       T_o=t["T_o"], max_steps=t["max_steps"], num_envs=10)
        out[name] = [r["score"] for r in res["per_seed"]]
        out[f"{name}_seconds"] = round(time.perf_counter() - t0, 1)
        print(f"{run} {name}: {res['score']:.3f} ({out[f'{name}_seconds']} s)", flush=True)
    return out


def report() -> str:
    rows = [json.loads(p.read_text()) for p in sorted(RAW.glob("*.json"))]
    md = header("Oracle contacts (Push-T)")
    md += ("| run | test seeds | Guider | oracle | oracle − Guider (± s.e.) | sign test p |\n"
           "|---|---|---|---|---|---|\n")
    for r in rows:
        c = paired_comparison([r["oracle"]], [r["guider"]])
        md += (f"| {r['run']} | {len(r['seeds'])} | {c['mean_b']:.3f} | {c['mean_a']:.3f} | "
               f"{c['mean_diff']:+.3f} ± {c['se']:.3f} | {c['sign_p']:.3g} |\n")
    if len(rows) > 1:
        c = paired_comparison([r["oracle"] for r in rows], [r["guider"] for r in rows])
        md += (f"| pooled ({len(rows)} runs) | {c['n']} pairs | {c['mean_b']:.3f} | "
               f"{c['mean_a']:.3f} | {c['mean_diff']:+.3f} ± {c['se']:.3f} | {c['sign_p']:.3g} |\n")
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
