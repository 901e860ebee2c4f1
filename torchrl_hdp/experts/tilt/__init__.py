"""The scripted Tilt demonstrator: push the box to the wall, tip it up, pinch it, lift it.

The Tilt task (:mod:`torchrl_hdp.envs.tilt`) is solved in stages, each a closed-loop controller
over the box's ground-truth pose and size (:mod:`.geometry`):

* :class:`PushToWall` (:mod:`.push`): the closed fingers, as one point pusher, push the box flat
  against the wall;
* :class:`TiltUp` (:mod:`.tilt_up`): they drag the box's far face up, or the fingertip's wedge
  lip scoops under its bottom face, until the box tips over onto the wall and stands upright;
* :class:`PinchLift` (:mod:`.pinch`): the hand grasps the upright box across its exposed top
  edge and lifts it off the table and the wall;
* :class:`TiltExpert` (:mod:`.expert`) chains them as a
  :class:`~torchrl_hdp.experts.base.ScriptedExpert` (``reset`` / ``act`` / ``phase`` / ``done``)
  and pushes and tilts again when the box is not upright.

Phase names: :mod:`.phases`. How well it works and what was tried: ``benchmarks/results/tilt.md``.

Example:
    >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
    >>> env = make_robosuite("tilt", seed=2)
    >>> expert = TiltExpert()
    >>> expert.reset(env, 2)
    >>> for _ in range(30):
    ...     _ = env.step(expert.act(env))
    >>> expert.phase_name in PUSH_PHASES, expert.tilt is None  # 30 steps in: still pushing
    (True, True)
"""

from torchrl_hdp.experts.tilt.expert import MIN_PINCH_TILT, TiltExpert
from torchrl_hdp.experts.tilt.geometry import (
    box_state,
    far_end,
    lip_geom_id,
    pinch_frame,
    tilt_angle,
    yaw_residual,
)
from torchrl_hdp.experts.tilt.phases import PHASE_NAMES, PINCH_PHASES, PUSH_PHASES, TILT_PHASES
from torchrl_hdp.experts.tilt.pinch import THICK_PINCH, THIN_PINCH, THINNEST_PINCH, PinchLift
from torchrl_hdp.experts.tilt.push import PushToWall
from torchrl_hdp.experts.tilt.tilt_up import TiltUp

# Datasets name their demonstrator by ``f"{cls.__module__}.{cls.__name__}"`` (meta.json, part of
# a run's signature): keep the name it had before the module became a package.
TiltExpert.__module__ = __name__

__all__ = [
    "MIN_PINCH_TILT",
    "PushToWall",
    "TiltUp",
    "TiltExpert",
    "box_state",
    "yaw_residual",
    "tilt_angle",
    "far_end",
    "pinch_frame",
    "lip_geom_id",
    "PinchLift",
    "PUSH_PHASES",
    "PINCH_PHASES",
    "THIN_PINCH",
    "THICK_PINCH",
    "THINNEST_PINCH",
    "TILT_PHASES",
    "PHASE_NAMES",
]
