"""Run the benchmark scripts and rebuild benchmarks/RESULTS.md from benchmarks/results/*.md.

    python -m benchmarks.run                 # run every benchmark, then rebuild RESULTS.md
    python -m benchmarks.run --only modules  # one benchmark
    python -m benchmarks.run --skip tilt     # every benchmark but one
    python -m benchmarks.run --collect       # only rebuild RESULTS.md from the saved tables

Each script writes its own table (with date, machine, thread count and the
exact command) to ``benchmarks/results/<name>.md``; RESULTS.md is those tables
in a fixed order. The machines are shared and noisy: every speed figure is a
median (min–max) of repeats, and comparisons are ratios measured side by side
in one run.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from torchrl_hdp._io import atomic_path

HERE = Path(__file__).resolve().parent
ORDER = ["modules", "planning", "peers", "peers_lerobot", "objectives", "pointnet", "eval",
         "scaling", "ddp", "profiles", "data", "pusht_env", "pusht_expert", "train_pusht",
         "robosuite_env", "train_robomimic", "tilt", "train_tilt"]
SCRIPTS = {"modules": "bench_modules.py", "peers": "bench_peers.py",
           "objectives": "bench_objectives.py", "pointnet": "bench_pointnet.py",
           "data": "bench_data.py", "pusht_env": "bench_pusht.py",
           "robosuite_env": "bench_robosuite.py", "scaling": "bench_scaling.py",
           "eval": "bench_eval.py", "ddp": "bench_ddp.py", "profiles": "bench_profiles.py",
           "tilt": "bench_tilt.py", "planning": "bench_planning.py"}


def targets_table(texts: dict[str, str]) -> str:
    """Every table row that states a target (a cell starting with ≤/≥) and a yes/no verdict."""
    rows = []
    for name, text in texts.items():
        for line in text.splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            for i, cell in enumerate(cells[:-1]):
                if cell[:1] in "≤≥" and cells[i + 1] in ("yes", "no"):
                    rows.append(f"| {name} | {cells[0]} | {cell} | {cells[i + 1]} |")
                    break
    if not rows:
        return ""
    return ("## Targets at a glance\n\nCollected from the tables below (each row names its "
            "benchmark; the numbers are in that section).\n\n"
            "| benchmark | measurement | target | met |\n|---|---|---|---|\n"
            + "\n".join(rows) + "\n")


def collect() -> Path:
    """Concatenate the saved tables into RESULTS.md (atomically)."""
    results = HERE / "results"
    names = sorted(p.stem for p in results.glob("*.md"))
    names = [n for n in ORDER if n in names] + [n for n in names if n not in ORDER]
    parts = ["# Benchmark results\n\n"
             "Written by `python -m benchmarks.run` from `benchmarks/results/*.md`; each "
             "section names the command, machine, thread count and date that produced it.\n"]
    texts = {name: (results / f"{name}.md").read_text().strip() for name in names}
    parts.append(targets_table(texts))
    for name in names:
        text = texts[name]
        # one top-level section per table, whatever heading level the script used
        lines = text.splitlines()
        top = min((len(x) - len(x.lstrip("#")) for x in lines if x.startswith("#")), default=2)
        shift = "#" * max(0, 2 - top)
        parts.append("\n".join(shift + x if x.startswith("#") else x for x in lines) + "\n")
    out = HERE / "RESULTS.md"
    with atomic_path(out) as tmp:
        tmp.write_text("\n".join(parts))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", action="append", choices=sorted(SCRIPTS))
    parser.add_argument("--skip", action="append", default=[], choices=sorted(SCRIPTS))
    parser.add_argument("--collect", action="store_true")
    args = parser.parse_args()
    if not args.collect:
        for name in [n for n in args.only or list(SCRIPTS) if n not in args.skip]:
            print(f"== {name}", flush=True)
            subprocess.run([sys.executable, str(HERE / SCRIPTS[name])], check=True,
                           cwd=HERE.parent)
    print(f"wrote {collect()}")


if __name__ == "__main__":
    main()
