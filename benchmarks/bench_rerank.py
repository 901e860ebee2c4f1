"""Can a learnt score choose among the Guider's draws? A contact re-ranker on Push-T.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_rerank.py [RUN ...] [--k 8] [--seeds 50]

The oracle's contact is worth +0.15 over one Guider draw, and handing over the one of 8 draws
nearest the oracle's +0.06 (``oracle_choice.md``): the draws hold better contacts than the one
the Guider happens to give. This tries to find them without the oracle. For each trained HDP run
(default: the study's ``outputs/study/pusht_hdp_seed{0,1,2}``) a small MLP ``D(o, c)`` is trained
on the run's 100 training demos to rank the demo's phased-contact label above ``k`` draws of the
run's own Guider at the same observation window (a softmax over the k + 1 candidates, cross-
entropy on the label: a density-ratio estimate of demos over Guider), on the windows whose label
is a contact (flag 1) and among the flagged candidates. At every plan the policy then draws k
contacts and hands over the flagged one ``D`` scores highest (draw 0 where none is flagged).
Measured: on 1024 held-out windows (20 demos, data seed 1), the chosen draw's distance to
the label against one draw, the nearest of k and the medoid; on the 50 test seeds, the score
paired with one draw (same call, same torch seed). Raw results in ``outputs/bench_rerank/``, the
table in ``benchmarks/results/rerank.md``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

try:
    from benchmarks.bench_oracle import rollout_scores
    from benchmarks.common import header, md_row, paired_diff, raw_results, write_result
    from benchmarks.study import held_out_buffer
except ImportError:  # run as a script
    from bench_oracle import rollout_scores
    from common import header, md_row, paired_diff, raw_results, write_result
    from study import held_out_buffer

from torchrl_hdp.eval import EnvPolicy, test_seeds, write_json
from torchrl_hdp.eval.stats import paired_comparison
from torchrl_hdp.modules.policy import ChunkExecutor
from torchrl_hdp.recipe import load_policy
from torchrl_hdp.train.checkpoint import atomic_save

ROOT = Path(__file__).resolve().parents[1]
RUNS = [ROOT / "outputs" / "study" / f"pusht_hdp_seed{k}" for k in (0, 1, 2)]
#: the runs' training demos: the first 100 of pusht400 (data seed 0; bench_guider_swap checks it)
TRAIN = {"root": ROOT / "outputs" / "data" / "pusht400", "n": 100, "data_seed": 0}
OUT = ROOT / "outputs" / "bench_rerank"


class ContactScore(nn.Module):
    """``D(o, c)``: a score for contact ``c`` (normalised, handed-over form) at the normalised
    observation window ``o``; higher = more like the demonstrator's.

    Example:
        >>> d = ContactScore(2 * 20, 3)
        >>> d(torch.zeros(4, 2, 20), torch.zeros(4, 8, 3)).shape   # one score per candidate
        torch.Size([4, 8])
    """

    def __init__(self, obs_flat: int, contact_dim: int, hidden: tuple[int, ...] = (256, 256)):
        super().__init__()
        layers, width = [], obs_flat + contact_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.Mish()]
            width = h
        self.net = nn.Sequential(*layers, nn.Linear(width, 1))

    def forward(self, obs: torch.Tensor, contacts: torch.Tensor) -> torch.Tensor:
        o = obs.flatten(1)[:, None].expand(-1, contacts.shape[1], -1)
        return self.net(torch.cat([o, contacts], -1)).squeeze(-1)


def windows_with_draws(run: Path, demos: dict, n: int, k: int, seed: int) -> dict:
    """``n`` windows of ``demos`` (normalised obs, normalised label) and ``k`` handed-over draws
    of the run's Guider at each (normalised), generator ``seed``."""
    rb, policy = held_out_buffer(run, n, demos)
    batch = rb.sample()
    obs, label = batch["observation"], batch["objective_contact"]
    guider = policy.planner.guider
    guider.generator = torch.Generator().manual_seed(seed)
    plain = EnvPolicy(policy.planner, None)  # the windows are normalised already
    with torch.no_grad():
        _, draws = plain.guider_draws(TensorDict(observation=obs, batch_size=[n]), k)
    return {"obs": obs, "label": label, "draws": draws}


def flagged_scores(score: ContactScore, obs: torch.Tensor, contacts: torch.Tensor) -> torch.Tensor:
    """``D``'s scores with unflagged candidates (Push-T's flag, index 2) pushed to -1e9."""
    s = score(obs, contacts)
    return torch.where(contacts[..., 2] > 0.5, s, torch.full_like(s, -1e9))


