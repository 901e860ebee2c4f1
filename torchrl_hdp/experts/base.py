"""The one interface of the scripted demonstrators: :class:`ScriptedExpert`.

Every demonstrator (Push-T, robosuite's Lift / Can / Square, Tilt) is a closed-loop script driven
one control step at a time by whoever steps the env (a dataset recipe, a test, a viewer)::

    expert.reset(env, episode_seed)   # after env.reset(): start the script on this episode
    while not expert.done:            # or until the env says the task succeeded
        env.step(expert.act(env))     # the next action, recomputed from the env's state
    expert.phase                      # the phase code of every action returned (phase_names)
    expert.phase_name                 # the name of the last one

The script reads the simulator's ground truth through ``env`` and keeps its own state; the
caller owns the env and its stepping, so one loop records demos of every task.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

__all__ = ["ScriptedExpert"]


class ScriptedExpert(abc.ABC):
    """A scripted demonstrator: ``reset`` per episode, ``act`` per step, its ``phase`` and ``done``.

    Subclasses set :attr:`phase_names` (code -> name), append the code of every action
    :meth:`act` returns to :attr:`phase` and say in :attr:`done` when the script has run out
    (later calls of :meth:`act` repeat or hold its last action).

    Example:
        >>> class Count(ScriptedExpert):
        ...     phase_names = {0: "up", 1: "rest"}
        ...     def reset(self, env, episode_seed=None):
        ...         self.phase = []
        ...     def act(self, env):
        ...         self.phase.append(0 if len(self.phase) < 2 else 1)
        ...         return np.array([float(len(self.phase))])
        ...     @property
        ...     def done(self):
        ...         return self.phase[-1:] == [1]
        >>> expert = Count()
        >>> expert.reset(None, 0)
        >>> expert.phase_name is None
        True
        >>> actions = []
        >>> while not expert.done:
        ...     actions.append(expert.act(None).item())
        >>> actions, expert.phase, expert.phase_name
        ([1.0, 2.0, 3.0], [0, 0, 1], 'rest')
    """

    #: phase code -> phase name (what :attr:`phase` holds, the datasets' ``expert_phase``)
    phase_names: ClassVar[Mapping[int, str]]
    #: the phase code of every action :meth:`act` returned since :meth:`reset`
    phase: list[int]

    @abc.abstractmethod
    def reset(self, env: Any, episode_seed: int | None = None) -> None:
        """Start the script on ``env``, already reset to the episode of ``episode_seed``."""

    @abc.abstractmethod
    def act(self, env: Any) -> np.ndarray:
        """The next action for ``env``'s current state (and record its phase)."""

    @property
    @abc.abstractmethod
    def done(self) -> bool:
        """Whether the script has run out (further actions repeat or hold the last one)."""

    @property
    def phase_name(self) -> str | None:
        """The name of the last action's phase (``None`` before the first action)."""
        return self.phase_names[self.phase[-1]] if self.phase else None
