"""The paper's report: one recipe run per training seed, then max / mean-of-last-10 scores.

    python recipes/pusht_seeds.py --seeds 0 1 2 [preset=cpu] [section.key=value ...]

Each seed trains under ``<out_dir>_seed<k>`` (resumable like any run); the
periodic evaluations are the checkpoints of the protocol, and the final
50-seed evaluation is appended as the last one. Writes
``<out_dir>_summary.json`` and prints the "max / last-10" table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pusht  # noqa: E402

from torchrl_hdp.eval import protocol_summary, write_json  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--last", type=int, default=10, help="checkpoints averaged at the end")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args(argv)
    preset = next((o.split("=", 1)[1] for o in args.overrides if o.startswith("preset=")), "cpu")
    rest = [o for o in args.overrides if not o.startswith("preset=")]
    base_out = pusht.load_config(preset, rest).train.out_dir
    histories, finals = [], []
    for seed in args.seeds:
        result = pusht.main([f"preset={preset}", *rest, f"train.seed={seed}",
                             f"train.out_dir={base_out}_seed{seed}"])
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
