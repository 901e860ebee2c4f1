"""Steer a Push-T policy live with prompts: a pygame window in the style of the teleop tool.

The policy runs at ``fps`` control steps per second. Mouse and keys:

* **left click**: queue a prompt at the pointer (a magenta cross; queued ones are smaller
  crosses, numbered). When the agent passes within ``tau_f`` of the active prompt the next one
  becomes active; with the queue empty the Guider is in charge again;
* **right click**: clear the queue;
* **Space**: pause / resume (prompts can be placed while paused); **N**: next episode;
  **Q** / **Esc**: quit.

Drawn each frame: the T, the goal, the agent, the Guider's predicted objective contact (orange
ring), the Actor's predicted chunk (purple polyline) and the prompts. Every step (state, action,
active prompt, the Guider's contact, the contact used, the plan) is kept and written to one
``.rrd`` (episodes one after another on the ``step`` timeline) by :meth:`PushTPromptWindow.save`.

Run it on a trained checkpoint with ``python recipes/pusht_prompt.py CKPT_DIR``. Headless (tests,
CI): ``SDL_VIDEODRIVER=dummy`` and scripted events, see ``tests/apps/test_pusht_prompt_window.py``.

Example:
    >>> import os; os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # doctest: +SKIP
    >>> win = PushTPromptWindow(policy, fps=0)  # doctest: +SKIP
    >>> win.run(seed=0, script=[[win.click(300, 200)]] + [[]] * 20)  # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from torchrl_hdp.apps.pusht_teleop import post_scripted_events
from torchrl_hdp.envs.history import observation_history
from torchrl_hdp.envs.pusht import PushTEnv

__all__ = ["PushTPromptWindow"]


class _PushTFrom(PushTEnv):
    """PushTEnv whose next reset can be a given state (``next_state``), else the seed's."""

    next_state: list[float] | None = None

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        state, self.next_state = self.next_state, None
        if state is not None:
            kwargs["reset_state"] = state
        return super()._reset(tensordict, **kwargs)


