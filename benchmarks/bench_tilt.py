"""Tilt demonstrator benchmark: success per phase over seeds, steps, time, contact sequence.

    OMP_NUM_THREADS=1 python benchmarks/bench_tilt.py --seeds 50

So far the demonstrator has its first phase (:class:`~torchrl_hdp.experts.tilt.PushToWall`):
the table reports how often the box ends flat against the wall, the steps and wall time per
push, and the per-phase finger contact sequence (which fingers touch the box in each phase, from
MuJoCo's contact list). Writes ``benchmarks/results/tilt.md``.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np

from torchrl_hdp.envs.robosuite_sim import finger_contacts, make_robosuite, seeded_reset
from torchrl_hdp.experts.tilt import PUSH_PHASES, PushToWall, yaw_residual

try:
    from benchmarks.common import header, write_result
except ImportError:  # run as a script
    from common import header, write_result


def run_push(env, seed: int) -> dict:
    """One push episode from seed ``seed``: flush flag, steps, seconds, contacts per phase.

    Example:
        >>> env = make_robosuite("tilt", seed=0)  # doctest: +SKIP
        >>> run_push(env, 2)["flush"]  # doctest: +SKIP
        True
    """
    seeded_reset(env, seed)
    t0 = time.perf_counter()
    push = PushToWall(env)
    contacts: dict[str, Counter] = {p: Counter() for p in PUSH_PHASES}
    steps = 0
    while not push.done:
        env.step(push.act())
        steps += 1
        flags, _ = finger_contacts(env, pads_only=False)
        label = {(False, False): "none", (True, False): "left", (False, True): "right",
                 (True, True): "both"}[(bool(flags[0]), bool(flags[1]))]  # fmt: skip
        contacts[PUSH_PHASES[push.phases[-1]]][label] += 1
    rot = env.sim.data._data.xmat[env.box_body_id].reshape(3, 3)
    return {"seed": seed, "flush": push.flush, "steps": steps,
            "seconds": time.perf_counter() - t0, "yaw_residual_deg": np.degrees(yaw_residual(rot)),
            "contacts": contacts}  # fmt: skip


def report(results: list[dict]) -> str:
    """The markdown section for ``results`` of :func:`run_push`.

    Example:
        >>> report([])[:6]
        '## Til'
    """
    n = len(results)
    md = header("Tilt demonstrator (push phase)")
    if n == 0:
        return md + "no episodes run\n"
    ok = [r for r in results if r["flush"]]
    steps = np.array([r["steps"] for r in results])
    secs = np.array([r["seconds"] for r in results])
    md += (f"- seeds 0..{n - 1}; env `make_robosuite('tilt')` (Panda, absolute OSC_POSE, 20 Hz); "
           "flush = box face on the wall (within 1 mm) and yaw residual < 2 deg\n"
           "- the later phases (tilt, pinch, lift) are not built yet: no task success rate\n\n"
           "| phase | reached | steps mean / median / max | time per episode mean / max (s) |\n"
           "|---|---|---|---|\n"
           f"| push to the wall | {len(ok)}/{n} ({100 * len(ok) / n:.0f}%) | "
           f"{steps.mean():.0f} / {np.median(steps):.0f} / {steps.max()} | "
           f"{secs.mean():.2f} / {secs.max():.2f} |\n\n")  # fmt: skip
    md += f"- failed seeds: {[r['seed'] for r in results if not r['flush']]}\n"
    md += "- finger contacts with the box per phase, steps summed over all episodes:\n\n"
    md += "| phase | none | left | right | both |\n|---|---|---|---|---|\n"
    for phase in PUSH_PHASES:
        total = Counter()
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
    parser.add_argument("--seeds", type=int, default=50)
    args = parser.parse_args()
    env = make_robosuite("tilt", seed=0)
    results = [run_push(env, s) for s in range(args.seeds)]
    path = write_result("tilt", report(results))
    print(path.read_text())


if __name__ == "__main__":
    main()
