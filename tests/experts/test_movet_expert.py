"""Move-T demonstrators: the push model against hand-derived motions, the interface, and each
mode's episodes (k of n seeds, never one seed's outcome), the end-zone hold and its labels.

The push model's expectations come from rigid-body arguments (a push through the centre of mass
translates the T by the push; an off-centre push turns it toward the side the torque says);
episode checks read the task's own scores (``stage2_success`` at the last step) and MuJoCo's
state, and require k of n seeds (:func:`physics_helpers.at_least`).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

pytest.importorskip("robosuite")

from physics_helpers import at_least  # noqa: E402

from torchrl_hdp.data.contacts import phased_objective_contacts  # noqa: E402
from torchrl_hdp.envs import movet as mt  # noqa: E402
from torchrl_hdp.envs.robosuite_sim import (  # noqa: E402
    finger_positions,
    make_robosuite,
    seeded_reset,
)
from torchrl_hdp.experts import movet as ex  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")


@functools.cache
def _env():
    return make_robosuite("movet", seed=0, control_freq=5, horizon=800)


def _episode(env, expert, seed: int, max_steps: int = 800) -> dict:
    """Run one demonstration; per-step fingers, contact flags, T poses (xyzw) before each action."""
    from torchrl_hdp.envs.robosuite_sim import (
        contact_geom_ids,
        contacts_from_data,
        object_geom_ids,
        object_pose,
    )

    seeded_reset(env, seed)
    expert.reset(env, seed)
    d = env.sim.data._data
    fingers_g, obj_g = contact_geom_ids(env), object_geom_ids(env)  # whole fingers on Move-T
    rows = {"fingers": [], "in_contact": [], "object_pose": [], "t_pose": []}
    while not expert.done and len(expert.phase) < max_steps:
        rows["fingers"].append(finger_positions(env))
        rows["in_contact"].append(contacts_from_data(d, fingers_g, obj_g)[0])
        rows["object_pose"].append(object_pose(env))
        rows["t_pose"].append(env.t_pose2d())
        env.step(expert.act(env))
    return {k: np.asarray(v) for k, v in rows.items()}


# ----------------------------------------------------------------------------- push model


def test_push_through_the_centre_of_mass_translates():
    pose = np.array([0.1, -0.05, 0.0])
    # the stem's end midpoint (0, -0.12) pushed straight up (+y): the line through the CoM
    out = ex.push_model_rollout(pose, np.array([[0.1, -0.17]]), np.array([[0.0, 1.0]]), 15)
    assert out[0, -1] == pytest.approx([0.1, -0.05 + 15 * 0.002, 0.0], abs=1e-9)
    # the same in a turned frame: the T at yaw 1, pushed along its own +y at its stem's end
    c, s = math.cos(1.0), math.sin(1.0)
    pose = np.array([0.0, 0.0, 1.0])
    contact = np.array([[s * 0.12, -c * 0.12]])
    out = ex.push_model_rollout(pose, contact, np.array([[-s, c]]), 10)
    assert out[0, -1] == pytest.approx([-s * 0.02, c * 0.02, 1.0], abs=1e-9)


def test_off_centre_push_turns_toward_the_torque():
    pose = np.array([0.0, 0.0, 0.0])
    # the bar's lower edge at x = +0.06, pushed up: torque (0.06, .) x (0, 1) > 0, CCW
    right = ex.push_model_rollout(pose, np.array([[0.06, 0.0]]), np.array([[0.0, 1.0]]), 10)
    left = ex.push_model_rollout(pose, np.array([[-0.06, 0.0]]), np.array([[0.0, 1.0]]), 10)
    assert right[0, -1, 2] > 0.01 and left[0, -1, 2] < -0.01
    assert right[0, -1, 2] == pytest.approx(-left[0, -1, 2])  # mirror images
    # the CoM moves less than the pusher (part of the push turns the T)
    assert 0 < right[0, -1, 1] < 0.02


def test_pushing_away_from_the_edge_moves_nothing():
    """A pusher at the stem's end moving outward (away from the T) leaves it in place."""
    pose = np.array([0.0, 0.0, 0.3])
    rot = ex._rot(np.array(0.3))
    tip = rot @ np.array([0.0, -0.12])
    out = ex.push_model_rollout(pose, tip[None], (rot @ np.array([0.0, -1.0]))[None], 5)
    assert out[0, -1] == pytest.approx(pose)


# ----------------------------------------------------------------------------- interface


def test_interface_and_bad_input():
    with pytest.raises(ValueError, match="mode must be one of"):
        ex.MoveTExpert("carry")
    with pytest.raises(ValueError, match="MoveT env"):
        ex.MoveTExpert("push").reset(make_robosuite("lift", seed=0))
    expert = ex.MoveTExpert("push")
    assert expert.phase_name is None and not expert.done
    with pytest.raises(ValueError, match="reset"):
        expert.act(_env())
    relative = make_robosuite("movet", seed=0, absolute=False, control_freq=5)
    with pytest.raises(ValueError, match="absolute"):
        ex.MoveTExpert("grasp").reset(relative)
    relative.close()


