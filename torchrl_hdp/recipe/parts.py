"""A run's parts from its config, for every task: data, modules, loss, evaluation, drawings.

Each function reads the composed config (:func:`torchrl_hdp.recipe.compose`); what differs by
task (the demos, the eval envs, the drawings) is asked of the task's family module,
:mod:`torchrl_hdp.recipe.pusht`, :mod:`torchrl_hdp.recipe.robosuite` or
:mod:`torchrl_hdp.recipe.movet` or :mod:`torchrl_hdp.recipe.tilt` (which may add
``episode_metrics``, numbers of each test episode, and
``metrics``, eval.json's extra numbers, also logged by the periodic evaluations).
"""

from __future__ import annotations

import copy
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig

from torchrl_hdp import Actor, Critic, Guider, HDPPolicy, SamplerConfig
from torchrl_hdp.data import ActionNoise, Normaliser, PhasedContacts, make_replay_buffer
from torchrl_hdp.data.contacts import SENSING, distance_contacts
from torchrl_hdp.data.replay_buffer import rank_scratch_dir
from torchrl_hdp.eval import EnvPolicy, evaluate, test_seeds
from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.recipe.config import point_encoder
from torchrl_hdp.train import Trainer

__all__ = ["Data", "Evaluation", "family", "make_data", "make_eval", "make_loss", "make_modules",
           "make_planner", "sense_contacts", "visualise"]


def family(cfg: DictConfig) -> ModuleType:
    """The module holding what is particular to ``cfg``'s task (a config without
    ``task.name`` is a Push-T run written before the builder).

    Example:
        >>> from torchrl_hdp.recipe import compose
        >>> family(compose("can")).__name__
        'torchrl_hdp.recipe.robosuite'
    """
    from torchrl_hdp.recipe import movet, pusht, robosuite

    name = cfg.task.get("name", "pusht")
    if name == "tilt":  # imports robosuite (the demonstrator's upright threshold)
        from torchrl_hdp.recipe import tilt

        return tilt
    return pusht if name == "pusht" else movet if name == "movet" else robosuite


@dataclass
class Data:
    """The training data of a run: ``episodes`` (as trained on), the replay buffer of HDP
    tuples, the fitted normaliser, the critic's action noise (``None`` without a Critic) and
    the policy's low-dim observation size."""

    episodes: list
    replay_buffer: Any
    normaliser: Normaliser
    action_noise: ActionNoise | None
    obs_dim: int


def make_data(cfg: DictConfig) -> Data:
    """Demos (generated where missing, checked), normaliser, replay buffer and transforms.

    The buffer holds HDP tuples: phased objective contacts labelled on write
    (:class:`PhasedContacts`), min-max normalisation (and the task's extra transforms, e.g.
    the object cloud) on sample, then the critic-only action noise when a Critic trains. It is
    derived from the episodes: rebuilt from scratch in ``<out_dir>/buffer`` on every (re)start
    (under ``torchrun`` each rank's own ``<out_dir>/buffer-rank<R>``).

    Example:
        >>> from torchrl_hdp.recipe import compose
        >>> data = make_data(compose("pusht", preset="smoke"))  # doctest: +SKIP
        >>> data.replay_buffer.sample()["objective_contact"].shape  # doctest: +SKIP
        torch.Size([8, 3])
    """
    t = cfg.task
    fam = family(cfg)
    episodes, obs_dim, extra = fam.load_episodes(cfg)
    normaliser = Normaliser(n_fingers=t.n_fingers, contact_obs_dims=list(t.contact_obs_dims))
    normaliser.fit(episodes)
    labeller = PhasedContacts(T_r=t.T_r, R=t.R, tau_l=t.tau_l, tau_r=math.radians(t.tau_r_deg),
                              tau_f=t.tau_f, scheme=t.contact_scheme, quat_order="xyzw",
                              final_contact=bool(t.get("final_contact", False)))
    scratch = Path(cfg.train.out_dir) / "buffer"
    shutil.rmtree(rank_scratch_dir(scratch), ignore_errors=True)  # under torchrun: this rank's
    rb = make_replay_buffer(
        episodes, T_o=t.T_o, T_p=t.T_p, T_r=t.T_r, batch_size=cfg.train.batch_size,
        storage="memmap", scratch_dir=str(scratch), transforms=[labeller, normaliser, *extra],
        seed=cfg.train.seed, observation_keys=fam.OBSERVATION_KEYS,
    )
    noise = None
    if cfg.loss.eta > 0:  # a critic to train: its noised copy (critic-only entries, eq. 431)
        half = fam.noise_bound(cfg, normaliser)
        noise = ActionNoise(tau_n1=-half, tau_n2=half, reading=cfg.loss.noise, seed=cfg.train.seed)
        rb.append_transform(noise)
    return Data(episodes, rb, normaliser, noise, obs_dim)


