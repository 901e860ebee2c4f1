"""Training throughput of the Trainer on 1 and 2 processes (DDP through torchrun, CPU / gloo).

Each configuration is one ``torchrun --standalone --nproc_per_node N`` job of this script
(``--worker``) with ``T`` torch threads per process; the job trains the Push-T HDP model
(the ``cpu`` preset's sizes: Actor UNet down dims (32, 64, 128), Guider and twin Critic
MLPs 256 x 256 x 256 ... as below) on a synthetic buffer at the global batch ``--batch``,
and times ``--steps`` Guider + Critic steps and ``--steps`` Actor steps after ``--warmup``
of each. Samples/s counts the global batch: ``batch * steps / seconds``. The table also
gives the 1-minute load average before the runs (this machine may be shared).

Writes ``benchmarks/results/ddp.md`` (``--out`` elsewhere; ``--quick``: tiny, no file).

Usage::

    python benchmarks/bench_ddp.py                       # 1x1, 1x2, 2x1 (procs x threads)
    python benchmarks/bench_ddp.py --configs 1x1 2x1 --steps 20
    python benchmarks/bench_ddp.py --device cuda --configs 1x1   # one GPU
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

try:
    from benchmarks.common import header, write_result
except ImportError:  # run as a script
    from common import header, write_result

ROOT = Path(__file__).resolve().parents[1]

SIZES = {"full": {"down_dims": (32, 64, 128), "hidden": (256, 256, 256), "T_p": 16, "T_r": 8},
         "quick": {"down_dims": (8, 16), "hidden": (16,), "T_p": 8, "T_r": 4}}


def _episodes(n_eps: int, length: int, T_p: int) -> list:
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(0)
    eps = []
    for _ in range(n_eps):
        eps.append(TensorDict({
            "observation": torch.randn(length, 20, generator=g),
            "action": torch.rand(length, 2, generator=g) * 2 - 1,
            "objective_contact": torch.rand(length, 3, generator=g) * 2 - 1,
            "next": {"objective_contact": torch.rand(length, 3, generator=g) * 2 - 1,
                     "reward": torch.zeros(length, 1),
                     "reached": torch.zeros(length, 1, dtype=torch.bool)},
        }, batch_size=[length]))
    return eps


def worker(args: argparse.Namespace) -> None:
    """One configuration: build, warm up, time both phases; rank 0 writes the JSON line."""
    from torchrl_hdp import Actor, Critic, Guider
    from torchrl_hdp.data import ActionNoise, make_replay_buffer
    from torchrl_hdp.objectives import HDPLoss
    from torchrl_hdp.train import TrainConfig, Trainer

    torch.set_num_threads(args.threads)
    s = SIZES[args.size]
    torch.manual_seed(0)
    rb = make_replay_buffer(_episodes(8, 100, s["T_p"]), T_o=2, T_p=s["T_p"], T_r=s["T_r"],
                            batch_size=args.batch, storage="tensor", seed=0,
                            transforms=[ActionNoise(tau_n1=-0.02, tau_n2=0.02, seed=0)],
                            observation_keys=("observation",))
    loss = HDPLoss(Guider(20, 3, 2, hidden_dims=s["hidden"], num_diffusion_steps=100),
                   Actor(20, 2, 3, 2, s["T_p"], down_dims=s["down_dims"]),
                   Critic(20, 2, 3, 2, s["T_r"], hidden_dims=s["hidden"]), eta=1e-3)
    n = args.warmup + args.steps
    with tempfile.TemporaryDirectory() as out:
        cfg = TrainConfig(pretrain_steps=n, actor_steps=n, batch_size=args.batch, log_every=n,
                          ckpt_every=10 * n, out_dir=out, progress=False, device=args.device,
                          logger="csv")
        trainer = Trainer(loss, rb, cfg)
        seconds = {}
        for phase, start in (("guider+critic", 0), ("actor", n)):
            trainer.fit(stop_at=start + args.warmup)
            if trainer.dist is not None:
                torch.distributed.barrier()
            t0 = time.perf_counter()
            trainer.fit(stop_at=start + n)  # ends with a barrier (and rank 0's checkpoint)
            seconds[phase] = time.perf_counter() - t0
    if trainer.is_main:
        print("RESULT " + json.dumps({"procs": trainer.world_size, "threads": args.threads,
                                      "seconds": seconds, "steps": args.steps,
                                      "batch": args.batch, "device": str(trainer.device)}))


def run_config(procs: int, threads: int, args: argparse.Namespace) -> dict:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node",
           str(procs), "-m", "benchmarks.bench_ddp", "--worker", "--threads", str(threads),
           "--batch", str(args.batch), "--steps", str(args.steps), "--warmup",
           str(args.warmup), "--size", args.size, "--device", args.device]
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
    if out.returncode != 0 or not lines:
        raise SystemExit(f"{procs} x {threads}: the job failed:\n{out.stdout[-2000:]}\n"
                         f"{out.stderr[-4000:]}")
    return json.loads(lines[0][len("RESULT "):])


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--threads", type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--configs", nargs="+", default=["1x1", "1x2", "2x1"],
                   help="processes x threads per process")
    p.add_argument("--batch", type=int, default=64, help="global batch (the cpu preset's)")
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--size", choices=sorted(SIZES), default="full")
    p.add_argument("--device", default="cpu")
    p.add_argument("--quick", action="store_true", help="tiny sizes, a few steps, no file")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    if args.quick:
        args.size, args.steps, args.warmup, args.batch = "quick", 2, 1, 8
        args.configs = ["1x1", "2x1"]
    if args.worker:
        return worker(args)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    rows, base = [], None
    for spec in args.configs:
        procs, threads = (int(x) for x in spec.split("x"))
        r = run_config(procs, threads, args)
        rates = {ph: args.batch * r["steps"] / sec for ph, sec in r["seconds"].items()}
        base = base or rates
        rows.append(f"| {procs} | {threads} | {procs * threads} | {r['device']} | "
                    + " | ".join(f"{rates[ph]:.0f} ({rates[ph] / base[ph]:.2f}x)"
                                 for ph in ("guider+critic", "actor")) + " |")
        print(rows[-1], flush=True)
    text = (header("DDP training throughput (bench_ddp)")
            + f"- load average (1 min) before the runs: {load:.2f} on {os.cpu_count()} cores\n"
            f"- per job: global batch {args.batch}, {args.steps} timed steps of each phase "
            f"after {args.warmup} warm-up steps, Push-T sizes ({args.size}: Actor down dims "
            f"{SIZES[args.size]['down_dims']}, Guider/Critic MLPs {SIZES[args.size]['hidden']})"
            f"; torchrun --standalone, gloo on CPU\n- rows are comparable within one run only: "
            f"other work on the machine competes with every extra process or thread\n\n"
            "| processes | threads / process | threads | device | Guider + Critic samples/s "
            "(vs first row) | Actor samples/s (vs first row) |\n|---|---|---|---|---|---|\n"
            + "\n".join(rows) + "\n")
    if args.quick:
        print(text)
        return
    path = write_result("ddp", text) if args.out is None else args.out
    if args.out is not None:
        args.out.write_text(text)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
