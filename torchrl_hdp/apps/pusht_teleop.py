"""Record Push-T demonstrations by hand: a pygame window where the mouse drives the agent.

As in the reference task's teleoperation, nothing happens until the mouse pointer comes within
30 px of the agent; from then on every frame (10 Hz) sends the pointer position as the action.
Only frames with an action are recorded. Keys: ``R`` restarts the episode (discarding it),
``Q``/``Esc`` quits. An episode ends at success (coverage > 0.95) or after ``max_steps``.

Episodes have the same layout as :meth:`torchrl_hdp.experts.pusht.PushTExpert.run_episode`
(state at t, ``action``, ``reward``, ``next``, ``seed``), and can be written to disk in the
native format (:func:`torchrl_hdp.data.episodes.write_episode`).

Run::

    python -m torchrl_hdp.apps.pusht_teleop --root outputs/data/pusht_human --n 5 --seed 0

Headless (tests, CI): ``SDL_VIDEODRIVER=dummy`` and scripted mouse events, see
``tests/apps/test_pusht_teleop.py``.

Example:
    >>> import os; os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # doctest: +SKIP
    >>> tele = PushTTeleop(fps=0)  # doctest: +SKIP
    >>> tele.run_episode(seed=0, script=[[]] * 3) is None  # doctest: +SKIP
    True
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_hdp.envs.pusht import PushTEnv

__all__ = ["PushTTeleop"]

ENGAGE_RADIUS = 30.0  # the reference engages teleoperation within 30 px of the agent


def post_scripted_events(pygame: Any, frames: Iterator[Sequence[Any]] | None) -> bool:
    """Post the next frame's synthetic events (headless tests); False once the script ends.

    ``frames`` is ``None`` for a live window: nothing is posted and the loop goes on.
    """
    if frames is None:
        return True
    batch = next(frames, None)
    if batch is None:
        return False
    for event in batch:
        pygame.event.post(event)
    return True


class PushTTeleop:
    """A pygame teleoperation loop around :class:`PushTEnv`.

    Args:
        env: the environment (a new ``PushTEnv`` by default).
        fps: frames (= control steps) per second; ``0`` runs as fast as possible (tests).
        window_size: window side in pixels (world coordinates are scaled to it).

    Example:
        >>> import os; os.environ["SDL_VIDEODRIVER"] = "dummy"  # doctest: +SKIP
        >>> PushTTeleop(fps=0).close()  # doctest: +SKIP
    """

    def __init__(self, env: PushTEnv | None = None, fps: int = 10, window_size: int = 512) -> None:
        import pygame

        self.pygame = pygame
        self.env = env if env is not None else PushTEnv()
        self.fps = int(fps)
        self.window_size = int(window_size)
        pygame.init()
        self.screen = pygame.display.set_mode((self.window_size, self.window_size))
        pygame.display.set_caption(
            "Push-T teleop: move the mouse onto the agent (R restart, Q quit)"
        )
        self.clock = pygame.time.Clock()
        self.mouse: tuple[float, float] | None = None
        self.quit = False

    def _poll(self) -> str | None:
        """Handle pending events; return "quit", "restart" or None."""
        pg = self.pygame
        scale = 512.0 / self.window_size
        command = None
        for event in pg.event.get():
            if event.type == pg.QUIT:
                command = "quit"
            elif event.type == pg.KEYDOWN and event.key in (pg.K_q, pg.K_ESCAPE):
                command = "quit"
            elif event.type == pg.KEYDOWN and event.key == pg.K_r:
                command = command or "restart"
            elif event.type == pg.MOUSEMOTION:
                # Track motion events rather than mouse.get_pos(): posted events work headless.
                self.mouse = (event.pos[0] * scale, event.pos[1] * scale)
        return command

    def _show(self) -> None:
        pg = self.pygame
        img = self.env.render(size=self.window_size, show_action=True)
        pg.surfarray.blit_array(self.screen, np.ascontiguousarray(img.swapaxes(0, 1)))
        pg.display.flip()

    def run_episode(
        self,
        seed: int,
        max_steps: int = 300,
        script: Iterable[Sequence[object]] | None = None,
    ) -> TensorDictBase | None:
        """Run one teleoperated episode from the reference initial state ``seed``.

        ``script``: optional per-frame lists of pygame events to post before each frame is
        processed (headless tests); the episode also stops when the script runs out. Returns
        the recorded episode, or ``None`` if nothing was recorded, the user quit or restarted.

        Example:
            >>> PushTTeleop(fps=0).run_episode(0, script=[[]])  # doctest: +SKIP
        """
        env = self.env
        env.max_steps = max_steps
        env.set_seed(int(seed))
        td = env.reset().exclude("done", "terminated", "truncated")
        frames = iter(script) if script is not None else None
        engaged = False
        steps: list[TensorDictBase] = []
        self.mouse = None
        while True:
            if not post_scripted_events(self.pygame, frames):
                break
            command = self._poll()
            if command == "quit":
                self.quit = True
                return None
            if command == "restart":
                return None
            if self.mouse is not None and not engaged:
                ax, ay = env.sim.agent_pos
                engaged = math.hypot(self.mouse[0] - ax, self.mouse[1] - ay) < ENGAGE_RADIUS
            if engaged and self.mouse is not None:
                td.set("action", torch.tensor(self.mouse, dtype=torch.float32))
                td = env.step(td)
                steps.append(td.clone(False))
                if td["next", "done"].item():
                    self._show()
                    break
                td = td["next"].exclude("reward", "done", "terminated", "truncated")
            self._show()
            if self.fps > 0:
                self.clock.tick(self.fps)
        if not steps:
            return None
        ep = torch.stack(steps, 0)
        ep.set("reward", ep["next", "reward"].clone())
        ep.set("seed", torch.full((ep.shape[0], 1), int(seed), dtype=torch.int64))
        return ep

    def close(self) -> None:
        """Close the window.

        Example:
            >>> PushTTeleop(fps=0).close()  # doctest: +SKIP
        """
        self.pygame.display.quit()
        self.pygame.quit()


def main() -> None:
    """Record ``--n`` episodes into ``--root`` (native format), starting at seed ``--seed``.

    Example:
        >>> main()  # doctest: +SKIP
    """
    parser = argparse.ArgumentParser(description="Record Push-T demos with the mouse.")
    parser.add_argument("--root", default="outputs/data/pusht_human")
    parser.add_argument("--n", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=300)
    args = parser.parse_args()
    from torchrl_hdp.data.episodes import load_dataset, write_episode

    root = Path(args.root)
    index = len(load_dataset(root)) if (root / "episodes").is_dir() else 0
    tele = PushTTeleop()
    seed = args.seed + index
    try:
        while index < args.n and not tele.quit:
            ep = tele.run_episode(seed, args.max_steps)
            if ep is not None:
                write_episode(root, index, ep, meta={"task": "pusht", "source": "teleop"})
                print(f"episode {index} (seed {seed}): {ep.shape[0]} steps, "
                      f"max coverage {ep['next', 'coverage'].max().item():.3f}")  # fmt: skip
                index += 1
                seed += 1
    finally:
        tele.close()


if __name__ == "__main__":
    main()
