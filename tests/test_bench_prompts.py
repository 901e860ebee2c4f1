"""bench_prompts' pieces: the prompt positions by hand, fixed-start rollouts, the report."""

import json
import math
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
from benchmarks import bench_prompts as bench  # noqa: E402


def test_side_prompts_by_hand():
    # theta = 0: bar ends at x = 256 -+ 60, the finger 15 px beyond, at the bar's mid-height
    assert bench.side_prompts((0, 0, 256.0, 280.0, 0.0)) == {"left": [181.0, 295.0],
                                                             "right": [331.0, 295.0]}
    # theta = pi: local (x, y) -> (256 - x, 200 - y)
    assert bench.side_prompts((0, 0, 256.0, 200.0, math.pi)) == {"left": [181.0, 185.0],
                                                                 "right": [331.0, 185.0]}


def test_rollouts_start_from_the_fixed_state():
    from torchrl_hdp import Actor, Guider, HDPPolicy
    from torchrl_hdp.eval import EnvPolicy

    torch.manual_seed(0)
    planner = HDPPolicy(Guider(20, 3, hidden_dims=(8,), num_diffusion_steps=2),
                        Actor(20, 2, 3, down_dims=(8, 16)), T_a=8)
    state = bench.STATES["A"]
    paths = bench.rollouts(EnvPolicy(planner, None), state, [181.0, 295.0], n=3, steps=4)
    assert paths.shape == (3, 4, 2)
    assert paths[:, 0].tolist() == [list(state[:2])] * 3


def test_report_reads_the_raw_results(tmp_path, monkeypatch):
    raw = tmp_path / "raw"
    raw.mkdir()
    row = {"hit": 0.5, "closest": 8.0, "closest_median": 7.0}
    st = {"state": list(bench.STATES["A"]), "prompts": bench.side_prompts(bench.STATES["A"]),
          "rows": {"left": row, "right": row, "none→left": row, "none→right": row},
          "paths": {}}
    (raw / "control_x.json").write_text(json.dumps(
        {"policy": "HDP η=0.001", "ckpt": "c", "train_step": 7, "n": 2, "steps": 3,
         "states": {"A": st}}))
    (raw / "supervisor_x_1.json").write_text(json.dumps(
        {"policy": "HDP η=0.001", "ckpt": "c", "supervised": True, "score": 0.5,
         "success_rate": 0.0, "per_seed": [{}, {}], "prompts_per_episode": [3, 1],
         "supervisor": {"reasons": {"wall": 4}}}))
    written = {}
    monkeypatch.setattr(bench, "RAW", raw)
    monkeypatch.setattr(bench, "write_result", lambda name, md: written.setdefault(name, md))
    bench.report()
    md = written["prompts"]
    assert "| HDP η=0.001 | 7 | A | left (181.0, 295.0) | 0.50 | 8.0 | 0.50 | 8.0 |" in md
    assert "| 0.500 | 0.00 | – | 2.00, 3 | wall 4 |" in md
