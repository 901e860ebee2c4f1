"""Push-T env throughput: TorchRL ``PushTEnv`` vs a minimal raw pymunk loop, and ``ParallelEnv(2)``.

All loops replay the same pre-drawn uniform random targets in [0, 512]^2 (so the agent hits the
block now and then), state observation, no rendering. The raw loop builds the same bodies and
runs the same 10 PD substeps per action but computes no observation, coverage or contact.

Run:
    OMP_NUM_THREADS=1 python benchmarks/bench_pusht.py --steps 2000 --repeats 5

Example:
    >>> from benchmarks.bench_pusht import raw_pymunk_steps_per_s  # doctest: +SKIP
"""

from __future__ import annotations

import argparse
import datetime
import functools
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import pymunk
import torch
from torchrl.envs import ParallelEnv, SerialEnv

from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.envs.pusht_batched import BatchedPushTEnv
from torchrl_hdp.envs.pusht_sim import BAR_VERTS, STEM_VERTS


def _actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 512.0, size=(n, 2)).astype(np.float32)


def raw_pymunk_steps_per_s(n: int, episode: int = 300) -> float:
    """Control steps/s of a bare pymunk Push-T loop (same bodies, 10 PD substeps per action).

    Example:
        >>> raw_pymunk_steps_per_s(10) > 0
        True
    """
    acts = _actions(n).tolist()

    def build() -> tuple[pymunk.Space, pymunk.Body]:
        space = pymunk.Space()
        space.gravity, space.damping = (0, 0), 0.0
        for a, b in (((5, 506), (5, 5)), ((5, 5), (506, 5)), ((506, 5), (506, 506)),
                     ((5, 506), (506, 506))):  # fmt: skip
            space.add(pymunk.Segment(space.static_body, a, b, 2))
        agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        agent.position = (256, 400)
        space.add(agent, pymunk.Circle(agent, 15))
        i = pymunk.moment_for_poly(1, BAR_VERTS)
        block = pymunk.Body(1, 2 * i)
        s1, s2 = pymunk.Poly(block, BAR_VERTS), pymunk.Poly(block, STEM_VERTS)
        block.center_of_gravity = (s1.center_of_gravity + s2.center_of_gravity) / 2
        block.position = (256, 300)
        space.add(block, s1, s2)
        return space, agent

    space, agent = build()
    t0 = time.perf_counter()
    for k, (ax, ay) in enumerate(acts):
        if k % episode == 0:
            space, agent = build()
        for _ in range(10):
            p, v = agent.position, agent.velocity
            agent.velocity = (v.x + (100 * (ax - p.x) - 20 * v.x) * 0.01,
                              v.y + (100 * (ay - p.y) - 20 * v.y) * 0.01)  # fmt: skip
            space.step(0.01)
    return n / (time.perf_counter() - t0)


def env_steps_per_s(env, n: int) -> float:
    """Env steps/s through TorchRL's ``step_and_maybe_reset`` (what ``rollout`` calls).

    Counts every sub-env step, so a batched env of B workers counts B per call.

    Example:
        >>> env_steps_per_s(PushTEnv(seed=0), 10) > 0
        True
    """
    b = max(1, env.batch_size.numel())
    acts = torch.from_numpy(_actions(n * b)).reshape(n, *env.batch_size, 2)
    td = env.reset()
    t0 = time.perf_counter()
    for k in range(n):
        td.set("action", acts[k])
        _, td = env.step_and_maybe_reset(td)
    return n * b / (time.perf_counter() - t0)


def env_inner_steps_per_s(env: PushTEnv, n: int) -> float:
    """Steps/s of ``PushTEnv._step`` alone (physics + coverage + output TensorDict).

    Example:
        >>> env_inner_steps_per_s(PushTEnv(seed=0), 10) > 0
        True
    """
    acts = torch.from_numpy(_actions(n))
    td = env.reset()
    t0 = time.perf_counter()
    for k in range(n):
        if k % 300 == 0:
            env.reset()
        td.set("action", acts[k])
        env._step(td)
    return n / (time.perf_counter() - t0)


