"""recipes/movet.py: the config (the paper's Move-T row, the three datasets), its bad-input errors,
and the smoke preset of HDP and Diffusion Policy end to end, with the demos it records.

As in the other robosuite tests, no check pins one seed's physics outcome: the demos are checked
for what holds in any successful one (stage 2 at its last step, the end-zone hold, the final
contacts), the trained smoke policies only for well-formed results.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("robosuite")
pytest.importorskip("rerun")
ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "movet.py"


def test_config_is_the_papers_move_t_row():
    """The paper's "Hyperparameters for Tasks", Move-T row (2/16/8/8, tau_l 0.002 m, tau_r 1 deg,
    tau_f 0.0075 m, R 10, Pos+6DRot+Close = 10-D) and its tasks table (800 steps, 700 points),
    the same numbers as the env's constants and the demo labeller's."""
    from torchrl_hdp.envs import movet as mt
    from torchrl_hdp.experts.collect import TASK_MAX_STEPS, contact_args
    from torchrl_hdp.recipe import compose

    cfg = compose("movet", "hdp", "paper")
    t = cfg.task
    assert (t.T_o, t.T_p, t.T_a, t.T_r) == (2, 16, 8, 8)
    assert (t.tau_l, t.tau_r_deg, t.tau_f, t.R) == (0.002, 1.0, 0.0075, 10.0)
    assert (t.max_steps, cfg.model.n_points, t.action_dim, t.action_key) == (
        800, 700, 10, "action10")
    assert t.final_contact is True and t.finger_radius == 0.015  # half the 0.03 m end-effector
    assert {k: t[k] for k in mt.HORIZONS} == mt.HORIZONS
    assert (t.tau_l, math.radians(t.tau_r_deg), t.tau_f, t.R) == pytest.approx(
        (mt.TAU_L, mt.TAU_R, mt.TAU_F, mt.REWARD_MAX))
    assert t.max_steps == mt.MAX_STEPS == TASK_MAX_STEPS["movet"]
    assert cfg.model.n_points == mt.N_POINTS
    lab = contact_args("movet")
    assert (lab["T_r"], lab["tau_l"], lab["tau_f"], lab["final_contact"]) == (
        t.T_r, t.tau_l, t.tau_f, True)
    assert lab["tau_r"] == pytest.approx(math.radians(t.tau_r_deg))


@pytest.mark.parametrize("dataset, counts", [
    ("push", {"push": 128}), ("grasp", {"grasp": 64}), ("both", {"push": 128, "grasp": 64})])
def test_datasets_are_the_papers(dataset, counts):
    """push 128, grasp 64, both = those 192 (each demo one mode, from the same folders)."""
    from torchrl_hdp.recipe import compose
    from torchrl_hdp.recipe.movet import demo_counts, mode_root

    for preset in ("cpu", "paper"):
        cfg = compose("movet", "hdp", preset, [f"data.dataset={dataset}"])
        assert demo_counts(cfg.data.dataset, cfg.data.n_demos) == counts
        assert cfg.train.out_dir.endswith(f"movet_{'cpu_' if preset == 'cpu' else ''}{dataset}")
        roots = {mode_root(cfg, m).as_posix() for m in counts}
        assert roots == {f"outputs/data/movet/{m}" for m in counts}
    assert sum(counts.values()) == {"push": 128, "grasp": 64, "both": 192}[dataset]
    # a given count: both splits it 2:1, at least one demo of each mode
    assert demo_counts("both", 2) == {"push": 1, "grasp": 1}
    assert demo_counts("both", 30) == {"push": 20, "grasp": 10}
    smoke = compose("movet", "dp", "smoke")
    assert (smoke.data.dataset, smoke.data.n_demos, smoke.data.root) == (
        "grasp", 2, "outputs/data/smoke_movet")
    assert smoke.model.use_guider is False and smoke.loss.eta == 0


def refused(argv: list[str]) -> str:
    """The message of the ``SystemExit`` the recipe's ``main(argv)`` raises (in process)."""
    from torchrl_hdp.recipe import main

    with pytest.raises(SystemExit) as err:
        main(argv, task="movet", tasks=("movet",))
    return str(err.value.code)


def test_bad_dataset_names_the_key_and_the_valid_values(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    msg = refused(["preset=smoke", "dataset=ph"])
    assert "unknown dataset 'ph'; valid datasets: ['push', 'grasp', 'both']" in msg
    assert "data.dataset" in msg
    assert "valid datasets: ['push', 'grasp', 'both']" in refused(
        ["preset=smoke", "data.dataset=pushes"])
    assert "data.dataset=both needs data.n_demos >= 2" in refused(
        ["preset=smoke", "dataset=both", "data.n_demos=1"])
    assert "unknown task 'can'; valid tasks: ['movet']" in refused(["task=can"])
    assert not (tmp_path / "outputs" / "data").exists()  # refused before any demo was made


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, str(RECIPE), *args], cwd=cwd, env=env,
                         capture_output=True, text=True, timeout=1800)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    return out


