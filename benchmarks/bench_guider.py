"""Does the Guider converge? Its held-out contact error against training steps, on Push-T.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_guider.py [--steps 20000] [--batch 64 256]

Trains the Guider alone (the ``cpu`` preset's network: MLP 1024-512-256, DDPM 100 steps, AdamW lr
1e-3, cosine with 500 warm-up steps over ``--steps``, PowerEMA) on the first 90 of 100 Push-T demos
and, every ``--every`` steps, samples the EMA Guider on windows of the 10 held-out demos and
compares with their phased-contact labels: flag accuracy (sample flag > 0.5 vs label) and the
position error in px where the label has a contact. Writes ``benchmarks/results/guider.md``.
The cosine runs over the whole ``--steps``: a shorter run decays earlier, so a point of this
curve is an upper bound of the error a run of that length reaches.
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import time
from pathlib import Path

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

try:
    from benchmarks.common import header, write_result
except ImportError:  # run as a script
    from common import header, write_result

from torchrl_hdp import Guider
from torchrl_hdp.data import Normaliser, PhasedContacts, load_dataset, make_replay_buffer
from torchrl_hdp.envs.pusht_sim import t_outline_points
from torchrl_hdp.objectives import GuiderLoss
from torchrl_hdp.objectives.ema import PowerEMA
from torchrl_hdp.recipe import compose
from torchrl_hdp.recipe.parts import sense_contacts
from torchrl_hdp.train import cosine_with_warmup

HERE = Path(__file__).resolve().parent


def buffers(root: str, n_train: int, n_held: int, batch: int, held_batch: int, seed: int,
            history: int | None = None, sensing: str = "collision"):
    """Training buffer, held-out batch and normaliser; ``history`` observation steps per window
    (the task's T_o by default), contacts by ``sensing`` (``collision``: the recorded flags)."""
    cfg = compose("pusht").task
    T_o = int(history or cfg.T_o)
    episodes = load_dataset(root)
    if len(episodes) < n_train + n_held:
        raise SystemExit(f"{root} holds {len(episodes)} demos, need {n_train + n_held}")
    keep = ("observation", "action", "fingers", "in_contact", "object_pose")
    episodes = [e.select(*keep) for e in episodes[: n_train + n_held]]
    if sensing != "collision":
        episodes = sense_contacts(episodes, sensing, t_outline_points(1.0),
                                  radius=cfg.finger_radius, margin=cfg.contact_margin)
    train, held = episodes[:n_train], episodes[n_train:]
    norm = Normaliser(n_fingers=1, contact_obs_dims=list(cfg.contact_obs_dims)).fit(train)

    def rb(eps, bs, s):
        labeller = PhasedContacts(T_r=cfg.T_r, R=cfg.R, tau_l=cfg.tau_l,
                                  tau_r=math.radians(cfg.tau_r_deg), tau_f=cfg.tau_f)
        return make_replay_buffer(eps, T_o=T_o, T_p=max(cfg.T_p, T_o), T_r=cfg.T_r, batch_size=bs,
                                  storage="tensor", transforms=[labeller, norm], seed=s,
                                  observation_keys=("observation",))

    return rb(train, batch, seed), rb(held, held_batch, 12345).sample(), norm


@torch.no_grad()
def held_out_error(guider: Guider, held, norm: Normaliser, k: int) -> dict[str, float]:
    """Single-sample errors, and the best of ``k`` samples (the demos are multimodal: one sample
    can be a good contact the demo did not take)."""
    gen = torch.Generator().manual_seed(0)
    guider.generator = gen
    n = held.shape[0]
    obs = held.select("observation").expand(k, n).reshape(k * n).clone()
    with set_exploration_type(ExplorationType.RANDOM):
        pred = guider(obs)["objective_contact"].reshape(k, n, 3)
    label = held["objective_contact"]
    flag_p, flag_l = pred[..., 2] > 0.5, label[:, 2] > 0.5
    # positions back in px, both read with the label's flag (where the label has a contact)
    with_flag = torch.cat([pred[..., :2], label[:, 2:].expand(k, n, 1)], -1)
    px_p = norm.normalise_contact(with_flag, inverse=True)[..., :2]
    px_l = norm.normalise_contact(label, inverse=True)[:, :2]
    err = (px_p - px_l).norm(dim=-1)[:, flag_l]  # (k, contacts)
    nan = float("nan")
    return {
        "flag_acc": float((flag_p[0] == flag_l).float().mean()),
        "pos_err_median": float(err[0].median()) if err.numel() else nan,
        "pos_err_best_median": float(err.min(0).values.median()) if err.numel() else nan,
        "contact_share": float(flag_l.float().mean()),
    }


def run(root: str, steps: int, every: int, batch: int, seed: int, held_batch: int,
        k: int, history: int | None = None, sensing: str = "collision") -> list[dict]:
    torch.manual_seed(seed)
    rb, held, norm = buffers(root, 90, 10, batch, held_batch, seed, history, sensing)
    T_o = int(held["observation"].shape[-2])
    guider = Guider(20, 3, T_o, hidden_dims=(1024, 512, 256), num_diffusion_steps=100)
    loss = GuiderLoss(guider)
    opt = torch.optim.AdamW(loss.parameters(), lr=1e-3, betas=(0.95, 0.999), weight_decay=1e-6)
    sched = cosine_with_warmup(opt, 500, steps)
    ema = PowerEMA(guider)
    rows, t0, run_loss = [], time.perf_counter(), []
    for step in range(1, steps + 1):
        out = loss(rb.sample())
        opt.zero_grad(set_to_none=True)
        out["loss_guider"].backward()
        opt.step()
        sched.step()
        ema.step()
        run_loss.append(float(out["loss_guider"].detach()))
        if step % every == 0 or step == steps:
            eval_guider = copy.deepcopy(ema.ema)
            row = {"step": step, "batch": batch, "loss": sum(run_loss) / len(run_loss),
                   "seconds": time.perf_counter() - t0,
                   **held_out_error(eval_guider, held, norm, k)}
            run_loss = []
            print({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()},
                  flush=True)
            rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", default="outputs/data/pusht")
    parser.add_argument("--steps", type=int, nargs="+", default=[16000, 8000],
                        help="steps per --batch entry")
    parser.add_argument("--every", type=int, default=1000)
    parser.add_argument("--batch", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--held-batch", type=int, default=1024)
    parser.add_argument("--k", type=int, default=8, help="samples per window for best-of-k")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--history", type=int, default=None,
                        help="observation steps the Guider sees (default: the task's T_o, 2)")
    parser.add_argument("--sensing", choices=("collision", "distance"), default="collision",
                        help="contact labels: the recorded collision flags or the distance rule")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    md = header("Guider held-out contact error against training steps (Push-T)")
    md += ("90 training demos, 10 held-out demos (1024 windows sampled once, seeded); EMA Guider, "
           f"DDPM samples per window. *flag acc.*: one sample's flag > 0.5 equals the label's; "
           f"*pos. error*: px, where the label has a contact, of one sample and the best of "
           f"{args.k} (the demos are multimodal).\n\n"
           "| batch | step | samples seen | train loss (since last row) | flag acc. | pos. error "
           f"median, 1 sample (px) | best of {args.k} (px) | time (s) |\n"
           "|---|---|---|---|---|---|---|---|\n")
    if len(args.steps) != len(args.batch):
        raise SystemExit(f"--steps needs one entry per --batch entry, got {args.steps}")
    for batch, steps in zip(args.batch, args.steps):
        for r in run(args.root, steps, args.every, batch, args.seed, args.held_batch, args.k,
                     args.history, args.sensing):
            md += (f"| {batch} | {r['step']} | {r['step'] * batch} | {r['loss']:.4f} | "
                   f"{r['flag_acc']:.3f} | {r['pos_err_median']:.1f} | "
                   f"{r['pos_err_best_median']:.1f} | {r['seconds']:.0f} |\n")
    print(md)
    if not args.no_write:
        print(write_result("guider", md))


if __name__ == "__main__":
    sys.exit(main())
