"""Does a Guider trained on more demos raise the score of the same trained Actor? (Push-T)

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_guider_swap.py [--arms n400 n100 n400_24k]
    OMP_NUM_THREADS=1 python benchmarks/bench_guider_swap.py --arms n400 n100 n400_24k n400_b n100_b

For each arm a fresh Guider of the study runs' architecture and optimiser (the recipe's own
builder, loss and Trainer: AdamW, warm-up + cosine, PowerEMA; no Critic) is trained on the
phased-contact labels of the first N demos of ``outputs/data/pusht400`` (data seed 0: its first
100 are the runs' training demos, checked by content digest), in the checkpoints' normalised
space (their normaliser, checked identical across the three runs, not a refit). Its held-out
error is measured as ``study.guider_error`` does, then it replaces the Guider of each HDP run
``outputs/study/pusht_hdp_seed{0,1,2}`` and the same Actor is scored on the 50 test seeds,
paired per test seed with the run's own Guider (same torch seed). Everything is resumable:
trained Guiders (``<arm>/guider.pt``: EMA state dict + config) and scores (``*.json``) under
``outputs/bench_guider_swap/`` are kept; the table goes to ``benchmarks/results/guider_swap.md``.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from collections.abc import Mapping
from pathlib import Path

import torch
from omegaconf import OmegaConf

try:
    from benchmarks.bench_oracle import rollout_scores
    from benchmarks.common import header, md_row, paired_cells, write_result
    from benchmarks.study import KEPT, guider_error
except ImportError:  # run as a script
    from bench_oracle import rollout_scores
    from common import header, md_row, paired_cells, write_result
    from study import KEPT, guider_error

from torchrl_hdp.data.episodes import dataset_identity
from torchrl_hdp.eval import test_seeds, write_json
from torchrl_hdp.eval.stats import paired_comparison
from torchrl_hdp.recipe import (
    load_policy,
    make_data,
    make_loss,
    make_trainer,
    signature_of,
    start_run,
)
from torchrl_hdp.recipe.pusht import load_episodes
from torchrl_hdp.train import read_checkpoint
from torchrl_hdp.train.checkpoint import atomic_save

ROOT = Path(__file__).resolve().parents[1]
RUNS = [ROOT / "outputs" / "study" / f"pusht_hdp_seed{k}" for k in (0, 1, 2)]
DATA = ROOT / "outputs" / "data" / "pusht400"
OUT = ROOT / "outputs" / "bench_guider_swap"
#: arm -> (demos, Guider steps, training seed); batch 64 as the runs. Seeds 10, 11: none of the
#: runs' (0, 1, 2); the ``_b`` arms repeat an arm with another seed (the spread of one Guider)
ARMS = {"n400": (400, 12000, 10), "n100": (100, 12000, 10), "n400_24k": (400, 24000, 10),
        "n400_b": (400, 12000, 11), "n100_b": (100, 12000, 11)}
#: (label, A arms, B arms): A against B paired per run and test seed (arms pooled in order)
CONTRASTS = [("400 vs 100 demos, seed 10: n400 vs n100", ["n400"], ["n100"]),
             ("400 vs 100 demos, seed 11: n400_b vs n100_b", ["n400_b"], ["n100_b"]),
             ("400 vs 100 demos, both seeds", ["n400", "n400_b"], ["n100", "n100_b"]),
             ("24 000 vs 12 000 steps, 400 demos: n400_24k vs n400", ["n400_24k"], ["n400"])]
EVAL_SEED = 0  # torch seed before each evaluation, as bench_oracle


def shared_normaliser(states: Mapping[str, Mapping[str, torch.Tensor]]) -> dict:
    """The one normaliser state of several checkpoints (``{name: state}``), which must be
    identical: one swapped Guider then reads and writes the same contact coordinates for every
    Actor. Otherwise ``SystemExit`` naming the checkpoint and entry that differ.

    Example:
        >>> a = {"obs_scale": torch.ones(2)}
        >>> shared_normaliser({"seed0": a, "seed1": {"obs_scale": torch.ones(2)}}) is a
        True
        >>> shared_normaliser({"seed0": a, "seed1": {"obs_scale": torch.zeros(2)}})
        Traceback (most recent call last):
        SystemExit: seed1: normaliser entry 'obs_scale' differs from seed0's; train one Guider \
per run instead
    """
    (first, ref), *rest = states.items()
    for name, state in rest:
        for key in sorted(set(ref) | set(state)):
            if key not in state or key not in ref or not torch.equal(state[key], ref[key]):
                raise SystemExit(f"{name}: normaliser entry {key!r} differs from {first}'s; "
                                 f"train one Guider per run instead")
    return ref


def guider_config(run: Path, arm: str):
    """The run's config with the arm's demos and steps: the Guider alone (no Critic, no Actor
    steps), the arm's seed, in ``OUT/<arm>``."""
    n, steps, seed = ARMS[arm]
    cfg = OmegaConf.load(run / "config.yaml")
    cfg.data.root, cfg.data.n_demos = str(DATA), n
    cfg.loss.eta = 0.0  # no Critic: only the Guider's part of the pretraining phase
    cfg.train.merge_with({"seed": seed, "pretrain_steps": steps, "actor_steps": 0,
                          "eval_every": 0, "progress": False, "out_dir": str(OUT / arm)})
    return cfg


