"""One prepared device check, for a session that is lent a GPU (15 minutes of device time in all).

It needs no recipe, no rerun and no dataset on disk, so it runs from the working tree plus a few
carried wheels. In one process, on ``--device``:

1. the PointNet training pass three ways (``bench_pointnet.measure``: dense autograd, argmax
   rows, distinct winners) at batch 256 × 256 and × 1024 points: speed and the gradient error
   against dense autograd, so the custom ``embedding_bag`` backward is checked on the device;
2. planning latency at batch 1 of paper-size ``HDPPolicy`` calls (Guider MLP 1024-512-256,
   DDPM 100; Actor UNet (128, 256, 512), DDPM 10), Push-T and 3-D (1024-point cloud);
3. the same Push-T plan with the fast settings (Actor fp16 where the device has the fbgemm
   kernel, i.e. the CPU; the Guider's compiled chain), and on CUDA the whole plan captured
   once as a CUDA graph and replayed per call (issue 25's <= 5 ms target at paper size): the
   replayed plan against the eager one on the same noise is checked to float tolerance;
4. the Diffusion Policy training step (paper-size Actor, batch 256), eager and
   ``torch.compile``d (``make_loss_step``, inductor; ``eager`` backend with ``--quick``):
   ms per step and the first losses of both from the same weights and seed;
5. a short paper-size Push-T training run through :class:`~torchrl_hdp.train.Trainer` with
   ``device`` set (scripted demos, phased contacts, minor/major action noise, batch 256):
   steps per second of each phase, first and last losses, then an evaluation of the EMA policy
   on test seeds in a ``BatchedPushTEnv`` (a pipeline check: a few hundred steps learn little).

Writes ``gpu_check.json`` and ``gpu_check.md`` to ``--out``. The training-step ratios of the
objectives issue are ``bench_objectives.py --device cuda`` (its own process: it measures the
CUDA allocator's peak per mode in fresh processes).

On the device machine (Python 3.12, its own CUDA torch; nothing to fetch there), carry the
wheels of what its image lacks, fetched here first::

    echo /.whl/ >> .git/info/exclude
    python -m pip download --no-deps --only-binary=:all: --python-version 3.12 \\
        --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \\
        --platform manylinux2014_x86_64 --platform manylinux_2_24_x86_64 -d .whl \\
        tensordict==0.14.3 torchrl==0.14.1 pyvers hoptorch orjson importlib_metadata \\
        "pymunk>=7,<8" cffi pycparser shapely   # ~10 MB; torchrl skips mujoco if absent

then ``run`` (``carry: [".whl"]``)::

    python3 -m pip install -q --no-index --no-deps --target /tmp/site .whl/*.whl &&
    PYTHONPATH=/tmp/site:. PYTHONUNBUFFERED=1 python3 benchmarks/gpu_check.py --device cuda \\
        --out $OUT && PYTHONPATH=/tmp/site:. python3 benchmarks/bench_objectives.py \\
        --device cuda --out $OUT/objectives_gpu.md

Here, at toy sizes (what CI runs): ``python benchmarks/gpu_check.py --device cpu --quick``.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hdp import Actor, Critic, Guider, HDPPolicy
from torchrl_hdp._io import atomic_path
from torchrl_hdp.data import ActionNoise, Normaliser, PhasedContacts, make_replay_buffer
from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.envs.pusht_batched import BatchedPushTEnv
from torchrl_hdp.eval import EnvPolicy, evaluate, test_seeds
from torchrl_hdp.experts.pusht import PushTExpert
from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.train import TrainConfig, Trainer, resolve_device

try:
    from benchmarks.bench_pointnet import measure as measure_pointnet
    from benchmarks.common import optimiser_step
except ImportError:  # run as a script
    from bench_pointnet import measure as measure_pointnet
    from common import optimiser_step

T_O, T_P, T_A, T_R = 2, 16, 8, 8


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _nets(quick: bool, obs: int, act: int, con: int, point_cloud: bool):
    """Paper-size Guider, Actor and Critic (toy sizes with ``quick``)."""
    guider = Guider(obs, con, T_O, point_cloud=point_cloud,
                    hidden_dims=(32,) if quick else (1024, 512, 256),
                    num_diffusion_steps=5 if quick else 100)
    actor = Actor(obs, act, con, T_O, T_P, point_cloud=point_cloud,
                  down_dims=(8, 16) if quick else (128, 256, 512), n_res_blocks=1,
                  num_diffusion_steps=3 if quick else 10)
    critic = Critic(obs, act, con, T_O, T_R, point_cloud=point_cloud,
                    hidden_dims=(32,) if quick else (512, 256, 128))
    return guider, actor, critic


def planning_latency(device: torch.device, quick: bool, calls: int) -> dict[str, list[float]]:
    """ms per batch-1 ``HDPPolicy`` call (Guider + Actor sampling), Push-T and 3-D."""
    out = {}
    for name, (obs, act, con, pc) in {"pusht": (20, 2, 3, False),
                                      "3d": (13, 10, 8, True)}.items():
        torch.manual_seed(0)
        guider, actor, _ = _nets(quick, obs, act, con, pc)
        policy = HDPPolicy(guider.to(device).eval(), actor.to(device).eval(), T_a=T_A)
        td = TensorDict(observation=torch.randn(1, T_O, obs), batch_size=[1])
        if pc:
            td["point_cloud"] = torch.rand(1, T_O, 32 if quick else 1024, 3)
        td = td.to(device)
        times = []
        with torch.no_grad():
            for i in range(calls + 2):  # two warm-up calls
                _sync(device)
                t0 = time.perf_counter()
                policy(td.clone())
                _sync(device)
                if i >= 2:
                    times.append((time.perf_counter() - t0) * 1e3)
        out[name] = times
    return out


def _median_ms(fn: Callable[[], object], device: torch.device, calls: int) -> list[float]:
    times = []
    for i in range(calls + 2):  # two warm-up calls
        _sync(device)
        t0 = time.perf_counter()
        fn()
        _sync(device)
        if i >= 2:
            times.append((time.perf_counter() - t0) * 1e3)
    return times


def fast_planning(device: torch.device, quick: bool, calls: int) -> dict:
    """Batch-1 Push-T plans with the fast settings, and on CUDA the plan as a CUDA graph.

    The graph is captured from one ``HDPPolicy`` call on a static input TensorDict (RANDOM
    exploration: the default generator, which CUDA graphs replay safely); a replay after
    copying a new observation in recomputes the whole plan without launching from Python.
    """
    torch.manual_seed(0)
    guider, actor, _ = _nets(quick, 20, 2, 3, False)
    fp16 = "fp16" if device.type == "cpu" else "fp32"  # the packed fp16 kernel is fbgemm's
    policy = HDPPolicy(guider.to(device).eval(), actor.to(device).eval(), T_a=T_A,
                       plan_weights=fp16, plan_compile=True)
    for m in (policy.guider, policy.actor):  # the eager backend keeps --quick fast in CI
        m.set_plan(m.plans.weights, True, backend="eager" if quick else "inductor")
    td = TensorDict(observation=torch.randn(1, T_O, 20), batch_size=[1]).to(device)
    out: dict = {"weights": fp16}
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        t0 = time.perf_counter()
        policy(td.clone())
        out["first_call_s"] = time.perf_counter() - t0
        out["eager_fast_ms"] = _median_ms(lambda: policy(td.clone()), device, calls)
        if device.type != "cuda":
            out["graph"] = "skipped: CUDA graphs need a CUDA device"
            return out
        try:
            plain = HDPPolicy(policy.guider, policy.actor, T_a=T_A)  # eager chains, fp32
            static = td.clone()
            side = torch.cuda.Stream()
            side.wait_stream(torch.cuda.current_stream())
            with torch.cuda.stream(side):  # warm-up off the capture stream, as torch asks
                for _ in range(3):
                    plain(static.clone())
            torch.cuda.current_stream().wait_stream(side)
            graph = torch.cuda.CUDAGraph()
            with torch.cuda.graph(graph):
                captured = plain(static)
            new_obs = torch.randn(1, T_O, 20, device=device)

            def replay() -> torch.Tensor:
                static["observation"].copy_(new_obs)
                graph.replay()
                return captured["action_chunk"]

            torch.manual_seed(5)
            replayed = replay().clone()
            torch.manual_seed(5)
            eager = plain(TensorDict(observation=new_obs.clone(), batch_size=[1]))
            out["graph_max_diff"] = float((replayed - eager["action_chunk"]).abs().max())
            out["graph_ms"] = _median_ms(replay, device, calls)
        except Exception as err:  # keep the rest of the check's numbers; say what failed
            out["graph"] = f"failed: {err!r}"[:500]
    return out


def compiled_training_step(device: torch.device, quick: bool, steps: int) -> dict:
    """ms per Diffusion Policy training step (Actor only, eta 0, AdamW), eager vs compiled."""
    from torchrl_hdp.train import make_loss_step

    batch = 8 if quick else 256
    g = torch.Generator().manual_seed(2)
    data = TensorDict({"observation": torch.rand(batch, T_O, 20, generator=g) * 2 - 1,
                       "action": torch.rand(batch, T_P, 2, generator=g) * 2 - 1},
                      [batch]).to(device)
    out = {"batch": batch, "backend": "eager" if quick else "inductor"}
    for name, compile_ in (("eager", False), ("compiled", True)):
        torch.manual_seed(0)
        actor = Actor(20, 2, 0, T_O, T_P, down_dims=(8, 16) if quick else (128, 256, 512),
                      n_res_blocks=1, num_diffusion_steps=3 if quick else 100)
        loss = HDPLoss(None, actor, None, eta=0.0).to(device)
        fn = make_loss_step(loss, ("actor",), compile=compile_, backend=out["backend"])
        opt = torch.optim.AdamW(loss.actor_loss.parameters(), lr=1e-4)

        def step(fn=fn, opt=opt) -> torch.Tensor:
            return optimiser_step(fn, opt, data)  # loss_actor_bc (+ loss_actor_q = 0)

        torch.manual_seed(3)
        t0 = time.perf_counter()
        out[f"{name}_first_loss"] = float(step())
        out[f"{name}_first_s"] = time.perf_counter() - t0
        out[f"{name}_ms"] = _median_ms(step, device, steps)
    return out


def short_training(device: str, quick: bool, n_demos: int, steps: int, eval_seeds: int) -> dict:
    """A paper-size Push-T run through the Trainer on ``device``, then an evaluation."""
    expert = PushTExpert(seed=0)
    keep = ("observation", "action", "fingers", "in_contact", "object_pose")
    t0 = time.perf_counter()
    episodes = [expert.run_episode(seed=s, max_steps=40 if quick else 300).select(*keep)
                for s in range(n_demos)]
    demo_s = time.perf_counter() - t0
    norm = Normaliser(n_fingers=1, contact_obs_dims=[18, 19]).fit(episodes)
    batch = 8 if quick else 256
    rb = make_replay_buffer(
        episodes, T_o=T_O, T_p=T_P, T_r=T_R, batch_size=batch, storage="tensor", seed=0,
        observation_keys=("observation",),
        transforms=[PhasedContacts(T_r=T_R, R=10.0, tau_l=3.0, tau_r=math.radians(1.0),
                                   tau_f=7.5), norm])
    half = 0.5 * 15.0 * float(norm.act_scale.mean())  # minor noise: half a finger radius
    rb.append_transform(ActionNoise(tau_n1=-half, tau_n2=half, seed=0))  # critic-only entries
    torch.manual_seed(0)
    loss = HDPLoss(*_nets(quick, 20, 2, 3, False), eta=1e-3)
    config = TrainConfig(seed=0, pretrain_steps=steps, actor_steps=steps, batch_size=batch,
                         warmup_steps=min(500, steps), log_every=10**9, ckpt_every=10**9,
                         out_dir="/tmp/gpu_check_run", progress=False, device=device)
    trainer = Trainer(loss, rb, config, normaliser=norm)
    phases: dict[str, dict] = {}
    for phase in ("guider+critic", "actor"):
        logs, dev = [], trainer.device
        _sync(dev)
        t0 = time.perf_counter()
        for _ in range(steps):
            logs.append(trainer.train_step(rb.sample()))
            trainer.step += 1
        _sync(dev)
        sec = time.perf_counter() - t0
        phases[phase] = {"steps_per_s": steps / sec, "first": logs[0], "last": logs[-1]}
    planner = EnvPolicy(HDPPolicy(trainer.ema_guider, trainer.ema_actor, T_a=T_A), norm)
    t0 = time.perf_counter()
    max_steps = 24 if quick else 300
    res = evaluate(planner.multistep(), lambda s: PushTEnv(seed=s, max_steps=max_steps),
                   test_seeds(eval_seeds), T_o=T_O, max_steps=max_steps, num_envs=eval_seeds,
                   make_batched_env=lambda ss: BatchedPushTEnv(ss, max_steps=max_steps))
    return {"demos": n_demos, "demo_s": demo_s, "batch": batch, "steps_per_phase": steps,
            "phases": phases, "eval_seeds": eval_seeds, "eval_score": res["score"],
            "eval_s": time.perf_counter() - t0}


def report(result: dict) -> str:
    """The markdown summary of :func:`main`'s result."""
    lines = [f"# Device check ({result['device_name']}, torch {result['torch']})", "",
             f"- date: {result['date']}; command: `{result['command']}`", "",
             "## PointNet training pass (forward + backward)", "",
             "| batch × points | path | ms, median (min–max) | gradient error |",
             "|---|---|---|---|"]
    for size, paths in result["pointnet"].items():
        for name, r in paths.items():
            ms = r["ms"]
            lines.append(f"| {size} | {name} | {ms[0]:.2f} ({ms[1]:.2f}–{ms[2]:.2f}) | "
                         f"{r['grad_err']:.1e} |")
    k_guider, k_actor = result["planning_steps"]
    lines += ["", f"## Planning latency, batch 1 (Guider DDPM {k_guider} + Actor DDPM {k_actor})",
              "",
              "| task | ms per call, median (min–max) |", "|---|---|"]
    for name, t in result["planning_ms"].items():
        lines.append(f"| {name} | {statistics.median(t):.1f} ({min(t):.1f}–{max(t):.1f}) |")
    fast = result["fast_planning"]
    ms = lambda t: f"{statistics.median(t):.1f} ({min(t):.1f}–{max(t):.1f})"  # noqa: E731
    lines += ["", "## Push-T plan, batch 1, fast settings", "",
              "| path | ms per call, median (min–max) | note |", "|---|---|---|",
              f"| Actor {fast['weights']}, compiled chains | {ms(fast['eager_fast_ms'])} | "
              f"first call {fast['first_call_s']:.1f} s (compiling) |"]
    if "graph_ms" in fast:
        lines.append(f"| the whole plan as a CUDA graph, replayed | {ms(fast['graph_ms'])} | "
                     f"max diff to eager {fast['graph_max_diff']:.1e}; target ≤ 5 ms |")
    else:
        lines.append(f"| the whole plan as a CUDA graph | – | {fast['graph']} |")
    ts = result["train_step"]
    lines += ["", f"## Diffusion Policy training step (batch {ts['batch']}, paper-size Actor)",
              "", "| step | ms, median (min–max) | first loss | first step s |",
              "|---|---|---|---|"]
    for name in ("eager", "compiled"):
        lines.append(f"| {name} ({ts['backend'] if name == 'compiled' else 'autograd'}) | "
                     f"{ms(ts[name + '_ms'])} | {ts[name + '_first_loss']:.6f} | "
                     f"{ts[name + '_first_s']:.1f} |")
    tr = result["training"]
    lines += ["", f"## Short Push-T training run (batch {tr['batch']}, {tr['demos']} demos)", "",
              "| phase | steps/s | first losses | last losses |", "|---|---|---|---|"]
    for name, ph in tr["phases"].items():
        fmt = lambda d: ", ".join(f"{k} {v:.3g}" for k, v in d.items()  # noqa: E731
                                  if k.startswith("loss_"))
        lines.append(f"| {name} | {ph['steps_per_s']:.1f} | {fmt(ph['first'])} | "
                     f"{fmt(ph['last'])} |")
    lines += ["", f"Evaluation of the EMA policy on {tr['eval_seeds']} test seeds: score "
              f"{tr['eval_score']:.3f} in {tr['eval_s']:.1f} s (a pipeline check)."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--quick", action="store_true", help="toy sizes (CI, on a CPU)")
    parser.add_argument("--out", default="outputs/gpu_check")
    args = parser.parse_args(argv)
    device = resolve_device(args.device)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    sizes = [(8, 32)] if args.quick else [(256, 256), (256, 1024)]
    result = {
        "device": str(device), "torch": torch.__version__, "python": platform.python_version(),
        "device_name": torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "command": "python " + " ".join(["benchmarks/gpu_check.py", *(argv or sys.argv[1:])]),
        "pointnet": {f"{b} × {n}": measure_pointnet(b, n, 2 if args.quick else 10, str(device))
                     for b, n in sizes},
    }
    print("pointnet done", flush=True)
    result["planning_ms"] = planning_latency(device, args.quick, 3 if args.quick else 20)
    result["planning_steps"] = (5, 3) if args.quick else (100, 10)
    print("planning done", flush=True)
    result["fast_planning"] = fast_planning(device, args.quick, 3 if args.quick else 50)
    print("fast planning done", flush=True)
    result["train_step"] = compiled_training_step(device, args.quick, 2 if args.quick else 20)
    print("training step done", flush=True)
    result["training"] = short_training(
        str(device), args.quick, n_demos=2 if args.quick else 10,
        steps=3 if args.quick else 200, eval_seeds=2 if args.quick else 10)
    result["total_s"] = time.perf_counter() - t_start
    text = report(result)
    for name, body in (("gpu_check.json", json.dumps(result, indent=1)), ("gpu_check.md", text)):
        with atomic_path(out / name) as tmp:  # a killed run leaves no half-written file
            tmp.write_text(body)
    print(text)
    return result


if __name__ == "__main__":
    main()
