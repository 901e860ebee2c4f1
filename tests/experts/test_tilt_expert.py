"""Tilt demonstrator: push flat to the wall, tilt the far end up, pinch the upright box and lift it.

Expectations come from MuJoCo's model and data by *name* (``box_g0`` corners from ``geom_xpos`` /
``geom_xmat`` / ``geom_size``, the contact list's ``box_g0`` / ``wall_collision`` /
``table_collision`` / finger-geom pairs), the wall plane y = 0.30 and the env's own success flag
(lifted > 5 cm, free of table and wall, for 5 steps), not from the demonstrator's helpers.

How physics tests are written here: MuJoCo rounds differently on other CPUs and the push, tilt
and pinch are chaotic (a micrometre changes a seed's outcome), so no test pins one seed's
discrete outcome. A test constructs the situation (the box's size and free-joint state set
directly, :func:`_place_box`; a fall is a teleport), or requires k of n cases to pass all of a
scenario's checks (:func:`_at_least`, k below the n measured to pass), or checks a property that
holds on any trajectory (phase order, the preset chosen for a box's size).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

pytest.importorskip("robosuite")
mujoco = pytest.importorskip("mujoco")

from physics_helpers import at_least as _at_least  # noqa: E402

from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset  # noqa: E402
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


def _corners(env) -> np.ndarray:
    m, d = env.sim.model._model, env.sim.data._data
    g = m.geom("box_g0").id
    r, p, h = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g], m.geom_size[g]
    signs = np.array(list(itertools.product((-1, 1), repeat=3)), dtype=float)
    return (signs * h) @ r.T + p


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
    # (PushToWall's 1 mm tolerance is on its flat-box estimate: a pushed 4.4 cm box placed square
    # to the wall, _place_box, ended 1.5 mm off it)
    assert corners[:, 1].max() <= WALL_FACE_Y + 1e-3
    assert corners[:, 1].max() >= WALL_FACE_Y - 2e-3
    low = wall_side[np.argsort(wall_side[:, 2])[:2]]
    edge = low[1] - low[0]
    assert np.degrees(np.arctan2(abs(edge[1]), abs(edge[0]))) < 2.5, wall_side
    # still lying flat on the table (the right finger's wedge lip, at the bottom of the far face,
    # pushes up as well as toward the wall: it may lift the box up to ~3 mm, pinched against the
    # wall, at the end of the push)
    assert corners[:, 2].min() == pytest.approx(TABLE_TOP, abs=3e-3)
    bottom = corners[np.argsort(corners[:, 2])[:4]]
    assert np.ptp(bottom[:, 2]) < 8e-3


def _assert_push_order(phases: list[int], reseats: int) -> None:
    """approach -> descend -> push, each at least once, in order, and back to approach only for
    a re-seat (the lip rode onto the box's top: PushToWall starts over from behind it)."""
    assert sorted(set(phases)) == [0, 1, 2]
    drops = [(a, b) for a, b in zip(phases, phases[1:]) if b < a]
    assert drops == [(2, 0)] * reseats, drops
    assert PUSH_PHASES[phases[-1]] == "push"


def test_push_ends_flush_against_the_wall():
    """2 of 4 seeds' pushes end flush (100 of 100 in benchmarks/results/tilt.md; 2 spare cases).

    (No check of MuJoCo's box / wall contact: contacts need overlap, and a flush box rests
    within micrometres of the wall as often as it presses into it, 4 of 8 placed boxes.)
    """
    env = make_robosuite("tilt", seed=0)

    def check(seed):
        push, steps = _run_push(env, seed)
        assert push.flush and steps < 200
        _assert_flush(env)
        _assert_push_order(push.phases, push.reseats)

    _at_least(2, (1, 3, 5, 7), check)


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


def _run_tilt(env, seed: int) -> tuple[TiltUp, list[int], int, int]:
    """Push, then :class:`TiltUp` at its own defaults (45 degrees, then hold); the push's
    re-seats last."""
    push, steps = _run_push(env, seed)
    tilt = TiltUp(env, push.target, push.rotvec)
    while not tilt.done:
        env.step(tilt.act())
        steps += 1
    return tilt, push.phases + tilt.phases, steps, push.reseats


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


def test_tilt_raises_the_far_end_and_holds_it():
    """2 of 7 seeds' tilts reach 45 degrees and hold the box there (18 of seeds 0..19 reach it;
    these 7 pass every check here; the first 4 passed 30 of 36 runs from starts perturbed by
    1e-6 to 1e-4, the end state's finger and arena contacts being what varies)."""
    env = make_robosuite("tilt", seed=0)

    def check(seed):
        tilt, phases, steps, reseats = _run_tilt(env, seed)
        assert tilt.done and tilt.reached and steps < 200
        _assert_tilted_and_held(env)
        # phases approach -> descend -> push (-> again on a re-seat) -> tilt -> hold, in order
        n_push = phases.index(3)
        _assert_push_order(phases[:n_push], reseats)
        assert sorted(set(phases[n_push:])) == [3, 4] and phases[n_push:] == sorted(phases[n_push:])
        assert PHASE_NAMES[phases[-1]] == "hold" and len(phases) == steps

    _at_least(2, (3, 5, 0, 2, 1, 6, 7), check)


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


def _check_full_episode(env, seed: int) -> None:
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


@pytest.mark.parametrize(
    "seeds",
    [(1, 0, 6, 7), (13, 9, 18, 22)],  # boxes of 2.1-4.4 cm dragged up; 2.0-2.5 cm, scooped
    ids=["drag", "scoop"],
)
def test_full_episode_lifts_the_box(seeds):
    """1 of 4 episodes passes every check (each of these 8 did; 87 of seeds 0..99 succeed
    within 200 steps)."""
    env = make_robosuite("tilt", seed=0)
    _at_least(1, seeds, lambda seed: _check_full_episode(env, seed))


def test_tilt_through_the_torchrl_env():
    """The expert drives RobosuiteEnv('tilt') through its 10-D actions, to the env's success
    (in 1 of 4 episodes: each of them did)."""
    import torch

    from torchrl_hdp.envs.robosuite import RobosuiteEnv
    from torchrl_hdp.envs.rotation import robosuite_to_action10

    env = RobosuiteEnv("tilt", seed=0, point_cloud=False, max_steps=300)

    def check(seed):
        td = env.reset(reset_seed=seed)
        raw = env.robosuite_env
        expert = TiltExpert()
        expert.reset(raw, seed)
        success = False
        for _ in range(220):
            action = robosuite_to_action10(expert.act(raw))
            td["action"] = torch.as_tensor(action, dtype=torch.float32)
            td = env.step(td)["next"]
            success |= bool(raw._check_success())
            if expert.done:
                break
        assert expert.done and success

    _at_least(1, (2, 3, 5, 9), check)


@pytest.mark.slow
def test_tilt_rate_over_seeds():
    """TiltUp at 45 degrees: held up by the finger, or tipped over upright onto the wall."""
    env = make_robosuite("tilt", seed=0)
    up = 0
    for seed in range(20):
        tilt, *_ = _run_tilt(env, seed)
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
    """A box not upright after the tilt is pushed and tilted once more, then the expert stops.

    Constructed: every tilt is cut short by a fall (:func:`_run_with_falls`), so the box is never
    upright. Read from the phase codes and the box pose, not from the expert's own flags: after
    the first tilt phase a push phase comes again, at most ``max_retries`` times; with
    ``max_retries=0`` no push follows a tilt.
    """
    env = make_robosuite("tilt", seed=0)
    runs = {}
    for retries in (0, 1):
        expert = TiltExpert(max_retries=retries, tilt_kwargs={"scoop": False})
        names, tilts, _ = _run_with_falls(env, 0, expert, stop_at_retry=False)
        first_tilt = names.index("tilt")
        pushed_again = any(p in PUSH_PHASES for p in names[first_tilt:])
        runs[retries] = (pushed_again, expert.retries, tilts[-1], len(names), expert.done)
    assert runs[0][:2] == (False, 0) and runs[1][:2] == (True, 1)
    # it gave up (nothing pinched) well before the bench's 300 steps
    for _, _, tilt, steps, done in runs.values():
        assert done and tilt < 75.0 and steps < 300
    assert runs[1][3] > runs[0][3]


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


def test_scoop_hold_leaves_the_lip_off_the_box():
    """After the scoop's hold the lip is clear of the box (MuJoCo's geom distance), so that the
    release that follows cannot drag the box up or over (it did on seeds 5 and 19: the hold's
    target chased the pressing goal and left the lip on the bottom face). 2 of 7 scooped
    episodes (2.5-3.6 cm boxes; each of them passed; from starts perturbed by 1e-4, seed 19's
    tilt once did not scoop and once its lip stayed on the box)."""
    env = make_robosuite("tilt", seed=0)

    def check(seed):
        expert, rec = _run_expert(env, seed, max_steps=200)
        assert expert.tilt is not None and expert.tilt.mode == "scoop"
        names = rec["phase"]
        assert "release" in names
        end = names.index("release")  # the first step after the hold
        assert names[end - 1] == "hold"
        # (mj_geomDistance now and then returns 0 for this box / box pair out of contact: take
        # the largest of the hold's last 3 steps, and the release's first)
        assert max(rec["lip_box"][end - 3 : end]) > 0.01 and rec["lip_box"][end] > 0.01
        assert any(rec["success"])

    _at_least(2, (5, 19, 9, 25, 30, 38, 41), check)


def test_short_thick_box_is_pushed_low():
    """Boxes shorter than 12 cm across the wall and thinner than 4.1 cm are pushed with the
    fingertips at their lowest (the grip site 1.5 cm up), others at the thickness less 2 cm
    (``PushToWall``'s geometry, from constructed boxes: no physics)."""
    env = make_robosuite("tilt", seed=0)
    for half, low in [((0.05, 0.051, 0.0185), True), ((0.05, 0.065, 0.0185), False),
                      ((0.05, 0.051, 0.021), False), ((0.05, 0.051, 0.012), True)]:  # fmt: skip
        _place_box(env, np.array(half), 0.0, 0.05)
        thick = 2 * half[2]
        want = TABLE_TOP + (0.015 if low else max(0.015, thick - 0.02))
        assert PushToWall(env).site_height == pytest.approx(want), half
        high = TABLE_TOP + max(0.015, thick - 0.02)
        assert PushToWall(env, low_below=0.0).site_height == pytest.approx(high), half


def test_short_thick_box_pushed_low_is_scooped():
    """Short 3.7-4.0 cm boxes (seed 267: 3.7 x 10.2 cm): pushed low, the tilt scoops and the box
    stays near the table (1 of 4 episodes; each of them did); pushed at the thick boxes' height
    (``low_below=0``) the lip and the wall carry it flat up the wall toward the 15 cm wall's top
    and the episode fails (1 of 4; each of these was carried up, seed 3's box was not)."""
    env = make_robosuite("tilt", seed=0)

    def short_thick(seed):
        seeded_reset(env, seed)
        m = env.sim.model._model
        size = 2 * m.geom_size[m.geom("box_g0").id]
        assert 0.036 <= size[2] < 0.041 and size[:2].min() < 0.12
        assert PushToWall(env).site_height == pytest.approx(TABLE_TOP + 0.015)

    def low(seed):
        short_thick(seed)
        expert, rec = _run_expert(env, seed, max_steps=200)
        tilting = [low for low, p in zip(rec["low"], rec["phase"]) if p == "tilt"]
        assert expert.tilt.mode == "scoop" and max(tilting) < 0.05 and any(rec["success"])

    def high(seed):
        short_thick(seed)
        seeded_reset(env, seed)
        expert = TiltExpert(push_kwargs={"low_below": 0.0})
        expert.reset(env, seed)
        lows = []
        for _ in range(120):
            env.step(expert.act(env))
            lows.append(float(_corners(env)[:, 2].min() - TABLE_TOP))
        # carried up the wall: off the table by more than the low push ever lifts it (5 cm);
        # 10-15 cm here, 5.6-9.8 cm from starts perturbed by 1e-4
        assert max(lows) > 0.05

    _at_least(1, (267, 3, 2, 24), low)
    _at_least(1, (267, 2, 24, 32), high)


_FALL_BOX = np.array([0.06, 0.05, 0.022])  # 12 x 10 x 4.4 cm, dragged up (no scoop)


def _run_with_falls(env, seed: int, expert: TiltExpert, stop_at_retry: bool, max_steps: int = 300):
    """Place :data:`_FALL_BOX` 2 cm from the wall, square to it (pushed straight in, it ends
    flush), run ``expert``, and each time a tilt phase has the box 20 degrees up, teleport it
    back flat, at rest, 6 cm beside the fingers (nothing interpenetrates; the drag's x
    correction moves the fingers 2 mm a step). Until ``expert.done``, or with ``stop_at_retry``
    the first push phase after a fall. Returns per-step phase names, tilts (degrees) and the
    index of the first step after each fall."""
    seeded_reset(env, seed)  # the robot's initial joint noise of the seed
    _place_box(env, _FALL_BOX, 0.0, 0.02)
    expert.reset(env, seed)
    names, tilts, falls, armed = [], [], [], False
    for _ in range(max_steps):
        env.step(expert.act(env))
        names.append(PHASE_NAMES[expert.phase[-1]])
        tilts.append(_tilt_deg(env))
        armed |= names[-1] == "tilt" and names[-2:-1] != ["tilt"]  # a tilt phase begins
        if armed and names[-1] == "tilt" and tilts[-1] > 20.0:
            armed = False  # one fall per tilt phase
            site = env.sim.data._data.site("gripper0_right_grip_site").xpos
            x = float(site[0]) + 0.06 + _FALL_BOX[0]
            x = x if x < 0.2 else float(site[0]) - 0.06 - _FALL_BOX[0]  # stay on the table
            _place_box(env, _FALL_BOX, x, 0.0005)
            assert _tilt_deg(env) < 0.1 and not _gripper_touches_box(env)
            falls.append(len(names))
        if expert.done or (stop_at_retry and falls and names[-1] in PUSH_PHASES):
            break
    return names, tilts, falls


def test_box_fallen_back_flat_ends_the_tilt():
    """A box that rose and fell back flat ends the tilt within a step or two (the tilt's drop from
    its peak, ``fell``), instead of tilting on to ``max_steps`` (120), and the expert pushes again.

    The fall is constructed, not waited for (which seed's box falls back is chaotic and differs
    across CPUs): :func:`_run_with_falls`. Whether the retry then lifts the box is left to the
    rate tests.
    """
    env = make_robosuite("tilt", seed=0)
    raised = 0
    for seed in (0, 1, 2):
        expert = TiltExpert(tilt_kwargs={"scoop": False})
        names, tilts, falls = _run_with_falls(env, seed, expert, stop_at_retry=True)
        if not falls:  # the drag did not get it 20 degrees up: no fall to test
            continue
        raised += 1
        fell_at = falls[0]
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
    # raised 3 of 3 when written (~21 degrees after ~20 drag steps; 8 of 8 placed up to 4 mm off
    # centre, 2-2.1 cm from the wall); one may miss elsewhere
    assert raised >= 2


def _stand_upright(env, half: np.ndarray, x: float) -> None:
    """Construct the upright box: on its former wall-side end face, its top face toward the wall
    (0.5 mm off it), its bottom face toward the robot, at rest, centre x ``x``."""
    env.set_box_half_size(half)
    c = np.sqrt(0.5)  # -90 degrees about x: the box's thin axis (z) along +y, its y axis down
    qpos = [x, WALL_FACE_Y - half[2] - 0.0005, TABLE_TOP + half[1], c, -c, 0.0, 0.0]
    env.sim.data.set_joint_qpos(env.box.joints[0], np.array(qpos))
    env.sim.data.set_joint_qvel(env.box.joints[0], np.zeros(6))
    env.sim.forward()


@pytest.mark.parametrize(
    "thick, pinch",
    [
        (0.021, {"angle": 65.0, "shift": -0.003, "depth": 0.006, "open_steps": 3}),  # thinnest
        (0.030, {"angle": 60.0, "shift": -0.003, "depth": 0.006, "open_steps": 3}),  # thin
        (0.044, {"angle": 60.0, "shift": -0.006, "depth": 0.01, "open_steps": 5}),  # thick
    ],
)
def test_pinch_settings_follow_the_box_thickness(thick, pinch):
    """A box below 2.5 cm is pinched at 65 degrees (:data:`THINNEST_PINCH`), below 3.6 cm with
    the thin settings, else the thick ones. Constructed: the box is placed flat 2 cm from the
    wall and, at the tilt's first step, stood upright beside the fingers (:func:`_stand_upright`);
    the tilt then finds it past its target and the pinch starts. Whether the pinch lifts it is
    left to the rate tests."""
    env = make_robosuite("tilt", seed=0)
    half = np.array([0.06, 0.05, thick / 2])
    seeded_reset(env, 0)
    _place_box(env, half, 0.0, 0.02)
    expert = TiltExpert()
    expert.reset(env, 0)
    stood = False
    for _ in range(150):
        env.step(expert.act(env))
        if expert.pinch is not None:
            break
        if PHASE_NAMES[expert.phase[-1]] == "tilt" and not stood:
            site = env.sim.data._data.site("gripper0_right_grip_site").xpos
            _stand_upright(env, half, float(site[0]) + 0.06 + half[0])
            assert _tilt_deg(env) > 89.9 and not _gripper_touches_box(env)
            stood = True
    assert stood and expert.pinch is not None and expert.upright and expert.retries == 0
    got = expert.pinch
    assert got.angle == pytest.approx(np.radians(pinch["angle"]))
    assert (got.shift, got.depth, got.open_steps) == pytest.approx(
        (pinch["shift"], pinch["depth"], pinch["open_steps"])
    )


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


@pytest.mark.parametrize("name", ["", "phases", "geometry", "push", "tilt_up", "pinch", "expert"])
def test_docstring_examples(name):
    """Every example of the package's files runs and prints what it says. ``TiltExpert`` is
    re-homed to the package (its dataset name), so the package's doctests hold its class and
    property examples and its methods' examples are collected from its class here."""
    import doctest
    import importlib

    module = importlib.import_module("torchrl_hdp.experts.tilt" + (f".{name}" if name else ""))
    finder = doctest.DocTestFinder()
    tests = finder.find(module)
    if name == "expert":
        for attr, fn in vars(TiltExpert).items():
            if callable(fn) and fn.__doc__:
                tests += finder.find(fn, f"TiltExpert.{attr}", module=False, globs=vars(module))
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for test in tests:
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.attempted > 0 and result.failed == 0


def test_a_nan_goal_ends_the_attempt_with_its_reason_and_the_arm_held():
    """The degenerate case built by hand: a NaN standoff puts the push's first goal at NaN."""
    from torchrl_hdp.envs.robosuite_sim import eef_pose

    env = make_robosuite("tilt", seed=0, absolute=True)
    expert = TiltExpert()
    expert.reset(env, 0)
    expert.push.standoff = float("nan")
    hold = eef_pose(env)[:3]
    action = expert.act(env)
    assert expert.done and expert.failure.startswith("non-finite goal")
    assert "'approach'" in expert.failure  # the phase it failed in
    assert np.isfinite(action).all()
    np.testing.assert_allclose(action[:3], hold)  # holds still where the arm is
    np.testing.assert_array_equal(expert.act(env), action)  # ... and keeps holding
    expert.reset(env, 0)
    assert expert.failure is None and not expert.done
