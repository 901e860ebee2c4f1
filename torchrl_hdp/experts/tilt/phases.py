"""The Tilt demonstrator's phase names, and what its three stages share (:class:`Stage`).

One code per phase, in the order the stages run them.

Example:
    >>> PHASE_NAMES[0], PHASE_NAMES[len(TILT_PHASES) - 1]  # the first push phase, the last
    ('approach', 'lift')
    >>> [TILT_PHASES.index(p) for p in ("tilt", "hold", "release")]  # the stages' codes follow
    [3, 4, 5]
"""

from __future__ import annotations

import numpy as np

__all__ = ["PUSH_PHASES", "PINCH_PHASES", "TILT_PHASES", "PHASE_NAMES", "Stage", "StageFailed"]

#: phase names of :class:`~torchrl_hdp.experts.tilt.PushToWall`, in order
PUSH_PHASES = ("approach", "descend", "push")
#: phase names of :class:`~torchrl_hdp.experts.tilt.PinchLift`, in order
PINCH_PHASES = ("release", "reach", "insert", "close", "lift")
#: phase names of :class:`~torchrl_hdp.experts.tilt.TiltExpert`, in order (its ``phase`` entries
#: index this): the push's, the tilt's (``tilt``, ``hold``), the pinch's
TILT_PHASES = (*PUSH_PHASES, "tilt", "hold", *PINCH_PHASES)
#: ``expert_phase`` code -> name, as :data:`torchrl_hdp.experts.robosuite.PHASE_NAMES`
PHASE_NAMES = dict(enumerate(TILT_PHASES))
#: the first phase that grasps the box (``close``; ``lift`` follows)
CLOSE = TILT_PHASES.index("close")


class StageFailed(RuntimeError):
    """A stage cannot go on; :attr:`reason` says why. :class:`~torchrl_hdp.experts.tilt.TiltExpert`
    then gives up the attempt with that reason (its ``failure``).

    Example:
        >>> StageFailed("non-finite goal").reason
        'non-finite goal'
    """

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class Stage:
    """What the push, the tilt and the pinch share: phases and a speed-limited target.

    A stage is called once per control step until :attr:`done`; :attr:`phase` is its current
    phase code (:data:`TILT_PHASES`), :attr:`phases` the code of every action it returned and
    :attr:`target` the commanded grip-site position, which :meth:`toward` moves at a bounded
    speed (the OSC tracks a target that moves smoothly; a jump would slam the arm).

    Example:
        >>> stage = Stage()
        >>> stage.phase, stage.target = 3, np.zeros(3)
        >>> stage.phase_name
        'tilt'
        >>> stage.toward(np.array([3.0, 4.0, 0.0]), speed=1.0), stage.target.round(9).tolist()
        (5.0, [0.6, 0.8, 0.0])
        >>> stage.toward(np.array([0.6, 0.8, 0.5]), speed=1.0), stage.target.tolist()  # arrives
        (0.5, [0.6, 0.8, 0.5])
    """

    phase: int
    phases: list[int]
    done: bool
    target: np.ndarray

    @property
    def phase_name(self) -> str:
        """The current phase's name (:data:`TILT_PHASES`)."""
        return TILT_PHASES[self.phase]

    def toward(self, goal: np.ndarray, speed: float) -> float:
        """Move :attr:`target` toward ``goal`` by at most ``speed``; the distance before.

        A goal that is not finite (the box's pose read from a degenerate state) raises
        :class:`StageFailed` and leaves :attr:`target` where it was: a NaN target would be
        commanded to the arm from then on.
        """
        if not np.isfinite(goal).all():
            raise StageFailed(f"non-finite goal {np.asarray(goal).tolist()} in phase "
                              f"{self.phase_name!r}")
        step = goal - self.target
        dist = float(np.linalg.norm(step))
        self.target = goal.copy() if dist <= speed else self.target + step / dist * speed
        return dist
