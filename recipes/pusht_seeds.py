"""The paper's report: one recipe run per training seed, then max / mean-of-last-10 scores.

    python recipes/pusht_seeds.py --seeds 0 1 2 [preset=cpu] [method=hdp|dp] [section.key=value ...]

Each seed trains under ``<out_dir>_seed<k>`` (resumable like any run); the
periodic evaluations are the checkpoints of the protocol, and the final
50-seed evaluation is appended as the last one. Writes
``<out_dir>_summary.json`` and prints the "max / last-10" table.
"""

from __future__ import annotations

import argparse

from torchrl_hdp.eval import protocol_summary, write_json
from torchrl_hdp.recipe import compose, parse_cli
from torchrl_hdp.recipe import main as run_recipe


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--last", type=int, default=10, help="checkpoints averaged at the end")
    parser.add_argument("overrides", nargs="*", help="method=, preset=, section.key=value")
    args = parser.parse_args(argv)
    task, method, preset, rest = parse_cli(args.overrides, task="pusht", tasks=("pusht",))
    base_out = compose(task, method, preset, rest).train.out_dir
    histories, finals = [], []
    for seed in args.seeds:
        result = run_recipe([f"method={method}", f"preset={preset}", *rest, f"train.seed={seed}",
                             f"train.out_dir={base_out}_seed{seed}"], task="pusht",
                            tasks=("pusht",))
        histories.append([p["score"] for p in result["periodic"]] + [result["score"]])
        finals.append(result["score"])
    summary = {"preset": preset, "seeds": args.seeds, "histories": histories,
               "final_scores": finals, **protocol_summary(histories, last=args.last)}
    write_json(summary, f"{base_out}_summary.json")
    print(f"\n| preset | training seeds | max | mean of last {args.last} |\n|---|---|---|---|\n"
          f"| {preset} | {len(args.seeds)} | {summary['max']:.3f} | {summary['last']:.3f} |")
    return summary


if __name__ == "__main__":
    main()
