"""Tilt demonstrator, push phase: the box ends flat against the wall, still lying on the table.

Expectations come from MuJoCo's model and data by *name* (``box_g0`` corners from ``geom_xpos`` /
``geom_xmat`` / ``geom_size``, the contact list's ``box_g0`` / ``wall_collision`` pairs) and the
wall plane y = 0.30, not from the demonstrator's own helpers.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

pytest.importorskip("robosuite")
mujoco = pytest.importorskip("mujoco")

from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset  # noqa: E402
from torchrl_hdp.experts import tilt as tilt_expert  # noqa: E402
from torchrl_hdp.experts.tilt import PUSH_PHASES, PushToWall  # noqa: E402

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
    # still lying flat on the table
    assert corners[:, 2].min() == pytest.approx(TABLE_TOP, abs=2e-3)
    bottom = corners[np.argsort(corners[:, 2])[:4]]
    assert np.ptp(bottom[:, 2]) < 3e-3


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
    assert flush >= 19


def test_relative_actions_rejected():
    env = make_robosuite("tilt", seed=0, absolute=False)
    with pytest.raises(ValueError, match="absolute"):
        PushToWall(env)


def test_docstring_examples():
    import doctest

    result = doctest.testmod(tilt_expert, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
