"""What the phased-contact labels carry under each contact-sensing rule (issue: labels that carry
the contact): contact fraction, phases per episode, fraction of r = R, fraction of vacuous-R tuples.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_labels.py [--root outputs/data/pusht] [--n 100]

Reads a Push-T dataset written by ``recipes/pusht_dataset.py`` and the config of
``torchrl_hdp/recipe/configs/task/pusht.yaml`` (T_r, R, tau_l, tau_r, tau_f, finger radius);
writes
``benchmarks/results/labels.md``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

try:
    from benchmarks.common import header, write_result
except ImportError:  # run as a script
    from common import header, write_result

from torchrl_hdp.data import load_dataset
from torchrl_hdp.data.contacts import distance_contacts, label_statistics, phased_objective_contacts
from torchrl_hdp.envs.pusht_sim import t_outline_points
from torchrl_hdp.recipe import compose

HERE = Path(__file__).resolve().parent


def statistics_for(episodes: list, cfg, sensing: str, margin: float, scheme: str) -> dict:
    """Label every episode with ``sensing`` (collision flags or the distance rule) and count."""
    t = cfg.task
    outline = t_outline_points(1.0)
    flags_all, labels = [], []
    for ep in episodes:
        fingers, pose = ep["fingers"].numpy(), ep["object_pose"].numpy()
        if sensing == "collision":
            flags = ep["in_contact"].numpy().astype(bool)
        else:
            flags = distance_contacts(fingers, pose, outline, radius=t.finger_radius, margin=margin)
        lab = phased_objective_contacts(
            fingers, flags, pose, T_r=t.T_r, R=t.R, tau_l=t.tau_l,
            tau_r=math.radians(t.tau_r_deg), tau_f=t.tau_f, scheme=scheme)
        flags_all.append(flags)
        labels.append(lab)
    return label_statistics(flags_all, labels)


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", default="outputs/data/pusht")
    parser.add_argument("--n", type=int, default=100)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    cfg = compose("pusht")
    episodes = load_dataset(args.root)[: args.n]
    if len(episodes) < args.n:
        raise SystemExit(f"{args.root} holds {len(episodes)} episodes, --n asks for {args.n}")
    rows = [("collision", 0.0), ("distance", 0.0), ("distance", 3.0), ("distance", 6.0)]
    md = header(f"Push-T contact labels, {len(episodes)} demos")
    md += ("| sensing | margin (px) | scheme | contact fraction | phases / episode | r = R | "
           "vacuous R | approach unflagged |\n" + "|---" * 8 + "|\n")
    for sensing, margin in rows:
        for scheme in ("phased",):
            s = statistics_for(episodes, cfg, sensing, margin, scheme)
            md += (f"| {sensing} | {margin if sensing == 'distance' else '-'} | {scheme} | "
                   f"{s['contact_fraction']:.3f} | {s['phases_per_episode']:.1f} | "
                   f"{s['reward_R_fraction']:.3f} | {s['vacuous_R_fraction']:.3f} | "
                   f"{s['approach_unflagged_fraction']:.3f} |\n")
    md += (f"\n{sum(len(e) for e in episodes)} steps. *vacuous R*: tuples whose objective "
           "contact flags no finger (nothing to reach) and that get r = R because \"every flagged "
           "finger is within tau_f\" holds vacuously (the paper's Algorithm 4 leaves it open). "
           "*approach unflagged*: of the steps with no contact and a contact later in the "
           "episode, those whose objective contact flags no finger (the Guider is taught \"no "
           "contact\" on the way to one). Collision flags a touch after the step's push has moved "
           "the T, so the touch's subgoal pose differs from the gap's and the gap is not merged "
           "(Algorithm 3); the distance rule flags it one step earlier.\n")
    print(md)
    if not args.no_write:
        print(write_result("labels", md))
    return md


if __name__ == "__main__":
    sys.exit(main() and 0)
