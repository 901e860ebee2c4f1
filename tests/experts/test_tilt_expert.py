"""Tilt demonstrator: push flat to the wall, tilt the far end up, pinch the upright box and lift it.

Expectations come from MuJoCo's model and data by *name* (``box_g0`` corners from ``geom_xpos`` /
``geom_xmat`` / ``geom_size``, the contact list's ``box_g0`` / ``wall_collision`` /
``table_collision`` / finger-geom pairs), the wall plane y = 0.30 and the env's own success flag
(lifted > 5 cm, free of table and wall, for 5 steps), not from the demonstrator's helpers.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

pytest.importorskip("robosuite")
mujoco = pytest.importorskip("mujoco")

from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset  # noqa: E402
from torchrl_hdp.experts import tilt as tilt_expert  # noqa: E402
from torchrl_hdp.experts.tilt import (  # noqa: E402
    PHASE_NAMES,
    PUSH_PHASES,
    TILT_PHASES,
    PushToWall,
    TiltExpert,
    TiltUp,
)

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

WALL_FACE_Y, TABLE_TOP = 0.30, 0.8


def _corners(env) -> np.ndarray:
    m, d = env.sim.model._model, env.sim.data._data
    g = m.geom("box_g0").id
    r, p, h = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g], m.geom_size[g]
    signs = np.array(list(itertools.product((-1, 1), repeat=3)), dtype=float)
    return (signs * h) @ r.T + p


def _wall_contacts(env) -> np.ndarray:
    m, d = env.sim.model._model, env.sim.data._data
    pts = []
    for k in range(d.ncon):
        names = {m.geom(int(d.contact[k].geom1)).name, m.geom(int(d.contact[k].geom2)).name}
        if names == {"box_g0", "wall_collision"}:
            pts.append(d.contact[k].pos.copy())
    return np.array(pts).reshape(-1, 3)


def _run_push(env, seed: int) -> tuple[PushToWall, int]:
    seeded_reset(env, seed)
    push = PushToWall(env)
    steps = 0
    while not push.done:
        env.step(push.act())
        steps += 1
    return push, steps


def _assert_flush(env) -> None:
    corners = _corners(env)
    wall_side = corners[np.argsort(corners[:, 1])[-4:]]  # the 4 corners nearest the wall
    # on the wall (MuJoCo's soft contacts: < 1 mm into it) and lying along it: the wall-side
    # bottom edge within 2.5 degrees of the wall's direction (x)
    assert corners[:, 1].max() <= WALL_FACE_Y + 1e-3
    assert corners[:, 1].max() >= WALL_FACE_Y - 1e-3
    low = wall_side[np.argsort(wall_side[:, 2])[:2]]
    edge = low[1] - low[0]
    assert np.degrees(np.arctan2(abs(edge[1]), abs(edge[0]))) < 2.5, wall_side
    # still lying flat on the table (the right finger's wedge lip, at the bottom of the far face,
    # pushes up as well as toward the wall: it may lift the box up to ~3 mm, pinched against the
    # wall, at the end of the push)
    assert corners[:, 2].min() == pytest.approx(TABLE_TOP, abs=3e-3)
    bottom = corners[np.argsort(corners[:, 2])[:4]]
    assert np.ptp(bottom[:, 2]) < 8e-3


@pytest.mark.parametrize("seed", [1, 3])
def test_push_ends_flush_against_the_wall(seed):
    env = make_robosuite("tilt", seed=seed)
    push, steps = _run_push(env, seed)
    assert push.flush and steps < 200
    _assert_flush(env)
    # phases go approach -> descend -> push, in order, each at least once
    assert sorted(set(push.phases)) == [0, 1, 2] and push.phases == sorted(push.phases)
    assert PUSH_PHASES[push.phases[-1]] == "push"
    # these two end pressed into the wall: MuJoCo's contact list holds the (box, wall) pair (a
    # box resting within a few micrometres of the wall, seed 18, has none: contacts need overlap)
    assert len(_wall_contacts(env)) >= 1


def test_box_is_not_flush_before_the_push():
    """The flush check above is not vacuous: a freshly reset box fails it."""
    env = make_robosuite("tilt", seed=1)
    with pytest.raises(AssertionError):
        _assert_flush(env)


@pytest.mark.slow
def test_push_flush_rate_over_seeds():
    env = make_robosuite("tilt", seed=0)
    flush = 0
    for seed in range(20):
        push, _ = _run_push(env, seed)
        if push.flush:
            _assert_flush(env)
            flush += 1
    assert flush >= 19  # 20 of 20 measured (100 of 100 in benchmarks/results/tilt.md)


def _contact_names(env) -> set[frozenset]:
    m, d = env.sim.model._model, env.sim.data._data
    return {
        frozenset((m.geom(int(d.contact[k].geom1)).name, m.geom(int(d.contact[k].geom2)).name))
        for k in range(d.ncon)
    }


def _tilt_deg(env) -> float:
    """Angle of the box's thinnest axis from vertical, from ``box_g0``'s geom frame and size."""
    m, d = env.sim.model._model, env.sim.data._data
    g = m.geom("box_g0").id
    thin = int(np.argmin(m.geom_size[g]))
    axis = d.geom_xmat[g].reshape(3, 3)[:, thin]
    return float(np.degrees(np.arccos(min(1.0, abs(axis[2])))))


def _run_tilt(env, seed: int) -> tuple[TiltUp, list[int], int]:
    """Push, then :class:`TiltUp` at its own defaults (45 degrees, then hold)."""
    push, steps = _run_push(env, seed)
    tilt = TiltUp(env, push.target, push.rotvec)
    while not tilt.done:
        env.step(tilt.act())
        steps += 1
    return tilt, push.phases + tilt.phases, steps


def _assert_tilted_and_held(env) -> None:
    m, d = env.sim.model._model, env.sim.data._data
    g = m.geom("box_g0").id
    assert _tilt_deg(env) > 40.0
    assert _corners(env)[:, 2].max() > TABLE_TOP + 0.05
    # tilted about the wall's direction (x), far (robot-side) end up: the box axis that is neither
    # the thin one nor along x, taken pointing up, points toward the robot (-y) or straight up
    rot = d.geom_xmat[g].reshape(3, 3)
    thin = int(np.argmin(m.geom_size[g]))
    k = min((i for i in range(3) if i != thin), key=lambda i: abs(rot[0, i]))
    up = rot[:, k] * np.sign(rot[2, k])
    # (on the smooth table the box yaws a little while it turns: |rot[0, k]| 0.24 on seed 5)
    assert up[1] < 0.05 and abs(rot[0, k]) < 0.3
    pairs = _contact_names(env)
    # it rests on the table or the wall (not lifted), and a finger of the closed gripper holds it,
    # unless it is past its tipping angle atan(length / thickness) (then it leans on the wall by
    # itself and the finger has stopped pressing)
    arena = {frozenset(("box_g0", "table_collision")), frozenset(("box_g0", "wall_collision"))}
    assert pairs & arena
    tipping = np.degrees(np.arctan2(m.geom_size[g][k], m.geom_size[g][thin]))
    if _tilt_deg(env) >= tipping:
        return
    parts = ("collision", "pad_collision")
    fingers = {f"gripper0_right_finger{i}_{part}" for i in (1, 2) for part in parts}
    fingers.add("gripper0_right_finger2_lip_collision")
    assert any(frozenset(("box_g0", f)) in pairs for f in fingers)


@pytest.mark.parametrize("seed", [3, 5])
def test_tilt_raises_the_far_end_and_holds_it(seed):
    env = make_robosuite("tilt", seed=seed)
    tilt, phases, steps = _run_tilt(env, seed)
    assert tilt.done and tilt.reached and steps < 200
    _assert_tilted_and_held(env)
    # phases approach -> descend -> push -> tilt -> hold, in order, each at least once
    assert sorted(set(phases)) == [0, 1, 2, 3, 4] and phases == sorted(phases)
    assert PHASE_NAMES[phases[-1]] == "hold" and len(phases) == steps


def _finger_box_flags(env) -> tuple[bool, bool]:
    """(left, right) finger touches ``box_g0``: any pair of it with a finger1 / finger2 geom."""
    pairs = _contact_names(env)
    out = []
    for i in (1, 2):
        names = {f"gripper0_right_finger{i}_collision", f"gripper0_right_finger{i}_pad_collision"}
        names |= {"gripper0_right_finger2_lip_collision"} if i == 2 else set()  # the right lip
        out.append(any(frozenset(("box_g0", g)) in pairs for g in names))
    return out[0], out[1]


def _run_full(env, seed: int, max_steps: int = 260) -> dict:
    """One full episode: per-step phase, finger flags, env success flag, box lowest height."""
    seeded_reset(env, seed)
    expert = TiltExpert()
    expert.reset(env, seed)
    rec = {"code": [], "phase": [], "fingers": [], "success": [], "arena": [], "low": []}
    arena = {frozenset(("box_g0", "table_collision")), frozenset(("box_g0", "wall_collision"))}
    for _ in range(max_steps):
        env.step(expert.act(env))
        rec["code"].append(expert.phase[-1])
        rec["phase"].append(PHASE_NAMES[expert.phase[-1]])
        rec["fingers"].append(_finger_box_flags(env))
        rec["success"].append(bool(env._check_success()))
        rec["arena"].append(bool(_contact_names(env) & arena))
        rec["low"].append(float(_corners(env)[:, 2].min() - TABLE_TOP))
        if expert.done:
            break
    rec["expert"] = expert
    return rec


@pytest.mark.parametrize("seed", [1, 13])  # 13: a 2.2 cm box, lifted by the scoop
def test_full_episode_lifts_the_box(seed):
    env = make_robosuite("tilt", seed=seed)
    rec = _run_full(env, seed)
    # the env's own success flag, within the paper's 200-step demo length
    first = rec["success"].index(True) if any(rec["success"]) else None
    assert first is not None and first < 200
    # success means: lowest corner > 5 cm above the table, no table / wall contact, 5 steps
    k = first
    assert all(low > 0.05 for low in rec["low"][k - 4 : k + 1])
    assert not any(rec["arena"][k - 4 : k + 1])
    # every phase occurs, in TILT_PHASES order
    names = rec["phase"]
    assert rec["code"] == sorted(rec["code"]) and set(names) == set(TILT_PHASES)
    assert len(set(TILT_PHASES)) == len(TILT_PHASES) == 10
    by_phase = {p: [f for f, q in zip(rec["fingers"], names) if q == p] for p in TILT_PHASES}
    # no finger touches the box while the hand moves to it or around it
    # (in ``insert`` the upper finger may already land on the top face)
    for p in ("approach", "descend", "release", "reach"):
        assert not any(l or r for l, r in by_phase[p]), p
    # the push and the tilt use the wall-side (right) finger of the closed pair, not the left
    assert any(r for _, r in by_phase["push"]) and not any(l for l, _ in by_phase["push"])
    # the box is held by both fingers when the lift succeeds, and lifted by them
    assert all(l and r for l, r in rec["fingers"][k - 4 : k + 1])
    assert all(l and r for l, r in by_phase["lift"][-3:])


def test_tilt_through_the_torchrl_env():
    """The expert drives RobosuiteEnv('tilt') through its 10-D actions, to the env's success."""
    import torch

    from torchrl_hdp.envs.robosuite import RobosuiteEnv
    from torchrl_hdp.envs.rotation import robosuite_to_action10

    env = RobosuiteEnv("tilt", seed=0, point_cloud=False, max_steps=300)
    td = env.reset(reset_seed=2)
    raw = env.robosuite_env
    expert = TiltExpert()
    expert.reset(raw, 2)
    success = False
    for _ in range(220):
        td["action"] = torch.as_tensor(robosuite_to_action10(expert.act(raw)), dtype=torch.float32)
        td = env.step(td)["next"]
        success |= bool(raw._check_success())
        if expert.done:
            break
    assert expert.done and success


