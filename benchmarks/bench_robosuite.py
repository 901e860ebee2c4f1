"""robosuite env step rate, state only: raw robosuite vs ``RobosuiteEnv``, Lift / Can / Square.

Every loop replays the same pre-drawn absolute pose targets (uniform within +-5 cm of the start
pose, the start orientation, gripper open/closed at random every 20 steps), 20 Hz control, no
renderer. Rows per task:

* raw robosuite: ``env.step(a7)`` on :func:`~torchrl_hdp.envs.robosuite_sim.make_robosuite`
  (robosuite computes its own observation dict, nothing else);
* ``RobosuiteEnv`` without / with the 1024-point cloud, through TorchRL's ``step_and_maybe_reset``
  (10-D action conversion, contacts, fingers, output TensorDict).

Repeats are interleaved (raw, env, env + cloud, raw, ...) so machine load hits all alike.

Run:
    OMP_NUM_THREADS=1 python benchmarks/bench_robosuite.py --steps 200 --repeats 5

Example:
    >>> raw_steps_per_s("lift", 5) > 0  # doctest: +SKIP
    True
"""

from __future__ import annotations

import argparse
import datetime
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.common import machine_line  # noqa: E402
from torchrl_hdp.envs.robosuite import RobosuiteEnv  # noqa: E402
from torchrl_hdp.envs.robosuite_sim import eef_pose, make_robosuite, seeded_reset  # noqa: E402
from torchrl_hdp.envs.rotation import quat_to_axis_angle, robosuite_to_action10  # noqa: E402

TASKS = ("lift", "can", "square")
TARGET_STEPS_PER_S = 100  # issue 7: >= 100 steps/s state-only