def train_score(data: dict, steps: int = 10000, batch: int = 256, seed: int = 0) -> ContactScore:
    """Fit ``D`` so that the label wins the softmax over {label, flagged draws} (cross-entropy),
    on the windows whose label is flagged."""
    torch.manual_seed(seed)
    keep = data["label"][:, 2] > 0.5
    obs, label, draws = data["obs"][keep], data["label"][keep], data["draws"][keep]
    score = ContactScore(obs[0].numel(), label.shape[-1])
    opt = torch.optim.AdamW(score.parameters(), lr=1e-3, weight_decay=1e-4)
    target = torch.zeros(batch, dtype=torch.long)
    for _ in range(steps):
        idx = torch.randint(0, obs.shape[0], (batch,))
        cand = torch.cat([label[idx, None], draws[idx]], 1)
        loss = nn.functional.cross_entropy(flagged_scores(score, obs[idx], cand), target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return score.eval()


def offline(score: ContactScore, data: dict, normaliser) -> dict:
    """Median px distance to the label (windows with a flagged label) of: draw 0, the medoid,
    D's choice, the nearest draw."""
    keep = data["label"][:, 2] > 0.5
    draws, obs = data["draws"][keep], data["obs"][keep]
    env = normaliser.normalise_contact(draws, inverse=True)  # (n, k, 3)
    lab = normaliser.normalise_contact(data["label"][keep], inverse=True)
    gap = (env[..., :2] - lab[:, None, :2]).norm(dim=-1)
    with torch.no_grad():
        pick = flagged_scores(score, obs, draws).argmax(-1)
    medoid = torch.cdist(draws, draws).sum(-1).argmin(-1)
    rows = torch.arange(gap.shape[0])
    return {name: round(float(g.median()), 1) for name, g in (
        ("one draw", gap[:, 0]), ("medoid", gap[rows, medoid]), ("scored", gap[rows, pick]),
        ("nearest", gap.min(-1).values))}


class Reranked(TensorDictModuleBase):
    """The policy with, at each plan, the highest-scoring of ``k`` Guider draws handed over
    (as its ``prompt``, env units)."""

    def __init__(self, policy: EnvPolicy, score: ContactScore, k: int) -> None:
        super().__init__()
        self.policy, self.score, self.k = policy, score, k
        self.in_keys = [key for key in policy.in_keys if key != policy.planner.prompt_key]
        self.out_keys = list(policy.out_keys)
        self.T_a = policy.T_a

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs, draws = self.policy.guider_draws(tensordict, self.k)
        with torch.no_grad():
            pick = flagged_scores(self.score, obs, draws).argmax(-1)  # none flagged: draw 0
        chosen = draws[torch.arange(draws.shape[0]), pick]
        norm = self.policy.normaliser
        prompt = norm.normalise_contact(chosen, inverse=True) if norm is not None else chosen
        tensordict.set(self.policy.planner.prompt_key,
                       prompt.reshape(*tensordict.batch_size, -1))
        return self.policy(tensordict)

    def multistep(self) -> ChunkExecutor:
        return ChunkExecutor(self, n_steps=self.T_a, action_keys=["action"],
                             chunk_keys=[self.policy.planner.chunk_key])


def run_one(run: Path, k: int, n_seeds: int, n_train: int) -> dict:
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{run.name}_k{k}.json"
    t0 = time.perf_counter()
    train = windows_with_draws(run, TRAIN, n_train, k, seed=1)
    held = windows_with_draws(run, None, 1024, k, seed=2)
    score = train_score(train)
    atomic_save(score.state_dict(), OUT / f"{run.name}_k{k}_score.pt")
    policy, cfg = load_policy(run)
    out = {"run": str(run), "k": k, "train_windows": n_train,
           "offline_train": offline(score, train, policy.normaliser),
           "offline_held_out": offline(score, held, policy.normaliser),
           "fit_seconds": round(time.perf_counter() - t0, 1)}
    print(run.name, out["offline_train"], out["offline_held_out"], flush=True)
    seeds = test_seeds(n_seeds)
    out["seeds"] = seeds
    for name in ("guider", "scored"):
        torch.manual_seed(0)
        actor = policy.multistep() if name == "guider" else Reranked(policy, score, k).multistep()
        with torch.no_grad():
            out[name] = rollout_scores(actor, cfg["task"], seeds)
        print(run.name, name, sum(out[name]) / len(seeds), flush=True)
    write_json(out, path)
    return out


def report() -> str:
    rows = raw_results(OUT)
    md = header("A learnt re-ranker of the Guider's draws (Push-T)")
    md += ("`D(o, c)` (MLP 256-256 over the normalised observation window and contact) trained "
           "on each run's 100 training demos (4096 windows, those with a flagged label) to rank "
           "the phased-contact label above the flagged ones of k draws of the run's own Guider; "
           "at each plan the highest-scoring flagged draw of k is handed over. Offline (windows "
           "with a flagged label): median px from the label of one draw / the medoid / D's "
           "choice / the nearest draw, on 1024 held-out windows (20 demos, data seed 1) and on "
           "the training windows. Online: 50 test seeds, paired with one draw.\n\n"
           "| run | k | held-out px: one / medoid / scored / nearest | training px: one / scored "
           "| one draw | scored | scored − one draw (± s.e., sign p) |\n"
           "|---|---|---|---|---|---|---|\n")
    for r in rows:
        h, t = r["offline_held_out"], r["offline_train"]
        c = paired_comparison([r["scored"]], [r["guider"]])
        md += md_row(Path(r["run"]).name, r["k"],
                     f"{h['one draw']} / {h['medoid']} / {h['scored']} / {h['nearest']}",
                     f"{t['one draw']} / {t['scored']}", f"{c['mean_b']:.3f}",
                     f"{c['mean_a']:.3f}", paired_diff(c, p=True))
    if len(rows) > 1:
        c = paired_comparison([r["scored"] for r in rows], [r["guider"] for r in rows])
        md += md_row(f"pooled ({len(rows)} runs)", "", "", "", f"{c['mean_b']:.3f}",
                     f"{c['mean_a']:.3f}", paired_diff(c, p=True))
    return md


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="*", type=Path, default=RUNS)
    parser.add_argument("--k", type=int, default=8)
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--train-windows", type=int, default=4096)
    args = parser.parse_args(argv)
    for run in args.runs:
        run_one(run, args.k, args.seeds, args.train_windows)
    md = report()
    print(md)
    print(write_result("rerank", md))


if __name__ == "__main__":
    main()