@pytest.mark.slow
def test_tilt_rate_over_seeds():
    """TiltUp at 45 degrees: held up by the finger, or tipped over upright onto the wall."""
    env = make_robosuite("tilt", seed=0)
    up = 0
    for seed in range(20):
        tilt, _, _ = _run_tilt(env, seed)
        # up: held by the finger, upright, or tipped on over onto the wall (all > 40 degrees
        # from flat, resting on the table or the wall, the highest corner > 5 cm up)
        if tilt.reached and _tilt_deg(env) > 40.0:
            arena = {
                frozenset(("box_g0", "table_collision")),
                frozenset(("box_g0", "wall_collision")),
            }
            # (or carried by the wedge lip under its far end, the scoop's hold)
            lip = frozenset(("box_g0", "gripper0_right_finger2_lip_collision"))
            assert _contact_names(env) & (arena | {lip})
            assert _corners(env)[:, 2].max() > TABLE_TOP + 0.05
            up += 1
    assert up >= 16  # 18 of 20 measured


@pytest.mark.slow
def test_task_success_rate_over_seeds():
    """Measured 19 of seeds 0..19 in these 260 steps; the threshold is a regression guard below
    it (the >= 90 % target is benchmarks/bench_tilt.py's, over 100 seeds and more)."""
    env = make_robosuite("tilt", seed=0)
    ok = 0
    for seed in range(20):
        rec = _run_full(env, seed)
        if any(rec["success"]):
            k = rec["success"].index(True)
            assert all(low > 0.05 for low in rec["low"][k - 4 : k + 1])
            ok += 1
    assert ok >= 17


