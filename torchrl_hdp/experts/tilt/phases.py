"""The Tilt demonstrator's phase names: one code per phase, in the order the stages run them.

Example:
    >>> PHASE_NAMES[0], PHASE_NAMES[len(TILT_PHASES) - 1]  # the first push phase, the last
    ('approach', 'lift')
    >>> [TILT_PHASES.index(p) for p in ("tilt", "hold", "release")]  # the stages' codes follow
    [3, 4, 5]
"""

__all__ = ["PUSH_PHASES", "PINCH_PHASES", "TILT_PHASES", "PHASE_NAMES"]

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
