"""The Push-T recipe end to end (smoke preset) and its bad-input errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from recipe_helpers import run_recipe, smoke_checkpoint

pytest.importorskip("pymunk")
ROOT = Path(__file__).resolve().parents[1]


def run(*args, cwd, check=True):
    return run_recipe("pusht.py", *args, cwd=cwd, check=check)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("smoke")
    out = run("preset=smoke", cwd=cwd)
    return cwd, out


def test_smoke_outputs_are_well_formed(smoke):
    cwd, out = smoke
    run_dir = cwd / "outputs" / "pusht_smoke"  # relative to the working directory
    smoke_checkpoint(run_dir, out.stdout, "| smoke | 20 |")
    result = json.loads((run_dir / "eval.json").read_text())
    assert len(result["per_seed"]) == 50
    assert [r["seed"] for r in result["per_seed"]] == list(range(100000, 100050))
    assert all(0.0 <= r["score"] <= 1.0 for r in result["per_seed"])
    assert result["score"] == pytest.approx(
        sum(r["score"] for r in result["per_seed"]) / 50)
    assert (run_dir / "logs" / "hdp" / "scalars" / "loss_guider.csv").exists()
    for png in ("training_curves.png", "rollouts.png"):
        assert (run_dir / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rrd = run_dir / "rerun" / "eval_seed100000.rrd"
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify",
                             str(rrd)], capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stderr
    from rerun.chunk import RrdReader

    steps: dict[str, set] = {}
    for chunk in RrdReader(rrd).stream().collect().stream():
        batch = chunk.to_record_batch()
        col = batch.column("step").to_pylist() if "step" in batch.schema.names else []
        steps.setdefault(chunk.entity_path, set()).update(s for s in col if s is not None)
    assert {"/world/block", "/world/agent", "/world/plan/predicted"} <= set(steps)
    # the first episode of seed 100000 ran to its first done: one step per env step
    first = result["per_seed"][0]["length"]
    assert steps["/world/agent"] == set(range(first))


def test_rerun_resumes_instead_of_retraining(smoke):
    cwd, _ = smoke
    out = run("preset=smoke", cwd=cwd)
    assert "resumed from" in out.stdout and "at step 20" in out.stdout


def test_incompatible_checkpoint_is_refused(smoke):
    cwd, _ = smoke
    out = run("preset=smoke", "model.down_dims=[8,16]", cwd=cwd, check=False)
    assert out.returncode != 0
    assert "another configuration (1 keys differ: model.down_dims" in out.stderr


def test_unknown_preset_and_key(tmp_path):
    out = run("preset=fast", cwd=tmp_path, check=False)
    assert out.returncode != 0
    assert "valid presets: ['cpu', 'cpu_long', 'paper', 'smoke']" in out.stderr
    out = run("preset=smoke", "train.sed=1", cwd=tmp_path, check=False)
    assert "unknown config key 'train.sed'" in out.stderr and "'seed'" in out.stderr


def test_demos_from_before_the_reference_resets_are_refused(tmp_path):
    from tensordict import TensorDict

    from torchrl_hdp.data import write_episode

    root = tmp_path / "data"
    meta = {"task": "pusht", "data_seed": 0, "imperfect": False, "max_steps": 16}  # no "reset"
    ep = TensorDict(observation=torch.zeros(20, 20), action=torch.zeros(20, 2), batch_size=[20])
    write_episode(root, 0, ep, meta=meta)
    out = run("preset=smoke", f"data.root={root}", cwd=tmp_path, check=False)
    assert out.returncode != 0
    assert "predate the reference's seeded starts" in out.stderr and str(root) in out.stderr


def test_dataset_of_another_task_is_refused(tmp_path):
    from tensordict import TensorDict

    from torchrl_hdp.data import write_episode

    root = tmp_path / "data"
    for i in range(2):
        ep = TensorDict(observation=torch.zeros(20, 13), action=torch.zeros(20, 10),
                        batch_size=[20])
        write_episode(root, i, ep, meta={"task": "lift"})
    out = run("preset=smoke", f"data.root={root}", cwd=tmp_path, check=False)
    assert out.returncode != 0
    assert "meta.json names task='lift', this run wants 'pusht'" in out.stderr
    # a folder of Push-T-named data with other dims is refused by shape
    write_episode(root, 0, TensorDict(observation=torch.zeros(20, 13), action=torch.zeros(20, 2),
                                      batch_size=[20]), meta={"task": "pusht", "data_seed": 0,
                  "imperfect": False, "max_steps": 16, "reset": "reference"}, overwrite=True)
    out = run("preset=smoke", f"data.root={root}", "data.n_demos=1", cwd=tmp_path, check=False)
    expected = "episode 0 'observation' has per-step shape (13,), the config expects (20,)"
    assert expected in out.stderr


def test_seeds_report_follows_the_protocol(tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "pusht_seeds.py"), "--seeds", "0", "1",
         "--last", "2", "preset=smoke", "eval.n_seeds=4", "eval.n_rendered=1"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads((tmp_path / "outputs" / "pusht_smoke_summary.json").read_text())
    h = summary["histories"]
    assert len(h) == 2 and all(len(x) == 2 for x in h)  # periodic at step 20 + the final eval
    # by hand: max over checkpoints, mean of the last 2, each averaged over seeds
    assert summary["max"] == pytest.approx((max(h[0]) + max(h[1])) / 2, abs=1e-6)
    last = (sum(h[0][-2:]) / 2 + sum(h[1][-2:]) / 2) / 2
    assert summary["last"] == pytest.approx(last, abs=1e-6)
    for seed in (0, 1):
        assert (tmp_path / "outputs" / f"pusht_smoke_seed{seed}" / "last.pt").exists()


def test_config_is_the_papers_pusht_row():
    """The paper's hyper-parameter table, Push-T row: T_o/T_p/T_a/T_r 2/16/8/8, tau_l 3 px,
    tau_r 1 deg, tau_f 7.5 px, SEef 30 px (finger radius 15), R 10; 300 rollout steps."""
    from torchrl_hdp.recipe import compose

    t = compose("pusht", "hdp", "cpu").task
    assert (t.T_o, t.T_p, t.T_a, t.T_r, t.max_steps) == (2, 16, 8, 8, 300)
    assert (t.tau_l, t.tau_r_deg, t.tau_f, 2 * t.finger_radius, t.R) == (3.0, 1.0, 7.5, 30.0, 10.0)