def _targets(start_pose: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``(n, 7)`` robosuite absolute actions around ``start_pose`` (pos + quat xyzw)."""
    rng = np.random.default_rng(seed)
    pos = start_pose[:3] + rng.uniform(-0.05, 0.05, size=(n, 3))
    aa = np.broadcast_to(quat_to_axis_angle(start_pose[3:]), (n, 3))
    grip = np.repeat(rng.choice([-1.0, 1.0], size=(n + 19) // 20), 20)[:n, None]
    return np.concatenate([pos, aa, grip], 1)


def _rates(n: int, t0: float, c0: float) -> tuple[float, float]:
    """(steps per wall second, steps per CPU second of this process) since ``t0``/``c0``."""
    return n / (time.perf_counter() - t0), n / max(time.process_time() - c0, 1e-9)


def raw_steps_per_s(task: str, n: int, env=None) -> tuple[float, float]:
    """(wall, CPU) steps/s of a bare robosuite loop (``env.step`` only) on the pre-drawn targets.

    Example:
        >>> raw_steps_per_s("lift", 5) > 0  # doctest: +SKIP
        True
    """
    env = env if env is not None else make_robosuite(task, seed=0)
    seeded_reset(env, 0)
    acts = _targets(eef_pose(env), n)
    t0, c0 = time.perf_counter(), time.process_time()
    for a in acts:
        env.step(a)
    return _rates(n, t0, c0)


def env_steps_per_s(env: RobosuiteEnv, n: int) -> tuple[float, float]:
    """(wall, CPU) steps/s of ``RobosuiteEnv`` through ``step_and_maybe_reset`` (``rollout``'s).

    Example:
        >>> env_steps_per_s(RobosuiteEnv("lift", seed=0), 5) > 0  # doctest: +SKIP
        True
    """
    td = env.reset(reset_seed=0)
    acts = torch.from_numpy(robosuite_to_action10(_targets(td["eef_pose"].double().numpy(), n)))
    acts = acts.float()
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(n):
        td.set("action", acts[k])
        _, td = env.step_and_maybe_reset(td)
    return _rates(n, t0, c0)


def _stats(xs: list[tuple[float, float]]) -> str:
    wall, cpu = [x[0] for x in xs], [x[1] for x in xs]
    return (f"{statistics.median(wall):.0f} | {min(wall):.0f} | {max(wall):.0f} | "
            f"{statistics.median(cpu):.0f}")


def main() -> None:
    """Run the benchmark and print/write ``benchmarks/results/robosuite_env.md``.

    Example:
        >>> import sys; sys.argv = ["bench", "--steps", "5", "--repeats", "1"]  # doctest: +SKIP
        >>> main()  # doctest: +SKIP
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    parser.add_argument("--out", default="benchmarks/results/robosuite_env.md",
                        help="markdown file to write ('-': print only)")  # fmt: skip
    args = parser.parse_args()
    torch.set_num_threads(1)
    import mujoco
    import robosuite

    loops = {}
    for task in args.tasks:
        raw = make_robosuite(task, seed=0, horizon=args.steps + 10)
        env = RobosuiteEnv(task, seed=0, point_cloud=False, max_steps=args.steps + 10)
        env_pc = RobosuiteEnv(task, seed=0, n_points=1024, max_steps=args.steps + 10)
        raw_steps_per_s(task, 20, raw)  # warm-up (numba compiles robosuite's kernels once)
        env_steps_per_s(env, 20)
        env_steps_per_s(env_pc, 20)
        loops[task] = (raw, env, env_pc)
    res = {t: {"raw": [], "env": [], "pc": []} for t in args.tasks}
    t_start = time.perf_counter()
    for _ in range(args.repeats):
        for task in args.tasks:
            raw, env, env_pc = loops[task]
            res[task]["raw"].append(raw_steps_per_s(task, args.steps, raw))
            res[task]["env"].append(env_steps_per_s(env, args.steps))
            res[task]["pc"].append(env_steps_per_s(env_pc, args.steps))
    wall = time.perf_counter() - t_start
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",) * 3

    names = {"lift": "Lift", "can": "PickPlaceCan", "square": "NutAssemblySquare"}
    lines = [
        "# robosuite env step rate (state only)",
        "",
        f"- command: `OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', '?')} python "
        f"benchmarks/bench_robosuite.py --steps {args.steps} --repeats {args.repeats}`",
        f"- machine: {machine_line()} (shared with other jobs; load average after the run "
        f"{', '.join(f'{x:.1f}' for x in load)})",
        f"- robosuite {robosuite.__version__}, mujoco {mujoco.__version__}; Panda, OSC_POSE "
        "absolute (world frame), control 20 Hz (25 physics steps of 2 ms per step), no renderer",
        f"- date: {datetime.datetime.now().strftime('%Y-%m-%d %H:%M')}; {args.repeats} interleaved "
        f"repeats of {args.steps} steps per loop, {wall:.0f} s timed in all",
        "- policy: pre-drawn absolute targets within +-5 cm of the start pose, gripper toggled "
        "at random every 20 steps",
        "",
        "| task | loop | steps/s median | min | max | steps per CPU-s median | env / raw "
        "(median of per-repeat wall ratios) |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in args.tasks:
        r = res[task]
        for key, label in (("raw", "raw robosuite `env.step`"),
                           ("env", "`RobosuiteEnv`, no point cloud"),
                           ("pc", "`RobosuiteEnv` + 1024-point cloud")):  # fmt: skip
            ratio = "" if key == "raw" else (
                f"{statistics.median(a[0] / b[0] for a, b in zip(r[key], r['raw'])):.2f}"
            )
            lines.append(f"| {names[task]} | {label} | {_stats(r[key])} | {ratio} |")
    lines += [
        "",
        "| target check | median wall steps/s | target | met |",
        "|---|---|---|---|",
    ]
    for task in args.tasks:
        med = statistics.median(x[0] for x in res[task]["pc"])
        lines.append(f"| {names[task]}, `RobosuiteEnv` + point cloud, state only | {med:.0f} | "
                     f"≥ {TARGET_STEPS_PER_S} | {'yes' if med >= TARGET_STEPS_PER_S else 'no'} |")
    lines += [
        "",
        "robosuite's own step dominates: each 20 Hz step runs the Python OSC controller and "
        "MuJoCo 25 times. The wrapper adds the 10-D -> axis-angle conversion, the contact-list "
        "scan, the finger and object poses, the point-cloud transform and TorchRL's step "
        "machinery. Steps per CPU-second (this process's CPU time) is what one unshared core "
        "would give; wall steps/s also carries the other jobs' load on the 2 shared cores.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.out != "-":
        out = ROOT / args.out if not os.path.isabs(args.out) else Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)


if __name__ == "__main__":
    main()
