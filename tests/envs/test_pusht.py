"""Push-T env: reference physics and geometry, contacts, specs, batching, bad input, render."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import torch
from shapely.geometry import Point
from tensordict import TensorDict
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from torchrl_hdp.envs.pusht import PushTEnv, render_pusht
from torchrl_hdp.envs.pusht_sim import GOAL_POSE, coverage_of, t_polygon

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def _expected_reference_state(seed: int) -> tuple[float, float, float, float, float]:
    # The reference's formulas, written out here independently of the env's code.
    rs = np.random.RandomState(seed=seed)
    ax, ay = rs.randint(50, 450), rs.randint(50, 450)
    bx, by = rs.randint(100, 400), rs.randint(100, 400)
    th = rs.randn() * 2 * np.pi - np.pi
    return float(ax), float(ay), float(bx), float(by), float(th)


def _legacy_origin(bx: float, by: float, th: float) -> tuple[float, float]:
    # The reference places the un-rotated T's origin at (bx, by), so its centre of gravity is at
    # (bx, by + 45), then turns the body about that point: origin = cog - R(th) (0, 45).
    return bx + 45.0 * math.sin(th), by + 45.0 - 45.0 * math.cos(th)


@pytest.mark.parametrize("seed", range(10))
def test_reset_matches_reference_initial_state(seed: int) -> None:
    env = PushTEnv()
    env.set_seed(seed)
    td = env.reset()
    ax, ay, bx, by, th = _expected_reference_state(seed)
    torch.testing.assert_close(td["agent_pos"], torch.tensor([ax, ay]))
    # The reference runs one physics step after placing the state; the block only moves if the
    # draw overlaps the agent or a wall, so compare the pose only when it is clear of both.
    ox, oy = _legacy_origin(bx, by, th)
    poly = t_polygon((ox, oy, th))
    if poly.distance(Point(ax, ay)) > 20.0 and min(poly.bounds) > 10 and max(poly.bounds) < 500:
        torch.testing.assert_close(
            td["block_pose"], torch.tensor([ox, oy, th % (2 * math.pi)]), atol=1e-3, rtol=0
        )
    torch.testing.assert_close(td["object_pose"], td["block_pose"])


def test_seeded_resets_are_the_reference_s_not_the_drawn_pose() -> None:
    """Over 20 seeds the block is where the reference's order puts it, and on average ~57 px
    (90 |sin(theta / 2)|) from the drawn xy, where the other order would put it."""
    env = PushTEnv(seed=0)
    moved, checked = [], 0
    for seed in range(20):
        td = env.reset()
        ax, ay, bx, by, th = _expected_reference_state(seed)
        ox, oy = _legacy_origin(bx, by, th)
        poly = t_polygon((ox, oy, th))
        if poly.distance(Point(ax, ay)) > 20.0 and min(poly.bounds) > 10 and max(poly.bounds) < 500:
            assert td["block_pose"][:2].tolist() == pytest.approx([ox, oy], abs=1e-3)
            checked += 1
        moved.append(math.hypot(td["block_pose"][0].item() - bx, td["block_pose"][1].item() - by))
    assert checked >= 15
    assert 30.0 < np.mean(moved) < 80.0 and max(moved) <= 90.0 + 1e-3


@pytest.mark.parametrize(
    "th, origin",
    [(0.0, (250.0, 260.0)), (math.pi / 2, (295.0, 305.0)), (math.pi, (250.0, 350.0)),
     (-math.pi / 2, (205.0, 305.0))],
)
def test_reset_state_conventions(th: float, origin: tuple[float, float]) -> None:
    """``"pose"`` puts the block exactly at the given pose; ``"reference"`` applies the reference's
    order, which moves the origin by (45 sin th, 45 (1 - cos th)) — the hand-computed values."""
    state = [60.0, 60.0, 250.0, 260.0, th]
    exact = PushTEnv().reset(reset_state=state)
    assert exact["block_pose"][:2].tolist() == pytest.approx([250.0, 260.0], abs=1e-4)
    ref = PushTEnv(reset_state_convention="reference").reset(reset_state=state)
    assert ref["block_pose"][:2].tolist() == pytest.approx(list(origin), abs=1e-4)
    assert ref["block_pose"][2].item() == pytest.approx(th % (2 * math.pi), abs=1e-5)
    with pytest.raises(ValueError, match="reset_state_convention"):
        PushTEnv(reset_state_convention="legacy")


def test_reference_convention_validates_the_pose_it_reaches() -> None:
    # at theta = pi the exact pose's T spans y 310..430; the reference's order moves the origin
    # to 430 + 90 = 520, outside the walls
    env = PushTEnv(reset_state_convention="reference")
    with pytest.raises(ValueError, match="overlaps the walls"):
        env.reset(reset_state=[60.0, 60.0, 256.0, 430.0, math.pi])
    PushTEnv().reset(reset_state=[60.0, 60.0, 256.0, 430.0, math.pi])  # the exact pose fits


def test_consecutive_resets_follow_seed_sequence() -> None:
    env = PushTEnv(seed=3)
    env.reset()
    td = env.reset()
    assert td["agent_pos"].tolist() == list(_expected_reference_state(4)[:2])


def _shift_goal(dx_local: float, dy_local: float) -> tuple[float, float, float]:
    x, y, th = GOAL_POSE
    c, s = math.cos(th), math.sin(th)
    return (x + c * dx_local - s * dy_local, y + s * dx_local + c * dy_local, th)


def test_coverage_goal_and_hand_computed_offsets() -> None:
    assert coverage_of(GOAL_POSE) == pytest.approx(1.0)
    # Shift along the bar (local x) by 10: bar overlap (120-10)*30, stem overlap (30-10)*90.
    expected_x = ((120 - 10) * 30 + (30 - 10) * 90) / 6300
    assert coverage_of(_shift_goal(10.0, 0.0)) == pytest.approx(expected_x, abs=1e-9)
    # Shift along the stem (local y) by 6: bar (30-6)*120 + stem (90-6)*30 + the shifted bar
    # entering the goal stem, 6*30.
    expected_y = ((30 - 6) * 120 + (90 - 6) * 30 + 6 * 30) / 6300
    assert coverage_of(_shift_goal(0.0, 6.0)) == pytest.approx(expected_y, abs=1e-9)
    assert coverage_of((100.0, 450.0, 0.0)) == 0.0


def test_reward_and_success_at_goal() -> None:
    env = PushTEnv()
    x, y, th = GOAL_POSE
    env.reset(reset_state=[60.0, 60.0, x, y, th])
    td = env.step(TensorDict({"action": torch.tensor([60.0, 60.0])}, []))["next"]
    assert td["coverage"].item() == pytest.approx(1.0, abs=1e-5)
    assert td["reward"].item() == pytest.approx(1.0)
    assert td["success"].item() and td["terminated"].item() and td["done"].item()
    assert not td["truncated"].item()


def test_pd_control_matches_independent_integration() -> None:
    env = PushTEnv()
    start, target = np.array([100.0, 100.0]), np.array([300.0, 150.0])
    env.reset(reset_state=[*start, 400.0, 300.0, 0.0])  # block far from the path
    p, v = start.copy(), np.zeros(2)
    dt = 0.01
    for step in range(20):
        td = env.step(TensorDict({"action": torch.tensor(target, dtype=torch.float32)}, []))
        td = td["next"]
        for _ in range(10):  # semi-implicit Euler, as pymunk integrates a kinematic body
            v = v + (100.0 * (target - p) + 20.0 * (0.0 - v)) * dt
            p = p + v * dt
        np.testing.assert_allclose(td["agent_pos"].numpy(), p, atol=1e-3)
        assert not td["in_contact"].item()
        if step == 14:  # ~critically damped (k_v = 2 sqrt(k_p)): within 2 px after 1.5 s
            assert np.linalg.norm(p - target) < 2.0
    assert np.linalg.norm(td["agent_pos"].numpy() - target) < 0.5


def test_contact_flag_and_point_on_known_edge() -> None:
    env = PushTEnv()
    # Block upright at (256, 300): its top edge (local y = 0) is the world line y = 300,
    # x in [196, 316]. Drive the agent straight down onto the middle of that edge.
    td = env.reset(reset_state=[256.0, 240.0, 256.0, 300.0, 0.0])
    assert not td["in_contact"].item() and td["contact_point"].abs().sum() == 0
    touched = None
    for _ in range(10):
        td = env.step(td.set("action", torch.tensor([256.0, 320.0])))["next"]
        if td["in_contact"].item():
            touched = td
            break
        assert td["contact_point"].abs().sum() == 0
        td = td.exclude("in_contact")
    assert touched is not None, "the agent never touched the block"
    cp = touched["contact_point"][0]
    bx, by, _ = touched["block_pose"].tolist()
    assert abs(cp[0].item() - 256.0) < 0.5
    assert abs(cp[1].item() - by) < 1.0  # on the (moving) top edge
    assert by > 300.0  # the push moved the block down
    # The agent's centre is one radius above the contact point.
    assert abs(touched["agent_pos"][1].item() + 15.0 - cp[1].item()) < 2.0


def test_observation_layout() -> None:
    env = PushTEnv(seed=1)
    td = env.reset()
    obs = td["observation"]
    torch.testing.assert_close(obs[:18], td["keypoints"].reshape(-1))
    torch.testing.assert_close(obs[18:], td["agent_pos"])
    torch.testing.assert_close(td["fingers"][0], td["agent_pos"])
    # Keypoint 0 is the outline vertex (-60, 0) in the T's frame.
    bx, by, th = td["block_pose"].tolist()
    k0 = (bx - 60 * math.cos(th), by - 60 * math.sin(th))
    torch.testing.assert_close(td["keypoints"][0], torch.tensor(k0), atol=1e-3, rtol=0)


def test_check_env_specs() -> None:
    check_env_specs(PushTEnv(seed=0))


def test_truncation_at_max_steps() -> None:
    env = PushTEnv(seed=0, max_steps=5)
    td = env.rollout(10, break_when_any_done=True)
    assert td.shape == (5,)
    assert td["next", "truncated"][-1].item() and td["next", "done"][-1].item()


def test_serial_env_rollout_and_reset_state() -> None:
    env = SerialEnv(2, functools.partial(PushTEnv, seed=0))
    states = torch.tensor([[60.0, 60.0, 256.0, 256.0, 0.0], [450.0, 450.0, 200.0, 200.0, 1.0]])
    td = env.reset(TensorDict({"reset_state": states}, [2]))
    torch.testing.assert_close(td["agent_pos"], states[:, :2])
    out = env.rollout(4, auto_reset=False, tensordict=td)
    assert out.shape == (2, 4)
    assert out["next", "observation"].shape == (2, 4, 20)
    env.close()


@pytest.mark.slow
def test_parallel_env_rollout() -> None:
    env = ParallelEnv(2, functools.partial(PushTEnv, seed=0))
    env.set_seed(0)
    out = env.rollout(5)
    assert out.shape == (2, 5)
    assert torch.isfinite(out["next", "observation"]).all()
    assert out["next", "contact_point"].shape == (2, 5, 1, 2)
    env.close()


def test_nan_action_raises() -> None:
    env = PushTEnv(seed=0)
    td = env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(td.set("action", torch.tensor([float("nan"), 10.0])))


def test_out_of_workspace_action_is_clipped() -> None:
    a, b = PushTEnv(), PushTEnv()
    for env in (a, b):
        env.reset(reset_state=[256.0, 60.0, 256.0, 300.0, 0.0])
    for _ in range(5):
        ta = a.step(TensorDict({"action": torch.tensor([1e4, -1e4])}, []))["next"]
        tb = b.step(TensorDict({"action": torch.tensor([512.0, 0.0])}, []))["next"]
        torch.testing.assert_close(ta["agent_pos"], tb["agent_pos"])


@pytest.mark.parametrize(
    "agent, block, match",
    [
        ((100.0, 100.0), (256.0, 3.0, 0.0), "walls"),  # bar through the top wall
        ((100.0, 100.0), (480.0, 256.0, 0.0), "walls"),  # bar through the right wall
        ((256.0, 310.0), (256.0, 300.0, 0.0), "overlaps the block"),  # agent inside the bar
        ((10.0, 100.0), (256.0, 256.0, 0.0), "agent .* overlaps the walls"),
        ((100.0, 100.0), (256.0, float("nan"), 0.0), "finite"),
    ],
)
def test_impossible_state_raises(agent, block, match) -> None:
    env = PushTEnv(seed=0)
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.set_state(agent, block)
    with pytest.raises(ValueError, match=match):
        env.reset(reset_state=[*agent, *block])


def test_set_state_keeps_episode() -> None:
    env = PushTEnv(seed=0)
    td = env.reset()
    env.step(td.set("action", torch.tensor([100.0, 100.0])))
    out = env.set_state((60.0, 60.0), GOAL_POSE)
    assert out["coverage"].item() == pytest.approx(1.0, abs=1e-5)
    assert env.step_count == 1


def test_block_polygons() -> None:
    env = PushTEnv()
    env.reset(reset_state=[60.0, 60.0, 256.0, 256.0, 0.0])
    bar, stem = env.block_polygons()
    np.testing.assert_allclose(bar.min(0), [196.0, 256.0])
    np.testing.assert_allclose(stem.max(0), [271.0, 376.0])


def test_render_png_with_overlays(tmp_path) -> None:
    from PIL import Image

    env = PushTEnv()
    td = env.reset(reset_state=[256.0, 240.0, 230.0, 300.0, 0.3])
    for _ in range(3):
        td = env.step(td.set("action", torch.tensor([256.0, 330.0])))["next"]
    overlays = {
        "objective_contact": np.array([[300.0, 320.0, 1.0]]),
        "trajectory": np.stack([np.linspace(256, 320, 8), np.linspace(290, 330, 8)], -1),
        "prompt": (150.0, 400.0),
    }
    img = env.render(overlays=overlays, show_action=True)
    assert img.dtype == np.uint8 and img.shape == (512, 512, 3)
    small = env.render(size=96)
    assert small.shape == (96, 96, 3)
    # The goal T's centre of gravity is green, the agent's centre is blue.
    gx, gy = 256 - 45 * math.sin(math.pi / 4), 256 + 45 * math.cos(math.pi / 4)
    assert tuple(img[int(gy), int(gx)]) == (144, 238, 144)
    ax, ay = td["agent_pos"].round().int().tolist()
    assert tuple(img[ay, ax]) == (65, 105, 225)
    path = tmp_path / "pusht_render.png"
    Image.fromarray(img).save(path)
    assert path.stat().st_size > 1000
    with pytest.raises(ValueError, match="overlays"):
        render_pusht((100, 100), GOAL_POSE, overlays={"bogus": 1})


def test_contact_point_on_rotated_stem_tip() -> None:
    env = PushTEnv()
    # Block at (256, 256) rotated by pi/2: local (u, v) -> world (256 - v, 256 + u), so the stem
    # tip (local v = 120, |u| <= 15) is the world segment x = 136, y in [241, 271].
    td = env.reset(reset_state=[90.0, 256.0, 256.0, 256.0, math.pi / 2])
    for _ in range(10):
        td = env.step(td.set("action", torch.tensor([150.0, 256.0])))["next"]
        if td["in_contact"].item():
            break
    assert td["in_contact"].item()
    cx, cy = td["contact_point"][0].tolist()
    bx, _, th = td["block_pose"].tolist()
    assert abs(cy - 256.0) < 0.5
    assert abs(cx - (bx - 120.0 * math.sin(th))) < 1.0  # on the stem tip as it moves
