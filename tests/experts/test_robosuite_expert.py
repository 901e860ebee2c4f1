"""Scripted robosuite demonstrators (Lift, Can, Square): success, misoperations, determinism.

How physics tests are written here: MuJoCo rounds differently on other CPUs and a contact-rich
episode can go another way, so no test pins one seed's outcome: a test requires k of n seeds to
pass all of an episode's checks (:func:`_at_least`, k below the n measured to pass), or checks a
property that holds on any trajectory (layout, determinism on one machine, misoperation labels).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("robosuite")

from physics_helpers import at_least as _at_least  # noqa: E402

from torchrl_hdp.data import load_dataset  # noqa: E402
from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset  # noqa: E402
from torchrl_hdp.experts.robosuite import (  # noqa: E402
    MISOPERATIONS,
    PHASE_NAMES,
    RobosuiteExpert,
    canonical_task,
)

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def lift_env():
    return make_robosuite("lift", seed=0, horizon=500)


def _rollout(env, expert: RobosuiteExpert, seed: int, max_steps: int):
    seeded_reset(env, seed)
    expert.reset(env, seed)
    actions = []
    for t in range(max_steps):
        a = expert.act(env)
        actions.append(a)
        env.step(a)
        if env._check_success():
            return True, t + 1, np.array(actions)
    return False, max_steps, np.array(actions)


@pytest.mark.parametrize("module", ["robosuite", "robosuite_motion"])
def test_docstring_examples(module: str) -> None:
    import doctest
    import importlib

    mod = importlib.import_module(f"torchrl_hdp.experts.{module}")
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_task_names() -> None:
    assert canonical_task("can") == "PickPlaceCan"
    assert canonical_task("NutAssemblySquare") == "NutAssemblySquare"
    with pytest.raises(ValueError, match="no demonstrator for task 'door'"):
        canonical_task("door")
    with pytest.raises(ValueError, match="no demonstrator for task 'tilt'"):
        canonical_task("tilt")  # a registered env, but its demonstrator is experts/tilt/
    with pytest.raises(ValueError, match="mode"):
        RobosuiteExpert("lift", mode="expert")


def test_lift_proficient_succeeds(lift_env) -> None:
    """2 of 3 seeds (100 of 100 succeed, in 41-46 steps: results/robosuite_experts.md)."""
    expert = RobosuiteExpert("lift", seed=0)

    def check(seed):
        ok, steps, actions = _rollout(lift_env, expert, seed, 150)
        assert ok
        assert actions.shape[1] == 7 and np.isfinite(actions).all()
        assert expert.misoperations == [] and expert.retries == 0
        assert steps < 80

    _at_least(2, (0, 1, 2), check)


def test_multi_human_injects_a_misoperation(lift_env) -> None:
    """1 of 2 seeds (100 of 100 succeed, each with a misoperation)."""
    expert = RobosuiteExpert("lift", mode="multi_human", seed=0)

    def check(seed):
        ok, steps, _ = _rollout(lift_env, expert, seed, 400)
        assert ok
        kinds = [m[0] for m in expert.misoperations]
        assert set(kinds) <= set(MISOPERATIONS)
        assert {"touch", "failed_grasp"} & set(kinds)
        names = {PHASE_NAMES[p] for p in expert.phase}
        assert {"touch", "failed_grasp"} & names
        assert len(expert.phase) == steps

    _at_least(1, (3, 5), check)


def test_seeded_reproducible(lift_env) -> None:
    a = _rollout(lift_env, RobosuiteExpert("lift", mode="multi_human", seed=4), 7, 60)[2]
    b = _rollout(lift_env, RobosuiteExpert("lift", mode="multi_human", seed=4), 7, 60)[2]
    np.testing.assert_array_equal(a, b)
    expert = RobosuiteExpert("lift", mode="multi_human", seed=4)
    styles = set()
    for s in range(4):
        seeded_reset(lift_env, s)
        expert.reset(lift_env, s)
        styles.add(round(expert.style.speed, 6))
    assert len(styles) > 1  # the operator changes between episodes


def test_rejects_wrong_env(lift_env) -> None:
    with pytest.raises(ValueError, match="Lift env"):
        RobosuiteExpert("can").reset(lift_env)
    delta = make_robosuite("lift", seed=0, absolute=False)
    with pytest.raises(ValueError, match="absolute"):
        RobosuiteExpert("lift").reset(delta)


def test_dataset_recipe_writes_and_resumes(tmp_path) -> None:
    from torchrl_hdp.experts import collect as rd
    from torchrl_hdp.viz.demos import merge_counts
    root = tmp_path / "lift_mh"
    # n=1: attempts go on until one succeeds (the first did, as 100 of 100 do: one attempt)
    recs = rd.robosuite_demos(root, "lift", "multi_human", n=1, workers=1, log=None)
    ok = [r for r in recs.values() if r["success"]]
    assert len(ok) == 1 and ok[0]["misoperations"] and max(recs) == len(recs) - 1
    ep = load_dataset(root)[0]
    for key in rd.KEYS:
        assert key in ep.keys(), key
    n = ep.shape[0]
    assert ep["fingers"].shape == (n, 2, 3) and ep["action10"].shape == (n, 10)
    assert bool(ep["success"][-1]) and not bool(ep["success"][:-1].any())
    assert np.load(root / "object_points.npy").shape == (rd.N_POINTS, 3)
    counts = merge_counts({k: ep[k].numpy() for k in ("fingers", "in_contact", "object_pose")})
    assert counts["recorded"] >= counts["merged"] >= 1
    assert counts["removed"] >= 1  # the injected touch / failed grasp is merged away
    # resume: nothing is rerun
    again = rd.robosuite_demos(root, "lift", "multi_human", n=1, workers=1, log=None)
    assert again == recs
    assert len((root / "attempts.jsonl").read_text().splitlines()) == len(recs)
    with pytest.raises(SystemExit, match="task"):
        rd.robosuite_demos(root, "can", "multi_human", n=1, workers=1, log=None)
    # the benchmark's summary of this folder
    from benchmarks.bench_robosuite_experts import summarise

    res = summarise(root, 1)
    assert res["success_first"] == int(recs[0]["success"]) and res["kept"] == 1
    assert res["recorded"] == counts["recorded"] and res["misop_touched"] >= 1
    # the rerun file names the contact changes Merge removed
    pytest.importorskip("rerun")
    from viz_helpers import read_rrd

    from torchrl_hdp.viz.demos import log_episode_rerun

    path = log_episode_rerun(root, 0, tmp_path / "ep.rrd", points=64)
    events = read_rrd(path)["events"]["values"]
    text = " ".join(str(v) for col in events.values() for v in col.values())
    assert "REMOVED by Merge" in text and "misoperation" in text


@pytest.mark.slow
@pytest.mark.parametrize("task", ["can", "square"])
@pytest.mark.parametrize("mode", ["proficient", "multi_human"])
def test_can_square_succeed(task: str, mode: str) -> None:
    env = make_robosuite(task, seed=0, horizon=500)
    expert = RobosuiteExpert(task, mode=mode, seed=0)
    wins = 0
    for seed in range(3):
        ok, _, _ = _rollout(env, expert, seed, 400)
        wins += ok
        if mode == "multi_human":
            assert expert.misoperations
    # measured 100 of 100 (proficient) and 95-100 of 100 (multi_human): one spare episode
    assert wins >= 2


def test_trim_drops_only_this_runs_surplus_episodes(tmp_path) -> None:
    """Asking for fewer demos than a folder holds must not delete the older ones."""
    from torchrl_hdp.experts.collect_loop import _trim
    for k in range(4):
        (tmp_path / "episodes" / f"episode_{k:06d}").mkdir(parents=True)
    done = {k: {"success": k != 1} for k in range(4)}  # attempt 1 failed: no episode kept
    _trim(tmp_path, done, n=1, fresh={3})
    left = sorted(p.name for p in (tmp_path / "episodes").iterdir())
    # successes 0, 2, 3: only 3 is both surplus (beyond n = 1) and made by this run
    assert left == ["episode_000000", "episode_000001", "episode_000002"]
