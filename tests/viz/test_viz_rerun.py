"""Rerun recordings of a real Push-T rollout and of training curves, read back with rerun."""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("rerun")
pytest.importorskip("pymunk")

from torchrl.record.loggers import CSVLogger  # noqa: E402
from viz_helpers import N_STEPS, T_A, T_O, read_rrd, tiny_rollout  # noqa: E402

from torchrl_hdp.viz import ENTITY_PATHS, log_pusht_rollout, log_training_curves  # noqa: E402

STEP_ENTITIES = ["world/block", "world/agent", "world/trail", "world/action",
                 "metrics/reward", "metrics/coverage", "metrics/replanned"]
PLAN_ENTITIES = ["world/contact/guider", "world/contact/objective", "world/plan/predicted",
                 "world/plan/predicted/points", "world/plan/executed"]


def _rerun_cli() -> str | None:
    exe = Path(sys.executable).parent / "rerun"
    return str(exe) if exe.exists() else shutil.which("rerun")


def _verify(path: Path) -> None:
    cli = _rerun_cli()
    if cli is None:
        return
    res = subprocess.run([cli, "rrd", "verify", str(path)], capture_output=True, text=True,
                         timeout=60, env={"RERUN_ANALYTICS": "0", "PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr


def test_rollout_keeps_fresh_plans_and_carries_them():
    td = tiny_rollout()
    fresh = td["replanned"].squeeze(-1)
    # every T_a steps, all envs together (no env finished in 20 steps)
    assert fresh.nonzero()[:, 1].unique().tolist() == [0, 8, 16]
    plan, chunk = td["action_plan"], td["action_chunk"]
    assert plan.shape == (3, N_STEPS, 16, 2) and not plan.isnan().any()
    # the executed chunk is the plan's [T_o-1 : T_o-1+T_a] (Diffusion Policy's indices)
    torch.testing.assert_close(chunk, plan[:, :, T_O - 1:T_O - 1 + T_A])
    # between plans the values are carried, at a plan they may change
    for key in ("action_plan", "objective_contact", "guider_contact"):
        v = td[key]
        torch.testing.assert_close(v[:, 1:8], v[:, :1].expand_as(v[:, 1:8]))
    # the actions sent are the chunk's, one per step
    torch.testing.assert_close(td["action"][:, 3], chunk[:, 3, 3])


def test_rollout_rrd_has_entities_and_one_row_per_step(tmp_path):
    td = tiny_rollout()
    path = log_pusht_rollout(td, tmp_path / "eval" / "episode_1.rrd", episode=1, T_a=T_A)
    assert path == tmp_path / "eval" / "episode_1.rrd" and path.is_file()
    assert [p.name for p in path.parent.iterdir()] == ["episode_1.rrd"]  # no temp file left
    _verify(path)
    ents = read_rrd(path)
    expected = set(ENTITY_PATHS.values()) - {"world/prompt"}
    assert expected <= set(ents), sorted(expected - set(ents))
    assert "world/prompt" not in ents  # no prompt in this rollout
    assert ents["world/goal"]["static"] and ents["world/workspace"]["static"]
    for e in STEP_ENTITIES:
        assert sorted(ents[e]["steps"]) == list(range(N_STEPS)), e
    for e in PLAN_ENTITIES:
        assert sorted(ents[e]["steps"]) == [0, 8, 16], e
    # values are the rollout's
    agent = ents["world/agent"]["values"]["Points2D:positions"]
    np.testing.assert_allclose(agent[5], td[1, 5]["agent_pos"].reshape(1, 2).numpy(), rtol=1e-6)
    radii = ents["world/agent"]["values"]["Points2D:radii"]
    assert radii[0] == [15.0]
    rewards = ents["metrics/reward"]["values"]["Scalars:scalars"]
    np.testing.assert_allclose([rewards[t][0] for t in range(N_STEPS)],
                               td[1]["next", "reward"].squeeze(-1).numpy(), rtol=1e-6)
    predicted = ents["world/plan/predicted/points"]["values"]["Points2D:positions"]
    executed = ents["world/plan/executed"]["values"]["Points2D:positions"]
    assert len(predicted[8]) == 16 and len(executed[8]) == T_A
    np.testing.assert_allclose(executed[8], td[1, 8]["action_chunk"].numpy(), rtol=1e-6)
    trail = ents["world/trail"]["values"]["LineStrips2D:strips"]
    assert len(trail[N_STEPS - 1][0]) == N_STEPS


def test_rollout_rrd_stops_at_first_done_and_logs_prompts(tmp_path):
    td = tiny_rollout()[0]  # an unbatched [T] rollout
    td["next", "done"][6] = True
    prompt = torch.full((N_STEPS, 3), float("nan"))
    prompt[8:] = torch.tensor([300.0, 200.0, 1.0])
    td["prompt"] = prompt
    path = log_pusht_rollout(td, tmp_path / "ep.rrd")
    ents = read_rrd(path)
    assert sorted(ents["world/agent"]["steps"]) == list(range(7))
    assert "world/prompt" not in ents  # the prompt starts after the episode ended
    path = log_pusht_rollout(td, tmp_path / "ep.rrd", stop_at_done=False)
    ents = read_rrd(path)
    assert sorted(ents["world/agent"]["steps"]) == list(range(N_STEPS))
    assert sorted(ents["world/prompt"]["steps"]) == list(range(8, N_STEPS))


def test_rollout_without_planner_outputs_still_logs(tmp_path):
    from torchrl_hdp.envs.pusht import PushTEnv

    env = PushTEnv(seed=3)
    td = env.rollout(6)
    path = log_pusht_rollout(td, tmp_path / "random.rrd", block_polygons_fn=env.block_polygons)
    ents = read_rrd(path)
    assert sorted(ents["world/block"]["steps"]) == list(range(6))
    assert not any(e.startswith("world/plan") or e.startswith("world/contact") for e in ents)


def test_failed_write_keeps_the_previous_file(tmp_path):
    td = tiny_rollout()
    path = log_pusht_rollout(td, tmp_path / "ep.rrd")
    before = path.read_bytes()
    with pytest.raises(KeyError, match="block_pose"):
        log_pusht_rollout(td.exclude("block_pose"), path)
    calls = []

    def broken_polygons(pose):
        calls.append(pose)
        if len(calls) > 5:
            raise RuntimeError("boom")
        return [np.zeros((4, 2))]

    with pytest.raises(RuntimeError, match="boom"):
        log_pusht_rollout(td, path, block_polygons_fn=broken_polygons)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["ep.rrd"]


def _write_csvs(log_dir: Path) -> None:
    logger = CSVLogger(exp_name="hdp", log_dir=str(log_dir))
    for step in range(0, 50, 5):
        logger.log_scalar("loss_actor", 1.0 / (step + 1), step=step)
        logger.log_scalar("loss_critic", 2.0 / (step + 1), step=step)
    logger.log_scalar("eval/score", 0.25, step=20)
    logger.log_scalar("eval/score", 0.5, step=45)
    # a resumed run logs a step again: the last value wins
    logger.log_scalar("eval/score", 0.55, step=45)


def test_training_curves_rrd(tmp_path):
    _write_csvs(tmp_path / "logs")
    scalars = tmp_path / "logs" / "hdp" / "scalars"
    assert (scalars / "eval" / "score.csv").is_file()
    path = log_training_curves(tmp_path / "logs", tmp_path / "curves.rrd")
    _verify(path)
    ents = read_rrd(path)
    assert {"curves/loss_actor", "curves/loss_critic", "curves/eval/score"} <= set(ents)
    actor = ents["curves/loss_actor"]
    assert sorted(actor["steps"]) == list(range(0, 50, 5))
    vals = actor["values"]["Scalars:scalars"]
    np.testing.assert_allclose([vals[s][0] for s in range(0, 50, 5)],
                               [1.0 / (s + 1) for s in range(0, 50, 5)], rtol=1e-6)
    score = ents["curves/eval/score"]["values"]["Scalars:scalars"]
    assert sorted(score) == [20, 45] and score[45] == [0.55]


def test_training_curves_without_csv_raises(tmp_path):
    with pytest.raises(FileNotFoundError, match="no scalar CSV"):
        log_training_curves(tmp_path, tmp_path / "curves.rrd")
    assert not (tmp_path / "curves.rrd").exists()


def test_concurrent_recordings_do_not_mix(tmp_path):
    dirs = []
    for i in range(3):
        d = tmp_path / f"run{i}"
        d.mkdir()
        (d / f"only_{i}.csv").write_text("".join(f"{s},{i + s}\n" for s in range(20)))
        dirs.append(d)
    threads = [threading.Thread(target=log_training_curves, args=(d, d / "c.rrd")) for d in dirs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    import rerun as rr

    assert rr.get_global_data_recording() is None  # the global stream was never touched
    for i, d in enumerate(dirs):
        curves = [e for e in read_rrd(d / "c.rrd") if e.startswith("curves/")]
        assert curves == [f"curves/only_{i}"]


def test_rollout_partial_replan_after_auto_reset():
    from torchrl_hdp import Actor, Guider, HDPPolicy
    from torchrl_hdp.envs.pusht import PushTEnv
    from torchrl_hdp.eval import evaluate
    from torchrl_hdp.eval.policy import EnvPolicy

    torch.manual_seed(0)
    planner = HDPPolicy(Guider(20, 3, T_O, hidden_dims=(8,), num_diffusion_steps=2),
                        Actor(20, 2, 3, T_O, 16, down_dims=(8, 16)), T_a=T_A)
    make = {0: lambda: PushTEnv(seed=0, max_steps=5), 1: lambda: PushTEnv(seed=1)}
    td = evaluate(EnvPolicy(planner, None).multistep(), lambda s: make[s](), [0, 1],
                  max_steps=12, return_rollouts=True)["rollouts"]
    fresh = td["replanned"].squeeze(-1)
    # env 0 is truncated after 5 steps and re-plans at its reset; env 1 keeps its rhythm
    assert fresh[0].nonzero().flatten().tolist() == [0, 5, 10]
    assert fresh[1].nonzero().flatten().tolist() == [0, 8]
    oc = td["objective_contact"]
    torch.testing.assert_close(oc[1, 5], oc[1, 4])  # env 1's contact carried through env 0's plan
    torch.testing.assert_close(td["action_chunk"], td["action_plan"][:, :, T_O - 1:T_O - 1 + T_A])
