"""The training step, profiled and timed against its peers: eager, compiled, LeRobot, TorchRL.

1. **Profiles** (``torch.profiler``, CPU, one step after two warm-up steps): our Diffusion
   Policy step at LeRobot's UNet shape (bench_peers (c): down dims (32, 64, 128), two residual
   blocks per level, batch 256), with the UNet's previous ``(B, C, T)`` layout and with the
   channels-last layout it now uses on the CPU, and one HDP Actor step (the Push-T paper-size
   Actor (128, 256, 512) with its frozen twin critic, oneshot Q term, batch 256). The tables
   are written as a section of ``benchmarks/results/profiles.md`` (that section only).
2. **Timing**, interleaved in the same rounds (the order rotates every round), CPU time of
   this process per step (``time.process_time``; wall beside it), one step = zero_grad + loss
   + backward + optimiser step:

   - Diffusion Policy at LeRobot's UNet shape, at Push-T's and at the 3-D tasks' low-dim
     shapes (bench_peers ``SHAPES``): ours eager (channels-last), ours compiled
     (``make_loss_step(compile=True)``: what ``train.compile=true`` runs) and LeRobot 0.4.4's
     ``DiffusionPolicy`` with a fused AdamW; at Push-T's also ours eager with the previous
     ``(B, C, T)`` UNet layout and with a ``foreach`` AdamW instead of the Trainer's fused one;
   - the diffusion-BC step of bench_peers (b): TorchRL's ``DiffusionActor`` +
     ``DiffusionBCLoss`` against our ``HDPActorLoss`` on the same MLP, eager and compiled;
   - the HDP Actor step (as profiled): eager against compiled.

   Every compiled step is checked equal to its eager step (the first step's loss, same seed)
   and its compile time (the first call, wall seconds, a cold inductor cache) is stated.
   Writes ``benchmarks/results/trainstep.md``.

The machine may be shared: launch as ``setsid nohup python benchmarks/bench_trainstep.py ... >
/tmp/bench_trainstep.log 2>&1 &``. The inductor cache goes to a fresh
``/tmp/bench_trainstep_inductor_*`` folder (a cold compile, by this process and the compiler
it starts; ``--cache-dir`` to reuse one), compiled with one thread (``compile_threads=1``).

    python benchmarks/bench_trainstep.py [--repeats 7] [--inner 2] [--parts profile dp bc hdp]
        [--quick]
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict

PARTS = ("profile", "dp", "bc", "hdp")


def _setup_inductor(cache_dir: str | None) -> str:
    """A fresh (cold) inductor cache named after this benchmark, compiled in this process."""
    path = cache_dir or tempfile.mkdtemp(prefix="bench_trainstep_inductor_")
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = path
    import torch._inductor.config as inductor_config

    inductor_config.compile_threads = 1
    return path


from torchrl_hdp.modules import Actor, Critic  # noqa: E402
from torchrl_hdp.objectives import HDPLoss  # noqa: E402
from torchrl_hdp.train import make_loss_step  # noqa: E402

try:
    from benchmarks import bench_peers as bp
    from benchmarks.bench_profiles import top_ops
    from benchmarks.common import RESULTS_DIR, header, md_table, optimiser_step, write_result
except ImportError:  # run as a script
    import bench_peers as bp
    from bench_profiles import top_ops
    from common import RESULTS_DIR, header, md_table, optimiser_step, write_result

#: torch.compile backend of the compiled steps (``--backend``; aot_eager for a quick check)
BACKEND = ["inductor"]
PROFILE_TITLE = "## Profiles of the training step (bench_trainstep)"


# ------------------------------------------------------------------ the steps
def dp_loss(dims: tuple[int, ...], K: int, layout: str,
            shape: bp.PeerShape = bp.PUSHT) -> HDPLoss:
    """Our Diffusion Policy at LeRobot's UNet shape (bench_peers (c)), seeded."""
    actor = bp.dp_actor(shape, dims, K)
    actor.denoiser.layout = layout
    return HDPLoss(None, actor, None, eta=0.0)


