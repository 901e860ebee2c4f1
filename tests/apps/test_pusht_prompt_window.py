"""The interactive prompt window, headless (SDL dummy driver) with scripted clicks and keys."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
pygame = pytest.importorskip("pygame")

from prompt_helpers import START, trained_toy_policy  # noqa: E402 (tests/eval, see pyproject)

from torchrl_hdp.apps.pusht_prompt_window import PushTPromptWindow  # noqa: E402

TOY_TAU = 30.0  # the toy planner lands within ~30 px of its contact (see tests/eval)


@pytest.fixture()
def window():
    policy = trained_toy_policy()
    torch.manual_seed(0)  # after the (cached) training: the same samples in any test order
    win = PushTPromptWindow(policy, fps=0, tau_f=TOY_TAU, window_size=256)
    yield win
    win.close()


def _dist(steps, point) -> torch.Tensor:
    agent = torch.stack([s["agent_pos"] for s in steps])
    return (agent - torch.tensor(point)).norm(dim=-1)


def test_a_click_places_a_prompt_and_the_agent_heads_to_it(window, tmp_path):
    target = (400.0, 120.0)
    script = [[]] * 3 + [[window.click(*target)]] + [[]] * 56
    steps = window.run(state=START, script=script)
    assert len(steps) == 60
    # the click (window pixels, half size) became a prompt in world coordinates
    assert torch.isnan(steps[2]["prompt"]).all()
    assert steps[3]["prompt"].tolist() == [400.0, 120.0, 1.0]
    assert steps[3]["objective_contact"].tolist() == [400.0, 120.0, 1.0]
    assert bool(steps[3]["replanned"])  # a fresh plan for the new prompt at once
    d = _dist(steps, target)
    assert d[3] > 4 * TOY_TAU and d[3:].min() <= TOY_TAU  # from far away to the prompt
    reached = [bool(s["prompt_reached"]) for s in steps]
    k = reached.index(True)
    assert d[k] <= TOY_TAU and (d[:k] > TOY_TAU).all()  # popped at the first step within reach
    assert torch.isnan(steps[-1]["prompt"]).all()  # then the Guider took over again
    # the whole interaction is in the recording
    rrd = window.save(tmp_path / "session.rrd")
    from rerun.chunk import RrdReader

    entities = {c.entity_path for c in RrdReader(rrd).stream().collect().stream()}
    assert {"/world/prompt", "/world/contact/guider", "/world/plan/predicted",
            "/world/agent"} <= entities
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify",
                             str(rrd)], capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stderr


def test_right_click_clears_space_pauses_and_bad_clicks_are_reported(window):
    K = pygame
    script = [[window.click(400, 120), window.click(400, 400)], [],
              [window.click(0, 0, button=3)], [],
              [window.key(K.K_SPACE)], [], [window.click(300, 300)], [],
              [window.key(K.K_SPACE)], []]
    steps = window.run(state=START, script=script)
    assert steps[0]["prompts_pending"].item() == 2
    assert steps[0]["prompt"].tolist() == [400.0, 120.0, 1.0]
    assert steps[2]["prompts_pending"].item() == 0 and torch.isnan(steps[2]["prompt"]).all()
    # frames 4-7 paused: no env steps, but the click while paused was queued
    assert len(steps) == len(script) - 4
    assert steps[4]["prompt"].tolist() == [300.0, 300.0, 1.0]
    assert not window.message
    window.queue.clear()
    window.run(state=START, script=[[pygame.event.Event(
        pygame.MOUSEBUTTONDOWN, pos=(300, 10), button=1)]])  # x = 600 px: off the table
    assert "outside the workspace" in window.message and window.queue.pending() == [0]


def test_next_and_quit_keys(window):
    steps = window.run(state=START, script=[[], [window.key(pygame.K_n)], [],
                                            [window.key(pygame.K_q)], []])
    assert len(steps) == 2 and window.quit
    assert steps[1]["agent_pos"].tolist() != list(START[:2])  # the next episode: seed 100001
