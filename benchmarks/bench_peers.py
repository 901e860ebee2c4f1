"""Peers side by side: our sampler vs a diffusers loop, our diffusion-BC step vs TorchRL's.

(a) **Sampler.** The same ε-network (our Actor's 1-D UNet, and our Guider's MLP)
is denoised at batch 1 by ``torchrl_hdp.diffusion.sample`` and by the loop the
official HDP / Diffusion Policy code runs: ``scheduler.set_timesteps(K)`` then
``scheduler.step(ε̂, t, x, generator=g).prev_sample`` for every t, with
``DDPMScheduler``/``DDIMScheduler`` configured as Diffusion Policy
(``squaredcos_cap_v2``, ``epsilon``, ``clip_sample=True``, ``fixed_small``;
DDIM ``set_alpha_to_one=True``, ``steps_offset=0``, η = 0). Both sides draw
x^K and every per-step noise from one ``torch.Generator`` seeded alike, in the
same order, so their samples must agree: checked with
``torch.testing.assert_close`` before any timing. Our side runs the modules' own
sampling path (``denoiser_for``: the ε-network's ``prepare`` - the Guider MLP's first
layer and the UNet's FiLM heads split so their condition and step parts are computed
once per call, the UNet's convolutions as GEMMs on time-major activations - inside
every timed call). Target: ours ≥ 1.5× faster.

(b) **Diffusion-BC training step.** TorchRL's ``DiffusionActor`` +
``DiffusionBCLoss`` vs our ``HDPActorLoss(actor, None, eta=0)`` on the *same*
MLP score network (TorchRL's default: 2 × 256 SiLU; input
[noisy action, observation, t]), same batch, same K, same linear β schedule,
same Adam; one step = zero_grad + loss + backward + optimiser step. TorchRL's
actor works on flat vectors, so the Push-T chunk (T_p = 16 × 2 actions,
T_o = 2 × 20 observations) is flattened for it; our Actor-like wrapper feeds the
identical flat tensors to the identical MLP. The two losses are checked equal
for the same seed. Target: ours ≤ 1.0× TorchRL's time.

Timings are interleaved (ours, peer, ours, peer, … with the order alternating
each repeat) and every ratio is per repeat; the table gives median (min–max).

    OMP_NUM_THREADS=2 python benchmarks/bench_peers.py [--repeats 10] [--threads N] [--quick]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from collections.abc import Callable

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torch import Tensor, nn

from torchrl_hdp.diffusion import NoiseSchedule, SamplerConfig, ddim_timesteps, sample
from torchrl_hdp.modules import Actor, Guider
from torchrl_hdp.objectives import HDPActorLoss

try:
    from benchmarks.common import header, write_result
except ImportError:  # run as a script
    from common import header, write_result

SAMPLE_ATOL = 1e-5
SAMPLE_RTOL = 1e-5


# ---------------------------------------------------------------------- timing
def interleaved(
    ours: Callable[[], object], peer: Callable[[], object], repeats: int, warmup: int = 2,
    inner: int = 1,
) -> tuple[list[float], list[float]]:
    """Per-repeat ms of ``ours`` and ``peer``, timed alternately (order flips each repeat)."""
    for _ in range(warmup):
        ours()
        peer()

    def one(fn: Callable[[], object]) -> float:
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        return (time.perf_counter() - t0) * 1e3 / inner

    t_ours, t_peer = [], []
    for r in range(repeats):
        if r % 2 == 0:
            t_ours.append(one(ours))
            t_peer.append(one(peer))
        else:
            t_peer.append(one(peer))
            t_ours.append(one(ours))
    return t_ours, t_peer


def _mmm(xs: list[float], unit: str = "", digits: int = 2) -> str:
    return f"{statistics.median(xs):.{digits}f}{unit} ({min(xs):.{digits}f}–{max(xs):.{digits}f})"


# ----------------------------------------------------------- (a) the samplers
def diffusers_available() -> bool:
    try:
        import diffusers  # noqa: F401
    except ImportError:  # pragma: no cover - optional peer
        return False
    return True


def diffusers_scheduler(kind: str, K: int):
    """The scheduler the official HDP / Diffusion Policy configs build."""
    from diffusers import DDIMScheduler, DDPMScheduler

    common = dict(num_train_timesteps=K, beta_schedule="squaredcos_cap_v2",
                  prediction_type="epsilon", clip_sample=True)
    if kind == "ddim":
        return DDIMScheduler(**common, set_alpha_to_one=True, steps_offset=0)
    return DDPMScheduler(**common, variance_type="fixed_small")


def diffusers_loop(scheduler, denoise: Callable[[Tensor, Tensor], Tensor], shape: tuple,
                   num_inference_steps: int, generator: torch.Generator) -> Tensor:
    """Diffusion Policy's ``conditional_sample``: x^K ~ N(0, I), then scheduler.step per t."""
    x = torch.randn(shape, generator=generator)
    scheduler.set_timesteps(num_inference_steps)
    for t in scheduler.timesteps:
        eps = denoise(x, t)
        x = scheduler.step(eps, t, x, generator=generator).prev_sample
    return x