def hdp_loss(dims: tuple[int, ...]) -> HDPLoss:
    """The Push-T HDP Actor (paper size: one residual block per level) and its twin critic."""
    torch.manual_seed(0)
    actor = Actor(bp.PUSHT_OBS, bp.PUSHT_ACT, 3, bp.T_O, bp.T_P, down_dims=dims, n_res_blocks=1,
                  num_diffusion_steps=10)
    critic = Critic(bp.PUSHT_OBS, bp.PUSHT_ACT, 3, bp.T_O, 4, hidden_dims=(256, 256))
    return HDPLoss(None, actor, critic, eta=1e-3)


class Step:
    """zero_grad + loss + backward + optimiser step of ``loss`` on ``batch`` (the Trainer's).

    The first step runs at construction, seeded (``first_loss``: every variant built from the
    same weights and seed must give the same value); for a compiled step it is the compile
    (``first_s``, wall seconds).
    """

    def __init__(self, loss: HDPLoss, batch: TensorDict, *, compile: bool = False,
                 optim: str = "fused", direct: bool = False, seed: int = 3) -> None:
        self.loss, self.batch = loss, batch
        # direct: the actor loss alone (bench_peers (b)'s eager side), not the HDPLoss call
        self.fn = loss.actor_loss if direct else make_loss_step(
            loss, ("actor",), compile=compile, backend=BACKEND[0])
        params = list(loss.actor_loss.parameters())
        if optim == "adam":  # bench_peers (b)'s optimiser, on both sides
            self.opt = torch.optim.Adam(params, lr=1e-4)
        else:
            self.opt = torch.optim.AdamW(params, fused=optim == "fused" or None,
                                         foreach=optim == "foreach" or None, **bp.HP)
        torch.manual_seed(seed)
        t0 = time.perf_counter()
        self.first_loss = self()
        self.first_s = time.perf_counter() - t0

    def __call__(self) -> float:
        return optimiser_step(self.fn, self.opt, self.batch).item()


def same_loss(steps: dict[str, object]) -> str:
    """The first (seeded) loss of each of our variants, and its distance to the first one's."""
    ours = {k: v.first_loss for k, v in steps.items() if isinstance(v, Step)}
    ref = next(iter(ours.values()))
    return ", ".join(f"{k} {v:.6f} (Δ {abs(v - ref):.1e})" for k, v in ours.items())


# -------------------------------------------------------------------- profiles
def profile_section(dims_dp: tuple[int, ...], dims_hdp: tuple[int, ...], batch: int,
                    rows: int) -> str:
    text = (f"{PROFILE_TITLE}\n\n" + header("x").split("\n", 2)[2]
            + "Top ops by self CPU time of one step (zero_grad + loss + backward + fused AdamW "
              "step) after two warm-up steps (`torch.profiler`, CPU, one thread). Where the "
              "time goes and what was changed: `trainstep_notes.md`.\n")
    cases = [(f"Diffusion Policy step, UNet {dims_dp} x 2 res blocks (LeRobot's shape), "
              f"batch {batch}, previous (B, C, T) layout", dp_loss(dims_dp, 100, "ncw"), False),
             (f"Diffusion Policy step, UNet {dims_dp} x 2 res blocks, batch {batch}, "
              "channels-last layout (now the CPU default)", dp_loss(dims_dp, 100, "auto"),
              False),
             (f"HDP Actor step (Actor {dims_hdp}, twin critic, oneshot Q), batch {batch}",
              hdp_loss(dims_hdp), True)]
    for title, loss, contact in cases:
        step = Step(loss, bp.dp_batch(bp.PUSHT, batch, 3 if contact else 0))
        table, total = top_ops(step, rows)
        text += f"\n### {title}\n\nTotal self CPU time {total:.0f} ms.\n\n{table}\n"
        print(f"profiled: {title}", flush=True)
    return text


