"""The Move-T `cpu` runs' table (benchmarks/results/train_movet.md) from their kept eval.json files.

    python benchmarks/report_movet.py [benchmarks/results/movet_runs]

Each folder under the root is one kept ``recipes/movet.py`` run (its ``eval.json`` and
``config.yaml``, copied from ``train.out_dir``), named ``<preset>_<dataset>_<method>_seed<k>``
with an optional ``_<tag>`` (a rerun of the same command on later code). Printed: one row per
run (final IoU at each test episode's last step, stage-1 / stage-2 counts, the best episode,
episodes that ended before the 800-step limit, the training time), then HDP − Diffusion Policy
paired per test seed on the final IoU for every dataset and tag where both methods ran.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from torchrl_hdp.eval.stats import paired_comparison

try:
    from benchmarks.common import md_table, paired_diff
except ImportError:  # run as a script
    from common import md_table, paired_diff

ROOT = Path(__file__).resolve().parent / "results" / "movet_runs"
NAME = re.compile(r"(?P<preset>[a-z_]+?)_(?P<dataset>push|grasp|both)_(?P<method>hdp|dp)"
                  r"_seed(?P<seed>\d+)(?:_(?P<tag>\w+))?$")
METHOD = {"hdp": "HDP", "dp": "Diffusion Policy"}


def load_runs(root: Path) -> list[dict]:
    """Every run folder under ``root`` whose name parses, with its eval.json; sorted by dataset,
    tag, method (HDP first)."""
    runs = []
    for d in sorted(Path(root).iterdir()):
        m = NAME.match(d.name)
        if m is None or not (d / "eval.json").exists():
            continue
        ev = json.loads((d / "eval.json").read_text())
        if ev.get("task") != "movet":
            raise SystemExit(f"{d / 'eval.json'}: task {ev.get('task')!r}, expected 'movet'")
        runs.append(dict(m.groupdict(), name=d.name, eval=ev, tag=m["tag"] or ""))
    order = {"push": 0, "grasp": 1, "both": 2}
    return sorted(runs, key=lambda r: (order[r["dataset"]], r["tag"], r["method"] != "hdp"))


COLUMNS = ("run", "method", "dataset", "final IoU (mean)", "stage 1 (IoU > 0.8)",
           "stage 2 (+ end zone)", "best final IoU", "ended early (T off the table)",
           "training min")


def row(run: dict, max_steps: int = 800) -> tuple:
    """One table row's cells (:data:`COLUMNS`)."""
    ev, seeds = run["eval"], run["eval"]["per_seed"]
    n = len(seeds)
    s1 = sum(bool(s["final_stage1_success"]) for s in seeds)
    s2 = sum(bool(s["final_success"]) for s in seeds)
    early = sum(int(s["length"]) < max_steps for s in seeds)
    best = max(float(s["final_iou"]) for s in seeds)
    return (run["name"], METHOD[run["method"]], f"{run['dataset']} ({ev['demos']} demos)",
            f"{ev['final_iou']:.3f}", f"{s1} / {n}", f"{s2} / {n}", f"{best:.2f}", early,
            f"{ev['train_seconds'] / 60:.0f}")


def paired_lines(runs: list[dict]) -> list[str]:
    """HDP − Diffusion Policy on the final IoU, paired per test seed, per dataset and tag."""
    out = []
    groups: dict[tuple[str, str], dict[str, dict]] = {}
    for r in runs:
        groups.setdefault((r["dataset"], r["tag"]), {})[r["method"]] = r
    for (dataset, tag), g in groups.items():
        if {"hdp", "dp"} <= set(g):
            a, b = ([float(s["final_iou"]) for s in g[m]["eval"]["per_seed"]]
                    for m in ("hdp", "dp"))
            c = paired_comparison([a], [b])
            out.append(f"- {dataset}{f' ({tag})' if tag else ''}: HDP − Diffusion Policy "
                       f"{paired_diff(c)} final IoU ({c['wins']} / {c['ties']} / {c['losses']}, "
                       f"sign p = {c['sign_p']:.2g}, {c['n']} test seeds)")
    return out


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("root", nargs="?", default=str(ROOT))
    runs = load_runs(Path(p.parse_args(argv).root))
    md = "\n".join(md_table(COLUMNS, [row(r) for r in runs]) + [""] + paired_lines(runs)) + "\n"
    print(md)
    return md


if __name__ == "__main__":
    main()