def test_actions_are_bounded_and_downward():
    env = _env()
    expert = ex.MoveTExpert("push", seed=0)
    seeded_reset(env, 2)
    expert.reset(env, 2)
    prev = None
    for _ in range(25):
        a = expert.act(env)
        a5 = mt.robosuite_to_movet_action(a)
        assert a.shape == (7,) and np.isfinite(a).all()
        assert np.allclose(mt.movet_action_to_robosuite(a5), a, atol=1e-9)  # a down rotation
        if prev is not None:  # the commanded target moves at most 2 cm per step
            assert np.linalg.norm(a5[:3] - prev[:3]) <= 0.02 + 1e-9
        prev = a5
        env.step(a)
    assert len(expert.phase) == 25 and set(expert.phase) <= set(ex.PHASE_NAMES)


# ----------------------------------------------------------------------------- episodes


def _check_demo(env, mode: str, imperfect: bool, seed: int) -> None:
    expert = ex.MoveTExpert(mode, imperfect=imperfect, seed=0)
    ep = _episode(env, expert, seed)
    assert expert.done, f"not done in 800 steps (IoU {env.iou():.3f})"
    assert env.stage2_success(), (
        f"last step: IoU {env.iou():.3f}, in the end zone {env.gripper_in_end_zone()}"
    )
    names = [ex.PHASE_NAMES[p] for p in expert.phase]
    used = {"push"} if mode == "push" else {"grasp", "transport", "place", "release"}
    assert used <= set(names)
    if mode == "push":  # never closes on the T: no grasp phases
        assert not {"grasp", "transport"} & set(names)
    # the end-zone hold: fingers (nearly) still for the last T_r steps, within half the reach
    # threshold tau_f, so final_contact labels where they end
    T_r = mt.HORIZONS["T_r"]
    tail = ep["fingers"][-T_r:]
    assert np.linalg.norm(tail - tail[-1], axis=-1).max() < mt.TAU_F / 2
    lab = phased_objective_contacts(
        ep["fingers"], ep["in_contact"], ep["object_pose"], T_r=T_r, R=mt.REWARD_MAX,
        tau_l=mt.TAU_L, tau_r=mt.TAU_R, tau_f=mt.TAU_F, final_contact=True,
    )  # fmt: skip
    # the steps before the final T_r (the way to the end zone) have the final fingers as goal
    last = lab.objective_contact[len(ep["fingers"]) - T_r - 1]
    assert last[6:].tolist() == [1.0, 1.0]
    gap = np.linalg.norm(last[:6].reshape(2, 3) - ep["fingers"][-1], axis=-1)
    assert (gap < mt.TAU_F / 2).all(), gap
    if imperfect:
        assert expert.misoperations, "imperfect mode injected nothing"
        for kind, a, b in expert.misoperations:
            assert kind in ex.MISOPERATIONS and 0 <= a <= b < len(expert.phase)
            if kind == "touch":  # the touch leaves the T (almost) where it was
                moved = np.linalg.norm(ep["t_pose"][min(b, len(ep["t_pose"]) - 1), :2]
                                       - ep["t_pose"][a, :2])  # fmt: skip
                assert moved < 0.006, f"touch moved the T {moved * 1000:.1f} mm"


def test_grasp_mode_demonstrations():
    env = _env()
    at_least(2, (0, 1, 2, 3), lambda s: _check_demo(env, "grasp", False, s))


def test_grasp_mode_imperfect_demonstrations():
    env = _env()
    at_least(2, (4, 5, 6, 7), lambda s: _check_demo(env, "grasp", True, s))


@pytest.mark.slow
def test_push_mode_demonstrations():
    env = _env()
    at_least(2, (0, 2, 3, 5), lambda s: _check_demo(env, "push", False, s))


@pytest.mark.slow
def test_push_mode_imperfect_demonstrations():
    env = _env()
    at_least(2, (3, 5, 6, 8), lambda s: _check_demo(env, "push", True, s))


def test_push_mode_first_pushes_bring_the_t_closer():
    """Over the first 120 steps the pushes cut the outline-vertex distance to the target."""
    env = _env()

    def check(seed):
        expert = ex.MoveTExpert("push", seed=0)
        seeded_reset(env, seed)
        expert.reset(env, seed)
        start = float(ex._cost(np.array(env.t_pose2d()), np.array(mt.TARGET_POSE)))
        for _ in range(120):
            env.step(expert.act(env))
        now = float(ex._cost(np.array(env.t_pose2d()), np.array(mt.TARGET_POSE)))
        assert now < 0.6 * start, f"{start:.3f} -> {now:.3f}"
        assert not env.t_off_table()

    at_least(2, (1, 4, 7, 9), check)


@pytest.mark.parametrize("module", ["movet", "movet_motion", "movet_push", "movet_grasp"])
def test_docstring_examples(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(f"torchrl_hdp.experts.{module}"),
                             optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
