"""3-D rerun recordings of robosuite rollouts, written and read back with rerun's own reader."""

from __future__ import annotations

import doctest
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("rerun")

from tensordict import TensorDict  # noqa: E402

from torchrl_hdp.viz import log_robosuite_rollout, rerun_3d  # noqa: E402

T, T_O, T_P, T_A, N = 20, 2, 16, 8, 50


def _rollout() -> TensorDict:
    """A [2, T] rollout with RobosuiteEnv's keys and the planner's outputs (ChunkExecutor's)."""
    g = torch.Generator().manual_seed(0)
    plan = torch.rand(2, T, T_P, 10, generator=g)
    replanned = torch.zeros(2, T, 1, dtype=torch.bool)
    replanned[:, ::T_A] = True
    for t in range(T):  # plans are carried between re-plans, as ChunkExecutor writes them
        plan[:, t] = plan[:, t - t % T_A]
    contact = torch.rand(2, T, 8, generator=g)
    contact[..., 6:] = torch.tensor([1.0, 0.0])  # only the first finger should be drawn
    done = torch.zeros(2, T, 1, dtype=torch.bool)
    done[1, 12] = True
    return TensorDict({
        "fingers": torch.rand(2, T, 2, 3, generator=g),
        "eef_pose": torch.rand(2, T, 7, generator=g),
        "object_pose": torch.tensor([0.0, 0, 0.8, 0, 0, 0, 1]).expand(2, T, 7).clone(),
        "point_cloud": torch.rand(2, T, T_O, N, 3, generator=g),
        "in_contact": torch.rand(2, T, 2, generator=g) > 0.5,
        "action": plan[:, :, T_O - 1],
        "action_plan": plan,
        "objective_contact": contact,
        "guider_contact": contact.clone(),
        "replanned": replanned,
        "next": {"reward": torch.zeros(2, T, 1), "done": done,
                 "success": done.clone()},
    }, batch_size=[2, T])


def _read(path: Path) -> dict[str, dict]:
    from rerun.chunk import RrdReader

    out: dict[str, dict] = {}
    for chunk in RrdReader(path).stream().collect().stream():
        entry = out.setdefault(chunk.entity_path.lstrip("/"), {"rows": {}})
        batch = chunk.to_record_batch()
        names = batch.schema.names
        steps = batch.column("step").to_pylist() if "step" in names else [None] * batch.num_rows
        for name in names:
            if ":" in name:
                for s, v in zip(steps, batch.column(name).to_pylist()):
                    entry["rows"].setdefault(name, {})[s] = v
    return out


def _verify(path: Path) -> None:
    exe = Path(sys.executable).parent / "rerun"
    cli = str(exe) if exe.exists() else shutil.which("rerun")
    if cli is None:
        return
    res = subprocess.run([cli, "rrd", "verify", str(path)], capture_output=True, text=True,
                         timeout=60, env={"RERUN_ANALYTICS": "0", "PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr


def test_rollout_rrd_entities_steps_and_values(tmp_path):
    td = _rollout()
    path = log_robosuite_rollout(td, tmp_path / "ep0.rrd", episode=0, T_o=T_O, T_a=T_A,
                                 max_points=20)
    _verify(path)
    rec = _read(path)
    for name in ("object", "object_frame", "fingers", "eef", "trail", "action",
                 "guider_contact", "objective_contact", "plan_predicted", "plan_executed",
                 "success", "in_contact", "replanned"):
        assert rerun_3d.ENTITY_PATHS_3D[name] in rec, name
    # one row per env step (episode 0 never finishes)
    fingers = rec["world/fingers"]["rows"]["Points3D:positions"]
    assert sorted(fingers) == list(range(T))
    np.testing.assert_allclose(fingers[5], td[0, 5]["fingers"].numpy(), rtol=1e-6)
    # the cloud: the window's latest frame, first max_points points
    cloud = rec["world/object"]["rows"]["Points3D:positions"]
    np.testing.assert_allclose(cloud[3], td[0, 3]["point_cloud"][-1, :20].numpy(), rtol=1e-6)
    # plans only where a fresh plan was made; the trajectory is the plan's xyz
    plans = rec["world/plan/predicted/points"]["rows"]["Points3D:positions"]
    assert sorted(plans) == [0, 8, 16]
    np.testing.assert_allclose(plans[8], td[0, 8]["action_plan"][:, :3].numpy(), rtol=1e-6)
    executed = rec["world/plan/executed"]["rows"]["Points3D:positions"]
    np.testing.assert_allclose(executed[0], td[0, 0]["action_plan"][T_O - 1:T_O - 1 + T_A, :3]
                               .numpy(), rtol=1e-6)
    # contacts: only the flagged finger
    contact = rec["world/contact/objective"]["rows"]["Points3D:positions"]
    np.testing.assert_allclose(contact[0], td[0, 0]["objective_contact"][None, :3].numpy(),
                               rtol=1e-6)
    # touching fingers are red
    def packed(rgb):  # rerun stores colours as 0xRRGGBBAA
        return (rgb[0] << 24) | (rgb[1] << 16) | (rgb[2] << 8) | 255

    touching, free = (packed(rerun_3d._COLOURS[k]) for k in ("finger_touching", "finger"))
    colours = rec["world/fingers"]["rows"]["Points3D:colors"]
    for t in range(T):
        flags = td[0, t]["in_contact"].tolist()
        assert colours[t] == [touching if f else free for f in flags]


def test_episode_stops_at_first_done(tmp_path):
    rec = _read(log_robosuite_rollout(_rollout(), tmp_path / "ep1.rrd", episode=1))
    assert sorted(rec["world/fingers"]["rows"]["Points3D:positions"]) == list(range(13))
    rec = _read(log_robosuite_rollout(_rollout(), tmp_path / "all.rrd", episode=1,
                                      stop_at_done=False))
    assert sorted(rec["world/fingers"]["rows"]["Points3D:positions"]) == list(range(T))


def test_rollout_without_planner_outputs_or_cloud(tmp_path):
    td = _rollout()[0].select("fingers", "observation", strict=False)
    td.set("observation", torch.rand(T, T_O, 13))
    rec = _read(log_robosuite_rollout(td, tmp_path / "bare.rrd"))
    eef = rec["world/eef"]["rows"]["Points3D:positions"]
    np.testing.assert_allclose(eef[4], td[4]["observation"][-1, None, :3].numpy(), rtol=1e-6)
    assert "world/object" not in rec and "world/plan/predicted" not in rec


def test_bad_input_is_a_clear_error(tmp_path):
    with pytest.raises(KeyError, match="needs 'fingers' and 'eef_pose'"):
        log_robosuite_rollout(TensorDict(a=torch.zeros(3, 1), batch_size=[3]), tmp_path / "x.rrd")
    assert not (tmp_path / "x.rrd").exists()
    with pytest.raises(ValueError, match="has 8 entries, got 3"):
        rerun_3d.contact_points_3d(np.zeros(3))


def test_examples():
    result = doctest.testmod(rerun_3d, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