def test_box_not_upright_is_pushed_and_tilted_again():
    """Seed 33 (a 2.2 cm box) jams below upright: the expert pushes and tilts once more, then stops.

    Read from the phase codes and the box pose, not from the expert's own flags: after the first
    tilt phase a push phase comes again, at most ``max_retries`` times; with ``max_retries=0`` no
    push follows a tilt.
    """
    env = make_robosuite("tilt", seed=33)
    runs = {}
    for retries in (0, 1):
        seeded_reset(env, 33)
        expert = TiltExpert(max_retries=retries)
        expert.reset(env, 33)
        steps = 0
        while not expert.done and steps < 300:
            env.step(expert.act(env))
            steps += 1
        names = [PHASE_NAMES[c] for c in expert.phase]
        first_tilt = names.index("tilt")
        runs[retries] = ("push" in names[first_tilt:], expert.retries, _tilt_deg(env), steps)
    assert runs[0][0] is False and runs[0][1] == 0
    assert runs[1][0] is True and runs[1][1] == 1
    # it gave up (a jammed or fallen box, nothing pinched) well before the bench's 300 steps
    assert runs[1][2] < 75.0 and runs[1][3] < 300


def _run_expert(env, seed: int, max_steps: int = 300, **kwargs) -> tuple[TiltExpert, dict]:
    """A whole episode; per step: phase name, box lowest corner, success; lip-box distance."""
    seeded_reset(env, seed)
    expert = TiltExpert(**kwargs)
    expert.reset(env, seed)
    m, d = env.sim.model._model, env.sim.data._data
    lip, box = m.geom("gripper0_right_finger2_lip_collision").id, m.geom("box_g0").id
    rec = {"phase": [], "low": [], "success": [], "lip_box": [], "tilt": []}
    for _ in range(max_steps):
        env.step(expert.act(env))
        rec["phase"].append(PHASE_NAMES[expert.phase[-1]])
        rec["low"].append(float(_corners(env)[:, 2].min() - TABLE_TOP))
        rec["success"].append(bool(env._check_success()))
        rec["lip_box"].append(float(mujoco.mj_geomDistance(m, d, lip, box, 0.1, None)))
        rec["tilt"].append(_tilt_deg(env))
        if expert.done:
            break
    return expert, rec


