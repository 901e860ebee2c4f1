"""Oracle contacts on Push-T: a trained HDP scored with its Guider and with the demonstrator's
planned next contact instead (:class:`~torchrl_hdp.eval.oracle.PushTOracle`), paired per test seed.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_oracle.py RUN [RUN ...] [--seeds 50] [--modes ...]

Each ``RUN`` is a ``recipes/pusht.py`` HDP run (``config.yaml`` + ``last.pt``; EMA weights). The
gap between the two scores is what the Guider's contacts cost; the oracle's score is the upper
bound of the hand-off. The same checkpoint is also scored with the Guider's sample handed over
raw (``round_contacts=False``): what the authors' rounding and masking change; and with the
medoid of 8 Guider samples handed over (``guider_samples=8``): a mode instead of one draw; and
(``--modes guider choose8``) with the one of 8 Guider draws nearest the oracle's contact handed
over (``PushTOracle(choose_among=8)``): the ceiling of choosing among the Guider's draws.
Raw results go to
``outputs/bench_oracle/*.json``, the tables to ``benchmarks/results/oracle.md`` and, for
``choose8``, ``oracle_choice.md`` (each rebuilt from every raw result present).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

try:
    from benchmarks import common
except ImportError:  # run as a script
    import common

from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.eval import evaluate, test_seeds, write_json
from torchrl_hdp.eval.oracle import PushTOracle
from torchrl_hdp.eval.stats import paired_comparison
from torchrl_hdp.recipe import load_policy

ROOT = Path(__file__).resolve().parents[1]

RAW = ROOT / "outputs" / "bench_oracle"


MODES = ("guider", "raw", "oracle", "medoid8", "choose8")


def score(run: Path, n_seeds: int, seed: int,
          modes: tuple[str, ...] = ("guider", "raw", "oracle", "medoid8")) -> dict:
    policy, cfg = load_policy(run)
    t = cfg["task"]
    seeds = test_seeds(n_seeds)
    out = {"run": str(run), "seeds": seeds}
    for name in modes:
        torch.manual_seed(seed)
        # raw: the Guider's sample handed over as sampled (no rounding, no masking)
        policy.planner.round_contacts = name != "raw"
        # medoid8: the medoid of 8 Guider samples (a mode of its distribution, not one draw)
        policy.planner.guider_samples = 8 if name == "medoid8" else 1
        oracle = None
        if name in ("oracle", "choose8"):
            oracle = PushTOracle(policy, seed=seed, choose_among=8 if name == "choose8" else 0)
        actor = (policy if oracle is None else oracle).multistep()
        t0 = time.perf_counter()
        out[name] = rollout_scores(actor, t, seeds)
        out[f"{name}_seconds"] = round(time.perf_counter() - t0, 1)
        if name == "choose8":  # how far the chosen draw lies from the oracle's contact, px
            gaps = [((c[0] - o[0]) ** 2 + (c[1] - o[1]) ** 2) ** 0.5 if c[2] else float("nan")
                    for c, o in zip(oracle.chosen, oracle.contacts)]
            out["choose8_gap_px"] = gaps
        print(f"{run} {name}: {sum(out[name]) / len(seeds):.3f} ({out[f'{name}_seconds']} s)",
              flush=True)
    return out


def rollout_scores(actor, task: dict, seeds: list[int]) -> list[float]:
    """Per-test-seed Push-T scores of ``actor`` (a multistep policy), 10 envs at a time."""
    res = evaluate(actor, lambda s: PushTEnv(seed=s, max_steps=task["max_steps"]), seeds,
                   T_o=task["T_o"], max_steps=task["max_steps"], num_envs=10)
    return [r["score"] for r in res["per_seed"]]


def report() -> str:
    rows = common.raw_results(RAW)
    md = common.header("Oracle contacts (Push-T)")
    md += ("*Guider*: the Guider's sample rounded and masked (the authors' hand-off, the "
           "default); *raw*: handed over as sampled; *oracle*: the demonstrator's next contact.\n\n"
           "| run | test seeds | Guider | raw | oracle | oracle − Guider (± s.e., sign p) | "
           "Guider − raw (± s.e., sign p) |\n|---|---|---|---|---|---|---|\n")
    for name, rs in common.per_run_and_pooled(rows):
        if not all("raw" in r for r in rs):
            continue
        o = paired_comparison([r["oracle"] for r in rs], [r["guider"] for r in rs])
        g = paired_comparison([r["guider"] for r in rs], [r["raw"] for r in rs])
        md += common.md_row(name, o["n"], f"{o['mean_b']:.3f}", f"{g['mean_b']:.3f}",
                            f"{o['mean_a']:.3f}", common.paired_diff(o, p=True),
                            common.paired_diff(g, p=True))
    return md


def report_choice() -> str:
    """The ``choose8`` table (``benchmarks/results/oracle_choice.md``)."""
    chosen = [r for r in common.raw_results(RAW) if "choose8" in r]
    md = common.header("Choosing among the Guider's draws (Push-T)")
    if chosen:
        md += ("*choose 8*: of 8 Guider draws (rounded and masked) the one nearest the "
               "oracle's contact is handed over: the ceiling of choosing among the Guider's "
               "draws with a perfect score (a run scored with `--modes guider choose8` gets its "
               "own Guider scores in the same call).\n\n"
               "| run | test seeds | Guider | choose 8 | chosen draw to oracle, median px | "
               "choose 8 − Guider (± s.e., sign p) |\n|---|---|---|---|---|---|\n")
        for name, rs in common.per_run_and_pooled(chosen):
            c = paired_comparison([r["choose8"] for r in rs], [r["guider"] for r in rs])
            gaps = sorted(g for r in rs for g in r["choose8_gap_px"] if g == g)
            med = gaps[len(gaps) // 2] if gaps else float("nan")
            md += common.md_row(name, c["n"], f"{c['mean_b']:.3f}", f"{c['mean_a']:.3f}",
                                f"{med:.1f}", common.paired_diff(c, p=True))
    return md


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="*", help="recipes/pusht.py HDP runs")
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--modes", nargs="+", choices=MODES,
                        default=["guider", "raw", "oracle", "medoid8"])
    args = parser.parse_args(argv)
    RAW.mkdir(parents=True, exist_ok=True)
    for run in args.runs:
        result = score(Path(run), args.seeds, args.seed, tuple(args.modes))
        path = RAW / f"{Path(run).name}.json"
        if path.exists():  # keep the modes scored before, replace the ones scored now
            result = {**json.loads(path.read_text()), **result}
        write_json(result, path)
    if {"raw", "oracle"} & set(args.modes):
        md = report()
        print(md)
        print(common.write_result("oracle", md))
    if "choose8" in args.modes:
        md = report_choice()
        print(md)
        print(common.write_result("oracle_choice", md))


if __name__ == "__main__":
    main()
