"""A tiny HDP run for tests/test_distributed.py, in one process or under ``torchrun``.

    torchrun --standalone --nproc_per_node 2 tests/ddp_worker.py train OUT
    torchrun --standalone --nproc_per_node 2 tests/ddp_worker.py long OUT

``train``: in ``OUT/ddp`` trains 4 steps (Guider + Critic), copies the checkpoint to
``OUT/ddp_step4.pt``, goes on to step 8 (Actor); in ``OUT/from1`` resumes the checkpoint
found there (written by one process) to step 8; evaluates a tiny policy on a few seeds.
Rank 0 writes what it saw to ``OUT/*.pt``. ``long``: a run of many slow steps that writes
each rank's pid (for the kill test) and resumes when run again.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import time
from pathlib import Path

import torch

from torchrl_hdp import Actor, Critic, Guider, HDPPolicy
from torchrl_hdp.data import ActionNoise, Normaliser, PhasedContacts, make_replay_buffer
from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.eval import EnvPolicy, evaluate, write_json
from torchrl_hdp.experts.pusht import PushTExpert
from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.train import TrainConfig, Trainer

EVAL_SEEDS = [5, 6, 7]


class ListLogger:
    """The scalars the trainer logs, in memory (a ``torchrl`` Logger's ``log_scalar``)."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, str, float]] = []

    def log_scalar(self, name: str, value: float, step: int | None = None) -> None:
        self.rows.append((int(step), name, float(value)))


def episodes() -> list:
    expert = PushTExpert(seed=0)
    keep = ("observation", "action", "fingers", "in_contact", "object_pose")
    return [expert.run_episode(seed=s, max_steps=30).select(*keep) for s in (0, 1)]


def build(eps, out_dir, *, steps=(4, 4), batch_size=8, ckpt_every=100, seed_init=0) -> Trainer:
    torch.manual_seed(seed_init)
    guider = Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=5)
    actor = Actor(20, 2, 3, 2, 8, down_dims=(8, 16))
    critic = Critic(20, 2, 3, 2, 4, hidden_dims=(16,))
    norm = Normaliser(n_fingers=1, contact_obs_dims=[18, 19]).fit(eps)
    rb = make_replay_buffer(
        eps, T_o=2, T_p=8, T_r=4, batch_size=batch_size, storage="tensor", seed=3,
        transforms=[PhasedContacts(T_r=4, R=10.0, tau_l=3.0, tau_r=math.radians(1), tau_f=7.5),
                    norm, ActionNoise(tau_n1=-0.02, tau_n2=0.02, seed=1)],
    )
    config = TrainConfig(seed=0, pretrain_steps=steps[0], actor_steps=steps[1],
                         batch_size=batch_size, warmup_steps=2, log_every=1,
                         ckpt_every=ckpt_every, out_dir=str(out_dir), progress=False)
    loss = HDPLoss(guider, actor, critic, eta=1e-2)
    return Trainer(loss, rb, config, normaliser=norm, logger=ListLogger())


def weights(trainer: Trainer) -> dict[str, torch.Tensor]:
    """Every trained weight, target and EMA copy, on the CPU."""
    out = {f"loss.{k}": v.detach().cpu().clone() for k, v in trainer.loss.state_dict().items()}
    for name, ema in trainer.emas.items():
        out.update({f"ema.{name}.{k}": v.detach().cpu().clone()
                    for k, v in ema.state_dict().items() if isinstance(v, torch.Tensor)})
    return out


def tiny_policy() -> EnvPolicy:
    torch.manual_seed(0)
    planner = HDPPolicy(None, Actor(20, 2, 0, down_dims=(8, 16), num_diffusion_steps=4), T_a=8)
    return EnvPolicy(planner, None)


def run_eval(num_envs: int) -> list[dict]:
    res = evaluate(tiny_policy().multistep(), lambda s: PushTEnv(seed=s, max_steps=24),
                   EVAL_SEEDS, max_steps=24, num_envs=num_envs)
    return res["per_seed"]


def train(out: Path) -> None:
    eps = episodes()
    trainer = build(eps, out / "ddp")
    trainer.maybe_resume()
    trainer.fit(stop_at=4)
    main = trainer.is_main
    if main:
        shutil.copy(out / "ddp" / "last.pt", out / "ddp_step4.pt")
    trainer.fit()
    result = {"logs": trainer.logger.rows if main else None, "weights": weights(trainer)}

    other = build(eps, out / "from1")  # a checkpoint of one process, resumed here
    assert other.maybe_resume() and other.step == 4, other.step
    other.fit()
    result["from1"] = {"logs": other.logger.rows if main else None, "weights": weights(other)}
    result["eval"] = {n: run_eval(n) for n in (1, 2)}
    write_json({"rank": trainer.dist.rank}, out / f"written_by_rank{trainer.dist.rank}.json")
    if main:
        torch.save(result, out / "ddp_result.pt")


def long(out: Path) -> None:
    trainer = build(episodes(), out / "long", steps=(40, 0), ckpt_every=2)
    pause = float(os.environ.get("DDP_WORKER_PAUSE", "0"))  # slow steps: time to kill one
    step = trainer.train_step
    trainer.train_step = lambda batch: (time.sleep(pause), step(batch))[1]
    resumed = trainer.maybe_resume()
    (out / f"pid{trainer.dist.rank}").write_text(f"{os.getpid()} {trainer.step}")
    print(f"rank {trainer.dist.rank}: {'resumed at' if resumed else 'started at'} step "
          f"{trainer.step}", flush=True)
    trainer.fit()
    print(f"rank {trainer.dist.rank}: done at step {trainer.step}", flush=True)


if __name__ == "__main__":
    torch.set_num_threads(1)
    {"train": train, "long": long}[sys.argv[1]](Path(sys.argv[2]))
