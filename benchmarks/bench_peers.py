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

(c) **LeRobot's DiffusionPolicy** (lerobot 0.4.4) against our Diffusion Policy
(``Actor(contact_dim=0)`` + ``HDPActorLoss(actor, None, eta=0)``, the ``dp``
method) at equal size: the same 1-D UNet shape (down dims (32, 64, 128), two
residual blocks per level - LeRobot's fixed count -, kernel 5, GroupNorm 8,
step embedding 128, FiLM scale and bias), horizon 16, n_obs_steps 2,
n_action_steps 8, DDPM with 100 squared-cosine train timesteps, ε-prediction,
clipped samples, one batch of normalised windows given to both, at two tasks'
shapes (``SHAPES``): the Push-T low-dim observation (20-D: 9 T keypoints + agent
xy; LeRobot takes it state-only as ``observation.state`` = agent xy and
``observation.environment_state`` = keypoints) with 2-D actions, and the 3-D
tasks' low-dim shapes (Can/Square: 13-D proprioception + 14-D object state,
10-D actions). Timed: one training step (zero_grad +
loss + backward + optimiser step; ours with the Trainer's fused AdamW, LeRobot
with its default optimiser preset - ``torch.optim.Adam``, lr 1e-4, betas
(0.95, 0.999), weight decay 1e-6 - and with ``AdamW(fused=True)`` of the same
hyperparameters), and batch-1 sampling of one chunk (ours: ``actor(td)``;
LeRobot: ``policy.diffusion.generate_actions``, what ``select_action`` runs when
its action queue is empty) with DDPM 100 steps and DDIM 10 of 100. These rows
are timed in CPU time (``time.process_time``) of this process, since the
machine may be shared with jobs at higher priority; wall time is reported
beside. LeRobot is optional: install it with ``bash
benchmarks/install_lerobot.sh`` (pinned, ``--no-deps``, into ``.peers/lerobot``, registered
after site-packages by a ``.pth`` file; see that script); without it these rows are skipped
with the reason.

Timings are interleaved (ours, peer, ours, peer, … with the order changing
each repeat) and every ratio is per repeat; the table gives median (min–max).

    OMP_NUM_THREADS=2 python benchmarks/bench_peers.py [--repeats 10] [--threads N] [--quick]
        [--parts sampler bc lerobot] [--check-lerobot]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torch import Tensor, nn

from torchrl_hdp.diffusion import NoiseSchedule, SamplerConfig, ddim_timesteps, sample
from torchrl_hdp.modules import Actor, Guider
from torchrl_hdp.objectives import HDPActorLoss

try:
    from benchmarks.common import header, optimiser_step, write_result
except ImportError:  # run as a script
    from common import header, optimiser_step, write_result

SAMPLE_ATOL = 1e-5
SAMPLE_RTOL = 1e-5
LEROBOT_VERSION = "0.4.4"
PARTS = ("sampler", "bc", "lerobot")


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
    # the peer's loop calls the UNet as Diffusion Policy's code runs it: torch's Conv1d on
    # (B, C, T) ("ncw"); our CPU forward's GEMM convolutions are part of our side's speed
    actor.denoiser.layout = "ncw"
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


# ------------------------------------------------- (c) LeRobot's DiffusionPolicy
_TORCHVISION_SHIM: list = []  # keeps the op schemas below registered for the process


def _import_torchvision() -> None:
    """Import torchvision even where its compiled ops cannot load.

    PyPI's torchvision 0.28 (the release paired with torch 2.13) is a CUDA build: against
    the CPU torch its ops library fails to load, and its Python part then stops at two fake
    kernels it registers without checking (``nms``, ``qnms``). Defining those two schemas
    (no kernel: calling them still fails) lets the rest import. LeRobot's diffusion module
    imports torchvision for its RGB encoder, which a state-only policy never builds.
    """
    try:
        import torchvision  # noqa: F401
        return
    except RuntimeError as e:
        if "torchvision::" not in str(e):
            raise
    for name in [m for m in sys.modules if m == "torchvision" or m.startswith("torchvision.")]:
        del sys.modules[name]
    lib = torch.library.Library("torchvision", "FRAGMENT")
    for op in ("nms", "qnms"):
        lib.define(f"{op}(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")
    _TORCHVISION_SHIM.append(lib)
    import torchvision  # noqa: F401


