"""benchmarks/bench_planning.py: the latency table runs (tiny nets), the score table pairs per
seed, and a bad setting is named."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.bench_planning import SETTINGS, TIMED, apply_setting, scores_section
from torchrl_hdp import Actor, Guider, HDPPolicy

ROOT = Path(__file__).resolve().parents[1]


def test_latency_quick_prints_every_setting():
    env = dict(os.environ, OMP_NUM_THREADS="1", RL_WARNINGS="0")
    out = subprocess.run([sys.executable, "-m", "benchmarks.bench_planning", "--quick"],
                         env=env, capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [r for r in out.stdout.splitlines() if r.startswith("| ") and "ms" not in r
            and not r.startswith("|---")]
    assert len(rows) == len(TIMED)  # default, per-call plans and every scored setting
    for r in rows:
        cells = [c.strip() for c in r.strip("|").split("|")]
        assert float(cells[1].split()[0]) > 0 and float(cells[3]) > 0  # CPU ms, ratio
    assert "| 1.00 |" in rows[0]  # the default against itself


def test_score_table_pairs_per_seed():
    # two checkpoints x two seeds: fp16 - default = (+0.2, 0) and (0, -0.1) -> mean +0.025
    rows = [{"run": "a", "seeds": [1, 2], "default": [0.5, 0.5], "fp16": [0.7, 0.5]},
            {"run": "b", "seeds": [1, 2], "default": [0.4, 0.6], "fp16": [0.4, 0.5]}]
    md = scores_section(rows)
    line = next(r for r in md.splitlines() if "fp16" in r)
    assert "| 4 | 0.500 | 0.525 | +0.025 ±" in line and "| 1 / 2 / 1 |" in line


def test_unknown_setting_lists_the_valid_ones():
    p = HDPPolicy(Guider(4, 3, hidden_dims=(8,), num_diffusion_steps=4),
                  Actor(4, 2, 3, down_dims=(8, 16)), T_a=4)
    with pytest.raises(ValueError, match=r"unknown setting 'bf16'; valid settings: \['default'"):
        apply_setting(p, "bf16")
    assert apply_setting(p, "int8").actor.plans.weights == "int8"
    both = apply_setting(p, "actor_ddim5+fp16+guider_ddim50")
    assert (both.actor.sampler.num_inference_steps, both.guider.sampler.num_inference_steps,
            both.actor.plans.weights) == (5, 50, "fp16")
    back = apply_setting(p, "default")  # every setting sets both samplers: nothing carries over
    assert back.actor.sampler.kind == back.guider.sampler.kind == "ddpm"
    assert set(SETTINGS) >= {"default", "fp16", "int8", "guider_ddim10"}


def test_targets_pick_the_fastest_setting_of_default_quality():
    from benchmarks.bench_planning import targets_section

    def lat(**ms):
        return {"settings": {n.replace("_", "+"): {"cpu": (v, v, v)} for n, v in ms.items()}}

    # default 0.5 on four seeds; fp16 ties (+0.0), fp16+compiled loses 0.2 on every seed: its
    # paired s.e. is 0, so -0.2 lies far outside two of them and it is not default quality
    rows = [{"seeds": [1, 2, 3, 4], "default": [0.5] * 4, "fp16": [0.5, 0.6, 0.4, 0.5],
             "fp16+compiled": [0.3] * 4}]
    md = targets_section(lat(default=75.0, fp16=45.0, fp16_compiled=39.0), rows)
    first = next(r for r in md.splitlines() if r.startswith("| default-quality plan, batch 1 |"))
    assert "`plan_weights=fp16`" in first and "| 45.0 |" in first and first.endswith("| no |")
    rows[0]["fp16+compiled"] = [0.5, 0.5, 0.6, 0.4]  # now a tie: the faster one is picked
    md = targets_section(lat(default=75.0, fp16=45.0, fp16_compiled=39.0), rows)
    first, stretch = [r for r in md.splitlines() if r.startswith("| default-quality")]
    assert "| 39.0 |" in first and first.endswith("| ≤ 40 ms | yes |")
    assert stretch.endswith("| ≤ 25 ms | no |")
