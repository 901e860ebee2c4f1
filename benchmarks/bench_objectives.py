"""Benchmark of the HDP losses: oneshot vs iterative actor step, and HDP step vs diffusion BC.

Measures, in one run on this machine (CPU):

1. the actor-loss step (forward + backward + AdamW step) with ``denoising="oneshot"``
   (snapshot gradient, eq. 47) vs ``"iterative"`` (full chain with gradients, eq. 46)
   at K = 10, η = 1e-3, for the paper's 3-D Actor (obs 13-D × T_o = 2 + object point
   cloud, action 10-D, T_p = 16, UNet down dims (128, 256, 512), one residual block);
   time ratio (median / min / max over repeats, each repeat a pair of steps);
2. the peak memory of each step: every mode runs in a **fresh subprocess** with
   ``MALLOC_MMAP_THRESHOLD_=131072`` (glibc then maps and unmaps every large tensor,
   so RSS follows live tensor memory); after two warm-up steps and ``malloc_trim``
   the RSS is read, one measured step runs while a thread samples RSS every 0.5 ms,
   and peak − baseline is reported. (On CPU ``tracemalloc`` does not see torch's
   allocations, ``ru_maxrss`` keeps the warm-up's high mark, and RSS deltas inside one
   process are blurred by the allocator's caching; a fresh process
   per mode keeps them apart.) The warm-up steps allocate AdamW's state, so the
   delta is the step's activations and gradients — what the two modes differ in;
3. the full HDP step (Guider + twin Critic + Actor losses, one AdamW step each,
   SoftUpdate) vs a plain diffusion-BC step of the same Actor (η = 0, no critic), for
   the 3-D setting at ``--points`` (256) and at the paper's 1024 points per cloud
   (``--paper-points``, its task table), and for Push-T;
4. the FLOPs of both steps (torch's matmul/convolution formulas) and the floor any
   exact implementation of the paper's networks has: the HDP step runs everything the
   BC step runs plus five more PointNets over the whole cloud (the Guider's, the two
   critics' on O_t and the two target critics' on O_{t+T_r}); a max-pool's exact value
   needs every point through the shared MLP, so HDP/BC ≥ (F_BC + 5·F_PointNet) / F_BC.

Writes a markdown table to ``benchmarks/results/objectives.md``.

Usage::

    python benchmarks/bench_objectives.py                # batch 256, paper sizes
    python benchmarks/bench_objectives.py --batch 32 --repeats 2   # quick check
    python benchmarks/bench_objectives.py --device cuda             # on a GPU (memory: the
                                                                    # CUDA allocator's peak)
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_hdp._io import atomic_path
from torchrl_hdp.modules import Actor, Critic, Guider
from torchrl_hdp.nets import PointNetEncoder
from torchrl_hdp.objectives import HDPActorLoss, HDPCriticLoss, HDPLoss

try:
    from benchmarks.common import count_flops
except ImportError:  # run as a script: benchmarks/ itself is on sys.path
    from common import count_flops

T_O, T_P, T_R, K = 2, 16, 8, 10
#: where the networks and batches live (``--device``)
DEVICE = torch.device("cpu")
#: PointNets over the whole cloud that an HDP step runs beyond the BC step's (see item 4)
EXTRA_POINTNETS = 5
# the paper's two observation settings: 3-D tasks (13-D proprio + object point cloud,
# 10-D actions, 2 fingers) and Push-T (20-D keypoint state, 2-D actions, 1 finger)
TASKS = {"3d": {"obs": 13, "act": 10, "con": 8, "pc": True},
         "pusht": {"obs": 20, "act": 2, "con": 3, "pc": False}}
TASK = dict(TASKS["3d"])


def make_batch(batch: int, n_points: int) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    obs, act, con, pc = TASK["obs"], TASK["act"], TASK["con"], TASK["pc"]

    def r(*s):
        return torch.rand(*s, generator=g) * 2 - 1

    def frame(prefix: dict) -> dict:
        if pc:
            prefix["point_cloud"] = r(batch, T_O, n_points, 3)
        return prefix

    return TensorDict(frame({  # drawn on the CPU (seeded alike everywhere), then moved
        "observation": r(batch, T_O, obs),
        "objective_contact": r(batch, con), "action": r(batch, T_P, act),
        "noise_level": torch.randint(0, 3, (batch,), generator=g),
        "next": frame({"observation": r(batch, T_O, obs),
                       "objective_contact": r(batch, con), "action": r(batch, T_P, act),
                       "reward": torch.zeros(batch, 1),
                       "reached": torch.zeros(batch, 1, dtype=torch.bool)}),
    }), [batch]).to(DEVICE)


def make_actor() -> Actor:
    return Actor(TASK["obs"], TASK["act"], TASK["con"], T_O, T_P, point_cloud=TASK["pc"],
                 down_dims=TASK.get("down_dims", (128, 256, 512)), n_res_blocks=1,
                 num_diffusion_steps=K).to(DEVICE)


def make_critic() -> Critic:
    return Critic(TASK["obs"], TASK["act"], TASK["con"], T_O, T_R, point_cloud=TASK["pc"],
                  hidden_dims=(512, 256, 128)).to(DEVICE)


def make_guider() -> Guider:
    return Guider(TASK["obs"], TASK["con"], T_O, point_cloud=TASK["pc"],
                  hidden_dims=(1024, 512, 256), num_diffusion_steps=100).to(DEVICE)


def _adamw(params, lr: float = 1e-4) -> torch.optim.Optimizer:
    # the Trainer's optimiser: fused AdamW, the official betas and weight decay
    return torch.optim.AdamW(params, lr=lr, betas=(0.95, 0.999), weight_decay=1e-6, fused=True)


class ActorStep:
    """One actor-loss step: forward, backward, AdamW (critic frozen)."""

    def __init__(self, denoising: str | None) -> None:
        torch.manual_seed(0)
        self.actor = make_actor()
        if denoising is None:  # plain diffusion BC: no critic at all
            self.loss = HDPActorLoss(self.actor, None, eta=0.0)
        else:
            critic_loss = HDPCriticLoss(make_critic())
            critic_loss._has_update_associated["qvalue_network"] = True
            self.loss = HDPActorLoss(self.actor, critic_loss, eta=1e-3, denoising=denoising)
        self.optim = _adamw(self.loss.parameters())

    def __call__(self, batch: TensorDict) -> None:
        out = self.loss(batch)
        self.optim.zero_grad(set_to_none=True)
        (out["loss_actor_bc"] + out["loss_actor_q"]).backward()
        self.optim.step()


class HDPStep:
    """Guider + critic + actor losses, one AdamW per network, SoftUpdate on the critic."""

    def __init__(self) -> None:
        torch.manual_seed(0)
        self.loss = HDPLoss(make_guider(), make_actor(), make_critic(), eta=1e-3)
        lr = {"guider_loss": 1e-3, "critic_loss": 1e-3, "actor_loss": 1e-4}
        self.optim = _adamw(
            [{"params": list(getattr(self.loss, name).parameters()), "lr": v}
             for name, v in lr.items()])

    def __call__(self, batch: TensorDict) -> None:
        out = self.loss(batch)
        self.optim.zero_grad(set_to_none=True)
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        self.optim.step()
        self.loss.update_targets()


def _make(mode: str):
    return {"oneshot": lambda: ActorStep("oneshot"), "iterative": lambda: ActorStep("iterative"),
            "bc": lambda: ActorStep(None), "hdp": HDPStep}[mode]()


def _sync() -> None:
    """Wait for the GPU's queued work, so a wall-clock interval covers it."""
    if DEVICE.type == "cuda":
        torch.cuda.synchronize(DEVICE)


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def mem_worker(mode: str, batch: int, n_points: int) -> dict:
    import ctypes
    import threading

    step, td = _make(mode), make_batch(batch, n_points)
    step(td)  # warm-up: allocates optimiser state and one-off caches
    step(td)
    if DEVICE.type == "cuda":  # the caching allocator's own count of live tensor bytes
        _sync()
        torch.cuda.reset_peak_memory_stats(DEVICE)
        base = torch.cuda.memory_allocated(DEVICE) / 2**20
        step(td)
        _sync()
        peak_cuda = torch.cuda.max_memory_allocated(DEVICE) / 2**20
        return {"mode": mode, "base_mib": base, "peak_mib": peak_cuda,
                "delta_mib": peak_cuda - base}
    ctypes.CDLL("libc.so.6").malloc_trim(0)  # give freed pages back before the baseline
    base = _rss_mib()
    peak = [base]
    done = threading.Event()

    def sample() -> None:  # torch ops release the GIL, so this samples during the step
        while not done.is_set():
            peak[0] = max(peak[0], _rss_mib())
            time.sleep(0.0005)

    thread = threading.Thread(target=sample)
    thread.start()
    step(td)
    done.set()
    thread.join()
    return {"mode": mode, "base_mib": base, "peak_mib": peak[0], "delta_mib": peak[0] - base}


