"""Tilt demonstrator benchmark: task success, how far each phase gets, per-phase finger contacts.

    OMP_NUM_THREADS=1 python benchmarks/bench_tilt.py --seeds 100
    OMP_NUM_THREADS=1 python benchmarks/bench_tilt.py --first 100 --seeds 100   # held out, printed

Runs :class:`~torchrl_hdp.experts.tilt.TiltExpert` (push to the wall, tilt the far end up until
the box stands upright against the wall, grasp its exposed top edge, lift) from seeds
``0 .. seeds-1`` on one ``make_robosuite("tilt")`` env, each episode until the expert is done (at
most ``MAX_STEPS`` steps), and reports: the env's own task success flag (lifted > 5 cm, free of
table and wall, for 5 steps) and the step it first holds, within the paper's 200-step demos or
not; per stage, how many episodes got through it (push flush on the wall, box upright, both
fingers on the box while closing or lifting, lifted); per box-thickness and per box-length bin
(the side across the wall, the lever the tilt works on); steps and wall time per episode; and
the per-phase finger contact sequence (which fingers touch the box in each phase, whole finger
geoms with the right finger's lip, from MuJoCo's contact list).
Writes ``benchmarks/results/tilt.md``.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np

from torchrl_hdp.envs.robosuite_sim import finger_contacts, make_robosuite, seeded_reset
from torchrl_hdp.experts.tilt import TILT_PHASES, TiltExpert, box_state, far_end

try:
    from benchmarks.common import header, write_result
except ImportError:  # run as a script
    from common import header, write_result

MAX_STEPS = 300
DEMO_STEPS = 200  # the paper's Tilt demo length
T_BINS = ((0.02, 0.03), (0.03, 0.04), (0.04, 0.05))  # box thickness bins (m, full size)
L_BINS = ((0.08, 0.11), (0.11, 0.13), (0.13, 0.16))  # box length across the wall (m)
_LABEL = {(False, False): "none", (True, False): "left", (False, True): "right",
          (True, True): "both"}  # fmt: skip
_CLOSE = TILT_PHASES.index("close")


def run_episode(env, seed: int) -> dict:
    """One demonstrator episode from seed ``seed``: outcome per stage, steps, seconds, contacts.

    Example:
        >>> env = make_robosuite("tilt", seed=0)  # doctest: +SKIP
        >>> run_episode(env, 1)["success"]  # doctest: +SKIP
        True
    """
    seeded_reset(env, seed)
    _, _, _, length, thickness = far_end(*box_state(env))  # flat: the side across the wall
    t0 = time.perf_counter()
    expert = TiltExpert()
    expert.reset(env, seed)
    contacts: dict[str, Counter] = {p: Counter() for p in TILT_PHASES}
    first, steps, gripped, lip_lift = None, 0, False, False
    while not expert.done and steps < MAX_STEPS:
        env.step(expert.act(env))
        steps += 1
        if env._check_success():
            if expert.grasping:  # the pinch's lift (not the lip alone, in the push or tilt)
                first = steps if first is None else first
            else:
                lip_lift = True
        flags, _ = finger_contacts(env, pads_only=False)
        code = expert.phase[-1]
        contacts[TILT_PHASES[code]][_LABEL[(bool(flags[0]), bool(flags[1]))]] += 1
        if code >= _CLOSE:
            gripped |= bool(flags.all())  # both fingers on the box while closing or lifting
    return {"seed": seed, "success": first is not None, "first": first,
            "in_demo": first is not None and first <= DEMO_STEPS, "flush": expert.push.flush,
            "upright": expert.upright, "gripped": gripped, "thickness": thickness,
            "length": length, "lip_lift": lip_lift, "steps": steps,
            "seconds": time.perf_counter() - t0, "contacts": contacts}  # fmt: skip


def _rate(rows: list[dict], key: str) -> str:
    k = sum(bool(r[key]) for r in rows)
    return f"{k}/{len(rows)} ({100 * k / max(len(rows), 1):.0f}%)"


def _bins(results: list[dict], key: str, bins, name: str) -> str:
    md = f"| box {name} | episodes | success | push flush | upright | gripped |\n"
    md += "|---|---|---|---|---|---|\n"
    for lo, hi in bins:
        rows = [r for r in results if lo <= r[key] < hi + 1e-9]
        rates = " | ".join(_rate(rows, k) for k in ("success", "flush", "upright", "gripped"))
        md += f"| {100 * lo:.0f}-{100 * hi:.0f} cm | {len(rows)} | {rates} |\n"
    return md + "\n"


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
    firsts = np.array([r["first"] for r in results if r["success"]])
    upright = [r for r in results if r["upright"]]
    gripped = [r for r in upright if r["gripped"]]
    ok = sum(r["success"] for r in results)
    md += ("| measurement | value | target | met |\n|---|---|---|---|\n"
           f"| demonstrator task success, {n} seeds | {100 * ok / n:.0f} % | ≥ 90 % | "
           f"{'yes' if ok >= 0.9 * n else 'no'} |\n\n")
    md += (f"- seeds {results[0]['seed']}..{results[-1]['seed']} on one `make_robosuite('tilt')` "
           "env (Panda with the Tilt fingers, absolute OSC_POSE, 20 Hz), `TiltExpert` (push, tilt "
           "upright, edge pinch, lift)\n"
           f"- **task success (env flag: lifted > 5 cm, free of table and wall, 5 steps, while "
           "the pinch closes or lifts): "
           f"{_rate(results, 'success')}**; within the paper's {DEMO_STEPS}-step demos: "
           f"{_rate(results, 'in_demo')}; step of first success mean / median / max: "
           f"{firsts.mean() if len(firsts) else float('nan'):.0f} / "
           f"{np.median(firsts) if len(firsts) else float('nan'):.0f} / "
           f"{firsts.max() if len(firsts) else 0}\n"
           f"- per stage: push ends flush on the wall {_rate(results, 'flush')}; box upright "
           f"(tilt >= 75 deg) after the tilt {_rate(results, 'upright')}; of those, both fingers "
           f"on the box while closing / lifting {_rate(upright, 'gripped')}, lifted (success) "
           f"{_rate(upright, 'success')}; of the gripped, lifted {_rate(gripped, 'success')}\n"
           f"- steps per episode (until the expert is done) mean / max: {steps.mean():.0f} / "
           f"{steps.max()}; wall time per episode mean / max: {secs.mean():.2f} / "
           f"{secs.max():.2f} s\n\n")  # fmt: skip
    md += _bins(results, "thickness", T_BINS, "thickness")
    md += _bins(results, "length", L_BINS, "length across the wall")
    md += f"- not upright after the tilt: {[r['seed'] for r in results if not r['upright']]}\n"
    md += ("- upright but not lifted: "
           f"{[r['seed'] for r in upright if not r['success']]}\n")  # fmt: skip
    md += ("- the env's flag before the pinch (the lip alone carried the box > 5 cm up in the "
           "push or tilt; not counted): "
           f"{[r['seed'] for r in results if r['lip_lift']]}\n")  # fmt: skip
    md += ("- finger contacts with the box per phase (whole finger geoms, the right finger with "
           "its lip; right = the wall-side finger while pushing and the upper one in the pinch), "
           "steps summed over all episodes:\n\n")  # fmt: skip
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
    parser.add_argument("--first", type=int, default=0,
                        help="first seed; other than 0 (held-out seeds) only prints the report")
    parser.add_argument(
        "--notes",
        type=str,
        default=str(Path(__file__).resolve().parent / "tilt_notes.md"),
        help="markdown file appended to the report (default: benchmarks/tilt_notes.md, the "
        "how-it-works and the history of what was tried; '' for none)",
    )
    args = parser.parse_args()
    env = make_robosuite("tilt", seed=0)
    results = [run_episode(env, s) for s in range(args.first, args.first + args.seeds)]
    md = report(results)
    if args.first:  # held-out seeds: tilt.md stays the benchmark seeds' report
        print(md)
        return
    if args.notes:
        with open(args.notes) as f:
            md += "\n" + f.read()
    path = write_result("tilt", md)
    print(path.read_text())


if __name__ == "__main__":
    main()