def sampler_cases(quick: bool) -> list[dict]:
    """(label, ε-network closure, shape, schedule, config) for each comparison, batch 1."""
    torch.manual_seed(0)
    hidden = (64, 64) if quick else (1024, 512, 256)
    dims = (32, 64) if quick else (128, 256, 512)
    guider = Guider(20, 3, 2, hidden_dims=hidden, num_diffusion_steps=100).eval()
    actor = Actor(20, 2, 3, 2, 16, down_dims=dims, num_diffusion_steps=10).eval()
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(1, 2, 20, generator=g)
    contact = torch.randn(1, 3, generator=g)
    with torch.inference_mode():
        g_cond = guider.condition(obs)
        a_cond = actor.condition(obs, None, contact)
    g_eps = lambda x, k: guider.predict_noise(x, k, g_cond)  # noqa: E731
    a_eps = lambda x, k: actor.predict_noise(x, k, a_cond)  # noqa: E731
    # how our modules sample (their denoiser_for): the ε-network's prepare(cond, steps, K) -
    # the Guider MLP's first layer split, the Actor UNet's FiLM split and GEMM convolutions -
    # run inside every timed call, as Guider/Actor.sample_from do
    def setup(net: nn.Module, steps, K: int) -> Callable[[Tensor], Callable]:
        return lambda cond: net.prepare(cond, list(steps), K)

    a_setup = setup(actor.denoiser, range(10), 10)
    g_ddpm = setup(guider.denoiser, range(100), 100)
    g_ddim = setup(guider.denoiser, ddim_timesteps(100, 10), 100)
    size = "tiny" if quick else "paper-size"
    return [
        dict(label=f"Actor ({size} UNet), DDPM 10 steps", eps=a_eps, setup=a_setup,
             cond=a_cond, shape=(1, 16, 2),
             schedule=actor.schedule, config=SamplerConfig("ddpm"), steps=10),
        dict(label=f"Actor ({size} UNet), DDIM 10 of K=10", eps=a_eps, setup=a_setup,
             cond=a_cond, shape=(1, 16, 2),
             schedule=actor.schedule, config=SamplerConfig("ddim", 10), steps=10),
        dict(label=f"Guider ({size} MLP), DDPM 100 steps", eps=g_eps, setup=g_ddpm,
             cond=g_cond, shape=(1, 3),
             schedule=guider.schedule, config=SamplerConfig("ddpm"), steps=100),
        dict(label=f"Guider ({size} MLP), DDIM 10 of K=100", eps=g_eps, setup=g_ddim,
             cond=g_cond, shape=(1, 3),
             schedule=guider.schedule, config=SamplerConfig("ddim", 10), steps=10),
    ]


def bench_sampler(case: dict, repeats: int) -> dict:
    sched = diffusers_scheduler(case["config"].kind, case["schedule"].num_steps)

    def ours(seed: int = 0) -> Tensor:
        eps = case["setup"](case["cond"])  # the per-call preparation is part of our time
        return sample(eps, case["shape"], case["schedule"],
                      case["config"], generator=torch.Generator().manual_seed(seed))

    def peer(seed: int = 0) -> Tensor:
        return diffusers_loop(sched, case["eps"], case["shape"], case["steps"],
                              torch.Generator().manual_seed(seed))

    with torch.inference_mode():
        max_err = 0.0
        for seed in range(3):  # same noise -> same sample, for several seeds
            a, b = ours(seed), peer(seed)
            torch.testing.assert_close(a, b, atol=SAMPLE_ATOL, rtol=SAMPLE_RTOL)
            max_err = max(max_err, (a - b).abs().max().item())
        t_ours, t_peer = interleaved(ours, peer, repeats)
    return dict(t_ours=t_ours, t_peer=t_peer, max_err=max_err)


# ------------------------------------------------------ (b) diffusion-BC step
def score_mlp(in_dim: int, out_dim: int, width: int) -> nn.Sequential:
    """TorchRL DiffusionActor's default score network (obs_dim given)."""
    return nn.Sequential(nn.Linear(in_dim, width), nn.SiLU(), nn.Linear(width, width), nn.SiLU(),
                         nn.Linear(width, out_dim))