def write_profile_section(section: str) -> Path:
    """Replace (or append) this benchmark's section of profiles.md, keeping the others."""
    path = RESULTS_DIR / "profiles.md"
    old = path.read_text() if path.exists() else ""
    if PROFILE_TITLE in old:
        old = old[: old.index(PROFILE_TITLE)]
    return write_result("profiles", old.rstrip("\n") + "\n\n" + section)


# ---------------------------------------------------------------------- timing
def ratios(times: dict[str, dict[str, list[float]]], num: str, den: str) -> list[float]:
    return [a / b for a, b in zip(times[num]["cpu"], times[den]["cpu"], strict=True)]


def _mmm(xs: list[float], digits: int = 2) -> str:
    return f"{statistics.median(xs):.{digits}f} ({min(xs):.{digits}f}–{max(xs):.{digits}f})"


def table(title: str, times: dict, pairs: list[tuple[str, str, str, float | None]],
          notes: dict[str, str]) -> str:
    rows = []
    for label, num, den, target in pairs:
        r = ratios(times, num, den)
        met = "—" if target is None else ("yes" if statistics.median(r) <= target else "no")
        rows.append((label, _mmm(times[num]["cpu"], 1), _mmm(times[den]["cpu"], 1),
                     f"{_mmm(r)}×", ", ".join(f"{x:.2f}" for x in r),
                     "(none)" if target is None else f"≤ {target}×", met))
    lines = md_table(("comparison", "num CPU ms", "den CPU ms", "ratio num / den",
                      "ratio per round", "target", "met"), rows)
    walls = "; ".join(f"{k} {statistics.median(v['wall']):.1f}" for k, v in times.items())
    extra = "".join(f"- {k}: {v}\n" for k, v in notes.items())
    return f"### {title}\n\n" + "\n".join(lines) + f"\n\n{extra}- wall ms (median): {walls}\n\n"


def bench_dp(lr, dims, K, batch, repeats, inner, shape: bp.PeerShape = bp.PUSHT) -> str:
    """The DP step at ``shape``; at Push-T's also the previous layout and a foreach AdamW."""
    b = bp.dp_batch(shape, batch)
    pusht = shape == bp.PUSHT
    steps: dict[str, Callable[[], float]] = {}
    if pusht:
        steps["ours (B, C, T) layout"] = Step(dp_loss(dims, K, "ncw", shape), b)
    steps["ours eager"] = Step(dp_loss(dims, K, "auto", shape), b)
    if pusht:
        steps["ours eager, foreach AdamW"] = Step(dp_loss(dims, K, "auto", shape), b,
                                                  optim="foreach")
    steps["ours compiled"] = Step(dp_loss(dims, K, "auto", shape), b, compile=True)
    notes = {"compile": f"{steps['ours compiled'].first_s:.1f} s wall for the first compiled "
                        f"step ({BACKEND[0]}, default mode; see the cache line above)",
             "same first loss (same weights, same seed)": same_loss(steps)}
    have_lerobot = not isinstance(lr, str)
    if have_lerobot:
        policy, _ = bp.lerobot_policy(lr, dims, K, shape=shape)
        policy.train()
        opt = torch.optim.AdamW(policy.get_optim_params(), fused=True, **bp.HP)
        lr_batch = bp.lerobot_batch(b["observation"], b["action"], shape)

        def lerobot_step() -> float:
            opt.zero_grad(set_to_none=True)
            loss, _ = policy.forward(lr_batch)
            loss.backward()
            opt.step()
            return loss.item()

        steps["LeRobot, fused AdamW"] = lerobot_step
        notes["LeRobot"] = (f"lerobot {lr.version}, `DiffusionPolicy` at the same UNet shape "
                            f"({bp._n_params(policy.diffusion) / 1e6:.3f} M params, ours "
                            f"{bp._n_params(steps['ours eager'].loss) / 1e6:.3f} M), "
                            "bench_peers (c)'s setup")
    else:
        notes["LeRobot"] = f"skipped: {lr}"
    times = bp.interleaved_cpu(steps, repeats, warmup=2, inner=inner)
    pairs = [("ours eager / LeRobot (fused AdamW)", "ours eager", "LeRobot, fused AdamW", 0.8),
             ("ours compiled / LeRobot (fused AdamW)", "ours compiled", "LeRobot, fused AdamW",
              0.8),
             ("ours eager, previous (B, C, T) layout / LeRobot", "ours (B, C, T) layout",
              "LeRobot, fused AdamW", None),
             ("ours eager, (B, C, T) layout / ours eager", "ours (B, C, T) layout",
              "ours eager", None),
             ("ours compiled / ours eager", "ours compiled", "ours eager", None),
             ("ours eager foreach AdamW / ours eager fused", "ours eager, foreach AdamW",
              "ours eager", None)]
    pairs = [row for row in pairs if row[1] in steps and row[2] in steps]  # those timed here
    title = (f"{shape.name}: Diffusion Policy training step, UNet {dims} x 2 res blocks, "
             f"batch {batch}, K = {K} (obs {shape.obs_dim}, action {shape.action_dim})")
    return table(title, times, pairs, notes)


