"""Scripted Move-T demonstrators: push mode and grasp mode (one mode per demonstration).

Both read the simulator's ground truth (the T's pose, the grip site, the finger contacts) of a
raw :class:`~torchrl_hdp.envs.movet.MoveT` env built by ``make_robosuite("movet", ...)`` and drive
a *commanded* grip-site pose toward goals at a bounded speed, closed loop: goals are recomputed
from the current state every step. :meth:`MoveTExpert.act` returns robosuite's 7-D absolute
action (:func:`~torchrl_hdp.envs.movet.robosuite_to_movet_action` gives the task's 5-D one). The
gripper always points down; its yaw is kept *unwrapped* inside the wrist's range (the Panda's
last joint turns about 5.5 rad, measured: :data:`YAW_RANGE`), choosing among the gripper's
symmetric yaws (it is symmetric under half a turn) the one that keeps the whole motion inside it.

* **push mode**: the closed fingers push the T on the table. Each push is planned on a
  quasi-static model (Lynch & Mason's pushing with an ellipsoidal limit surface, the T's
  friction carried at the corners MuJoCo's box-plane contacts use): candidates are contact points
  on the T's outline edges (away from corners) and push directions within 0.3 rad of the edge's
  inward normal; each is rolled out on the model (sticking or sliding at the finger, mu = 1) in
  2 mm steps, and the cost is the mean distance of the T's 8 outline vertices to the target's.
  One of the near-best pushes by cost decrease per step (travel + push) is drawn at random, so
  similar starts give different contact sequences. The gripper travels low when the straight path
  keeps clear of the T, else over it; pushes with the outer face of one finger (closing axis along
  the edge's normal), backs off and plans again, until the IoU passes :data:`IOU_GOAL`.
* **grasp mode**: the open gripper descends over the bar (left or right of the stem) or the stem,
  closes across the part's 4 cm width, lifts the T 2.5 cm, carries it so that the *measured* T
  pose (not the planned grasp) lands on the target, lowers, releases and lifts; a place that
  misses :data:`IOU_GOAL` is re-grasped and corrected (up to 3 times).

Then both modes move the open gripper over the end zone and hold it there for ``hold_steps``
(default T_r + 2 = 10) steps, so the fingers stay within half the reach threshold tau_f of
their final positions for the last T_r steps: the labelling's ``final_contact=True``
(:func:`~torchrl_hdp.data.contacts.phased_objective_contacts`) records them as the stage-2
objective contact.

``imperfect=True`` draws, per episode, one or both of two misoperations (Push-T's imperfect mode
on a gripper): ``touch``, a finger advances on a T edge until it touches, then withdraws
(the T stays where it was, within a few mm); ``overshoot``, one push runs 1.6-2.2x its planned
length (push mode) or the carried T is taken 3-5 cm past the target and brought back (grasp
mode); both are corrected by the closed loop. Push mode schedules each within its first 150
steps (a push episode that is done sooner goes without it), grasp mode at its first chance.
Speeds also vary per episode. What was injected is
:attr:`MoveTExpert.misoperations` as ``(kind, first_step, last_step)``.

Example:
    >>> expert = MoveTExpert("grasp", seed=0)
    >>> expert.mode, expert.phase_names[4]
    ('grasp', 'transport')
"""


from __future__ import annotations

from collections.abc import Generator
from typing import Any, ClassVar

import numpy as np

from torchrl_hdp.envs.movet_geometry import HORIZONS, MAX_STEPS, TARGET_POSE
from torchrl_hdp.envs.movet_task import MoveT
from torchrl_hdp.envs.robosuite_sim import finger_geom_ids, object_geom_ids
from torchrl_hdp.experts.movet_grasp import GraspMode
from torchrl_hdp.experts.movet_motion import (  # noqa: F401  (re-exported)
    _PHASE,
    IOU_GOAL,
    MISOPERATIONS,
    MODES,
    PHASE_NAMES,
    TRAVEL_Z,
    YAW_RANGE,
    _rot,
)
from torchrl_hdp.experts.movet_push import PushMode, _cost, push_model_rollout  # noqa: F401

__all__ = ["MoveTExpert", "PHASE_NAMES", "MODES", "MISOPERATIONS", "IOU_GOAL", "YAW_RANGE",
           "push_model_rollout"]  # fmt: skip


