"""The benchmark scripts still run (tiny sizes; they write nothing in quick mode)."""

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_bench_modules_quick():
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_modules.py"),
                          "--quick"], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [line for line in out.stdout.splitlines() if line.startswith("| Push-T |")
            or line.startswith("| 3-D (Can/Square) |")]
    # 7 timed calls + a parameter, a FLOP and a weight-traffic line per task, each latency a
    # positive number
    assert len(set(rows)) == 20  # (printed as they come, then as one table)
    for row in rows:
        if "| (" not in row:
            assert float(row.split("|")[3].split()[0]) > 0


def test_bench_objectives_quick(tmp_path):
    """Tiny sizes: every table row is written and each ratio is a positive number."""
    env = dict(os.environ, OMP_NUM_THREADS="1", RL_WARNINGS="0")
    out_md = tmp_path / "objectives.md"
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_objectives.py"),
                          "--batch", "2", "--points", "8", "--repeats", "1", "--out", str(out_md),
                          "--actor-dims", "16", "32"],
                         env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    text = out_md.read_text()
    rows = [r for r in text.splitlines() if r.startswith("| 3-D") or r.startswith("| Push-T")]
    assert len(rows) == 6  # HDP/BC and the cost breakdown: 3-D at 8 and 1024 points, Push-T
    assert float(text.split("iterative/oneshot ")[1].split()[0]) > 0
    for row in rows[:3]:  # the FLOP ratio of our step can't beat the floor every exact one has
        cells = [c.strip() for c in row.strip("|").split("|")]
        flop_ratio, floor = float(cells[4].split()[0]), float(cells[5])
        assert flop_ratio >= floor >= 1.0
        assert (floor > 1.0) == row.startswith("| 3-D")


def test_bench_pointnet_quick():
    """All three training paths run and give the dense gradients (relative error < 1e-4)."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_pointnet.py"),
                          "--quick"], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = {line for line in out.stdout.splitlines() if line.startswith("| 8 × 32 |")}
    assert len(rows) == 3
    for row in rows:
        assert float(row.strip("|").split("|")[-2]) < 1e-4


def test_gpu_check_quick(tmp_path):
    """The prepared device check runs end to end at toy size on the CPU: dense gradients,
    finite losses in both training phases, a score in [0, 1], both files written."""
    import json

    env = dict(os.environ, OMP_NUM_THREADS="1", RL_WARNINGS="0")
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "gpu_check.py"), "--device",
                          "cpu", "--quick", "--out", str(tmp_path)],
                         env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads((tmp_path / "gpu_check.json").read_text())
    assert "## Short Push-T training run" in (tmp_path / "gpu_check.md").read_text()
    assert all(r["grad_err"] < 1e-4 for r in res["pointnet"]["8 × 32"].values())
    assert set(res["planning_ms"]) == {"pusht", "3d"}
    phases = res["training"]["phases"]
    assert "loss_guider" in phases["guider+critic"]["last"]
    assert "loss_actor_bc" in phases["actor"]["last"]
    assert all(math.isfinite(v) for ph in phases.values() for v in ph["last"].values())
    assert 0.0 <= res["training"]["eval_score"] <= 1.0
    # the fast-plan and compiled-step sections: the CUDA graph says why it did not run here,
    # and the compiled step starts from the eager step's loss (same weights, same seed)
    assert res["fast_planning"]["graph"].startswith("skipped")
    step = res["train_step"]
    assert math.isclose(step["compiled_first_loss"], step["eager_first_loss"], rel_tol=1e-5)


def test_count_flops_matches_hand_count():
    """Linear forward + backward: 2·m·k·n for the product, twice that for the two gradients."""
    import torch

    from benchmarks.common import count_flops

    x = torch.randn(64, 32, requires_grad=True)
    w = torch.randn(16, 32, requires_grad=True)
    assert count_flops(lambda: torch.nn.functional.linear(x, w).sum().backward()) == (
        3 * 2 * 64 * 32 * 16)
    conv = torch.nn.Conv1d(4, 8, kernel_size=3, bias=False)  # 2·C_out·C_in·k per output step
    y = torch.randn(2, 4, 10)
    with torch.no_grad():
        assert count_flops(lambda: conv(y)) == 2 * 8 * 4 * 3 * 2 * 8


def test_bench_eval_quick():
    """The evaluation benchmark runs end to end (smoke nets, 2 seeds) and prints every row."""
    env = dict(os.environ, OMP_NUM_THREADS="1", RL_WARNINGS="0")
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_eval.py"), "--quick"],
                         env=env, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [r for r in out.stdout.splitlines() if r.startswith("| Guider")]
    assert len(rows) == 4
    for r in rows:  # the latency column is a positive number of ms
        assert float(r.split("|")[5].split()[0]) > 0


def test_bench_scaling_quick():
    """The scaling benchmark runs at tiny sizes and prints the three tables."""
    env = dict(os.environ, OMP_NUM_THREADS="1", RL_WARNINGS="0")
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_scaling.py"),
                          "--quick"], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert sum(r.startswith("| Actor (") or r.startswith("| Guider (")
               for r in out.stdout.splitlines()) == 4
    assert "| 4 |" in out.stdout and "| (16, 32) |" in out.stdout


def test_targets_table_collects_rows_with_a_target_and_verdict():
    from benchmarks.run import targets_table

    text = ("| measurement | value | target | met |\n|---|---|---|---|\n"
            "| oneshot speed-up | 7.2 | ≥ 5× | yes |\n| HDP/BC | 2.2 | ≤ 1.3× | no |\n"
            "| plain row | 3 | 4 | 5 |\n")
    table = targets_table({"objectives": text})
    assert "| objectives | oneshot speed-up | ≥ 5× | yes |" in table
    assert "| objectives | HDP/BC | ≤ 1.3× | no |" in table
    assert "plain row" not in table
    assert targets_table({"x": "no tables here"}) == ""


def test_bench_profiles_quick():
    """The profile script prints one top-ops table per missed target, with positive times."""
    env = dict(os.environ, OMP_NUM_THREADS="1", RL_WARNINGS="0")
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_profiles.py"),
                          "--quick"], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.count("### ") == 3
    rows = [r for r in out.stdout.splitlines() if r.startswith("| `")]
    assert len(rows) == 24 and all(float(r.split("|")[3]) >= 0 for r in rows)


@pytest.mark.slow  # two inductor compiles, ~70 s here
def test_bench_compile_quick():
    """torch.compile'd variants run and match the plain module (tiny UNet, prints only)."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_compile.py"),
                          "--quick"], env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [r for r in out.stdout.splitlines() if r.startswith("| plain") or r.startswith(
        "| prepared")]
    assert len(rows) == 4
    for row in rows:
        assert float(row.split("|")[2].split()[0]) > 0  # a positive time
        assert float(row.split("|")[4]) < 1e-4  # same output as the plain module


@pytest.mark.slow
def test_bench_ddp_quick():
    """1 and 2 processes under torchrun: a row each, positive samples/s, nothing written."""
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_ddp.py"), "--quick"],
                         env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    rows = [r for r in out.stdout.splitlines() if r.startswith("| 1 | 1 |")
            or r.startswith("| 2 | 1 |")]
    assert len(set(rows)) == 2
    for row in set(rows):
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert float(cells[4].split()[0]) > 0 and float(cells[5].split()[0]) > 0