def time_pair(a, b, td: TensorDict, repeats: int) -> tuple[list[float], list[float]]:
    for _ in range(2):  # warm-up (first steps pay one-off allocation and kernel setup)
        a(td), b(td)
    ta, tb = [], []
    for _ in range(repeats):  # interleaved, so machine load affects both alike
        _sync()
        t0 = time.perf_counter()
        a(td)
        _sync()
        ta.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        b(td)
        _sync()
        tb.append(time.perf_counter() - t0)
    return ta, tb


def _stats(num: list[float], den: list[float]) -> tuple[float, float, float]:
    ratios = [x / y for x, y in zip(num, den)]
    return statistics.median(ratios), min(ratios), max(ratios)


def _flops(bc: ActorStep, hdp: HDPStep, td: TensorDict) -> dict[str, float]:
    """FLOPs of one BC and one HDP step (already warmed up: optimiser state and caches exist),
    and the floor of HDP/BC for exact PointNets."""
    out: dict[str, float] = {"bc": count_flops(lambda: bc(td)), "hdp": count_flops(lambda: hdp(td))}
    out["ratio"] = out["hdp"] / out["bc"]
    if TASK["pc"]:
        mlp = PointNetEncoder(in_channels=3 * T_O).point_mlp.to(DEVICE)
        with torch.no_grad():
            points = td["point_cloud"].transpose(1, 2).flatten(-2)  # (B, N, 3 T_o)
            out["pointnet"] = count_flops(lambda: mlp(points))
        out["floor"] = (out["bc"] + EXTRA_POINTNETS * out["pointnet"]) / out["bc"]
    else:  # Push-T: no point cloud, the extra networks are small MLPs
        out["pointnet"], out["floor"] = 0.0, 1.0
    return out