def make_modules(cfg: DictConfig, obs_dim: int) -> tuple[Guider | None, Actor, Critic | None]:
    """The Guider (``None`` without objective contacts), Actor and Critic (``None`` when
    ``loss.eta = 0``) of ``cfg.model``, for ``obs_dim``-wide observations.

    Example:
        >>> from torchrl_hdp.recipe import compose
        >>> guider, actor, critic = make_modules(compose("pusht", "dp", "smoke"), 20)
        >>> guider is None, type(actor).__name__, critic is None
        (True, 'Actor', True)
    """
    t, m = cfg.task, cfg.model
    enc = point_encoder(cfg)
    pc = {}  # Push-T has no cloud; the robosuite tasks' may be off (model.point_encoder=none)
    if "point_encoder" in m:
        pc = dict(point_cloud=enc is not None, point_encoder=enc or "pointnet_hdp",
                  point_embed_dim=m.point_embed_dim)
    contact_dim = t.contact_dim if m.use_guider else 0
    guider = Guider(obs_dim, t.contact_dim, t.T_o, hidden_dims=tuple(m.guider_hidden),
                    num_diffusion_steps=m.guider_steps, sampler=_sampler(m, "guider"),
                    **pc) if m.use_guider else None
    actor = Actor(obs_dim, t.action_dim, contact_dim, t.T_o, t.T_p,
                  down_dims=tuple(m.down_dims), n_res_blocks=m.n_res_blocks,
                  num_diffusion_steps=m.actor_steps, sampler=_sampler(m, "actor"), **pc)
    critic = Critic(obs_dim, t.action_dim, contact_dim, t.T_o, t.T_r,
                    hidden_dims=tuple(m.critic_hidden), **pc) if cfg.loss.eta > 0 else None
    return guider, actor, critic


def _sampler(m: DictConfig, which: str) -> SamplerConfig:
    """``model.<which>_ddim`` as the module's sampler: DDIM over that many of its
    ``<which>_steps``, or DDPM over all of them (null; configs before the key: DDPM)."""
    n, K = m.get(f"{which}_ddim"), m[f"{which}_steps"]
    if n is None:
        return SamplerConfig()
    if n > K:
        raise ValueError(f"model.{which}_ddim={n} must be <= model.{which}_steps={K} (DDIM "
                         "visits a subset of the steps the net was trained on), or null")
    return SamplerConfig("ddim", int(n))


def make_loss(cfg: DictConfig, obs_dim: int) -> HDPLoss:
    """:class:`HDPLoss` over :func:`make_modules`' networks (``cfg.loss``).

    Example:
        >>> from torchrl_hdp.recipe import compose
        >>> loss = make_loss(compose("pusht", "dp", "smoke"), 20)
        >>> loss.guider_loss is None, loss.critic_loss is None  # Diffusion Policy: the Actor only
        (True, True)
    """
    guider, actor, critic = make_modules(cfg, obs_dim)
    return HDPLoss(guider, actor, critic, eta=cfg.loss.eta, denoising=cfg.loss.denoising,
                   gamma=cfg.loss.gamma, tau=cfg.loss.tau)


def make_planner(
    trainer: Trainer, normaliser: Normaliser, T_a: int,
    observation_keys: tuple[str, ...] = ("observation",), *,
    round_contacts: bool = True, n_fingers: int | None = None, guider_samples: int = 1,
    plan_weights: str = "fp32", plan_compile: bool = False,
) -> EnvPolicy:
    """An env-unit policy from copies of the trainer's EMA Guider and Actor.

    ``round_contacts`` / ``n_fingers`` / ``guider_samples``: the Guider→Actor hand-off of
    :class:`HDPPolicy` (``model.round_contacts``, ``task.n_fingers``, ``model.guider_samples``);
    ``plan_weights`` / ``plan_compile``: its planning speed (``model.plan_weights``,
    ``model.plan_compile``).

    Example:
        >>> policy = make_planner(trainer, normaliser, T_a=8)  # doctest: +SKIP
        >>> policy.planner.T_a  # doctest: +SKIP
        8
    """
    guider = trainer.ema_guider
    return EnvPolicy(HDPPolicy(copy.deepcopy(guider) if guider is not None else None,
                               copy.deepcopy(trainer.ema_actor), T_a=T_a,
                               round_contacts=round_contacts, n_fingers=n_fingers,
                               guider_samples=guider_samples, plan_weights=plan_weights,
                               plan_compile=plan_compile), normaliser,
                     observation_keys=observation_keys)


@dataclass
class Evaluation:
    """How a run is scored: ``run(trainer, seeds)`` (``evaluate``'s result), ``periodic`` (the
    Trainer's ``eval_fn``), ``planner(trainer)`` and the env factory."""

    run: Callable[[Trainer, list[int]], dict]
    periodic: Callable[[Trainer, int], dict[str, float]]
    planner: Callable[[Trainer], EnvPolicy]
    make_env: Callable[[int], Any]


