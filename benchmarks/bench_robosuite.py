"""robosuite env step rate, state only: raw robosuite vs ``RobosuiteEnv``, Lift / Can / Square.

Every loop replays the same pre-drawn absolute pose targets (uniform within +-5 cm of the start
pose, the start orientation, gripper open/closed at random every 20 steps), 20 Hz control, no
renderer. Rows per task, each with robosuite's own controller (``fast_control=False``) and with
:mod:`torchrl_hdp.envs.robosuite_fast` (``fast_control=True``, the default):

* raw robosuite: ``env.step(a7)`` on :func:`~torchrl_hdp.envs.robosuite_sim.make_robosuite`
  (robosuite computes its own observation dict, nothing else);
* ``RobosuiteEnv`` without / with the 1024-point cloud, through TorchRL's ``step_and_maybe_reset``
  (10-D action conversion, contacts, fingers, output TensorDict).

Repeats are interleaved (raw slow, raw fast, env slow, env fast, cloud slow, cloud fast, raw
slow, ...) so machine load hits all alike.

Run:
    OMP_NUM_THREADS=1 python benchmarks/bench_robosuite.py --steps 200 --repeats 3

Example:
    >>> raw_steps_per_s("lift", 5) > 0  # doctest: +SKIP
    True
"""

from __future__ import annotations

import argparse
import datetime
import os
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from torchrl_hdp.envs.robosuite import RobosuiteEnv
from torchrl_hdp.envs.robosuite_sim import eef_pose, make_robosuite, seeded_reset
from torchrl_hdp.envs.rotation import quat_to_axis_angle, robosuite_to_action10

try:
    from benchmarks.common import machine_line
except ImportError:  # run as a script
    from common import machine_line

ROOT = Path(__file__).resolve().parents[1]

TASKS = ("lift", "can", "square")
TARGET_STEPS_PER_S = 100  # issue 7: >= 100 steps/s state-only
KINDS = ("raw", "env", "pc")  # raw robosuite, RobosuiteEnv, RobosuiteEnv + point cloud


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
    """``median | min | max`` of the wall steps/s of one loop's repeats."""
    wall = [x[0] for x in xs]
    return f"{statistics.median(wall):.0f} | {min(wall):.0f} | {max(wall):.0f}"


def _median_cpu(xs: list[tuple[float, float]]) -> float:
    return statistics.median(x[1] for x in xs)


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
        for fast in (False, True):
            n = args.steps + 10
            raw = make_robosuite(task, seed=0, horizon=n, fast_control=fast)
            env = RobosuiteEnv(task, seed=0, point_cloud=False, max_steps=n, fast_control=fast)
            env_pc = RobosuiteEnv(task, seed=0, n_points=1024, max_steps=n, fast_control=fast)
            raw_steps_per_s(task, 20, raw)  # warm-up (numba compiles / loads its kernels once)
            env_steps_per_s(env, 20)
            env_steps_per_s(env_pc, 20)
            loops[task, fast] = {"raw": raw, "env": env, "pc": env_pc}
    res = {(t, f, k): [] for t in args.tasks for f in (False, True) for k in KINDS}
    t_start = time.perf_counter()
    for _ in range(args.repeats):
        for task in args.tasks:
            for kind in KINDS:
                for fast in (False, True):
                    loop = loops[task, fast][kind]
                    rate = (raw_steps_per_s(task, args.steps, loop) if kind == "raw"
                            else env_steps_per_s(loop, args.steps))  # fmt: skip
                    res[task, fast, kind].append(rate)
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
        "- robosuite control: `fast_control=False`, robosuite's Python controller on all 25 "
        "substeps; fast control: `fast_control=True` (the default), "
        "`torchrl_hdp.envs.robosuite_fast`: robosuite's own policy step, the other 24 substeps' "
        "OSC torques in one jitted call (the same `data.ctrl`, bit for bit)",
        "",
        "| task | loop | robosuite control: steps/s median | min | max | fast control: steps/s "
        "median | min | max | fast / robosuite (median of per-repeat wall ratios) | steps per "
        "CPU-s median, robosuite / fast |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task in args.tasks:
        for kind, label in (("raw", "raw robosuite `env.step`"),
                            ("env", "`RobosuiteEnv`, no point cloud"),
                            ("pc", "`RobosuiteEnv` + 1024-point cloud")):  # fmt: skip
            slow, fast = res[task, False, kind], res[task, True, kind]
            ratio = statistics.median(b[0] / a[0] for a, b in zip(slow, fast))
            cpu = f"{_median_cpu(slow):.0f} / {_median_cpu(fast):.0f}"
            lines.append(f"| {names[task]} | {label} | {_stats(slow)} | {_stats(fast)} | "
                         f"{ratio:.2f} | {cpu} |")  # fmt: skip
    lines += [
        "",
        "| target check (fast control, state only) | median wall steps/s, no cloud | + point "
        "cloud | target | met |",
        "|---|---|---|---|---|",
    ]
    for task in args.tasks:
        env_med = statistics.median(x[0] for x in res[task, True, "env"])
        pc_med = statistics.median(x[0] for x in res[task, True, "pc"])
        met = "yes" if min(env_med, pc_med) >= TARGET_STEPS_PER_S else "no"
        label = f"{names[task]}, `RobosuiteEnv` with fast control, without / with point cloud"
        lines.append(f"| {label} | {env_med:.0f} | {pc_med:.0f} | ≥ {TARGET_STEPS_PER_S} | {met} |")
    lines += [
        "",
        "With robosuite's own control each 20 Hz step runs the Python OSC controller and MuJoCo "
        "25 times, and the controller dominates. The fast path keeps robosuite's policy step "
        "(goal, gripper ramp, proprioceptive buffers) and computes the other 24 substeps' "
        "torques with the same arithmetic in one numba call; what is left is MuJoCo's physics, "
        "robosuite's observables and the wrapper's own work (the 10-D -> axis-angle conversion, "
        "the contact-list scan, the finger and object poses, the point-cloud transform and "
        "TorchRL's step machinery). Steps per CPU-second (this process's CPU time) is what one "
        "unshared core would give; wall steps/s also carries the other jobs' load on the 2 "
        "shared cores.",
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
