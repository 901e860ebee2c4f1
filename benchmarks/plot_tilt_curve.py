"""Tilt's learning curves at the ``cpu_long`` preset: HDP and Diffusion Policy, from kept runs.

    python benchmarks/plot_tilt_curve.py [RUN_DIR ...] [--out docs/images/tilt_cpu_long_curve.png]

Each ``RUN_DIR`` holds a run's ``eval.json`` (its ``periodic`` 50-seed evaluations and ``method``
from ``config.yaml``'s ``model.use_guider``); default: the kept runs under
``benchmarks/results/tilt_runs/cpu_long_*``. Plots the success and upright rates against Actor
steps, one line per run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import yaml  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def curve(run: Path) -> tuple[str, list[float], list[dict]]:
    """The run's label (HDP or Diffusion Policy, from its config), the Actor step of each
    periodic evaluation and the evaluations. HDP's logged steps include the Guider + Critic
    phase (``train.pretrain_steps``), which Diffusion Policy does not have."""
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    hdp = cfg["model"].get("use_guider", True)
    rows = json.loads((run / "eval.json").read_text())["periodic"]
    offset = cfg["train"]["pretrain_steps"] if hdp else 0
    return ("HDP" if hdp else "Diffusion Policy"), [r["step"] - offset for r in rows], rows


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="*", type=Path)
    parser.add_argument("--out", type=Path, default=ROOT / "docs/images/tilt_cpu_long_curve.png")
    args = parser.parse_args(argv)
    runs = args.runs or sorted((ROOT / "benchmarks/results/tilt_runs").glob("cpu_long_*"))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharex=True)
    for run in runs:
        label, steps, rows = curve(run)
        for ax, key in zip(axes, ("success_rate", "upright_rate")):
            ax.plot(steps, [r[key] for r in rows], marker="o", label=label)
    for ax, title in zip(axes, ("success (lifted), 50 test seeds", "upright (≥ 75°)")):
        ax.set_title(title)
        ax.set_xlabel("Actor steps")
        ax.set_ylim(0, 0.5)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle("Tilt, preset=cpu_long (one training seed each)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    return args.out


if __name__ == "__main__":
    print(main())
