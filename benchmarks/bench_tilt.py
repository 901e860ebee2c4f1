"""Tilt demonstrator benchmark: task success, how far each phase gets, per-phase finger contacts.

    OMP_NUM_THREADS=1 python benchmarks/bench_tilt.py --seeds 100

Runs :class:`~torchrl_hdp.experts.tilt.TiltExpert` (push to the wall, tilt the far end up, hold)
from seeds ``0 .. seeds-1`` on one ``make_robosuite("tilt")`` env and reports: the env's task
success (lifted for 5 steps; the demonstrator has no pinch / lift yet, so this is the honest
zero), how often the push ends flush and the tilt reaches its target and still holds the box above
40 degrees at the end, per box-thickness bin, the steps and wall time per episode, and the
per-phase finger contact sequence (which fingers touch the box in each phase, whole finger geoms,
from MuJoCo's contact list). Writes ``benchmarks/results/tilt.md``.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np

from torchrl_hdp.envs.robosuite_sim import finger_contacts, make_robosuite, seeded_reset
from torchrl_hdp.experts.tilt import TILT_PHASES, TiltExpert, box_state, far_end, tilt_angle

try:
    from benchmarks.common import header, write_result
except ImportError:  # run as a script
    from common import header, write_result

HELD_DEG = 40.0  # "held up": the box's thin axis still this far from vertical after the hold
MAX_STEPS = 300
BINS = ((0.02, 0.03), (0.03, 0.04), (0.04, 0.05))  # box thickness bins (m, full size)
_LABEL = {(False, False): "none", (True, False): "left", (False, True): "right",
          (True, True): "both"}  # fmt: skip


def run_episode(env, seed: int) -> dict:
    """One demonstrator episode from seed ``seed``: outcome, steps, seconds, contacts per phase.

    Example:
        >>> env = make_robosuite("tilt", seed=0)  # doctest: +SKIP
        >>> run_episode(env, 2)["held"]  # doctest: +SKIP
        True
    """
    seeded_reset(env, seed)
    t0 = time.perf_counter()
    expert = TiltExpert()
    expert.reset(env, seed)
    contacts: dict[str, Counter] = {p: Counter() for p in TILT_PHASES}
    success, steps, peak = False, 0, 0.0
    while not expert.done and steps < MAX_STEPS:
        env.step(expert.act(env))
        steps += 1
        success |= bool(env._check_success())
        peak = max(peak, env.box_lowest_height())
        flags, _ = finger_contacts(env, pads_only=False)
        contacts[TILT_PHASES[expert.phase[-1]]][_LABEL[(bool(flags[0]), bool(flags[1]))]] += 1
    centre, rot, half = box_state(env)
    _, _, _, length, thickness = far_end(centre, rot, half)
    angle = float(np.degrees(tilt_angle(rot)))
    reached = expert.tilt is not None and expert.tilt.reached
    return {"seed": seed, "success": success, "flush": expert.push.flush, "reached": reached,
            "held": reached and angle > HELD_DEG, "angle_deg": angle, "thickness": thickness,
            "length": length, "lowest_peak_cm": 100 * peak, "steps": steps,
            "seconds": time.perf_counter() - t0, "contacts": contacts}  # fmt: skip


def _rate(rows: list[dict], key: str) -> str:
    k = sum(bool(r[key]) for r in rows)
    return f"{k}/{len(rows)} ({100 * k / max(len(rows), 1):.0f}%)"


def report(results: list[dict]) -> str:
    """The markdown section for ``results`` of :func:`run_episode`.

    Example:
        >>> report([])[:6]
        '## Til'
    """
    n = len(results)
    md = header("Tilt demonstrator")
    if n == 0:
        return md + "no episodes run\n"
    steps = np.array([r["steps"] for r in results])
    secs = np.array([r["seconds"] for r in results])
    held_angles = np.array([r["angle_deg"] for r in results if r["held"]])
    md += (f"- seeds 0..{n - 1} on one `make_robosuite('tilt')` env (Panda, absolute OSC_POSE, "
           "20 Hz), `TiltExpert` (push to the wall, tilt the far end up, hold); no pinch / lift "
           "yet\n"
           f"- **task success (env flag: lifted > 5 cm, free of table and wall, 5 steps): "
           f"{_rate(results, 'success')}**\n"
           f"- push ends flush on the wall: {_rate(results, 'flush')}; tilt reaches 45 deg: "
           f"{_rate(results, 'reached')}; box still held above {HELD_DEG:.0f} deg after the "
           f"hold: {_rate(results, 'held')} (final tilt of those: median "
           f"{np.median(held_angles) if len(held_angles) else float('nan'):.0f}, range "
           f"{held_angles.min() if len(held_angles) else float('nan'):.0f}-"
           f"{held_angles.max() if len(held_angles) else float('nan'):.0f} deg)\n"
           f"- steps per episode mean / max: {steps.mean():.0f} / {steps.max()}; wall time per "
           f"episode mean / max: {secs.mean():.2f} / {secs.max():.2f} s\n\n")  # fmt: skip
    md += "| box thickness | episodes | success | push flush | tilt reached | held > 40 deg |\n"
    md += "|---|---|---|---|---|---|\n"
    for lo, hi in BINS:
        rows = [r for r in results if lo <= r["thickness"] < hi + 1e-9]
        rates = " | ".join(_rate(rows, k) for k in ("success", "flush", "reached", "held"))
        md += f"| {100 * lo:.0f}-{100 * hi:.0f} cm | {len(rows)} | {rates} |\n"
    md += f"\n- not held at the end: {[r['seed'] for r in results if not r['held']]}\n"
    md += ("- finger contacts with the box per phase (whole finger geoms; right = the wall-side "
           "finger of the closed pair), steps summed over all episodes:\n\n")  # fmt: skip
    md += "| phase | none | left | right | both |\n|---|---|---|---|---|\n"
    for phase in TILT_PHASES:
        total: Counter = Counter()
        for r in results:
            total.update(r["contacts"][phase])
        md += f"| {phase} | " + " | ".join(str(total[k]) for k in ("none", "left", "right",
                                                                    "both")) + " |\n"  # fmt: skip
    return md


def main() -> None:
    """Run the benchmark and write ``benchmarks/results/tilt.md``.

    Example:
        >>> main  # doctest: +SKIP
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument(
        "--notes", type=str, default="", help="markdown file appended to the report"
    )
    args = parser.parse_args()
    env = make_robosuite("tilt", seed=0)
    results = [run_episode(env, s) for s in range(args.seeds)]
    md = report(results)
    if args.notes:
        with open(args.notes) as f:
            md += "\n" + f.read()
    path = write_result("tilt", md)
    print(path.read_text())


if __name__ == "__main__":
    main()