def check_training_demos(run: Path) -> int:
    """The run's training demos (content digests in its checkpoint) are the first ones of
    ``DATA``, after the same contact sensing; ``SystemExit`` otherwise. Returns their count."""
    want = read_checkpoint(run / "last.pt")["config"]["extra"]["dataset"]
    cfg = guider_config(run, "n100")
    cfg.data.n_demos = want["episodes"]
    got = dataset_identity(load_episodes(cfg)[0])
    if got["checksums"] != want["checksums"]:
        bad = [i for i, (a, b) in enumerate(zip(got["checksums"], want["checksums"])) if a != b]
        raise SystemExit(f"{DATA}: episodes {bad[:5]} differ from {run}'s training demos")
    return want["episodes"]


def train_guider(arm: str, run: Path, normaliser: dict, *, cfg=None, mix=None) -> dict:
    """``<out_dir>/guider.pt`` (trained now unless it exists; an interrupted run resumes).

    ``cfg``: another config than ``guider_config(run, arm)`` (its ``train.out_dir`` is where the
    Guider goes); ``mix``: ``mix(data)`` returns the buffer the Trainer samples instead of
    ``data.replay_buffer`` (e.g. extra pairs mixed in)."""
    cfg = guider_config(run, arm) if cfg is None else cfg
    path = Path(cfg.train.out_dir) / "guider.pt"
    if not path.exists():
        lock, state = start_run(cfg)
        try:
            torch.manual_seed(cfg.train.seed)
            data = make_data(cfg)
            # the checkpoint's map, not this data's refit (the buffer normalises on sample)
            data.normaliser.load_state_dict(normaliser)
            trainer = make_trainer(cfg, make_loss(cfg, data.obs_dim), data, None, state=state)
            if mix is not None:
                trainer.rb = mix(data)
            t0 = time.perf_counter()
            trainer.fit()
            atomic_save({"guider": trainer.ema_guider.state_dict(),
                         "config": OmegaConf.to_container(cfg, resolve=True),
                         "train_seconds": round(time.perf_counter() - t0, 1)}, path)
            print(f"{arm}: trained in {time.perf_counter() - t0:.0f} s -> {path}", flush=True)
        finally:
            lock.release()
    return torch.load(path, weights_only=False)


def score(run: Path, arm: str, saved: dict | None) -> dict:
    """``OUT/<run>__<arm>.json``: per-test-seed scores with the run's Guider (``saved`` None)
    or the arm's, and that Guider's held-out error (computed now unless the file exists)."""
    path = OUT / f"{run.name}__{arm}.json"
    if path.exists():
        return json.loads(path.read_text())
    policy, cfg = load_policy(run)
    if saved is not None:
        policy.planner.guider.load_state_dict(saved["guider"])
    seeds = test_seeds(50)
    # a swapped Guider's error is the same in every run (one normaliser, one task config)
    cached = OUT / arm / "guider_error.json"
    if saved is not None and cached.exists():
        err = json.loads(cached.read_text())
    else:  # on a copy: the measurement gives the Guider its own seeded generator
        err = guider_error(run, guider=copy.deepcopy(policy.planner.guider))
        if saved is not None:
            write_json(err, cached)
    torch.manual_seed(EVAL_SEED)
    t0 = time.perf_counter()
    scores = rollout_scores(policy.multistep(), cfg["task"], seeds)
    out = {"run": str(run), "arm": arm, "guider_error": err, "seeds": seeds, "scores": scores,
           "eval_seconds": round(time.perf_counter() - t0, 1),
           "train_seconds": saved["train_seconds"] if saved else None}
    print(f"{run.name} {arm}: {sum(scores) / len(scores):.3f}, Guider {err}", flush=True)
    write_json(out, path)
    return out