def import_lerobot() -> SimpleNamespace | str:
    """LeRobot's DiffusionPolicy classes, or why they cannot be imported (a message).

    benchmarks/install_lerobot.sh puts LeRobot in a folder of its own that a ``.pth`` file
    places after site-packages, so the environment's own packages (torch, diffusers, ...)
    take precedence over the copies in that folder.
    """
    try:
        _import_torchvision()
        import lerobot
        from lerobot.configs.types import FeatureType, PolicyFeature
        from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
        from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    except Exception as e:  # missing or mismatched optional peer: skip it, never fail the run
        return (f"LeRobot is not importable ({type(e).__name__}: {e}); install lerobot=="
                f"{LEROBOT_VERSION} with `bash benchmarks/install_lerobot.sh`")
    return SimpleNamespace(version=getattr(lerobot, "__version__", "unknown"),
                           DiffusionConfig=DiffusionConfig, DiffusionPolicy=DiffusionPolicy,
                           FeatureType=FeatureType, PolicyFeature=PolicyFeature)


def interleaved_cpu(fns: dict[str, Callable[[], object]], repeats: int, warmup: int = 2,
                    inner: int = 1) -> dict[str, dict[str, list[float]]]:
    """Per-repeat CPU and wall ms of each function, timed in turn (the order rotates each repeat).

    CPU time (``time.process_time``: every thread of this process) is what a function costs
    however loaded the machine is; wall time is returned beside it.
    """
    names = list(fns)
    for _ in range(warmup):
        for name in names:
            fns[name]()
    out = {name: {"cpu": [], "wall": []} for name in names}
    for r in range(repeats):
        for name in names[r % len(names):] + names[:r % len(names)]:
            c0, w0 = time.process_time(), time.perf_counter()
            for _ in range(inner):
                fns[name]()
            out[name]["cpu"].append((time.process_time() - c0) * 1e3 / inner)
            out[name]["wall"].append((time.perf_counter() - w0) * 1e3 / inner)
    return out