class MLPEpsActor(TensorDictModuleBase):
    """Our Actor's interface (``condition`` / ``predict_noise`` / ``schedule``) around a flat MLP.

    ``predict_noise`` feeds the MLP exactly what TorchRL's ``DiffusionBCLoss`` feeds
    its score network: [flattened noisy chunk, flattened observation, float(k)].
    """

    def __init__(self, mlp: nn.Module, obs_dim: int, action_dim: int, T_o: int, T_p: int,
                 K: int) -> None:
        super().__init__()
        self.mlp = mlp
        self.obs_dim, self.action_dim, self.T_o, self.T_p = obs_dim, action_dim, T_o, T_p
        self.contact_dim = 0
        self.point_cloud = False
        self.schedule = NoiseSchedule(K, "linear", clip_sample=True)
        self.sampler = SamplerConfig()
        self.in_keys = ["observation"]
        self.out_keys = ["action"]

    def condition(self, observation: Tensor, point_cloud: Tensor | None = None,
                  contact: Tensor | None = None) -> Tensor:
        return observation.flatten(1)

    def predict_noise(self, x_k: Tensor, k: Tensor, cond: Tensor) -> Tensor:
        inp = torch.cat([x_k.flatten(1), cond, k.to(x_k.dtype).unsqueeze(-1)], dim=-1)
        return self.mlp(inp).view_as(x_k)

    def forward(self, tensordict):  # pragma: no cover - training-only wrapper
        raise NotImplementedError


def bench_bc(batch: int, width: int, K: int, repeats: int, inner: int,
             check_inputs: bool = True) -> dict:
    from torchrl.modules import DiffusionActor
    from torchrl.objectives import DiffusionBCLoss

    obs_dim, A, T_o, T_p = 20, 2, 2, 16
    torch.manual_seed(0)
    mlp = score_mlp(T_p * A + T_o * obs_dim + 1, T_p * A, width)
    theirs_actor = DiffusionActor(action_dim=T_p * A, obs_dim=T_o * obs_dim,
                                  score_network=copy.deepcopy(mlp), num_steps=K)
    theirs = DiffusionBCLoss(theirs_actor)
    ours = HDPActorLoss(MLPEpsActor(copy.deepcopy(mlp), obs_dim, A, T_o, T_p, K), None, eta=0.0,
                        check_inputs=check_inputs)
    g = torch.Generator().manual_seed(2)
    obs = torch.randn(batch, T_o, obs_dim, generator=g)
    act = torch.rand(batch, T_p, A, generator=g) * 2 - 1
    td_ours = TensorDict({"observation": obs, "action": act}, [batch])
    td_theirs = TensorDict({"observation": obs.flatten(1), "action": act.flatten(1)}, [batch])

    # same seed -> same k and noise in the same order -> the same loss value
    torch.manual_seed(3)
    l_ours = ours(td_ours)["loss_actor_bc"].detach()
    torch.manual_seed(3)
    l_theirs = theirs(td_theirs)["loss_diffusion_bc"].detach()
    torch.testing.assert_close(l_ours, l_theirs, atol=1e-5, rtol=1e-5)

    opt_ours = torch.optim.Adam(ours.parameters(), lr=1e-4)
    opt_theirs = torch.optim.Adam(theirs.parameters(), lr=1e-4)

    def step_ours() -> None:
        opt_ours.zero_grad(set_to_none=True)
        ours(td_ours)["loss_actor_bc"].backward()
        opt_ours.step()

    def step_theirs() -> None:
        opt_theirs.zero_grad(set_to_none=True)
        theirs(td_theirs)["loss_diffusion_bc"].backward()
        opt_theirs.step()

    t_ours, t_theirs = interleaved(step_ours, step_theirs, repeats, warmup=5, inner=inner)
    n_params = sum(p.numel() for p in mlp.parameters())
    return dict(t_ours=t_ours, t_peer=t_theirs, loss=l_ours.item(), n_params=n_params)