def make_eval(cfg: DictConfig, normaliser: Normaliser) -> Evaluation:
    """The test-seed evaluation of ``cfg.eval`` (the paper's protocol: score = mean max reward,
    success rate) with the trained EMA planner; the task family's ``episode_metrics`` go into
    each seed's row and its ``metrics`` (their numbers) into each periodic evaluation's log.

    Example:
        >>> ev = make_eval(compose("pusht", preset="smoke"), normaliser)  # doctest: +SKIP
        >>> ev.run(trainer, test_seeds(2))["score"]  # doctest: +SKIP
        0.0...
    """
    t, e = cfg.task, cfg.eval
    fam = family(cfg)
    make_env, batched = fam.make_env_fn(cfg)

    def planner(trainer: Trainer) -> EnvPolicy:
        return make_planner(trainer, normaliser, t.T_a, n_fingers=t.n_fingers,
                            round_contacts=cfg.model.round_contacts,
                            guider_samples=cfg.model.guider_samples,
                            plan_weights=cfg.model.plan_weights,
                            plan_compile=cfg.model.plan_compile)

    def run(trainer: Trainer, seeds: list[int]) -> dict:
        return evaluate(planner(trainer).multistep(), make_env, seeds, T_o=t.T_o,
                        max_steps=t.max_steps, num_envs=e.num_envs, parallel=e.parallel,
                        make_batched_env=batched,
                        episode_metrics=getattr(fam, "episode_metrics", None))

    def periodic(trainer: Trainer, step: int) -> dict[str, float]:
        res = run(trainer, test_seeds(e.periodic_seeds))
        extra = fam.metrics(res["per_seed"]) if hasattr(fam, "metrics") else {}
        return {"score": res["score"], "success_rate": res["success_rate"],
                **{k: float(v) for k, v in extra.items() if v is not None}}  # logged scalars

    return Evaluation(run, periodic, planner, make_env)


def visualise(cfg: DictConfig, trainer: Trainer, evaluation: Evaluation, out: Path) -> list[Path]:
    """Training curves (PNG + .rrd) and ``eval.n_rendered`` re-rolled test episodes, drawn the
    task's way (2-D Push-T frames, 3-D robosuite scenes).

    Example:
        >>> visualise(cfg, trainer, evaluation, Path("run"))  # doctest: +SKIP
        [PosixPath('run/training_curves.png'), ...]
    """
    from torchrl_hdp.viz import log_training_curves, plot_training_curves

    log_training_curves(out / "logs", out / "training_curves.rrd")
    plot_training_curves(out / "logs", out / "training_curves.png")
    seeds = test_seeds(cfg.eval.n_rendered)
    if not seeds:  # eval.n_rendered=0: curves only
        return [out / "training_curves.png"]
    t = cfg.task
    rollouts = evaluate(evaluation.planner(trainer).multistep(), evaluation.make_env, seeds,
                        T_o=t.T_o, max_steps=t.max_steps, num_envs=len(seeds),
                        return_rollouts=True)["rollouts"]
    return [out / "training_curves.png", *family(cfg).visualise(cfg, rollouts, seeds, out)]


def sense_contacts(
    episodes: list, sensing: str, object_points, *, radius: float, margin: float,
    quat_order: str = "xyzw",
) -> list:
    """The episodes with ``in_contact`` by ``task.contact_sensing`` (``collision`` | ``distance``).

    ``collision`` keeps the simulator's flags; ``distance`` replaces them with the authors' rule
    (:func:`~torchrl_hdp.data.contacts.distance_contacts`: within ``radius + margin`` of the
    object's points). ``object_points`` is ``(M, D)``, or one cloud per episode ``(E, M, D)``.
    The files on disk are not touched.

    Example:
        >>> from tensordict import TensorDict
        >>> ep = TensorDict(fingers=torch.tensor([[[3.0, 0.0]]]), object_pose=torch.zeros(1, 3),
        ...                 in_contact=torch.zeros(1, 1, dtype=torch.bool), batch_size=[1])
        >>> out = sense_contacts([ep], "distance", np.array([[1.0, 0.0]]), radius=1.5, margin=0.6)
        >>> out[0]["in_contact"].tolist()
        [[True]]
    """
    if sensing not in SENSING:
        raise SystemExit(f"task.contact_sensing must be one of {SENSING}, got {sensing!r}")
    if sensing == "collision":
        return episodes
    points = np.asarray(object_points)
    out = []
    for k, ep in enumerate(episodes):
        cloud = points[k] if points.ndim == 3 else points
        flags = distance_contacts(ep["fingers"].numpy(), ep["object_pose"].numpy(), cloud,
                                  radius=radius, margin=margin, quat_order=quat_order)
        # a new td: the episode may be a view of the dataset's memmap files
        out.append(ep.exclude("in_contact").set("in_contact", torch.from_numpy(flags)))
    return out