@dataclass(frozen=True)
class PeerShape:
    """A task's low-dim Diffusion Policy shapes, and how LeRobot takes its observation.

    Our observation window is ``(B, T_o, env_dim + state_dim)``; LeRobot's state-only policy
    takes the same numbers as ``observation.state`` (the robot's) and
    ``observation.environment_state`` (the object's). ``env_first``: where the object's part
    sits in our observation.
    """

    name: str
    env_dim: int
    state_dim: int
    action_dim: int
    env_first: bool

    @property
    def obs_dim(self) -> int:
        return self.env_dim + self.state_dim

    def split(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """(state, environment state) of an observation window."""
        e, s = self.env_dim, self.state_dim
        if self.env_first:
            return obs[..., e:], obs[..., :e]
        return obs[..., :s], obs[..., s:]


# Push-T low-dim layout (Diffusion Policy's): 9 keypoints (18) then the agent's xy (2)
PUSHT_OBS, PUSHT_KEYPOINTS, PUSHT_ACT, T_O, T_P, T_A = 20, 18, 2, 2, 16, 8
#: the training hyperparameters of every timed AdamW (the Trainer's Actor defaults)
HP = dict(lr=1e-4, betas=(0.95, 0.999), weight_decay=1e-6)
PUSHT = PeerShape("Push-T", PUSHT_KEYPOINTS, PUSHT_OBS - PUSHT_KEYPOINTS, PUSHT_ACT, True)
# the robomimic tasks' low-dim layout (our `model.point_encoder=none`, Diffusion Policy's
# robomimic low-dim): proprioception (13) then Can/Square's object state (14); 10-D actions
THREE_D = PeerShape("3-D (Can/Square low-dim)", 14, 13, 10, False)
SHAPES = (PUSHT, THREE_D)


def lerobot_policy(lr: SimpleNamespace, down_dims: tuple[int, ...], K: int,
                   scheduler: str = "DDPM", inference_steps: int | None = None,
                   shape: PeerShape = PUSHT):
    """LeRobot's state-only DiffusionPolicy for ``shape`` at our DP's size."""
    ft, pf = lr.FeatureType, lr.PolicyFeature
    cfg = lr.DiffusionConfig(
        n_obs_steps=T_O, horizon=T_P, n_action_steps=T_A,
        input_features={
            "observation.state": pf(type=ft.STATE, shape=(shape.state_dim,)),
            "observation.environment_state": pf(type=ft.ENV, shape=(shape.env_dim,)),
        },
        output_features={"action": pf(type=ft.ACTION, shape=(shape.action_dim,))},
        down_dims=tuple(down_dims), kernel_size=5, n_groups=8, diffusion_step_embed_dim=128,
        use_film_scale_modulation=True, noise_scheduler_type=scheduler, num_train_timesteps=K,
        beta_schedule="squaredcos_cap_v2", prediction_type="epsilon", clip_sample=True,
        num_inference_steps=inference_steps, device="cpu", push_to_hub=False,
    )
    return lr.DiffusionPolicy(cfg), cfg


def lerobot_batch(obs: Tensor, act: Tensor | None = None,
                  shape: PeerShape = PUSHT) -> dict[str, Tensor]:
    """Our (B, T_o, obs_dim) observation window (and (B, T_p, A) chunk) as LeRobot's batch."""
    state, env = shape.split(obs)
    batch = {"observation.state": state, "observation.environment_state": env}
    if act is not None:
        batch["action"] = act
        batch["action_is_pad"] = torch.zeros(act.shape[:2], dtype=torch.bool)
    return batch


def _n_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def dp_actor(shape: PeerShape, down_dims: tuple[int, ...], K: int) -> Actor:
    """Our Diffusion Policy (the ``dp`` method's Actor) at LeRobot's UNet shape, seeded."""
    torch.manual_seed(0)
    return Actor(shape.obs_dim, shape.action_dim, 0, T_O, T_P, down_dims=down_dims,
                 n_res_blocks=2, kernel_size=5, n_groups=8, step_embed_dim=128,
                 num_diffusion_steps=K)


def dp_batch(shape: PeerShape, batch: int, contact_dim: int = 0) -> TensorDict:
    """A seeded batch of normalised windows (values in [-1, 1]) of ``shape``, with an
    ``objective_contact`` of ``contact_dim`` entries when that is not 0 (the HDP steps)."""
    g = torch.Generator().manual_seed(2)
    entries = {"observation": torch.rand(batch, T_O, shape.obs_dim, generator=g) * 2 - 1,
               "action": torch.rand(batch, T_P, shape.action_dim, generator=g) * 2 - 1}
    if contact_dim:
        entries["objective_contact"] = torch.rand(batch, contact_dim, generator=g) * 2 - 1
    return TensorDict(entries, [batch])


def bench_lerobot(lr: SimpleNamespace, batch: int, down_dims: tuple[int, ...], K: int,
                  ddim_steps: int, repeats: int, inner: int,
                  shape: PeerShape = PUSHT) -> list[dict]:
    """Training step and batch-1 sampling, ours vs LeRobot's, CPU ms per repeat."""
    ours_actor = dp_actor(shape, down_dims, K)
    ours = HDPActorLoss(ours_actor, None, eta=0.0)
    policy, cfg = lerobot_policy(lr, down_dims, K, shape=shape)
    policy_fused = copy.deepcopy(policy)
    n_ours, n_lr = _n_params(ours_actor), _n_params(policy.diffusion)

    td = dp_batch(shape, batch)  # the same normalised windows on both sides
    obs = td["observation"]
    lr_batch = lerobot_batch(obs, td["action"], shape)

    opt_ours = torch.optim.AdamW(ours.parameters(), fused=True, **HP)  # the Trainer's
    opt_default = cfg.get_optimizer_preset().build(policy.get_optim_params())
    opt_fused = torch.optim.AdamW(policy_fused.get_optim_params(), fused=True, **HP)

    def step_ours() -> float:
        return optimiser_step(ours, opt_ours, td).item()

    def lerobot_step(pol, opt) -> Callable[[], float]:
        def step() -> float:
            opt.zero_grad(set_to_none=True)
            loss, _ = pol.forward(lr_batch)
            loss.backward()
            opt.step()
            return loss.item()
        return step

    steps = {"ours": step_ours, "default": lerobot_step(policy, opt_default),
             "fused": lerobot_step(policy_fused, opt_fused)}
    policy.train()
    policy_fused.train()
    first = {name: fn() for name, fn in steps.items()}  # ε-MSE of an untrained net: about 1
    train = interleaved_cpu(steps, repeats, warmup=2, inner=inner)
    opt_label = f"{type(opt_default).__name__}, its preset"
    rows = [dict(what=f"{shape.name}: training step, batch {batch}, vs LeRobot's default "
                      "optimiser "
                      f"({type(opt_default).__name__})", peer_label=f"LeRobot ({opt_label})",
                 ours=train["ours"], peer=train["default"], target=None, first=first,
                 peer_key="default"),
            dict(what=f"{shape.name}: training step, batch {batch}, vs LeRobot with fused "
                      "AdamW",
                 peer_label="LeRobot (fused AdamW)",
                 ours=train["ours"], peer=train["fused"], target=0.8, first=first,
                 peer_key="fused")]

    obs1 = obs[:1]
    td1 = TensorDict({"observation": obs1}, [1])
    for kind, n_steps in (("ddpm", K), ("ddim", ddim_steps)):
        ours_actor.sampler = SamplerConfig(kind, None if kind == "ddpm" else n_steps)
        lr_pol, _ = lerobot_policy(lr, down_dims, K, kind.upper(), n_steps, shape)
        lr_pol.load_state_dict(policy.state_dict())
        lr_pol.eval()
        ours_actor.eval()
        b1 = lerobot_batch(obs1, shape=shape)

        def sample_ours() -> Tensor:
            with torch.no_grad():
                return ours_actor(td1)["action"]

        def sample_lr(pol=lr_pol, b1=b1) -> Tensor:
            with torch.no_grad():  # what select_action runs on an empty action queue
                return pol.diffusion.generate_actions(b1)

        a_ours, a_lr = sample_ours(), sample_lr()
        shapes_ok = (tuple(a_ours.shape) == (1, T_P, shape.action_dim)
                     and tuple(a_lr.shape) == (1, T_A, shape.action_dim)
                     and bool(a_ours.isfinite().all()) and bool(a_lr.isfinite().all()))
        if not shapes_ok:
            raise RuntimeError(f"unexpected samples: ours {tuple(a_ours.shape)}, LeRobot "
                               f"{tuple(a_lr.shape)}")
        res = interleaved_cpu({"ours": sample_ours, "peer": sample_lr}, repeats, warmup=2)
        label = f"DDPM {K} steps" if kind == "ddpm" else f"DDIM {n_steps} of K={K}"
        rows.append(dict(what=f"{shape.name}: batch-1 sampling, {label}",
                         peer_label="LeRobot (`generate_actions`)", ours=res["ours"],
                         peer=res["peer"], target=0.8 if kind == "ddpm" else None,
                         first=None, peer_key="peer"))
    ours_actor.sampler = SamplerConfig()
    for row in rows:
        row.update(n_ours=n_ours, n_lr=n_lr)
    return rows


def lerobot_rows(lr: SimpleNamespace, rows: list[dict], dims: tuple[int, ...]) -> list[str]:
    """Markdown table rows: CPU ms, per-repeat time ratio ours / LeRobot, wall ms beside."""
    out = []
    for row in rows:
        ratios = [o / p for o, p in zip(row["ours"]["cpu"], row["peer"]["cpu"], strict=True)]
        med = statistics.median(ratios)
        target = f"≤ {row['target']}×" if row["target"] else "(none)"
        met = ("yes" if med <= row["target"] else "no") if row["target"] else "—"
        check = (f"UNet {dims}, 2 res blocks/level: {row['n_ours'] / 1e6:.3f} M params ours, "
                 f"{row['n_lr'] / 1e6:.3f} M LeRobot; wall ms ours "
                 f"{statistics.median(row['ours']['wall']):.1f}, LeRobot "
                 f"{statistics.median(row['peer']['wall']):.1f}")
        if row["first"]:
            check += (f"; first-step loss ours {row['first']['ours']:.3f}, LeRobot "
                      f"{row['first'][row['peer_key']]:.3f}")
        out.append(
            f"| {row['what']} | {_mmm(row['ours']['cpu'])} | {_mmm(row['peer']['cpu'])} "
            f"({row['peer_label']}, lerobot {lr.version}) | time ratio {_mmm(ratios, '×')} | "
            f"{', '.join(f'{r:.2f}' for r in ratios)} | {target} | {met} | {check} |"
        )
    return out


LEROBOT_SETUP = (
    "Setup (c). Both sides get the same batch of windows of the task's shapes, already "
    "normalised to [-1, 1] (uniform random values: the cost of these networks does not depend "
    "on the values). Push-T: 20-D observation, 2-D actions; LeRobot takes the observation as "
    "`observation.state` (agent xy, 2-D) and `observation.environment_state` (the 9 "
    "keypoints, 18-D). 3-D: the robomimic tasks' low-dim shapes (our `model.point_encoder="
    "none`, Diffusion Policy's robomimic low-dim): 27-D observation = 13-D proprioception "
    "(`observation.state`) + Can/Square's 14-D object state (`observation.environment_state`), "
    "10-D actions (position, 6-D rotation, gripper). LeRobot has no point-cloud encoder, so "
    "the 3-D rows compare the low-dim policy at those shapes. Ours: `Actor(obs_dim, "
    "action_dim, contact_dim=0, down_dims, n_res_blocks=2)` (the `dp` method's Actor at "
    "LeRobot's UNet shape) trained by `HDPActorLoss(actor, None, eta=0)` with the Trainer's "
    "`AdamW(fused=True)`; its input checks are on (the default). LeRobot: "
    "`DiffusionPolicy(DiffusionConfig(...))` with those two inputs, `policy.forward(batch)` "
    "as its training loss. What differs, and is not timed: LeRobot 0.4.4 normalises in a separate "
    "preprocessor pipeline (`make_diffusion_pre_post_processors`), ours in the data pipeline "
    "and env transforms, so neither normalisation is in the step; its training loop also "
    "clips the gradient norm (10) and steps a cosine LR schedule, ours steps the LR schedule "
    "and the Actor's EMA (LeRobot keeps no EMA): the timed step is zero_grad + loss + "
    "backward + optimiser step on both. LeRobot's vision path (ResNet encoder, resize/crop) "
    "is not built for a state-only policy; `do_mask_loss_for_padding` is off (its default, "
    "and our loss has no padding mask). Sampling: our `actor(td)` returns all T_p = 16 "
    "actions, LeRobot's `generate_actions` samples the same 16 and keeps n_action_steps = 8; "
    "both under `torch.no_grad`, weights as the timed training steps left them (DDIM rows: "
    "LeRobot's `DDIMScheduler` "
    "defaults, ours `SamplerConfig('ddim', n)`). Timing: CPU time of this process "
    "(`time.process_time`), since the machine may be running other jobs at higher priority; "
    "the wall medians in the last column show how loaded it was. CPU time still grows when the "
    "cores are shared (caches, memory bandwidth), so compare the per-repeat ratios, not the "
    "absolute ms of runs on differently loaded machines.\n"
)


def check_lerobot() -> int:
    """Import LeRobot, build a tiny policy, take one step and one sample; 0 when all works."""
    lr = import_lerobot()
    if isinstance(lr, str):
        print(lr, file=sys.stderr)
        return 1
    rows = bench_lerobot(lr, 4, (16, 32), 10, 5, repeats=1, inner=1)
    print(f"LeRobot {lr.version} DiffusionPolicy works here (torch {torch.__version__}): "
          f"{rows[0]['n_lr']} params at down dims (16, 32), first loss "
          f"{rows[0]['first']['default']:.3f}")
    return 0


# ------------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--batch", type=int, default=256, help="diffusion-BC batch")
    parser.add_argument("--quick", action="store_true", help="tiny nets, 3 repeats (CI)")
    parser.add_argument("--parts", nargs="+", choices=PARTS, default=list(PARTS),
                        help="which comparisons to run (default: all)")
    parser.add_argument("--lerobot-inner", type=int, default=2,
                        help="LeRobot comparison: training steps per timed repeat")
    parser.add_argument("--check-lerobot", action="store_true",
                        help="only check that LeRobot imports and runs here (exit 0/1)")
    args = parser.parse_args(argv)
    if args.check_lerobot:
        raise SystemExit(check_lerobot())
    if args.threads:
        torch.set_num_threads(args.threads)
    repeats = 3 if args.quick else args.repeats
    batch = 16 if args.quick else args.batch
    inner = 1 if args.quick else 5

    md = ""
    if "sampler" in args.parts or "bc" in args.parts:
        md = _sampler_and_bc(args, repeats, batch, inner)
    if "lerobot" in args.parts:
        md += _lerobot_section(args, repeats, batch)
    print(md)
    return md


def _lerobot_section(args: argparse.Namespace, repeats: int, batch: int) -> str:
    dims = (16, 32) if args.quick else (32, 64, 128)
    K, ddim_steps = (10, 5) if args.quick else (100, 10)
    md = header("LeRobot's DiffusionPolicy side by side (bench_peers)")
    md += f"- threads: torch {torch.get_num_threads()}\n\n"
    lr = import_lerobot()
    if isinstance(lr, str):
        print(f"skipping LeRobot: {lr}", flush=True)
        md += f"LeRobot's DiffusionPolicy was skipped: {lr}.\n\n"
    else:
        inner = 1 if args.quick else args.lerobot_inner
        lines = []
        for shape in SHAPES:
            rows = bench_lerobot(lr, batch, dims, K, ddim_steps, repeats, inner, shape)
            lines += lerobot_rows(lr, rows, dims)
            for line in lines[-len(rows):]:
                print(line, flush=True)
        md += (
            f"Each side timed {repeats}× after 2 warm-up calls, in turn (the order rotates "
            f"every repeat); CPU ms per call, median (min–max)"
            + ("" if args.quick else f" (training: mean of {inner} steps per repeat)")
            + ". Ratio = our time / LeRobot's, per repeat (< 1: ours is faster).\n\n"
            "| comparison | ours CPU ms | peer CPU ms | ratio | ratio per repeat | target | met "
            "| check |\n|---|---|---|---|---|---|---|---|\n" + "\n".join(lines) + "\n\n"
            + LEROBOT_SETUP
        )
    if not args.quick:
        write_result("peers_lerobot", md)
    return md


def _sampler_and_bc(args: argparse.Namespace, repeats: int, batch: int, inner: int) -> str:
    rows = []
    have_diffusers = diffusers_available()
    if have_diffusers and "sampler" in args.parts:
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
    for check in (True, False) if "bc" in args.parts else ():  # checks on (default), then off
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
        "`conditional_sample` loop (`set_timesteps` + `step(..., generator=g)` each call) "
        "calling the network as that code does (the UNet's `layout=\"ncw\"`: torch's "
        "`Conv1d` on `(B, C, T)`; our CPU forward's GEMM convolutions would be our work on "
        "both sides), with "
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
    if not args.quick and {"sampler", "bc"} <= set(args.parts):  # a whole page or none
        write_result("peers", md)
    return md


if __name__ == "__main__":
    main()