def bench_bc(batch, repeats, inner) -> str:
    from torchrl.modules import DiffusionActor
    from torchrl.objectives import DiffusionBCLoss

    obs_dim, A, T_o, T_p, K, width = 20, 2, 2, 16, 100, 256
    torch.manual_seed(0)
    mlp = bp.score_mlp(T_p * A + T_o * obs_dim + 1, T_p * A, width)
    theirs = DiffusionBCLoss(DiffusionActor(action_dim=T_p * A, obs_dim=T_o * obs_dim,
                                            score_network=copy.deepcopy(mlp), num_steps=K))
    g = torch.Generator().manual_seed(2)
    obs = torch.randn(batch, T_o, obs_dim, generator=g)
    act = torch.rand(batch, T_p, A, generator=g) * 2 - 1
    td = TensorDict({"observation": obs, "action": act}, [batch])
    td_theirs = TensorDict({"observation": obs.flatten(1), "action": act.flatten(1)}, [batch])

    def ours_loss() -> HDPLoss:
        return HDPLoss(None, bp.MLPEpsActor(copy.deepcopy(mlp), obs_dim, A, T_o, T_p, K), None,
                       eta=0.0)

    opt_theirs = torch.optim.Adam(theirs.parameters(), lr=1e-4)

    def step_theirs() -> float:
        opt_theirs.zero_grad(set_to_none=True)
        loss = theirs(td_theirs)["loss_diffusion_bc"]
        loss.backward()
        opt_theirs.step()
        return loss.item()

    torch.manual_seed(3)
    first_theirs = step_theirs()  # the same k and ε as our first step: the same loss
    steps = {"ours eager": Step(ours_loss(), td, optim="adam", direct=True),
             "ours eager, HDPLoss call": Step(ours_loss(), td, optim="adam"),
             "ours compiled": Step(ours_loss(), td, optim="adam", compile=True),
             "TorchRL": step_theirs}
    times = bp.interleaved_cpu(steps, repeats, warmup=5, inner=inner)
    notes = {"same first loss (same weights, same seed)": same_loss(steps) + f", TorchRL "
                                                                           f"{first_theirs:.6f}",
             "compile": f"{steps['ours compiled'].first_s:.1f} s wall ({BACKEND[0]})",
             "setup": "bench_peers (b): the same MLP 2 × 256 SiLU on [flat chunk, obs, k], "
                      "linear β, Adam(lr 1e-4) on both; our input checks on (the default)"}
    pairs = [("ours eager (HDPActorLoss, as bench_peers) / TorchRL", "ours eager", "TorchRL",
              1.0),
             ("ours eager through HDPLoss (the Trainer's call) / TorchRL",
              "ours eager, HDPLoss call", "TorchRL", None),
             ("ours compiled / TorchRL", "ours compiled", "TorchRL", 1.0)]
    return table(f"diffusion-BC step, batch {batch}, K = {K}, MLP 2 × {width}", times, pairs,
                 notes)