class PushTPromptWindow:
    """The policy in a pygame window, steered by mouse prompts; the session goes to a ``.rrd``.

    Args:
        policy: an :class:`~torchrl_hdp.eval.policy.EnvPolicy` (env units).
        T_o: observation history the policy was trained with.
        tau_f: reach threshold of a prompt (px).
        fps: control steps per second; ``0`` runs as fast as possible (tests).
        max_steps: steps per episode.
        window_size: window side in pixels (world coordinates are scaled to it).

    Example:
        >>> import os; os.environ["SDL_VIDEODRIVER"] = "dummy"  # doctest: +SKIP
        >>> PushTPromptWindow(policy, fps=0).close()  # doctest: +SKIP
    """

    def __init__(self, policy: Any, *, T_o: int = 2, tau_f: float = 7.5, fps: int = 10,
                 max_steps: int = 300, window_size: int = 512) -> None:
        os.environ.setdefault("SDL_AUDIODRIVER", "dummy")  # no sound: keep ALSA quiet
        import pygame

        from torchrl_hdp.eval.prompts import PromptedPolicy, PromptQueue

        self.pygame = pygame
        self.base = _PushTFrom(max_steps=max_steps)
        self.env = TransformedEnv(self.base, observation_history(T_o))
        self.prompted = PromptedPolicy(policy, PromptQueue(num_envs=1, tau_f=tau_f))
        self.queue = self.prompted.queue
        self.fps = int(fps)
        self.window_size = int(window_size)
        self.steps: list[TensorDictBase] = []
        self.paused = False
        self.quit = False
        self.message = ""
        pygame.init()
        self.screen = pygame.display.set_mode((self.window_size, self.window_size))
        pygame.display.set_caption("Push-T prompts: left click prompt, right click clear, "
                                   "Space pause, N next, Q quit")
        self.clock = pygame.time.Clock()
        try:
            self.font = pygame.font.Font(None, 22)
        except (ImportError, NotImplementedError, RuntimeError):  # pygame built without fonts
            self.font = None

    # ------------------------------------------------------------------ events
    def _to_world(self, pos: Sequence[float]) -> tuple[float, float]:
        scale = 512.0 / self.window_size
        return (float(pos[0]) * scale, float(pos[1]) * scale)

    def click(self, x: float, y: float, button: int = 1) -> Any:
        """A synthetic mouse click at world point ``(x, y)`` (for scripts and tests).

        Example:
            >>> win.click(100, 100).button  # doctest: +SKIP
            1
        """
        s = self.window_size / 512.0
        return self.pygame.event.Event(self.pygame.MOUSEBUTTONDOWN,
                                       pos=(int(round(x * s)), int(round(y * s))), button=button)

    def key(self, key: int) -> Any:
        """A synthetic key press (e.g. ``pygame.K_SPACE``).

        Example:
            >>> win.key(win.pygame.K_SPACE).type == win.pygame.KEYDOWN  # doctest: +SKIP
            True
        """
        return self.pygame.event.Event(self.pygame.KEYDOWN, key=key)

    def _poll(self) -> str | None:
        """Handle pending events; return "quit", "next" or None."""
        pg = self.pygame
        command = None
        for event in pg.event.get():
            if event.type == pg.QUIT or (event.type == pg.KEYDOWN
                                         and event.key in (pg.K_q, pg.K_ESCAPE)):
                command = "quit"
            elif event.type == pg.KEYDOWN and event.key == pg.K_SPACE:
                self.paused = not self.paused
            elif event.type == pg.KEYDOWN and event.key == pg.K_n:
                command = command or "next"
            elif event.type == pg.MOUSEBUTTONDOWN and event.button == 1:
                try:
                    self.queue.push(self._to_world(event.pos))
                    self.message = ""
                except ValueError as err:  # outside the workspace: say so, keep running
                    self.message = str(err)
            elif event.type == pg.MOUSEBUTTONDOWN and event.button == 3:
                self.queue.clear()
        return command

    # ------------------------------------------------------------------ drawing
    def _show(self, td: TensorDictBase | None) -> None:
        pg = self.pygame
        overlays: dict[str, Any] = {}
        if td is not None:
            plan = td.get("action_plan", None)
            if plan is not None and torch.isfinite(plan).all():
                overlays["trajectory"] = plan.reshape(-1, 2).numpy()
            guess = td.get("guider_contact", None)
            if guess is not None and torch.isfinite(guess).all():
                overlays["objective_contact"] = guess.reshape(1, -1).numpy()
        queued = self.queue.queued(0)
        if len(queued):
            overlays["prompt"] = queued[0, :2].numpy()
        img = self.base.render(size=self.window_size, overlays=overlays)
        pg.surfarray.blit_array(self.screen, np.ascontiguousarray(img.swapaxes(0, 1)))
        s = self.window_size / 512.0
        for k, p in enumerate(queued[1:, :2].tolist(), start=2):
            x, y = p[0] * s, p[1] * s
            for a, b in (((x - 6, y - 6), (x + 6, y + 6)), ((x - 6, y + 6), (x + 6, y - 6))):
                pg.draw.line(self.screen, (255, 0, 255), a, b, 2)
            self._text(str(k), (x + 7, y - 7))
        self._text("x prompt   o Guider's contact   - predicted chunk", (8, 8))
        status = (f"prompts queued: {len(queued)}   step {self.base.step_count}"
                  + ("   PAUSED" if self.paused else "") + (f"   {self.message}"
                                                           if self.message else ""))
        self._text(status, (8, self.window_size - 20))
        pg.display.flip()

    def _text(self, text: str, at: tuple[float, float]) -> None:
        if self.font is not None:
            self.screen.blit(self.font.render(text[:90], True, (20, 20, 20)), at)

    # ------------------------------------------------------------------ the loop
    def _reset(self, seed: int, state: Sequence[float] | None) -> TensorDictBase:
        self.base.set_seed(int(seed))
        self.base.next_state = None if state is None else [float(v) for v in state]
        self.queue.clear()
        return self.env.reset()

    def run(
        self,
        seed: int = 100_000,
        *,
        state: Sequence[float] | None = None,
        script: Iterable[Sequence[object]] | None = None,
        episodes: int | None = None,
    ) -> list[TensorDictBase]:
        """Run episodes from ``seed`` (or the first from ``state`` = ``[ax, ay, bx, by, θ]``).

        ``script``: per-frame lists of pygame events posted before each frame (headless
        tests); the loop stops when it runs out. ``episodes``: stop after that many. Returns
        the recorded steps so far (also in ``self.steps``).

        Example:
            >>> win.run(seed=0, script=[[win.click(300, 200)]] + [[]] * 5)  # doctest: +SKIP
        """
        frames = iter(script) if script is not None else None
        td = self._reset(seed, state)
        done_episodes = 0
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            while not self.quit:
                if not post_scripted_events(self.pygame, frames):
                    break
                command = self._poll()
                if command == "quit":
                    self.quit = True
                    break
                new_episode = command == "next"
                if not self.paused and not new_episode:
                    td = self.prompted(td)
                    td = self.env.step(td)
                    self.steps.append(td.clone())
                    new_episode = bool(td["next", "done"].item())
                    shown = td
                    td = step_mdp(td, keep_other=True)  # keeps the executor's chunk cache
                    self._show(shown)
                else:
                    self._show(self.steps[-1] if self.steps else None)
                if new_episode:
                    done_episodes += 1
                    if episodes is not None and done_episodes >= episodes:
                        break
                    seed += 1
                    td = self._reset(seed, None)
                if self.fps > 0:
                    self.clock.tick(self.fps)
        return self.steps

    def save(self, path: str | os.PathLike) -> Path | None:
        """Write the whole session (every step so far) to a ``.rrd`` file; ``None`` if empty.

        Example:
            >>> win.save("session.rrd")  # doctest: +SKIP
        """
        if not self.steps:
            return None
        from torchrl_hdp.viz import log_pusht_rollout

        steps = [s.exclude("next").set("next", s["next"].select("reward", "coverage", "done"))
                 for s in self.steps]
        return log_pusht_rollout(torch.stack(steps, 0), path, stop_at_done=False,
                                 T_o=2, T_a=self.prompted.policy.T_a,
                                 application_id="torchrl_hdp_prompts")

    def close(self) -> None:
        """Close the window.

        Example:
            >>> win.close()  # doctest: +SKIP
        """
        self.pygame.display.quit()
        self.pygame.quit()
