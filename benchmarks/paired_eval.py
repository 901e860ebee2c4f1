"""One run's evaluation against kept runs of the same task, paired per test seed.

    python benchmarks/paired_eval.py NEW_RUN KEPT_RUN [KEPT_RUN ...] [--key score]

Each argument is a run folder (or its ``eval.json``) of a recipe with the same test seeds.
Printed: each run's final 50-seed mean and the paper's protocol over its periodic evaluations
(max, mean of the last 10); then NEW − KEPT per kept run and pooled over them (NEW's seeds
repeated against each kept run), mean ± standard error, wins / ties / losses and the sign
test. Use it to check that a change left a preset's score where it was (against the kept runs
of several training seeds, since one seed's final score moves by about ±0.05).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from torchrl_hdp.eval import protocol_summary
from torchrl_hdp.eval.stats import paired_comparison

try:
    from benchmarks.common import md_table, paired_diff
except ImportError:  # run as a script
    from common import md_table, paired_diff


def load_eval(run: str | Path) -> dict:
    """A run's eval.json (the folder or the file itself)."""
    path = Path(run)
    path = path / "eval.json" if path.is_dir() else path
    if not path.is_file():
        raise SystemExit(f"{run}: no eval.json (pass a recipe's train.out_dir or its eval.json)")
    return json.loads(path.read_text())


def scores(ev: dict, key: str, where: str) -> tuple[list[int], list[float]]:
    """Test seeds and their ``key`` scores."""
    rows = ev.get("per_seed") or []
    if not rows or key not in rows[0]:
        raise SystemExit(f"{where}: per_seed has no {key!r} entry (keys: "
                         f"{sorted(rows[0]) if rows else 'none'})")
    return [int(r["seed"]) for r in rows], [float(r[key]) for r in rows]


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("new")
    p.add_argument("kept", nargs="+")
    p.add_argument("--key", default="score", help="per-seed entry to compare (default: score)")
    args = p.parse_args(argv)
    runs = [args.new, *args.kept]
    evals = [load_eval(r) for r in runs]
    seeds, values = zip(*(scores(ev, args.key, r) for ev, r in zip(evals, runs)))
    for r, s in zip(runs[1:], seeds[1:]):
        if s != seeds[0]:
            raise SystemExit(f"{r}: other test seeds than {args.new}; they must be the same")
    rows = []
    for r, ev, v in zip(runs, evals, values):
        hist = [float(x["score"]) for x in ev.get("periodic") or []]
        proto = protocol_summary([hist]) if hist else None
        rows.append((r, f"{sum(v) / len(v):.3f}",
                     f"{proto['max']:.3f} / {proto['last']:.3f}" if proto else "–"))
    lines = md_table(("run", f"final {args.key} (mean)", "protocol max / mean of last 10"), rows)
    lines.append("")
    for r, v in zip(runs[1:], values[1:]):
        c = paired_comparison([values[0]], [v])
        lines.append(f"- new − {r}: {paired_diff(c, p=True)} ({c['wins']} / {c['ties']} / "
                     f"{c['losses']}, {c['n']} test seeds)")
    if len(runs) > 2:
        c = paired_comparison([values[0]] * (len(runs) - 1), list(values[1:]))
        lines.append(f"- new − the {len(runs) - 1} kept runs pooled: {paired_diff(c, p=True)} "
                     f"({c['n']} pairs)")
    md = "\n".join(lines) + "\n"
    print(md)
    return md


if __name__ == "__main__":
    main()
