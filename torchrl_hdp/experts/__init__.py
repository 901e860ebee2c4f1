"""Scripted demonstrators, one :class:`ScriptedExpert` interface (``reset``, ``act``, ``phase``,
``done``; :mod:`torchrl_hdp.experts.base`):

* :class:`~torchrl_hdp.experts.pusht.PushTExpert`: Push-T, a push planner with the simulator as
  its model (needs the ``pusht`` extra);
* :class:`~torchrl_hdp.experts.robosuite.RobosuiteExpert`: robosuite's Lift, Can and Square,
  proficient or multi-human (needs robosuite);
* :class:`~torchrl_hdp.experts.tilt.TiltExpert`: the Tilt task (needs robosuite).
* :class:`~torchrl_hdp.experts.movet.MoveTExpert`: the Move-T task, push or grasp mode (needs
  robosuite).
"""

from torchrl_hdp.experts.base import ScriptedExpert

__all__ = ["ScriptedExpert", "PushTExpert"]


# The Push-T demonstrator needs the optional `pusht` extra (pymunk, shapely): import it lazily.
def __getattr__(name: str):
    if name == "PushTExpert":
        from .pusht import PushTExpert

        return PushTExpert
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
