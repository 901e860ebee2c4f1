"""Data-pipeline benchmarks: contact labelling throughput and HDP-tuple sampling latency.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_data.py [--repeats 5] [--samples 50]

Writes a markdown table to ``benchmarks/results/data.md``.
"""

from __future__ import annotations

import argparse
import datetime
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

try:
    from benchmarks.common import machine_line, md_table
except ImportError:  # run as a script
    from common import machine_line, md_table

from torchrl_hdp.data import (
    ActionNoise,
    Normaliser,
    PhasedContacts,
    make_replay_buffer,
    phased_objective_contacts,
)

N_EPISODES, N_STEPS = 200, 300


def synthetic_episodes(se3: bool, seed: int = 0):
    """Push-T-like (SE(2), 1 finger) or gripper-like (SE(3), 2 fingers) episodes with phases."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(N_EPISODES):
        n, f = N_STEPS, (2 if se3 else 1)
        flags = np.zeros((n, f), bool)
        t = int(rng.integers(5, 20))
        while t < n:  # touch/release phases of random lengths
            length = int(rng.integers(5, 40))
            flags[t : t + length] = True
            t += length + int(rng.integers(3, 30))
        moving = flags.any(1, keepdims=True)
        d = 3 if se3 else 2
        pos = np.cumsum(rng.normal(size=(n, d)) * 0.01 * moving, 0)
        ang = np.cumsum(rng.normal(size=n) * 0.05 * moving[:, 0])
        if se3:
            quat = np.stack([0 * ang, 0 * ang, np.sin(ang / 2), np.cos(ang / 2)], 1)
            pose = np.concatenate([pos, quat], 1)
        else:
            pose = np.concatenate([pos, ang[:, None]], 1)
        fingers = pos[:, None] + rng.normal(size=(n, f, d)) * 0.01
        out.append((fingers, flags, pose))
    return out


def bench_labelling(repeats: int):
    rows = []
    for se3 in (False, True):
        eps = synthetic_episodes(se3)
        thr = dict(T_r=8, R=10.0, tau_l=0.02, tau_r=np.radians(10 if se3 else 1), tau_f=0.004)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for fingers, flags, pose in eps:
                phased_objective_contacts(fingers, flags, pose, **thr)
            times.append(time.perf_counter() - t0)
        med = statistics.median(times)
        rows.append(("SE(3), 2 fingers" if se3 else "SE(2), 1 finger", med, min(times),
                     max(times), N_EPISODES * N_STEPS / med))
    return rows


def bench_sampling(samples: int, storage: str):
    eps_np = synthetic_episodes(se3=False)
    g = torch.Generator().manual_seed(0)
    episodes = []
    for fingers, flags, pose in eps_np:
        episodes.append(TensorDict(
            observation=torch.randn(N_STEPS, 20, generator=g),
            action=torch.randn(N_STEPS, 2, generator=g),
            fingers=torch.as_tensor(fingers, dtype=torch.float32),
            in_contact=torch.as_tensor(flags),
            object_pose=torch.as_tensor(pose, dtype=torch.float32),
            batch_size=[N_STEPS],
        ))
    norm = Normaliser(n_fingers=1, contact_obs_dims=[18, 19]).fit(episodes)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as scratch:
        rb = make_replay_buffer(
            episodes, T_o=2, T_p=16, T_r=8, batch_size=256, storage=storage,
            scratch_dir=scratch if storage == "memmap" else None, seed=0,
            transforms=[
                PhasedContacts(T_r=8, R=10.0, tau_l=0.02, tau_r=np.radians(1), tau_f=0.004),
                norm,
                ActionNoise(tau_n1=-0.05, tau_n2=0.05, seed=0),
            ],
        )
        build = time.perf_counter() - t0
        for _ in range(5):  # warm-up
            rb.sample()
        times = []
        for _ in range(samples):
            t0 = time.perf_counter()
            rb.sample()
            times.append((time.perf_counter() - t0) * 1e3)
    return storage, build, statistics.median(times), min(times), max(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--samples", type=int, default=50)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "data.md"))
    args = parser.parse_args()
    lab = bench_labelling(args.repeats)
    smp = [bench_sampling(args.samples, s) for s in ("memmap", "tensor")]
    cmd = "OMP_NUM_THREADS=" + os.environ.get("OMP_NUM_THREADS", "<unset>") + " python " + \
        " ".join(sys.argv)
    lines = [
        "# Data pipeline benchmarks",
        "",
        f"- command: `{cmd}`",
        f"- machine: {machine_line()} (shared with other jobs)",
        f"- torch threads: {torch.get_num_threads()}, torch {torch.__version__}, "
        f"numpy {np.__version__}",
        f"- date: {datetime.datetime.now().isoformat(timespec='seconds')}",
    ]
    # (title, columns, cell formats) of the two tables, one row per result
    tables = [
        (f"## Phased objective contacts, {N_EPISODES} episodes x {N_STEPS} steps, T_r = 8 "
         f"(median of {args.repeats})",
         ["episodes", "total s (median)", "min s", "max s", "steps/s"],
         ["{}", "{:.3f}", "{:.3f}", "{:.3f}", "{:,.0f}"], lab),
        (f"## Sampling one batch of 256 HDP tuples (T_o 2, T_p 16, T_r 8; 60 000 steps; "
         f"Normaliser + ActionNoise; {args.samples} samples after 5 warm-up)",
         ["storage", "build + label s", "median ms", "min ms", "max ms"],
         ["{}", "{:.2f}", "{:.2f}", "{:.2f}", "{:.2f}"], smp),
    ]  # fmt: skip
    for title, columns, formats, results in tables:
        rows = [[f.format(v) for f, v in zip(formats, r)] for r in results]
        lines += ["", title, "", *md_table(columns, rows)]
    lines += [
        "",
        "Reference: an actor-loss train step with UNet1D [128, 256, 512] at batch 256 takes "
        "~1.0 s on this CPU (REFERENCE.md), so the 5 % budget is ~50 ms per batch.",
        "",
    ]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
