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
from collections.abc import Iterator, Mapping
from typing import Any, ClassVar

import numpy as np

__all__ = ["ScriptedExpert", "GeneratorExpert", "PICK_AND_PLACE_PHASES"]

#: the phases of a gripper's pick and place, codes 0-6 of the robosuite and Move-T demonstrators'
#: ``phase_names`` (which append their own), so their datasets' ``expert_phase`` codes agree
PICK_AND_PLACE_PHASES = ("approach", "descend", "grasp", "lift", "transport", "place", "release")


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
    #: why the script gave up on this episode, or ``None`` (the demo-collection log records it)
    failure: str | None = None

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


class GeneratorExpert(ScriptedExpert):
    """A :class:`ScriptedExpert` whose script is a generator of ``(phase code, action)`` pairs.

    ``reset`` sets :attr:`_script` (and ``_finished = False``); :meth:`_advance`, called by
    ``act``, takes the script's next pair, or once it has run out holds :meth:`_action` under the
    phase ``hold_phase`` and from then on :attr:`done` is true.

    Example:
        >>> class Ramp(GeneratorExpert):
        ...     phase_names = {0: "up", 1: "hold"}
        ...     def reset(self, env, episode_seed=None):
        ...         self.phase, self._finished = [], False
        ...         self._script = ((0, np.array([float(v)])) for v in (1, 2))
        ...     def act(self, env):
        ...         return self._advance(hold_phase=1)
        ...     def _action(self):
        ...         return np.array([0.0])
        >>> expert = Ramp()
        >>> expert.reset(None)
        >>> [expert.act(None).item() for _ in range(4)], expert.phase, expert.done
        ([1.0, 2.0, 0.0, 0.0], [0, 0, 1, 1], True)
    """

    _script: Iterator[tuple[int, np.ndarray]] | None = None
    _finished: bool = False

    @abc.abstractmethod
    def _action(self) -> np.ndarray:
        """The action that holds the current command (repeated once the script has run out)."""

    def _advance(self, hold_phase: int) -> np.ndarray:
        """The script's next action (its phase code appended to :attr:`phase`)."""
        try:
            code, action = next(self._script)
        except StopIteration:
            self._finished = True
            code, action = hold_phase, self._action()
        self.phase.append(code)
        return action

    @property
    def done(self) -> bool:
        """Whether the script has run out (further actions hold the last command)."""
        return self._finished
