"""Train and evaluate HDP on Push-T, end to end.

    python recipes/pusht.py --preset smoke|cpu|paper [section.key=value ...]

1. demonstrations: scripted expert demos in the native format (resumable);
2. replay buffer of HDP tuples: phased objective contacts labelled on write,
   min-max normalisation on sample;
3. Guider + Critic, then the Actor against the frozen Critic (the official
   order), with EMA weights, checkpoints that resume, csv logs;
4. evaluation on the paper's test seeds (max reward per episode), results in
   ``<out_dir>/eval.json``, a table on stdout and a rendered PNG.

Running the same command again resumes from ``<out_dir>/last.pt``.
"""

from __future__ import annotations

import math
import shutil
import sys
import time
from pathlib import Path

import torch
from omegaconf import DictConfig

from torchrl_hdp import Actor, Critic, Guider
from torchrl_hdp.data import (
    ActionNoise,
    Normaliser,
    PhasedContacts,
    load_meta,
    make_replay_buffer,
)
from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.envs.pusht_batched import BatchedPushTEnv
from torchrl_hdp.envs.pusht_sim import t_outline_points
from torchrl_hdp.eval import EnvPolicy, evaluate, test_seeds, write_json
from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.train import Trainer
from torchrl_hdp.viz import (
    log_pusht_rollout,
    log_training_curves,
    plot_rollout_grid,
    plot_training_curves,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402
from _common import make_planner, make_trainer, parse_cli, sense_contacts, start_run  # noqa: E402
from pusht_dataset import generate  # noqa: E402

HERE = Path(__file__).resolve().parent


def load_config(preset: str, overrides: list[str]) -> DictConfig:
    """The YAML defaults, merged with a preset and ``key=value`` overrides.

    Unknown presets and unknown keys are errors that list the valid ones.
    """
    return _common.load_config(HERE / "pusht.yaml", preset, overrides)


def make_modules(cfg: DictConfig) -> tuple[Guider | None, Actor, Critic | None]:
    t, m = cfg.task, cfg.model
    contact_dim = t.contact_dim if m.use_guider else 0
    guider = Guider(t.obs_dim, t.contact_dim, t.T_o, hidden_dims=tuple(m.guider_hidden),
                    num_diffusion_steps=m.guider_steps) if m.use_guider else None
    actor = Actor(t.obs_dim, t.action_dim, contact_dim, t.T_o, t.T_p,
                  down_dims=tuple(m.down_dims), n_res_blocks=m.n_res_blocks,
                  num_diffusion_steps=m.actor_steps)
    critic = Critic(t.obs_dim, t.action_dim, contact_dim, t.T_o, t.T_r,
                    hidden_dims=tuple(m.critic_hidden)) if cfg.loss.eta > 0 else None
    return guider, actor, critic


def make_data(cfg: DictConfig):
    t, d = cfg.task, cfg.data
    episodes = generate(d.root, d.n_demos, seed=d.seed, imperfect=d.imperfect,
                        max_steps=t.max_steps)
    check_dataset(episodes, d.root, cfg)
    episodes = sense_contacts(episodes, t.contact_sensing, t_outline_points(1.0),
                              radius=t.finger_radius, margin=t.contact_margin)
    normaliser = Normaliser(n_fingers=t.n_fingers, contact_obs_dims=list(t.contact_obs_dims))
    normaliser.fit(episodes)
    labeller = PhasedContacts(T_r=t.T_r, R=t.R, tau_l=t.tau_l, tau_r=math.radians(t.tau_r_deg),
                              tau_f=t.tau_f, scheme=t.contact_scheme)
    # the buffer is derived from the episodes: rebuilt from scratch on every (re)start
    scratch = Path(cfg.train.out_dir) / "buffer"
    shutil.rmtree(scratch, ignore_errors=True)
    rb = make_replay_buffer(
        episodes, T_o=t.T_o, T_p=t.T_p, T_r=t.T_r, batch_size=cfg.train.batch_size,
        storage="memmap", scratch_dir=str(scratch),
        transforms=[labeller, normaliser], seed=cfg.train.seed,
        observation_keys=("observation",),
    )
    # minor noise is clipped to half a finger radius, in normalised action units (eq. 431)
    half = 0.5 * t.finger_radius * float(normaliser.act_scale.mean())
    noise = None
    if cfg.loss.eta > 0:  # a critic to train: its noised copy (critic-only entries, eq. 431)
        noise = ActionNoise(tau_n1=-half, tau_n2=half, reading=cfg.loss.noise, seed=cfg.train.seed)
        rb.append_transform(noise)
    return episodes, rb, normaliser, noise


def check_dataset(episodes: list, root: str, cfg: DictConfig) -> None:
    """A dataset of another task (or other dims) is an error naming what differs."""
    meta = load_meta(root)
    if meta.get("task") != "pusht":
        raise SystemExit(f"{root}: meta.json names task {meta.get('task')!r}, expected 'pusht'")
    t = cfg.task
    want = {"observation": (t.obs_dim,), "action": (t.action_dim,),
            "fingers": (t.n_fingers, 2), "in_contact": (t.n_fingers,), "object_pose": (3,)}
    for i, ep in enumerate(episodes):
        for key, shape in want.items():
            if key not in ep.keys():
                raise SystemExit(f"{root}: episode {i} has no {key!r} (keys: {sorted(ep.keys())})")
            if tuple(ep[key].shape[1:]) != shape:
                raise SystemExit(f"{root}: episode {i} {key!r} has per-step shape "
                                 f"{tuple(ep[key].shape[1:])}, the config expects {shape}")


def make_eval(cfg: DictConfig, normaliser: Normaliser):
    t, e = cfg.task, cfg.eval

    def planner(trainer: Trainer) -> EnvPolicy:
        return make_planner(trainer, normaliser, t.T_a, n_fingers=t.n_fingers,
                            round_contacts=cfg.model.round_contacts)

    def run(trainer: Trainer, seeds: list[int]) -> dict:
        def make_env(seed: int) -> PushTEnv:
            return PushTEnv(seed=seed, max_steps=t.max_steps)

        batched = None
        if e.get("batched", True) and not e.parallel:  # one TorchRL step for all envs
            batched = lambda ss: BatchedPushTEnv(ss, max_steps=t.max_steps)  # noqa: E731
        return evaluate(planner(trainer).multistep(), make_env, seeds, T_o=t.T_o,
                        max_steps=t.max_steps, num_envs=e.num_envs, parallel=e.parallel,
                        make_batched_env=batched)

    def periodic(trainer: Trainer, step: int) -> dict[str, float]:
        res = run(trainer, test_seeds(e.periodic_seeds))
        return {"score": res["score"], "success_rate": res["success_rate"]}

    return run, periodic, planner


def visualise(cfg: DictConfig, trainer: Trainer, planner, out: Path) -> None:
    """Training curves (PNG + .rrd) and a few re-rolled test episodes (PNG grid + .rrd)."""
    t = cfg.task
    log_training_curves(out / "logs", out / "training_curves.rrd")
    plot_training_curves(out / "logs", out / "training_curves.png")
    seeds = test_seeds(cfg.eval.n_rendered)

    def make_env(seed: int) -> PushTEnv:
        return PushTEnv(seed=seed, max_steps=t.max_steps)

    rollouts = evaluate(planner(trainer).multistep(), make_env, seeds, T_o=t.T_o,
                        max_steps=t.max_steps, num_envs=len(seeds),
                        return_rollouts=True)["rollouts"]
    for i, seed in enumerate(seeds):
        log_pusht_rollout(rollouts, out / "rerun" / f"eval_seed{seed}.rrd", episode=i,
                          T_o=t.T_o, T_a=t.T_a)
    plot_rollout_grid(rollouts, out / "rollouts.png", n=len(seeds), seeds=seeds)


def main(argv: list[str] | None = None) -> dict:
    preset, overrides = parse_cli(argv, __doc__)
    cfg = load_config(preset, overrides)
    lock, state = start_run(cfg)  # refuses a busy folder or another run's checkpoint up front
    try:
        return train_and_evaluate(cfg, preset, state)
    finally:
        lock.release()


def train_and_evaluate(cfg: DictConfig, preset: str, state: dict | None) -> dict:
    """Train (or resume from ``state``, the checkpoint :func:`start_run` read) and evaluate."""
    out = Path(cfg.train.out_dir)
    torch.manual_seed(cfg.train.seed)

    t0 = time.perf_counter()
    episodes, rb, normaliser, noise = make_data(cfg)
    guider, actor, critic = make_modules(cfg)
    loss = HDPLoss(guider, actor, critic, eta=cfg.loss.eta, denoising=cfg.loss.denoising,
                   gamma=cfg.loss.gamma, tau=cfg.loss.tau)
    run_eval, periodic, planner = make_eval(cfg, normaliser)
    trainer = make_trainer(cfg, loss, rb, normaliser, noise, periodic, episodes=episodes,
                           state=state)
    trainer.fit()
    train_time = time.perf_counter() - t0

    final = run_eval(trainer, test_seeds(cfg.eval.n_seeds))
    result = {
        "preset": preset, "steps": trainer.step, "train_seconds": round(train_time, 1),
        "score": final["score"], "success_rate": final["success_rate"],
        "periodic": trainer.eval_history, "per_seed": final["per_seed"],
    }
    write_json(result, out / "eval.json")
    visualise(cfg, trainer, planner, out)
    print(f"\n| preset | steps | demos | test seeds | score (mean max reward) | success |"
          f"\n|---|---|---|---|---|---|"
          f"\n| {preset} | {trainer.step} | {len(episodes)} | {cfg.eval.n_seeds} | "
          f"{final['score']:.3f} | {final['success_rate']:.2f} |")
    print(f"results: {out / 'eval.json'}; logs: {out / 'logs'}")
    return result


if __name__ == "__main__":
    main()