def report(arms: list[str]) -> str:
    """The markdown page from every score file present."""
    def load(run: Path, arm: str) -> dict | None:
        path = OUT / f"{run.name}__{arm}.json"
        return json.loads(path.read_text()) if path.exists() else None

    md = header("Swapped Guiders: more demos for the same Actor (Push-T)")
    md += ("Each arm's Guider (MLP 1024-512-256, 100 DDPM steps, lr 1e-3, warm-up + cosine, "
           "PowerEMA, batch 64, training seed 10; `_b`: 11) is trained on the first N demos of "
           "data seed 0 in the study checkpoints' normalised space and swapped into the HDP runs "
           "`outputs/study/pusht_hdp_seed{0,1,2}`; *own*: the run's Guider (100 demos, 12 000 "
           "steps beside the Critic). Held-out error on 1024 windows of 20 demos of data seed 1: "
           "flag accuracy, median px error of one sample and of the best of 8.\n\n"
           "| Guider | run | demos | steps | train (s, last start) | flag acc. | pos. err. (px) "
           "| best of 8 (px) | score (50 seeds) |\n" + "|---" * 9 + "|\n")
    for arm in ["own", *arms]:
        n, steps, _ = ARMS.get(arm, (100, 12000, None))
        for run in RUNS:
            r = load(run, arm)
            if r is None:
                continue
            g, secs = r["guider_error"], r["train_seconds"]
            md += (f"| {arm} | {run.name[-5:]} | {n} | {steps} | {secs if secs else ''} | "
                   f"{g['flag_acc']:.3f} | {g['pos_err_median']:.1f} | "
                   f"{g['pos_err_best_median']:.1f} | {sum(r['scores']) / 50:.3f} |\n")
    kept = [(KEPT / r.name / "analysis.json", load(r, "own")) for r in RUNS]
    kept = [(json.loads(k.read_text())["oracle"]["guider"], o["scores"]) for k, o in kept
            if k.exists() and o]
    if kept:  # the study's analysis evaluated the same way: the same numbers, up to float drift
        seed_gap = max(abs(x - y) for a, b in kept for x, y in zip(a, b))
        mean_gap = max(abs(sum(a) - sum(b)) / len(a) for a, b in kept)
        md += (f"\nThe own-Guider scores reproduce `study.py analyse`'s (bench_oracle's *Guider*) "
               f"in {len(kept)} runs: per test seed within {seed_gap:.3f}, means within "
               f"{mean_gap:.4f}.\n")
    md += ("\nSwapped − own, paired per test seed (same Actor, same torch seed):\n\n"
           "| Guider | run | pairs | own | swapped | swapped − own (± s.e.) | wins / ties / losses "
           "| sign p |\n" + "|---" * 8 + "|\n")
    for arm in arms:
        pairs = [(load(r, "own"), load(r, arm)) for r in RUNS]
        pairs = [(o, s) for o, s in pairs if o and s]
        rows = [(Path(o["run"]).name[-5:], [(o, s)]) for o, s in pairs]
        for name, ps in rows + ([("pooled", pairs)] if len(pairs) > 1 else []):
            c = paired_comparison([s["scores"] for _, s in ps], [o["scores"] for o, _ in ps])
            md += md_row(arm, name, c["n"], *paired_cells(c, means="ba"))
    rows = []
    for label, a_arms, b_arms in CONTRASTS:
        a_runs = [load(r, arm) for arm in a_arms for r in RUNS]
        b_runs = [load(r, arm) for arm in b_arms for r in RUNS]
        if all(a_runs) and all(b_runs):
            c = paired_comparison([x["scores"] for x in a_runs], [x["scores"] for x in b_runs])
            rows.append(md_row(label, c["n"], *paired_cells(c, means="ba")))
    if rows:
        md += ("\nSwapped against swapped (the same Actors and test seeds; only the Guider's demos "
               "or steps differ):\n\n| A vs B | pairs | B | A | A − B (± s.e.) | wins / ties / "
               "losses | sign p |\n" + "|---" * 7 + "|\n" + "".join(rows))
    notes = ROOT / "benchmarks" / "results" / "guider_swap_notes.md"
    return md + ("\n" + notes.read_text() if notes.exists() else "")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--arms", nargs="+", choices=list(ARMS), default=list(ARMS)[:3])
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args(argv)
    if not args.report_only:
        normaliser = shared_normaliser({str(r): read_checkpoint(r / "last.pt")["normaliser"]
                                        for r in RUNS})
        # as the checkpoints compare them (Push-T runs older than task.name lack it)
        tasks = [signature_of(OmegaConf.load(r / "config.yaml"))["task"] for r in RUNS]
        if any(t != tasks[0] for t in tasks):
            raise SystemExit(f"the runs' task sections (labels, sensing) differ: {RUNS}")
        print(f"normalisers and task configs of {len(RUNS)} runs identical", flush=True)
        from torchrl_hdp.experts.collect import pusht_demos

        pusht_demos(DATA, max(a[0] for a in ARMS.values()), seed=0, progress=False)
        for run in RUNS:
            print(f"{run}: its {check_training_demos(run)} training demos are "
                  f"{DATA.name}'s first", flush=True)
        for arm in args.arms:
            saved = train_guider(arm, RUNS[0], normaliser)
            for run in RUNS:  # the pairs' other half (once)
                score(run, "own", None)
            for run in RUNS:
                score(run, arm, saved)
    md = report(args.arms)
    print(md)
    print(write_result("guider_swap", md))


if __name__ == "__main__":
    main()