def _floor(batch: int, n_points: int, repeats: int) -> dict[str, float]:
    """Time the pieces the HDP step adds, as fractions of one diffusion-BC step (no optimiser)."""
    torch.manual_seed(0)
    td = make_batch(batch, n_points)
    guider_loss = HDPLoss(make_guider(), make_actor(), make_critic()).guider_loss
    critic_loss = HDPCriticLoss(make_critic())
    bc = HDPActorLoss(make_actor(), None, eta=0.0)

    def step(loss):
        out = loss(td)
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        loss.zero_grad(set_to_none=True)

    def encoder_forward():
        with torch.no_grad():
            bc.actor_network.encoder(td["observation"], td.get("point_cloud", None))

    fns = {"bc": lambda: step(bc), "guider": lambda: step(guider_loss),
           "critic": lambda: step(critic_loss), "encoder_fwd": encoder_forward}
    times: dict[str, list[float]] = {k: [] for k in fns}
    for f in fns.values():
        f()
    for _ in range(repeats):
        for name, f in fns.items():
            _sync()
            t0 = time.perf_counter()
            f()
            _sync()
            times[name].append(time.perf_counter() - t0)
    ref = statistics.median(times["bc"])
    return {k: statistics.median(v) / ref for k, v in times.items() if k != "bc"}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--points", type=int, default=256, help="points per object cloud")
    p.add_argument("--paper-points", type=int, default=1024,
                   help="a second 3-D row at the paper's points per cloud (0: skip it)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default=None,
                   help="default: results/objectives.md (objectives_gpu.md with --device cuda)")
    p.add_argument("--actor-dims", type=int, nargs="+", default=None,
                   help="UNet down dims (default: the paper's 128 256 512)")
    p.add_argument("--device", default="cpu", help="cpu (default), cuda, cuda:N")
    p.add_argument("--mem-worker", default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    global DEVICE
    DEVICE = torch.device(args.device)
    if args.out is None:
        name = "objectives.md" if DEVICE.type == "cpu" else "objectives_gpu.md"
        args.out = str(Path(__file__).parent / "results" / name)
    if args.actor_dims:
        for setting in TASKS.values():
            setting["down_dims"] = tuple(args.actor_dims)
        TASK.update(down_dims=tuple(args.actor_dims))
    if args.mem_worker:
        print(json.dumps(mem_worker(args.mem_worker, args.batch, args.points)))
        return

    threads = torch.get_num_threads()
    TASK.update(TASKS["3d"])
    td = make_batch(args.batch, args.points)
    one, it = _make("oneshot"), _make("iterative")
    n_actor = sum(p.numel() for p in one.actor.parameters())
    t_one, t_it = time_pair(one, it, td, args.repeats)
    del one, it
    hdp_rows: dict[str, dict] = {}
    settings = [("3d", args.points), ("3d_paper", args.paper_points), ("pusht", args.points)]
    for name, n_points in settings:
        if not n_points or (name == "3d_paper" and n_points == args.points):
            continue
        TASK.update(TASKS[name.removesuffix("_paper")])
        td = make_batch(args.batch, n_points)
        bc, hdp = _make("bc"), _make("hdp")
        t_bc, t_hdp = time_pair(bc, hdp, td, args.repeats)
        flops = _flops(bc, hdp, td)  # the timed steps themselves, after their warm-up
        del bc, hdp
        hdp_rows[name] = {"t_bc": t_bc, "t_hdp": t_hdp, "flops": flops,
                          "floor": _floor(args.batch, n_points, args.repeats)}
    TASK.update(TASKS["3d"])

    mem = {}
    for mode in ("oneshot", "iterative"):
        res = subprocess.run(
            [sys.executable, __file__, "--mem-worker", mode, "--batch", str(args.batch),
             "--points", str(args.points), "--device", args.device]
            + (["--actor-dims", *map(str, args.actor_dims)] if args.actor_dims else []),
            capture_output=True, text=True, check=True,
            # a fixed mmap threshold makes glibc map/unmap every large tensor, so the
            # process RSS follows the live tensor memory instead of the heap's high mark
            env={**os.environ, "MALLOC_MMAP_THRESHOLD_": "131072", "RL_WARNINGS": "0"})
        mem[mode] = json.loads(res.stdout.strip().splitlines()[-1])

    speed = _stats(t_it, t_one)
    m1, mi = mem["oneshot"]["delta_mib"], mem["iterative"]["delta_mib"]
    saving = 1 - m1 / mi
    med = statistics.median
    cmd = "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]])
    names = {"3d": f"3-D (point cloud {args.points} pts, 2 fingers)",
             "3d_paper": f"3-D (point cloud {args.paper_points} pts, the paper's, 2 fingers)",
             "pusht": "Push-T (low-dim state, 1 finger)"}
    lines = [
        "# HDP objectives benchmark", "",
        f"- command: `OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', '')} {cmd}`",
        f"- machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
        f"(shared with other jobs), torch {torch.__version__}, {threads} threads, "
        + (torch.cuda.get_device_name(DEVICE) if DEVICE.type == "cuda" else "CPU"),
        f"- date: {_dt.datetime.now().isoformat(timespec='minutes')}",
        f"- Actor: paper's 3-D Actor (obs {TASK['obs']}×{T_O} + point cloud {args.points} pts, "
        f"action {TASK['act']}, T_p {T_P}, down dims {TASK.get('down_dims', (128, 256, 512))}, "
        f"1 res block, K = {K}), "
        f"{n_actor / 1e6:.1f} M params; batch {args.batch}; {args.repeats} repeats; "
        "fused AdamW (the Trainer's)",
        ("- memory: the CUDA allocator's peak increase over its live bytes during one step, "
         "in a fresh process after two warm-up steps" if DEVICE.type == "cuda" else
         "- memory: peak RSS increase (sampled every 0.5 ms) of one step in a fresh process "
         "after two warm-up steps (see the script's docstring)"), "",
        "| measurement | oneshot | iterative | ratio (median / min / max) | paper | target | met |",
        "|---|---|---|---|---|---|---|",
        f"| actor step time (s, median) | {med(t_one):.3f} | {med(t_it):.3f} | "
        f"iterative/oneshot {speed[0]:.2f} / {speed[1]:.2f} / {speed[2]:.2f} | 4× | ≥ 5× "
        f"| {'yes' if speed[0] >= 5 else 'no'} |",
        f"| actor step peak memory (MiB) | {m1:.0f} | {mi:.0f} | saving {100 * saving:.0f} % "
        f"| 24 % | ≥ 30 % | {'yes' if saving >= 0.3 else 'no'} |", "",
        "Full HDP step (Guider + twin Critic + Actor with the Q term, one optimiser step, "
        "SoftUpdate) over a plain diffusion-BC step of the same Actor (η = 0, no Guider, no "
        "critic), each network at the paper's size. FLOPs: torch's matmul/convolution "
        "count of one step; floor: the FLOP ratio of the BC step plus the "
        f"{EXTRA_POINTNETS} PointNets over the whole cloud that HDP adds (docstring, item 4):",
        "", "| task | plain diffusion BC s | full HDP step s | HDP/BC time (median / min / "
        "max) | HDP/BC FLOPs (BC / HDP GFLOP) | FLOP floor | target | met |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task, row in hdp_rows.items():
        r, fl = _stats(row["t_hdp"], row["t_bc"]), row["flops"]
        lines.append(f"| {names[task]} | {med(row['t_bc']):.3f} | {med(row['t_hdp']):.3f} | "
                     f"{r[0]:.2f} / {r[1]:.2f} / {r[2]:.2f} | {fl['ratio']:.2f} "
                     f"({fl['bc'] / 1e9:.1f} / {fl['hdp'] / 1e9:.1f}) | {fl['floor']:.2f} | "
                     f"≤ 1.3× | {'yes' if r[0] <= 1.3 else 'no'} |")
    time_floors = {}  # the FLOP floor in time, at this run's time per FLOP of the extra work
    for task, row in hdp_rows.items():
        fl = row["flops"]
        if fl["floor"] > 1:
            per_flop = (_stats(row["t_hdp"], row["t_bc"])[0] - 1) / (fl["ratio"] - 1)
            time_floors[names[task]] = 1 + per_flop * (fl["floor"] - 1)
    if time_floors:
        lines += ["", "The floor counts arithmetic, not time: the PointNets' wide matmuls can run "
                  "at a different FLOP rate from the UNet's convolutions. Scaled by this run's "
                  "own time per FLOP of the extra work ((time ratio − 1) / (FLOP ratio − 1)), "
                  "the floor in time is " + "; ".join(
                      f"{v:.2f}× for {k}" for k, v in time_floors.items()) + "."]
    lines += ["", "Where the extra time goes (forward + backward, no optimiser, as a fraction "
              "of one diffusion-BC forward + backward; medians):", "",
              "| task | Guider loss | Critic loss (twins + twin targets) | one observation "
              "encoder forward |", "|---|---|---|---|"]
    for task, row in hdp_rows.items():
        f = row["floor"]
        lines.append(f"| {names[task]} | {f['guider']:.2f} | {f['critic']:.2f} | "
                     f"{f['encoder_fwd']:.3f} |")
    lines += ["", "Raw: " + json.dumps({"t_oneshot": t_one, "t_iterative": t_it,
                                         "hdp": hdp_rows, "mem": mem})]
    text = "\n".join(lines) + "\n"
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:  # a killed run leaves the last table intact
        tmp.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