@pytest.mark.parametrize("seed", [5, 19])  # 3.3 and 2.6 cm boxes, both scooped
def test_scoop_hold_leaves_the_lip_off_the_box(seed):
    """After the scoop's hold the lip is clear of the box (MuJoCo's geom distance), so that the
    release that follows cannot drag the box up or over (it did on both seeds: the hold's target
    chased the pressing goal and left the lip on the bottom face)."""
    env = make_robosuite("tilt", seed=seed)
    expert, rec = _run_expert(env, seed, max_steps=200)
    assert expert.tilt is not None and expert.tilt.mode == "scoop"
    names = rec["phase"]
    end = names.index("release")  # the first step after the hold
    assert names[end - 1] == "hold"
    # (mj_geomDistance now and then returns 0 for this box / box pair out of contact: take the
    # largest of the hold's last 3 steps, and the release's first)
    assert max(rec["lip_box"][end - 3 : end]) > 0.01 and rec["lip_box"][end] > 0.01
    assert any(rec["success"])


def test_short_thick_box_is_pushed_low_and_scooped():
    """Seed 267, a 3.7 x 10.2 cm box: pushed with the fingers at their lowest, the tilt scoops and
    the box stays near the table; pushed at the thick boxes' height (``low_below=0``) the lip and
    the wall carry it flat up the wall to the 15 cm wall's top, and the episode fails."""
    env = make_robosuite("tilt", seed=267)
    m = env.sim.model._model
    size = 2 * m.geom_size[m.geom("box_g0").id]
    assert size[2] == pytest.approx(0.037, abs=5e-4) and size[:2].min() < 0.12
    seeded_reset(env, 267)
    assert PushToWall(env).site_height == pytest.approx(TABLE_TOP + 0.015)
    expert, rec = _run_expert(env, 267, max_steps=200)
    tilting = [low for low, p in zip(rec["low"], rec["phase"]) if p == "tilt"]
    assert expert.tilt.mode == "scoop" and max(tilting) < 0.05 and any(rec["success"])

    seeded_reset(env, 267)
    high = TiltExpert(push_kwargs={"low_below": 0.0})
    high.reset(env, 267)
    lows = []
    for _ in range(120):
        env.step(high.act(env))
        lows.append(float(_corners(env)[:, 2].min() - TABLE_TOP))
    assert max(lows) > 0.10  # carried up the wall


