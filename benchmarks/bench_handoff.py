"""Which Guider contact to hand over? Inference-only hand-off rules on trained Push-T HDP runs.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_handoff.py RUN [RUN ...] [--modes commit20 ...]

Each ``RUN`` is a ``recipes/pusht.py`` HDP run (``config.yaml`` + ``last.pt``; EMA weights),
scored on the 50 test seeds with the same noise seeding as ``benchmarks/bench_oracle.py``, whose
``guider`` entry (in the run's kept ``analysis.json``) is the paired baseline: one fresh Guider
draw per plan, rounded and masked (the paper). The rules (none is in the paper):

* ``nearest8``: of 8 Guider samples, the one nearest to the contact of the previous plan
  (the medoid of the 8 at an episode's start): temporal consistency;
* ``flagged8``: the medoid of the flagged samples among 8 (of all 8 when none is flagged):
  never "no contact" while the Guider thinks a contact possible;
* ``hold20``: keep the previous plan's flagged contact while the agent is more than 20 px from
  it, at most 4 plans in a row, else a fresh draw;
* ``commit20``: keep the previous plan's flagged contact while the agent is more than 20 px from
  it *and* the T has not moved since that contact was adopted (the approach of one push), else a
  fresh draw.

Raw results go to ``outputs/bench_handoff/<run>.json`` (resumable: a mode already there is not
rerun); the table to ``benchmarks/results/handoff.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase

try:
    from benchmarks.common import header, md_row, paired_cells, write_result
except ImportError:  # run as a script
    from common import header, md_row, paired_cells, write_result

from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.eval import evaluate, test_seeds, write_json
from torchrl_hdp.eval.policy import EnvPolicy
from torchrl_hdp.eval.stats import paired_comparison
from torchrl_hdp.modules.policy import round_contact
from torchrl_hdp.recipe import load_policy

ROOT = Path(__file__).resolve().parents[1]
RAW = ROOT / "outputs" / "bench_handoff"
KEPT = ROOT / "benchmarks" / "results" / "study_runs"
MODES = ("nearest8", "flagged8", "hold20", "commit20")
K = 8


class HandOff(EnvPolicy):
    """An env-unit HDP planner whose Guider contact follows one of :data:`MODES`.

    Reads the contact carried from the previous plan (``objective_contact``), ``is_init``, the
    agent's and the T's pose besides the planner's inputs.
    """

    def __init__(self, base: EnvPolicy, mode: str) -> None:
        super().__init__(base.planner, base.normaliser, tuple(base.observation_keys))
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; valid: {list(MODES)}")
        self.mode = mode
        self.in_keys = [*self.in_keys, "objective_contact", "is_init", "agent_pos", "block_pose"]
        self.planner._guider_contact = self._pick  # this instance's planner only
        self._prev: torch.Tensor | None = None  # previous plan's contact, normalised
        self._init: torch.Tensor | None = None
        self._hold: torch.Tensor | None = None  # rows that keep the previous contact
        self._held: torch.Tensor | None = None  # hold20: plans held in a row
        self._pose: torch.Tensor | None = None  # commit20: the T's pose at adoption
        self.n_hold = self.n_plans = 0

    def _pick(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        p = self.planner
        batch = td.batch_size
        obs = td.select(*p.guider.in_keys).reshape(-1)
        n = obs.shape[0]
        _, raw = p.guider.sample_from(obs.expand(K, n).reshape(K * n))
        raw = raw.reshape(K, n, -1).transpose(0, 1)  # (n, K, D)
        handed = round_contact(raw, p.n_fingers)
        dist = torch.cdist(handed, handed)
        if self.mode == "flagged8":
            flag = handed[..., -1] > 0.5
            use = torch.where(flag.any(-1, keepdim=True), flag, torch.ones_like(flag))
            spread = torch.where(use.unsqueeze(1), dist, torch.full_like(dist, 1e6)).sum(-1)
            idx = torch.where(use, spread, torch.full_like(spread, 1e12)).argmin(-1)
        elif self.mode == "nearest8":
            idx = dist.sum(-1).argmin(-1)
            if self._prev is not None:
                ok = torch.isfinite(self._prev).all(-1) & ~self._init
                near = (handed - self._prev.unsqueeze(1)).norm(dim=-1).argmin(-1)
                idx = torch.where(ok, near, idx)
        else:  # hold20 / commit20: a fresh single draw unless the previous contact is held
            idx = torch.zeros(n, dtype=torch.long)
        rows = torch.arange(n)
        raw, handed = raw[rows, idx], handed[rows, idx]
        if self._hold is not None:
            handed = torch.where(self._hold.unsqueeze(-1), self._prev, handed)
        return raw.reshape(*batch, -1), handed.reshape(*batch, -1)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        prev = td.get("objective_contact", None)
        init = td.get("is_init", None)
        n = td.numel()
        self._init = init.reshape(-1) if init is not None else torch.ones(n, dtype=torch.bool)
        self._prev = None if prev is None else self.normaliser.normalise_contact(
            prev.reshape(-1, prev.shape[-1]))
        self._hold = None
        if self.mode in ("hold20", "commit20") and prev is not None:
            prev = prev.reshape(-1, 3)
            far = (td.get("agent_pos").reshape(-1, 2) - prev[:, :2]).norm(dim=-1) > 20.0
            hold = torch.isfinite(prev).all(-1) & (prev[:, 2] > 0.5) & far & ~self._init
            if self.mode == "hold20":
                held = (self._held if self._held is not None and self._held.shape == far.shape
                        else torch.zeros_like(far, dtype=torch.long))
                hold &= held < 4
                self._held = torch.where(hold, held + 1, torch.zeros_like(held))
            else:
                pose = td.get("block_pose").reshape(-1, 3)
                same = self._pose is not None and self._pose.shape == pose.shape
                rested = (((pose[:, :2] - self._pose[:, :2]).norm(dim=-1) < 1.0)
                          & ((pose[:, 2] - self._pose[:, 2]).abs() < 0.02)) if same \
                    else torch.zeros_like(hold)
                hold &= rested
                self._pose = (torch.where(hold.unsqueeze(-1), self._pose, pose) if same
                              else pose.clone())
            self._hold = hold
            self.n_hold += int(hold.sum())
        self.n_plans += n
        return super().forward(td)


def score(run: Path, modes: list[str], n_seeds: int) -> dict:
    path = RAW / f"{run.name}.json"
    out = json.loads(path.read_text()) if path.exists() else {"run": str(run)}
    seeds = test_seeds(n_seeds)
    for mode in modes:
        if mode in out:
            continue
        policy, cfg = load_policy(run)
        t = cfg["task"]
        torch.manual_seed(0)  # as bench_oracle's runs (evaluate seeds each batch of test seeds)
        actor = HandOff(policy, mode)
        t0 = time.perf_counter()
        horizon = int(t["max_steps"])
        res = evaluate(actor.multistep(), lambda s, h=horizon: PushTEnv(seed=s, max_steps=h),
                       seeds, T_o=t["T_o"], max_steps=horizon, num_envs=10)
        out[mode] = [r["score"] for r in res["per_seed"]]
        out[f"{mode}_held"] = [actor.n_hold, actor.n_plans]
        print(f"{run.name} {mode}: {res['score']:.3f} (held {actor.n_hold} of {actor.n_plans} "
              f"plans, {time.perf_counter() - t0:.0f} s)", flush=True)
        write_json(out, path)
    return out


def report() -> str:
    md = header("Hand-off rules (Push-T)")
    md += ("Inference-only rules for the contact handed to the Actor (`bench_handoff.py`'s "
           "docstring), each against the run's one fresh Guider draw (the paper; "
           "`analysis.json`'s `guider`), paired on the 50 test seeds and pooled over runs:\n\n"
           "| rule | runs | rule | one draw | rule − one draw (± s.e.) | per run | "
           "wins / ties / losses | sign p | plans held |\n" + "|---" * 9 + "|\n")
    results = [json.loads(p.read_text()) for p in sorted(RAW.glob("*.json"))]
    for mode in MODES:
        a, b, held = [], [], [0, 0]
        for r in results:
            base = KEPT / Path(r["run"]).name / "analysis.json"
            if mode not in r or not base.exists():
                continue
            a.append(r[mode])
            b.append(json.loads(base.read_text())["oracle"]["guider"])
            held = [h + x for h, x in zip(held, r.get(f"{mode}_held", [0, 0]))]
        if not a:
            continue
        c = paired_comparison(a, b)
        share = f"{held[0] / held[1]:.0%}" if held[1] else "–"
        md += md_row(mode, len(a), *paired_cells(c, per_run=True), share)
    return md


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="*", help="recipes/pusht.py HDP runs")
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    parser.add_argument("--seeds", type=int, default=50)
    args = parser.parse_args(argv)
    RAW.mkdir(parents=True, exist_ok=True)
    for run in args.runs:
        score(Path(run), args.modes, args.seeds)
    md = report()
    print(md)
    print(write_result("handoff", md))


if __name__ == "__main__":
    main()
