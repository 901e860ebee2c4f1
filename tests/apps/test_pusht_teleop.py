"""Push-T teleoperation, headless (SDL dummy driver) with scripted mouse events."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
pygame = pytest.importorskip("pygame")

from torchrl_hdp.apps.pusht_teleop import PushTTeleop  # noqa: E402
from torchrl_hdp.envs.pusht_sim import reference_initial_state  # noqa: E402


def _motion(x: float, y: float):
    return [pygame.event.Event(pygame.MOUSEMOTION, pos=(int(x), int(y)), rel=(0, 0), buttons=())]


@pytest.fixture()
def tele():
    t = PushTTeleop(fps=0)
    yield t
    t.close()


def test_mouse_drives_agent_and_episode_is_recorded(tele) -> None:
    ax, ay = reference_initial_state(0)[:2]
    path = np.stack([np.linspace(ax, ax + 60, 12), np.full(12, ay)], -1)
    script = [_motion(ax + 100, ay)]  # far from the agent: not engaged, nothing recorded
    script += [_motion(*p) for p in path]
    ep = tele.run_episode(seed=0, script=script)
    assert ep is not None and ep.shape[0] == 12
    torch.testing.assert_close(ep["action"][:, 0], torch.tensor(path[:, 0].astype(int)).float())
    assert ep["next", "agent_pos"][-1, 0] > ax + 30  # the agent followed the mouse
    for key in ("observation", "in_contact", "contact_point", "object_pose", "seed", "reward"):
        assert key in ep.keys()


def test_no_engagement_records_nothing(tele) -> None:
    assert tele.run_episode(seed=0, script=[[]] * 3) is None


def test_restart_and_quit_keys(tele) -> None:
    ax, ay = reference_initial_state(1)[:2]
    r = [pygame.event.Event(pygame.KEYDOWN, key=pygame.K_r, mod=0, unicode="r", scancode=0)]
    assert tele.run_episode(seed=1, script=[_motion(ax, ay), r]) is None
    assert not tele.quit
    q = [pygame.event.Event(pygame.KEYDOWN, key=pygame.K_q, mod=0, unicode="q", scancode=0)]
    assert tele.run_episode(seed=1, script=[q]) is None
    assert tele.quit


def test_episode_writes_in_native_format(tele, tmp_path) -> None:
    episodes = pytest.importorskip("torchrl_hdp.data.episodes")
    ax, ay = reference_initial_state(2)[:2]
    ep = tele.run_episode(seed=2, script=[_motion(ax, ay + k) for k in range(5)])
    episodes.write_episode(tmp_path, 0, ep, meta={"task": "pusht", "source": "teleop"})
    (back,) = episodes.load_dataset(tmp_path)
    torch.testing.assert_close(back["action"], ep["action"])
