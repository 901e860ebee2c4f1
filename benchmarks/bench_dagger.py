"""Is the Push-T Guider's gap covariate shift? Its error on the policy's own states, and one
DAgger round for the Guider alone.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_dagger.py [--stage probe|collect|dagger|all]

1. **On-policy error.** Each HDP run ``outputs/study/pusht_hdp_seed{0,1,2}`` is rolled out on the
   50 test seeds with a Guider (its own, or a swapped one from ``bench_guider_swap``); at every
   plan :class:`~torchrl_hdp.eval.oracle.ContactProbe` also asks
   :class:`~torchrl_hdp.eval.oracle.PushTOracle` what it would hand over from that state,
   without using it (the oracle draws from numpy, not torch: the rollout and its scores are
   those of the plain policy). Distance (px) between the
   Guider's handed-over contact and the oracle's where the Guider flags one, and the share of
   plans where it flags one (the oracle always does). The same on the held-out demo windows of
   ``study.guider_error`` (the oracle's planner run from each window's state), beside
   ``guider_error``'s numbers against the phased labels.
2. **DAgger, Guider only.** The same probe on training seeds 5000-5059 (disjoint from the test
   seeds 100000+ and the demo seeds 0-399, 1000-1019) of each run with its own Guider records
   (normalised observation window, oracle contact as a normalised label); a fresh Guider is
   trained as ``bench_guider_swap``'s ``n100`` control (same recipe, seed 10) on the 100 demos'
   windows plus these pairs, each pair weighted as one demo window, then swapped into the three
   runs and scored on the test seeds (the probe again: its on-policy error comes with it).

Raw results (resumable: what exists is kept) under ``outputs/bench_dagger/``; the table goes to
``benchmarks/results/dagger.md``.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

try:
    from benchmarks import bench_guider_swap as swap
    from benchmarks.bench_oracle import rollout_scores
    from benchmarks.common import header, md_row, paired_cells, write_result
    from benchmarks.study import KEPT, guider_error, held_out_buffer
except ImportError:  # run as a script
    import bench_guider_swap as swap
    from bench_oracle import rollout_scores
    from common import header, md_row, paired_cells, write_result
    from study import KEPT, guider_error, held_out_buffer

from torchrl_hdp.data import Normaliser
from torchrl_hdp.eval import test_seeds, write_json
from torchrl_hdp.eval.oracle import ContactProbe, PushTOracle
from torchrl_hdp.eval.stats import paired_comparison
from torchrl_hdp.modules.policy import round_contact
from torchrl_hdp.recipe import load_policy
from torchrl_hdp.train import read_checkpoint
from torchrl_hdp.train.checkpoint import atomic_save

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "outputs" / "bench_dagger"
RUNS = swap.RUNS
#: the DAgger data's start states: none of the test seeds (100000+) or demo seeds (0-399, 1000+)
TRAIN_SEEDS = list(range(5000, 5060))
EVAL_SEED = swap.EVAL_SEED
ARMS = ("own", "n400_24k", "dagger", "n100")  # Guiders probed on the test seeds, in this order


def oracle_label(contact: torch.Tensor, normaliser: Normaliser) -> torch.Tensor:
    """The oracle's contacts ``[x, y, 1]`` (env px, ``(..., 3)``) as Guider training labels:
    the phased labels' layout (position, then flag; Push-T's one finger) in the normalised space
    the Guider trains in (the agent-position dims' min-max map; flags stay 0/1).

    Example:
        >>> norm = Normaliser(n_fingers=1, contact_obs_dims=[0, 1])
        >>> norm.load_state_dict({"obs_lo": torch.tensor([10.0, 20.0]),
        ...     "obs_scale": torch.tensor([0.01, 0.02]), "obs_shift": torch.tensor([-1.0, -1.0]),
        ...     "act_lo": torch.zeros(2), "act_scale": torch.ones(2),
        ...     "act_shift": torch.zeros(2)})
        <All keys matched successfully>
        >>> oracle_label(torch.tensor([[110.0, 70.0, 1.0]]), norm).tolist()
        [[0.0, 0.0, 1.0]]
    """
    if contact.shape[-1] != 3:
        raise ValueError(f"oracle contacts must be [x, y, 1] rows (Push-T); got shape "
                         f"{tuple(contact.shape)}")
    if not bool((contact[..., 2] == 1).all()):
        raise ValueError(f"oracle contacts must be [x, y, 1] rows (flagged); got flags "
                         f"{contact[..., 2].unique().tolist()}")
    return normaliser.normalise_contact(contact.float())


def contact_distances(guider: torch.Tensor, oracle: torch.Tensor) -> dict[str, float]:
    """Handed-over Guider contacts against oracle contacts (both ``(n, 3)`` env px, rounded
    flags): ``flag_share`` (Guider flags a contact: the oracle always does), ``px_median``
    (distance where both flag; torch's lower median, as ``guider_error``), ``n``.

    Example:
        >>> g = torch.tensor([[3.0, 4.0, 1.0], [0.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
        >>> contact_distances(g, torch.tensor([[0.0, 0.0, 1.0]] * 3))
        {'n': 3, 'flag_share': 0.6667, 'px_median': 1.0, 'px_mean': 3.0}
    """
    both = (guider[:, 2] > 0.5) & (oracle[:, 2] > 0.5)
    d = (guider[both, :2] - oracle[both, :2]).norm(dim=-1)
    nan = float("nan")
    return {"n": int(guider.shape[0]), "flag_share": round(float(both.float().mean()), 4),
            "px_median": round(float(d.median()), 2) if d.numel() else nan,
            "px_mean": round(float(d.mean()), 2) if d.numel() else nan}


def guider_weights(arm: str) -> dict | None:
    """The Guider state dict of a swapped arm (``None``: the run's own)."""
    if arm == "own":
        return None
    path = OUT / "dagger" / "guider.pt" if arm == "dagger" else swap.OUT / arm / "guider.pt"
    return torch.load(path, weights_only=False)["guider"]


def probe(run: Path, arm: str, split: str) -> dict:
    """``OUT/<run>__<arm>__<split>.json`` (and ``.pt``: the per-plan tensors): the run with the
    arm's Guider on the test seeds (``split='test'``) or ``TRAIN_SEEDS`` (``'train'``)."""
    path = OUT / f"{run.name}__{arm}__{split}.json"
    if path.exists():
        return json.loads(path.read_text())
    policy, cfg = load_policy(run)
    weights = guider_weights(arm)
    if weights is not None:
        policy.planner.guider.load_state_dict(weights)
    seeds = test_seeds(50) if split == "test" else TRAIN_SEEDS
    probe_ = ContactProbe(policy, seed=0)
    torch.manual_seed(EVAL_SEED)
    scores = rollout_scores(probe_.multistep(), cfg["task"], seeds)
    rows = probe_.stacked()
    atomic_save(rows, path.with_suffix(".pt"))
    out = {"run": str(run.relative_to(ROOT)), "arm": arm, "split": split, "seeds": seeds,
           "scores": scores, "on_policy": contact_distances(rows["guider"], rows["oracle"])}
    print(f"{run.name} {arm} {split}: {statistics.fmean(scores):.3f}, {out['on_policy']}",
          flush=True)
    write_json(out, path)
    return out


def held_out_reference(run: Path, windows: int = 1024) -> dict[str, torch.Tensor]:
    """``OUT/heldout_oracle.pt``: the held-out windows of ``study.guider_error`` (same demos,
    buffer seed and count) with the oracle's contact from each window's state, and the phased
    label (env px). One set for all runs: their normalisers and task sections are identical."""
    path = OUT / "heldout_oracle.pt"
    if path.exists():
        ref = torch.load(path, weights_only=False)
        if "agent" in ref:  # older files lack the states
            return ref
    rb, policy = held_out_buffer(run, windows)
    held = rb.sample()
    oracle = PushTOracle(policy, seed=0)
    agent = held["fingers"][:, 0].tolist()
    pose = held["object_pose"].tolist()
    ref = {"obs": held["observation"].clone(), "agent": held["fingers"][:, 0].clone(),
           "pose": held["object_pose"].clone(),
           "oracle": torch.tensor([oracle.contact(a, q) for a, q in zip(agent, pose)]),
           "label": policy.normaliser.normalise_contact(held["objective_contact"], inverse=True)}
    atomic_save(ref, path)
    return ref


def guider_samples(run: Path, arm: str, obs: torch.Tensor, k: int = 1, seed: int = 0,
                   hand_over: bool = True) -> torch.Tensor:
    """``(k, n, 3)`` env-px contacts of the arm's Guider (in ``run``) on normalised windows
    ``obs`` ``(n, T_o, obs_dim)``; generator ``seed`` as ``guider_error``. ``hand_over``: rounded
    and masked as the Actor gets them; else raw positions read as flagged (for best-of-k)."""
    from tensordict import TensorDict

    policy, _ = load_policy(run)
    weights = guider_weights(arm)
    if weights is not None:
        policy.planner.guider.load_state_dict(weights)
    guider = policy.planner.guider
    guider.generator = torch.Generator().manual_seed(seed)
    n = obs.shape[0]
    td = TensorDict(observation=obs, batch_size=[n]).expand(k, n).reshape(k * n).clone()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        raw = guider(td)["objective_contact"].reshape(k, n, -1)
    c = round_contact(raw) if hand_over else torch.cat([raw[..., :2], torch.ones_like(
        raw[..., 2:])], -1)
    return policy.normaliser.normalise_contact(c, inverse=True)


def best_of(samples: torch.Tensor, oracle: torch.Tensor) -> float:
    """Median over rows of the nearest of ``samples`` ``(k, n, 3)`` to ``oracle`` ``(n, 3)``
    (px, positions only).

    Example:
        >>> s = torch.tensor([[[0.0, 5.0, 1.0], [9.0, 0.0, 1.0]],
        ...                   [[0.0, 1.0, 1.0], [3.0, 0.0, 1.0]]])
        >>> best_of(s, torch.zeros(2, 3))   # nearest per row: 1 and 3 (lower median)
        1.0
    """
    d = (samples[..., :2] - oracle[None, :, :2]).norm(dim=-1).min(0).values
    return round(float(d.median()), 2)


def diagnostics() -> dict:
    """``OUT/diagnostics.json``: how far apart two oracle draws are on the held-out states (the
    reference's own spread), each Guider's best of 8 against the oracle there, and each Guider
    on the pooled DAgger pairs (the states the own Guiders visited on ``TRAIN_SEEDS``; the
    *dagger* Guider trained on them)."""
    path = OUT / "diagnostics.json"
    if path.exists():
        return json.loads(path.read_text())
    ref = held_out_reference(RUNS[0])
    policy, _ = load_policy(RUNS[0])
    second = PushTOracle(policy, seed=1)
    agent, pose = ref["agent"].tolist(), ref["pose"].tolist()
    oracle_b = torch.tensor([second.contact(a, q) for a, q in zip(agent, pose)])
    pairs = [torch.load(OUT / f"{r.name}__own__train.pt", weights_only=False) for r in RUNS]
    pair_obs = torch.cat([p["obs"] for p in pairs])
    pair_oracle = torch.cat([p["oracle"] for p in pairs])
    out = {"heldout_oracle_vs_oracle_seed1": contact_distances(oracle_b, ref["oracle"]),
           "guiders": {}}
    for run, arm in [(r, "own") for r in RUNS] + [(RUNS[0], a) for a in ARMS[1:]]:
        name = arm if arm != "own" else f"own {run.name[-5:]}"
        best = guider_samples(run, arm, ref["obs"], k=8, hand_over=False)
        fit = guider_samples(run, arm, pair_obs)[0]
        out["guiders"][name] = {"heldout_best8_vs_oracle": best_of(best, ref["oracle"]),
                                "dagger_pairs": contact_distances(fit, pair_oracle)}
        print(f"diagnostics {name}: {out['guiders'][name]}", flush=True)
    write_json(out, path)
    return out


def held_out_error(run: Path, arm: str) -> dict:
    """``OUT/<run>__<arm>__heldout.json``: the arm's Guider (one sample per window, generator
    seed 0 as ``guider_error``, handed over: rounded and masked) against the oracle on the
    held-out demo states, and ``guider_error``'s numbers against the phased labels."""
    path = OUT / f"{run.name}__{arm}__heldout.json"
    if path.exists():
        return json.loads(path.read_text())
    ref = held_out_reference(RUNS[0])
    handed = guider_samples(run, arm, ref["obs"])[0]
    policy, _ = load_policy(run)
    weights = guider_weights(arm)
    if weights is not None:
        policy.planner.guider.load_state_dict(weights)
    cached = KEPT / run.name / "analysis.json"
    if arm == "own" and cached.exists():
        labels = json.loads(cached.read_text())["guider"]
    elif arm != "own" and arm != "dagger" and (swap.OUT / arm / "guider_error.json").exists():
        labels = json.loads((swap.OUT / arm / "guider_error.json").read_text())
    else:
        labels = guider_error(run, guider=copy.deepcopy(policy.planner.guider))
    out = {"run": str(run.relative_to(ROOT)), "arm": arm,
           "vs_oracle": contact_distances(handed, ref["oracle"]),
           "vs_labels": labels,
           # the reference itself: how far the oracle's contact is from the demo's phased label
           "oracle_vs_label": contact_distances(ref["label"], ref["oracle"])}
    print(f"{run.name} {arm} held-out: {out}", flush=True)
    write_json(out, path)
    return out


class MixedBuffer:
    """A replay buffer's demo windows with on-policy pairs mixed in, uniformly over the union:
    each batch row is replaced, with probability ``n_pairs / (n_pairs + n_windows)``, by a
    random on-policy pair (its ``observation`` window and ``objective_contact`` label; the
    Guider's loss reads only those). Everything else is the wrapped buffer's (the Trainer
    saves its sampler state through here).

    Example:
        >>> from tensordict import TensorDict
        >>> class Demo:
        ...     def sample(self):
        ...         return TensorDict(observation=torch.zeros(1000, 2, 3),
        ...                           objective_contact=torch.zeros(1000, 3), batch_size=[1000])
        >>> mix = MixedBuffer(Demo(), torch.ones(5, 2, 3), torch.ones(5, 3), n_windows=15)
        >>> b = mix.sample()
        >>> share = float(b["objective_contact"][:, 2].mean())   # 5 / (5 + 15) expected
        >>> rows_agree = (b["observation"][:, 0, 0] == b["objective_contact"][:, 0]).all()
        >>> 0.2 < share < 0.3, bool(rows_agree)
        (True, True)
    """

    def __init__(self, rb, observation: torch.Tensor, contact: torch.Tensor, *,
                 n_windows: int, seed: int = 0) -> None:
        if observation.shape[0] != contact.shape[0] or n_windows < 1:
            raise ValueError(f"MixedBuffer: {observation.shape[0]} observation windows vs "
                             f"{contact.shape[0]} labels, n_windows={n_windows} (must match, >0)")
        self.rb, self.obs, self.contact = rb, observation, contact
        self.share = observation.shape[0] / (observation.shape[0] + n_windows)
        self.generator = torch.Generator().manual_seed(seed)

    def __getattr__(self, name: str):
        return getattr(self.__dict__["rb"], name)

    def sample(self, *args, **kwargs) -> TensorDictBase:
        batch = self.rb.sample(*args, **kwargs)
        g = self.generator
        take = torch.rand(batch.shape[0], generator=g) < self.share
        pick = torch.randint(self.obs.shape[0], (int(take.sum()),), generator=g)
        for key, src in (("observation", self.obs), ("objective_contact", self.contact)):
            value = batch.get(key).clone()
            value[take] = src[pick].to(value.dtype)
            batch.set(key, value)
        return batch


def train_dagger() -> dict:
    """``OUT/dagger/guider.pt``: the n100 control's recipe (``bench_guider_swap``, seed 10) on
    the demos plus every run's on-policy pairs from ``TRAIN_SEEDS``."""
    normaliser = swap.shared_normaliser({str(r): read_checkpoint(r / "last.pt")["normaliser"]
                                         for r in RUNS})
    norm = Normaliser(n_fingers=1, contact_obs_dims=[18, 19])
    norm.load_state_dict(normaliser)
    pairs = [torch.load((OUT / f"{r.name}__own__train.pt"), weights_only=False) for r in RUNS]
    obs = torch.cat([p["obs"] for p in pairs])
    labels = oracle_label(torch.cat([p["oracle"] for p in pairs]), norm)
    cfg = swap.guider_config(RUNS[0], "n100")
    cfg.train.out_dir = str(OUT / "dagger")

    def mix(data):
        n_windows = sum(int(e.shape[0]) for e in data.episodes)
        info = {"pairs": int(obs.shape[0]), "demo_windows": n_windows,
                "pair_share": round(obs.shape[0] / (obs.shape[0] + n_windows), 4)}
        print(f"dagger: {info}", flush=True)
        write_json(info, OUT / "dagger" / "mix.json")
        return MixedBuffer(data.replay_buffer, obs, labels, n_windows=n_windows,
                           seed=cfg.train.seed)

    return swap.train_guider("dagger", RUNS[0], normaliser, cfg=cfg, mix=mix)


def _mean(xs: list[float]) -> float:
    return statistics.fmean(xs) if xs else float("nan")


def report() -> str:
    """The markdown page from every raw result present."""
    def load(name: str) -> dict | None:
        p = OUT / name
        return json.loads(p.read_text()) if p.exists() else None

    md = header("On-policy Guider error and one DAgger round for the Guider (Push-T)")
    md += ("Runs `outputs/study/pusht_hdp_seed{0,1,2}` (cpu preset, 100 demos). *On-policy*: "
           "every plan of the run's rollouts on the 50 test seeds with that Guider "
           "(`evaluate`, 10 envs, 300 steps; envs that succeed reset and go on, so some plans "
           "are from a second episode); the oracle (`PushTOracle`'s planner, 64 candidates) is "
           "asked at the same state but not used. *Held-out demo*: the 1024 windows of "
           "`study.guider_error` (20 demos, data seed 1), the oracle run from each window's "
           "state (`PushTSim` set to it). px: median distance between the Guider's handed-over "
           "contact and the oracle's where the Guider flags one; flag: share of plans the Guider "
           "flags (the oracle always flags 1). *vs labels*: `guider_error` against the phased "
           "labels (flag accuracy, median px of one sample).\n\n"
           "| Guider | run | on-policy plans | on-policy px | on-policy flag | held-out px vs "
           "oracle | held-out flag | vs labels: flag acc. | vs labels: px | score (50) |\n"
           + "|---" * 10 + "|\n")
    for arm in ARMS:
        for run in RUNS:
            t, h = load(f"{run.name}__{arm}__test.json"), load(f"{run.name}__{arm}__heldout.json")
            if t is None and h is None:
                continue
            op = t["on_policy"] if t else {}
            vo = h["vs_oracle"] if h else {}
            vl = h["vs_labels"] if h else {}
            md += (f"| {arm} | {run.name[-5:]} | {op.get('n', '')} | {op.get('px_median', '')} | "
                   f"{op.get('flag_share', '')} | {vo.get('px_median', '')} | "
                   f"{vo.get('flag_share', '')} | {vl.get('flag_acc', float('nan')):.3f} | "
                   f"{vl.get('pos_err_median', float('nan')):.1f} | "
                   f"{_mean(t['scores']) if t else float('nan'):.3f} |\n")
    h = load(f"{RUNS[0].name}__own__heldout.json")
    if h:
        r = h["oracle_vs_label"]
        md += (f"\nThe reference itself on the held-out windows: the oracle's contact is "
               f"{r['px_median']} px (median; mean {r['px_mean']}) from the phased label where "
               f"the label flags a contact ({r['flag_share']:.3f} of windows).\n")
    own = [(load(f"{r.name}__own__test.json"), json.loads((swap.OUT / f"{r.name}__own.json")
                                                           .read_text())) for r in RUNS]
    own = [(a, b) for a, b in own if a]
    if own:
        gap = max(abs(x - y) for a, b in own for x, y in zip(a["scores"], b["scores"]))
        md += (f"\nWith the probe, the own-Guider scores match `bench_guider_swap`'s *own* in "
               f"{len(own)} runs to within {gap:.3f} per test seed (the oracle does not touch "
               f"the policy's random stream).\n")
    train = [load(f"{r.name}__own__train.json") for r in RUNS]
    train = [t for t in train if t]
    if train:
        md += (f"\nDAgger data: each run with its own Guider on training seeds "
               f"{TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]} ({len(train)} runs): "
               f"{sum(t['on_policy']['n'] for t in train)} plans, score "
               f"{_mean([_mean(t['scores']) for t in train]):.3f}, on-policy px "
               f"{', '.join(str(t['on_policy']['px_median']) for t in train)}.\n")
    saved = OUT / "dagger" / "guider.pt"
    if saved.exists():
        s = torch.load(saved, weights_only=False)
        m = load("dagger/mix.json") or {}
        md += (f"The *dagger* Guider: `n100`'s recipe (seed 10, 12 000 steps, batch 64; the same "
               f"demo batches) on the 100 demos' windows plus those pairs (oracle contact as a "
               f"normalised label, flag 1), each pair weighted as one demo window: "
               f"{m.get('pairs')} pairs, {m.get('demo_windows')} demo windows, so "
               f"{m.get('pair_share')} of each batch's rows on average; trained in "
               f"{s['train_seconds']} s.\n")
    md += ("\nPaired per test seed (same Actor, same torch stream; 50 seeds per run):\n\n"
           "| A vs B | run | pairs | B | A | A − B (± s.e.) | wins / ties / losses | sign p |\n"
           + "|---" * 8 + "|\n")
    for a_arm, b_arm in (("dagger", "own"), ("dagger", "n100"), ("n400_24k", "own")):
        pairs = []
        for r in RUNS:
            a = load(f"{r.name}__{a_arm}__test.json")
            bp = swap.OUT / f"{r.name}__{b_arm}.json"
            b = json.loads(bp.read_text()) if bp.exists() else None
            if a and b:
                pairs.append((r.name[-5:], a["scores"], b["scores"]))
        groups = [(n, [(a, b)]) for n, a, b in pairs]
        groups += [("pooled", [(a, b) for _, a, b in pairs])] if len(pairs) > 1 else []
        for name, ps in groups:
            c = paired_comparison([a for a, _ in ps], [b for _, b in ps])
            md += md_row(f"{a_arm} vs {b_arm}", name, c["n"], *paired_cells(c, means="ba"))
    d = load("diagnostics.json")
    if d:
        r = d["heldout_oracle_vs_oracle_seed1"]
        md += (f"\nDiagnostics (`--stage diagnose`). Two oracle draws (numpy seeds 0 and 1) from "
               f"the same held-out states are {r['px_median']} px apart (median; mean "
               f"{r['px_mean']}): the reference's own spread. Per Guider: the nearest of 8 "
               f"samples to the oracle on the held-out windows (median px), and one handed-over "
               f"sample against the oracle on the {TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]} pairs (the "
               f"states the own Guiders visited; *dagger* was trained on them):\n\n"
               "| Guider | held-out best of 8 vs oracle (px) | DAgger pairs: px | flag | "
               "pairs |\n|---|---|---|---|---|\n")
        for name, g in d["guiders"].items():
            p = g["dagger_pairs"]
            md += (f"| {name} | {g['heldout_best8_vs_oracle']} | {p['px_median']} | "
                   f"{p['flag_share']} | {p['n']} |\n")
    notes = ROOT / "benchmarks" / "results" / "dagger_notes.md"
    return md + ("\n" + notes.read_text() if notes.exists() else "")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--stage", default="all",
                        choices=["probe", "collect", "dagger", "diagnose", "all", "report"])
    args = parser.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    s = args.stage
    if s in ("probe", "all"):  # item 1: own and the 24k-step Guider
        for arm in ("own", "n400_24k"):
            for run in RUNS:
                held_out_error(run, arm)
                probe(run, arm, "test")
    if s in ("collect", "all"):  # item 2's data: training seeds only
        for run in RUNS:
            probe(run, "own", "train")
    if s in ("diagnose", "all"):
        diagnostics()
    if s in ("dagger", "all"):
        train_dagger()
        for run in RUNS:
            held_out_error(run, "dagger")
            probe(run, "dagger", "test")
        for run in RUNS:  # the control's on-policy error, last (it has its scores already)
            held_out_error(run, "n100")
            probe(run, "n100", "test")
    md = report()
    print(md)
    print(write_result("dagger", md))


if __name__ == "__main__":
    main()