def _stats(xs: list[float]) -> str:
    return f"{statistics.median(xs):,.0f} | {min(xs):,.0f} | {max(xs):,.0f}"


def _expert_episode(args: tuple[int, bool, int]) -> tuple[int, bool, int, float, float]:
    from torchrl_hdp.experts.pusht import PushTExpert

    seed, imperfect, n_candidates = args
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    ep = PushTExpert(seed=0, imperfect=imperfect, n_candidates=n_candidates).run_episode(seed)
    dt = time.perf_counter() - t0
    cov = float(ep["next", "coverage"].max())
    return seed, bool(ep["next", "success"][-1].item()), ep.shape[0], cov, dt


def expert_report(n: int, workers: int, n_candidates: int, out: str) -> str:
    """Run the scripted expert (clean and imperfect) on seeds ``0..n-1``; write a markdown report.

    Example:
        >>> expert_report(2, 1, 16, "/tmp/pusht_expert.md")  # doctest: +SKIP
    """
    import multiprocessing as mp

    lines = [
        "# Push-T scripted expert",
        "",
        f"- command: `OMP_NUM_THREADS=1 python benchmarks/bench_pusht.py --expert {n} "
        f"--workers {workers} --candidates {n_candidates}`",
        f"- machine: {os.cpu_count()} cores (shared with other jobs), {workers} worker processes; "
        f"date {datetime.datetime.now().strftime('%Y-%m-%d %H:%M')}",
        f"- episodes: reference initial states for seeds 0..{n - 1}, expert seed 0, "
        "max 300 steps, success = coverage > 0.95",
        "",
        "| mode | success | episode length mean / median / p90 (all) | length of successes "
        "mean | max coverage mean (failures) | time/episode mean / max (s) | wall (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    details = []
    for imperfect in (False, True):
        t0 = time.perf_counter()
        with mp.get_context("fork").Pool(workers) as pool:
            res = pool.map(_expert_episode, [(s, imperfect, n_candidates) for s in range(n)], 1)
        wall = time.perf_counter() - t0
        ok = np.array([r[1] for r in res])
        ln = np.array([r[2] for r in res])
        cov = np.array([r[3] for r in res])
        dt = np.array([r[4] for r in res])
        fail_cov = f"{cov[~ok].mean():.3f}" if (~ok).any() else "-"
        lines.append(
            f"| {'imperfect' if imperfect else 'clean'} | {ok.sum()}/{n} ({ok.mean():.0%}) | "
            f"{ln.mean():.0f} / {np.median(ln):.0f} / {np.percentile(ln, 90):.0f} | "
            f"{ln[ok].mean():.0f} | {fail_cov} | {dt.mean():.2f} / {dt.max():.2f} | {wall:.0f} |"
        )
        hist, edges = np.histogram(ln[ok], bins=[0, 50, 100, 150, 200, 250, 301])
        details.append(
            f"- {'imperfect' if imperfect else 'clean'}: failed seeds "
            f"{[r[0] for r in res if not r[1]]}; successful-episode lengths by bin "
            + ", ".join(f"{int(a)}-{int(b) - 1}: {h}" for a, b, h in zip(edges, edges[1:], hist))
        )
    text = "\n".join(lines + [""] + details + [""])
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(text)
    return text


def main() -> None:
    """Run the benchmark and print/write a markdown table.

    Example:
        >>> import sys; sys.argv = ["bench", "--steps", "20", "--repeats", "1"]  # doctest: +SKIP
        >>> main()  # doctest: +SKIP
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--parallel-steps", type=int, default=1000)
    parser.add_argument("--out", default=None)
    parser.add_argument("--expert", type=int, default=0, help="run N expert episodes instead")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--candidates", type=int, default=64)
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.expert:
        out = args.out or "benchmarks/results/pusht_expert.md"
        print(expert_report(args.expert, args.workers, args.candidates, out))
        return
    args.out = args.out or "benchmarks/results/pusht_env.md"

    env = PushTEnv(seed=0)
    env_steps_per_s(env, 200)  # warm-up
    raw_pymunk_steps_per_s(200)
    batched = {n: BatchedPushTEnv(range(n)) for n in (10, 50)}
    for b in batched.values():
        env_steps_per_s(b, 10)
    env_r, raw_r, inner_r, ratio = [], [], [], []
    b_rate: dict[int, list[float]] = {n: [] for n in batched}
    b_ratio: dict[int, list[float]] = {n: [] for n in batched}
    for _ in range(args.repeats):  # interleaved, so machine load hits all alike
        e = env_steps_per_s(env, args.steps)
        r = raw_pymunk_steps_per_s(args.steps)
        inner_r.append(env_inner_steps_per_s(env, args.steps))
        env_r.append(e)
        raw_r.append(r)
        ratio.append(e / r)
        for n, b in batched.items():  # the same number of env steps in calls of n
            rate = env_steps_per_s(b, max(1, args.steps // n))
            b_rate[n].append(rate)
            b_ratio[n].append(rate / r)
    ser = SerialEnv(2, functools.partial(PushTEnv, seed=0))
    env_steps_per_s(ser, 50)
    ser_r = [env_steps_per_s(ser, args.parallel_steps) for _ in range(max(1, args.repeats // 2))]
    ser.close()
    par = ParallelEnv(2, functools.partial(PushTEnv, seed=0))
    par.set_seed(0)
    env_steps_per_s(par, 50)
    par_r = [env_steps_per_s(par, args.parallel_steps) for _ in range(max(1, args.repeats // 2))]
    par.close()

    lines = [
        "# Push-T env throughput",
        "",
        f"- command: `OMP_NUM_THREADS=1 python benchmarks/bench_pusht.py --steps {args.steps} "
        f"--repeats {args.repeats}`",
        f"- machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
        "(shared with other jobs), CPU only",
        f"- torch {torch.__version__}, torch threads {torch.get_num_threads()}, "
        f"pymunk {pymunk.version}, Python {platform.python_version()}",
        f"- date: {datetime.datetime.now().strftime('%Y-%m-%d %H:%M')}",
        "- policy: pre-drawn uniform random targets; state obs; no rendering; "
        f"{args.repeats} interleaved repeats",
        "",
        "| loop | steps/s median | min | max |",
        "|---|---|---|---|",
        f"| raw pymunk (10 PD substeps, nothing else) | {_stats(raw_r)} |",
        f"| `PushTEnv._step` only (physics + coverage + output TensorDict) | {_stats(inner_r)} |",
        f"| `PushTEnv` single (TorchRL `step_and_maybe_reset`) | {_stats(env_r)} |",
        f"| `SerialEnv(2, PushTEnv)` (total env steps) | {_stats(ser_r)} |",
        f"| `ParallelEnv(2, PushTEnv)` (total env steps) | {_stats(par_r)} |",
        *(f"| `BatchedPushTEnv({n})` (one TorchRL step for {n} sims; total env steps) | "
          f"{_stats(b_rate[n])} |" for n in batched),
        "",
        "| env / raw pymunk (per repeat) | median | min | max | target | met |",
        "|---|---|---|---|---|---|",
        f"| `PushTEnv` single | {statistics.median(ratio):.2f} | {min(ratio):.2f} | "
        f"{max(ratio):.2f} | ≥ 0.9× | {'yes' if statistics.median(ratio) >= 0.9 else 'no'} |",
        *(f"| `BatchedPushTEnv({n})` per env step | {statistics.median(v):.2f} | {min(v):.2f} | "
          f"{max(v):.2f} | ≥ 0.9× | {'yes' if statistics.median(v) >= 0.9 else 'no'} |"
          for n, v in b_ratio.items()),
        "",
        "The gap between the `_step` row and the single-env row is TorchRL's own step "
        "machinery (`step_mdp`, done checks) on ~15 keys, paid once per call: "
        "`BatchedPushTEnv` pays it once for all its sims (what `evaluate` uses for Push-T). "
        "On 2 shared cores `ParallelEnv`'s inter-process hand-off costs more than a step, so "
        "batch data generation over processes (as `recipes/pusht_dataset.py` does) instead.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)


if __name__ == "__main__":
    main()