def entities(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {c.entity_path.lstrip("/") for c in RrdReader(path).stream().collect().stream()}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """HDP then Diffusion Policy at preset=smoke in one folder (DP reuses the demos)."""
    cwd = tmp_path_factory.mktemp("movet_smoke")
    hdp = run("preset=smoke", cwd=cwd)
    dp = run("preset=smoke", "method=dp", "train.out_dir=outputs/movet_smoke_dp", cwd=cwd)
    return cwd, hdp, dp


@pytest.mark.parametrize("method", ["hdp", "dp"])
def test_smoke_runs_end_to_end(smoke, method):
    cwd, hdp, dp = smoke
    out = cwd / "outputs" / ("movet_smoke_grasp" if method == "hdp" else "movet_smoke_dp")
    res = json.loads((out / "eval.json").read_text())
    steps = 20 if method == "hdp" else 10  # Diffusion Policy: no Guider + Critic steps
    assert f"| smoke | movet | grasp | {steps} | 2 | 3 |" in (hdp if method == "hdp" else dp).stdout
    assert (res["task"], res["dataset"], res["demos"], res["steps"]) == (
        "movet", "grasp", 2, steps)
    assert res["use_guider"] is (method == "hdp")
    rows = res["per_seed"]
    assert [r["seed"] for r in rows] == [100000, 100001, 100002]
    assert all(1 <= r["length"] <= 12 for r in rows)  # smoke: task.max_steps = 12
    # the Move-T numbers are the last steps' (per seed), summarised
    assert all(0.0 <= r["final_iou"] <= 1.0 for r in rows)
    assert res["final_iou"] == pytest.approx(np.mean([r["final_iou"] for r in rows]), abs=1e-6)
    assert res["stage2_rate"] == pytest.approx(np.mean([r["final_success"] for r in rows]))
    assert res["stage1_rate"] == pytest.approx(np.mean([r["final_stage1_success"] for r in rows]))
    assert res["stage2_rate"] == res["success_rate"]  # the env ends an episode at stage 2
    assert res["stage2_rate"] <= res["stage1_rate"]
    state = torch.load(out / "last.pt", weights_only=False)
    assert any("guider" in k for k in state["loss"]) is (method == "hdp")
    if method == "hdp":  # the rerun file: target, end zone, IoU and the contacts' stages
        rrd = out / "rerun" / "eval_seed100000.rrd"
        names = entities(rrd)
        for entity in ("world/target", "world/end_zone", "world/fingers", "world/object",
                       "world/plan/predicted", "metrics/iou", "metrics/stage1_success",
                       "metrics/contact_stage", "metrics/success"):
            assert entity in names, (entity, sorted(names))


def test_smoke_demos_carry_the_stage_2_final_contact(smoke):
    """The smoke run's demos (recorded on MoveTEnv without success termination) end after the
    end-zone hold, at stage 2; the recipe's replay buffer gives the steps before the last T_r
    the last recorded finger positions as their objective contact, both fingers flagged."""
    from torchrl_hdp.data import load_dataset
    from torchrl_hdp.envs.movet import END_ZONE, TAU_F
    from torchrl_hdp.experts.movet import PHASE_NAMES
    from torchrl_hdp.recipe import compose, make_data

    cwd, _, _ = smoke
    data_dir = cwd / "outputs" / "data" / "smoke_movet" / "grasp"
    meta = json.loads((data_dir / "meta.json").read_text())
    assert (meta["task"], meta["mode"], meta["imperfect"]) == ("movet", "grasp", False)
    episodes = load_dataset(data_dir)
    assert len(episodes) == 2
    cfg = compose("movet", "hdp", "smoke", [f"data.root={cwd / 'outputs/data/smoke_movet'}",
                                            f"train.out_dir={cwd / 'outputs/labels'}"])
    T_r = cfg.task.T_r
    stored = make_data(cfg).replay_buffer.storage[:]
    for k, ep in enumerate(episodes):
        n = ep.shape[0]
        assert bool(ep["success"][-1]) and float(ep["iou"][-1]) > 0.8
        assert [PHASE_NAMES[int(p)] for p in ep["expert_phase"][-T_r:]] == ["hold"] * T_r
        last = ep["fingers"][-1].numpy()
        centre = last[:, :2].mean(0)  # the grip site between the open pads: in the end zone
        assert np.abs(centre - np.array(END_ZONE[:2])).max() <= END_ZONE[2]
        # the 13-D observation's pads are the fingers (MoveTEnv's layout)
        np.testing.assert_allclose(ep["observation"][:, 7:13].numpy(),
                                   ep["fingers"].reshape(n, 6).numpy(), atol=1e-6)
        # 10-D actions: the 7-D action's position and gripper, a unit 6-D rotation
        a10, a7 = ep["action10"].numpy(), ep["action"].numpy()
        np.testing.assert_allclose(a10[:, :3], a7[:, :3], atol=1e-6)
        np.testing.assert_allclose(a10[:, -1], a7[:, -1], atol=1e-6)
        mine = stored[stored["episode"].reshape(-1) == k]
        assert mine.shape[0] == n
        contact = mine["objective_contact"][n - T_r - 1].numpy()
        assert contact[6:].tolist() == [1.0, 1.0]
        gap = np.linalg.norm(contact[:6].reshape(2, 3) - last, axis=-1)
        assert (gap < TAU_F / 2).all(), gap