# ------------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--batch", type=int, default=256, help="diffusion-BC batch")
    parser.add_argument("--quick", action="store_true", help="tiny nets, 3 repeats (CI)")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    repeats = 3 if args.quick else args.repeats
    batch = 16 if args.quick else args.batch
    inner = 1 if args.quick else 5

    rows = []
    have_diffusers = diffusers_available()
    if have_diffusers:
        import diffusers

        for case in sampler_cases(args.quick):
            res = bench_sampler(case, repeats)
            ratios = [p / o for o, p in zip(res["t_ours"], res["t_peer"], strict=True)]
            met = statistics.median(ratios) >= 1.5
            rows.append(
                f"| sampler, batch 1: {case['label']} | {_mmm(res['t_ours'])} | "
                f"{_mmm(res['t_peer'])} (diffusers {diffusers.__version__}) | "
                f"speed-up {_mmm(ratios, '×')} | {', '.join(f'{r:.2f}' for r in ratios)} | "
                f"≥ 1.5× | {'yes' if met else 'no'} | equal samples, max |Δ| "
                f"{res['max_err']:.1e} |"
            )
            print(rows[-1], flush=True)
    for check in (True, False):  # our default (input checks on), then without them
        res = bench_bc(batch, 256, 100, repeats, inner, check_inputs=check)
        ratios = [o / p for o, p in zip(res["t_ours"], res["t_peer"], strict=True)]
        met = statistics.median(ratios) <= 1.0
        rows.append(
            f"| diffusion-BC step, batch {batch}, K=100, MLP 2×256 ({res['n_params'] / 1e3:.0f} "
            f"k params){'' if check else ', our input checks off (`check_inputs=False`)'} | "
            f"{_mmm(res['t_ours'])} | {_mmm(res['t_peer'])} (TorchRL DiffusionActor + "
            f"DiffusionBCLoss) | time ratio {_mmm(ratios, '×')} | "
            f"{', '.join(f'{r:.2f}' for r in ratios)} | ≤ 1.0× | {'yes' if met else 'no'} | "
            f"equal loss for the same seed ({res['loss']:.4f}) |"
        )
        print(rows[-1], flush=True)

    md = header("Peers side by side (bench_peers)")
    md += (
        f"- threads: torch {torch.get_num_threads()}\n\n"
        f"Each side timed {repeats}× after warm-up, interleaved (the order flips every repeat); "
        "times are median (min–max) ms per call"
        + ("" if args.quick else f" (diffusion-BC: mean of {inner} steps per repeat)")
        + ". Ratios are per repeat: sampler speed-up = diffusers time / ours; "
        "diffusion-BC = ours / TorchRL's.\n\n"
        "| comparison | ours ms | peer ms | ratio | ratio per repeat | target | met | check |\n"
        "|---|---|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n\n"
    )
    if not have_diffusers:  # pragma: no cover
        md += "diffusers is not installed: the sampler comparison (a) was skipped.\n\n"
    md += (
        "Setup. (a) Same ε-network object on both sides (our Actor's UNet, our Guider's MLP), "
        "`torch.inference_mode`, batch 1; the diffusers side is Diffusion Policy's "
        "`conditional_sample` loop (`set_timesteps` + `step(..., generator=g)` each call) with "
        "`DDPMScheduler(squaredcos_cap_v2, epsilon, clip_sample=True, fixed_small)` / "
        "`DDIMScheduler(..., set_alpha_to_one=True, steps_offset=0)`, η = 0; x^K and every "
        "per-step noise come from one generator seeded alike on both sides, and the samples are "
        f"asserted equal (`assert_close`, atol = rtol = {SAMPLE_ATOL:g}) for 3 seeds. "
        "Our side times the modules' own sampling path (`denoiser_for` -> the ε-network's "
        "`prepare`, run inside every timed call: the Guider MLP's first layer and the UNet's "
        "FiLM heads split so their condition and step parts are computed once per call, not "
        "once per step; the UNet's convolutions as one GEMM each on time-major activations, "
        "`torchrl_hdp/nets/unet1d_inference.py`) against the diffusers loop calling the plain "
        "module; same weights, same samples. "
        "(b) TorchRL's `DiffusionActor` only takes a score network on flat "
        "[noisy action, observation, t] vectors and a linear β schedule, so it cannot wrap our "
        "Actor's UNet; the closest equal setup is used instead: the same MLP (TorchRL's default "
        "2 × 256 SiLU, identical initial weights) inside TorchRL's actor and inside an "
        "Actor-interface wrapper (`condition` = flattened observation, `predict_noise` = MLP on "
        "[flat chunk, obs, float(k)]) trained by our `HDPActorLoss(actor, None, eta=0)`; same "
        "linear β (1e-4 … 0.02), same K, same batch of Push-T-shaped chunks (T_o = 2 × 20, "
        "T_p = 16 × 2, flattened for TorchRL), Adam(lr 1e-4) on both. What differs: our loss "
        "runs its input checks (`check_inputs=True`, the default: shapes, a NaN/inf sum per input "
        "and the timestep range; the second row turns them off) and computes ᾱ in float64; "
        "TorchRL's checks nothing. Both losses are asserted equal for the same seed.\n"
    )
    if not args.quick:
        write_result("peers", md)
    print(md)
    return md


if __name__ == "__main__":
    main()