def _place_box(env, half: np.ndarray, x: float, gap: float) -> None:
    """Construct the box's state: size ``half``, flat on the table, a face parallel to the wall
    ``gap`` from it, centre x ``x``, at rest (its free joint's qpos / qvel, then ``forward``)."""
    env.set_box_half_size(half)
    qpos = [x, WALL_FACE_Y - half[1] - gap, TABLE_TOP + half[2], 1.0, 0.0, 0.0, 0.0]
    env.sim.data.set_joint_qpos(env.box.joints[0], np.array(qpos))
    env.sim.data.set_joint_qvel(env.box.joints[0], np.zeros(6))
    env.sim.forward()


def _gripper_touches_box(env) -> bool:
    return any("box_g0" in pair and any(n.startswith("gripper0_") for n in pair)
               for pair in _contact_names(env))  # fmt: skip


def test_box_fallen_back_flat_ends_the_tilt():
    """A box that rose and fell back flat ends the tilt within a step or two (the tilt's drop from
    its peak, ``fell``), instead of tilting on to ``max_steps`` (120), and the expert pushes again.

    The fall is constructed, not waited for (which seed's box falls back is chaotic and differs
    across CPUs): a 12 x 10 x 4.4 cm box is placed 2 cm from the wall, square to it (pushed
    straight in, it ends flush), the drag raises it, and once it is 20 degrees up it is
    teleported back flat, at rest, 6 cm beside the fingers (nothing interpenetrates; the drag's
    x correction moves the fingers 2 mm a step, so they do not reach it before the stall check).
    Whether the retry then lifts the box is left to the rate tests.
    """
    env = make_robosuite("tilt", seed=0)
    half = np.array([0.06, 0.05, 0.022])
    raised = 0
    for seed in (0, 1, 2):
        seeded_reset(env, seed)  # the robot's initial joint noise of the seed
        _place_box(env, half, 0.0, 0.02)
        expert = TiltExpert(tilt_kwargs={"scoop": False})
        expert.reset(env, seed)
        names, tilts, fell_at = [], [], None
        for _ in range(150):
            env.step(expert.act(env))
            names.append(PHASE_NAMES[expert.phase[-1]])
            tilts.append(_tilt_deg(env))
            if fell_at is None and names[-1] == "tilt" and tilts[-1] > 20.0:
                fell_at = len(names)  # the index of the first step after the fall
                site = env.sim.data._data.site("gripper0_right_grip_site").xpos
                _place_box(env, half, float(site[0]) + 0.06 + half[0], 0.0005)
                assert _tilt_deg(env) < 0.1 and not _gripper_touches_box(env)
            if fell_at is not None and names[-1] in PUSH_PHASES:
                break  # the retry's push has started
        if fell_at is None:  # the drag did not get it 20 degrees up: no fall to test
            continue
        raised += 1
        first_tilt = names.index("tilt")
        last_tilt = len(names) - 1 - names[::-1].index("tilt")
        assert fell_at > first_tilt + 1
        # the tilt ends within stall_steps (+ 2) of the fall, not at max_steps
        assert last_tilt - fell_at < expert.tilt_kwargs.get("stall_steps", 15) + 2, names
        assert names[last_tilt + 1] == "hold"
        # the box stayed flat, and the expert starts over: push phases after the tilt, once
        assert max(tilts[fell_at:]) < 5.0
        assert names[-1] in PUSH_PHASES and "hold" in names[last_tilt:]
        assert expert.retries == 1 and expert.tilt is None and not expert.upright
    # raised 3 of 3 when written (~21 degrees after ~20 drag steps); one may miss elsewhere
    assert raised >= 2


def test_thinnest_box_gets_the_steeper_pinch():
    """A 2.1 cm box (seed 275) is pinched at 65 degrees (:data:`THINNEST_PINCH`) and lifted."""
    env = make_robosuite("tilt", seed=275)
    m = env.sim.model._model
    assert 2 * m.geom_size[m.geom("box_g0").id].min() < 0.025
    expert, rec = _run_expert(env, 275, max_steps=200)
    assert expert.pinch is not None
    assert expert.pinch.angle == pytest.approx(np.radians(65.0))
    assert any(rec["success"])


def test_expert_rejects_other_tasks():
    with pytest.raises(ValueError, match="Tilt"):
        TiltExpert().reset(make_robosuite("lift", seed=0))
    with pytest.raises(ValueError, match="proficient"):
        TiltExpert(mode="multi_human")


def test_relative_actions_rejected():
    env = make_robosuite("tilt", seed=0, absolute=False)
    with pytest.raises(ValueError, match="absolute"):
        PushToWall(env)
    with pytest.raises(ValueError, match="absolute"):
        TiltExpert().reset(env)


def test_docstring_examples():
    import doctest

    result = doctest.testmod(tilt_expert, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