def bench_hdp(dims, batch, repeats, inner) -> str:
    b = bp.dp_batch(bp.PUSHT, batch, contact_dim=3)
    steps = {"ours eager": Step(hdp_loss(dims), b),
             "ours compiled": Step(hdp_loss(dims), b, compile=True)}
    times = bp.interleaved_cpu(steps, repeats, warmup=1, inner=inner)
    notes = {"same first loss (same weights, same seed)": same_loss(steps),
             "compile": f"{steps['ours compiled'].first_s:.1f} s wall ({BACKEND[0]})"}
    return table(f"HDP Actor step (Actor {dims}, twin critic 2 × 256, oneshot Q, η = 1e-3), "
                 f"batch {batch}", times,
                 [("ours compiled / ours eager", "ours compiled", "ours eager", None)], notes)


# ------------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--inner", type=int, default=2, help="steps per timed round (DP, HDP)")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--parts", nargs="+", choices=PARTS, default=list(PARTS))
    p.add_argument("--cache-dir", default=None, help="inductor cache (default: a fresh one)")
    p.add_argument("--rows", type=int, default=10, help="profile rows")
    p.add_argument("--backend", default="inductor", help="torch.compile backend")
    p.add_argument("--quick", action="store_true", help="tiny nets, prints only (CI)")
    args = p.parse_args(argv)
    BACKEND[0] = args.backend
    cache = _setup_inductor(args.cache_dir)
    torch.set_num_threads(1)
    q = args.quick
    repeats, inner = (2, 1) if q else (args.repeats, args.inner)
    batch = 8 if q else args.batch
    dims_dp = (16, 32) if q else (32, 64, 128)
    dims_hdp = (16, 32) if q else (128, 256, 512)
    K = 10 if q else 100
    t0 = time.perf_counter()
    md = header("Training step: eager, compiled and the peers (bench_trainstep)")
    state = "given: warm if an earlier run filled it" if args.cache_dir else "fresh: cold"
    md += (f"- threads: torch {torch.get_num_threads()}; inductor cache {cache} ({state}), "
           f"compile_threads 1\n\nEach step timed {repeats}× after warm-up, the variants in "
           f"turn within each round (the order rotates every round); CPU ms per step "
           f"(`time.process_time`, mean of {inner} steps per round for DP/HDP, 5 for BC), "
           "median (min–max); ratios per round.\n\n")
    full = not q and {"dp", "bc", "hdp"} <= set(args.parts)
    jobs = [("profile", lambda: profile_section(dims_dp, dims_hdp, batch, args.rows)),
            ("dp", lambda: "".join(bench_dp(bp.import_lerobot(), dims_dp, K, batch, repeats,
                                            inner, shape) for shape in bp.SHAPES)),
            ("bc", lambda: bench_bc(batch, repeats, 1 if q else 5)),
            ("hdp", lambda: bench_hdp(dims_hdp, batch, repeats, max(1, inner // 2)))]
    for name, job in jobs:
        if name not in args.parts:
            continue
        try:
            text = job()
        except Exception as e:  # keep the other parts' numbers; the failure is written down
            if q:
                raise
            text = f"### {name}: failed\n\n```\n{traceback.format_exc()}```\n\n"
            print(f"{name} failed: {e!r}", file=sys.stderr, flush=True)
        if name == "profile":
            print(text, flush=True)
            if not q:
                write_profile_section(text)
            continue
        md += text
        print(text, flush=True)
        if full:  # written after every part: a later failure keeps what was measured
            write_result("trainstep", md + f"Run time so far {time.perf_counter() - t0:.0f} s.\n")
    md += f"Total run time {time.perf_counter() - t0:.0f} s wall.\n"
    print(md, flush=True)
    if full:
        write_result("trainstep", md)
    return md


if __name__ == "__main__":
    sys.exit(main() and 0)