class MoveTExpert(PushMode, GraspMode):
    """Scripted Move-T demonstrator, push or grasp mode (see the module docstring).

    A :class:`~torchrl_hdp.experts.base.ScriptedExpert`: call :meth:`reset` after each
    ``env.reset()``, then :meth:`act` every step until :attr:`done`; :attr:`phase` holds the phase
    code of every action (:data:`PHASE_NAMES`). The env is a raw robosuite ``MoveT`` with
    absolute, world-frame OSC_POSE actions (``make_robosuite("movet", control_freq=5)``).

    Args:
        mode: ``"push"`` or ``"grasp"``.
        imperfect: inject misoperations (``touch``, ``overshoot``) and vary the speeds.
        seed: base seed of the expert's own draws; episode ``s`` always draws the same ones.
        hold_steps: steps held in the end zone at the end (default T_r + 2).
        max_steps: the episode budget the script plans for (the task's 800).

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset
        >>> env = make_robosuite("movet", seed=0, control_freq=5)
        >>> expert = MoveTExpert("grasp", seed=0)
        >>> _ = seeded_reset(env, 3); expert.reset(env, 3)
        >>> for _ in range(6):
        ...     _ = env.step(expert.act(env))
        >>> expert.phase_name, len(expert.phase), expert.done
        ('descend', 6, False)
    """

    phase_names: ClassVar[dict[int, str]] = PHASE_NAMES

    def __init__(
        self,
        mode: str = "push",
        imperfect: bool = False,
        seed: int = 0,
        hold_steps: int = HORIZONS["T_r"] + 2,
        max_steps: int = MAX_STEPS,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"MoveTExpert mode must be one of {MODES}, got {mode!r}")
        if int(hold_steps) < 1 or int(max_steps) < 1:
            raise ValueError(f"hold_steps and max_steps must be >= 1, got {hold_steps}, "
                             f"{max_steps}")  # fmt: skip
        self.mode = mode
        self.imperfect = bool(imperfect)
        self.seed = int(seed)
        self.hold_steps = int(hold_steps)
        self.max_steps = int(max_steps)
        self.phase: list[int] = []
        self.misoperations: list[tuple[str, int, int]] = []
        self.retries = 0
        self._script = None
        self._env = None
        self._finished = False
        # what plan_push reads before reset (a planner without a simulator): the perfect
        # demonstrator's speeds, the task's target, the seed's stream; reset draws them anew
        self.speed, self.slow, self.rot_speed = 0.02, 0.005, 0.3
        self._target = np.asarray(TARGET_POSE, dtype=np.float64)
        self._rng = np.random.default_rng(self.seed)

    # ------------------------------------------------------------------ interface
    def reset(self, env: Any, episode_seed: int | None = None) -> None:
        """Start on ``env`` (already reset): draw this episode's speeds and misoperations.

        Example:
            >>> MoveTExpert("push").reset(object())
            Traceback (most recent call last):
            ...
            ValueError: MoveTExpert needs a robosuite MoveT env (make_robosuite('movet')), ...
        """
        if not isinstance(env, MoveT):
            raise ValueError(f"MoveTExpert needs a robosuite MoveT env (make_robosuite('movet')), "
                             f"got {type(env).__name__}")  # fmt: skip
        ctrl = env.robots[0].part_controllers["right"]
        if getattr(ctrl, "input_type", None) != "absolute" or getattr(
            ctrl, "input_ref_frame", "world"
        ) != "world":
            raise ValueError("MoveTExpert writes absolute world-frame OSC_POSE actions: build the "
                             "env with make_robosuite('movet') (absolute=True)")  # fmt: skip
        ep = 0 if episode_seed is None else int(episode_seed)
        self._rng = np.random.default_rng([self.seed, ep, MODES.index(self.mode),
                                           int(self.imperfect)])  # fmt: skip
        r = self._rng
        self.speed = float(r.uniform(0.014, 0.026)) if self.imperfect else 0.02
        self.slow = float(r.uniform(0.004, 0.007)) if self.imperfect else 0.005
        self.rot_speed = float(r.uniform(0.2, 0.35)) if self.imperfect else 0.3
        if self.imperfect:
            kinds = [str(r.choice(MISOPERATIONS))]
            if r.random() < 0.4:
                kinds.append("touch" if kinds[0] == "overshoot" else "overshoot")
            # push mode: somewhere in the first 30 s; grasp mode: at the first chance
            late = self.mode == "push"
            self._misops = {k: int(r.integers(0, 150)) if late else 0 for k in kinds}
        else:
            self._misops = {}
        self.misoperations = []
        self.phase = []
        self.retries = 0
        self._env = env
        self._finished = False
        self._site = int(env.robots[0].eef_site_id["right"])
        self._fingers = finger_geom_ids(env, pads_only=False)
        self._obj_geoms = object_geom_ids(env)
        self._target = np.asarray(env.target_pose, dtype=np.float64)
        p = self._eef_pos()
        self._cmd = p.copy()
        self._yaw = self._eef_yaw()  # unwrapped
        self._grip = -1.0
        self._script = self._run()

    def act(self, env: Any) -> np.ndarray:
        """The next robosuite 7-D absolute action; after the script, the last pose is held.

        Example:
            >>> MoveTExpert("grasp").act(None)
            Traceback (most recent call last):
            ...
            ValueError: MoveTExpert.act: call reset(env) first, with the env it acts on
        """
        if self._script is None or env is not self._env:
            raise ValueError("MoveTExpert.act: call reset(env) first, with the env it acts on")
        return self._advance(hold_phase=_PHASE["hold"])

    # ------------------------------------------------------------------ script
    def _run(self) -> Generator:
        if self.mode == "push":
            yield from self._push_mode()
        else:
            yield from self._grasp_mode()
        yield from self._end_zone()

    def _end_zone(self) -> Generator:
        ex, ey, _ = self._env.end_zone
        here = self._eef_pos()
        self._grip = -1.0
        up = max(here[2], TRAVEL_Z)
        yield from self._to([*here[:2], up], self._yaw, "retreat", tol=0.01)
        yield from self._to([ex, ey, up], self._yaw, "end_zone", tol=0.006, max_steps=80)
        yield from self._hold("hold", self.hold_steps)
