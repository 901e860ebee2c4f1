"""The Tilt demonstrator (:class:`TiltExpert`): push to the wall, tip up, pinch, lift.

The stages run one after the other, each a closed-loop controller that recomputes its goal from
the box's ground-truth pose and size every step: :class:`~torchrl_hdp.experts.tilt.PushToWall`
(push the box flat against the wall), :class:`~torchrl_hdp.experts.tilt.TiltUp` (tip it up until
it stands upright against the wall), :class:`~torchrl_hdp.experts.tilt.PinchLift` (grasp its
exposed top edge and lift it). A box that is not upright after the tilt is pushed and tilted
again. Every action is an *absolute* OSC_POSE action (world-frame grip-site position, axis-angle
orientation, gripper ``-1`` open / ``+1`` closed / ``0`` hold), the 7-D raw action of an env
built with ``make_robosuite("tilt", absolute=True)``. Measured success rates, and what was tried
to get there: ``benchmarks/results/tilt.md``.

Example:
    >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
    >>> env = make_robosuite("tilt", seed=1)
    >>> expert = TiltExpert()
    >>> expert.reset(env, 1)
    >>> while not expert.done and len(expert.phase) < 300:
    ...     _ = env.step(expert.act(env))
    >>> first = list(dict.fromkeys(expert.phase))  # each phase's first step, in time order
    >>> first == sorted(first), expert.phase_names[first[0]]  # the stages run in order
    (True, 'approach')
"""

from __future__ import annotations

import numpy as np

from torchrl_hdp.envs.robosuite_sim import eef_pose
from torchrl_hdp.experts.base import ScriptedExpert
from torchrl_hdp.experts.tilt.geometry import box_state, tilt_angle
from torchrl_hdp.experts.tilt.phases import CLOSE, PHASE_NAMES, StageFailed
from torchrl_hdp.experts.tilt.pinch import THICK_PINCH, THIN_PINCH, THINNEST_PINCH, PinchLift
from torchrl_hdp.experts.tilt.push import PushToWall
from torchrl_hdp.experts.tilt.tilt_up import TiltUp

__all__ = ["MIN_PINCH_TILT", "TiltExpert"]

#: rad: the tilt below which the pinch is not tried (the box is not "upright")
MIN_PINCH_TILT = float(np.radians(75.0))


class TiltExpert(ScriptedExpert):
    """The Tilt demonstrator: :class:`PushToWall`, :class:`TiltUp` to upright, :class:`PinchLift`.

    A :class:`~torchrl_hdp.experts.base.ScriptedExpert`, like
    :class:`~torchrl_hdp.experts.robosuite.RobosuiteExpert`: :meth:`reset` after each
    ``env.reset()``, :meth:`act` every step, :attr:`phase` the phase code of every action
    (:data:`PHASE_NAMES`), :attr:`retries` (how often the push and tilt started over) and
    :attr:`misoperations` (always empty: the proficient operator only). The tilt runs to
    ``tilt_target`` (default 80 degrees; the box then tips onto the wall by itself) or until it
    stalls, and holds ``hold_steps``; if the box is then below ``min_pinch_tilt`` (fallen back or
    jammed) the push and tilt start over, at most ``max_retries`` times, then the pinch is not
    tried (:attr:`upright` false) and the expert is done. After the lift it keeps the last
    action. The env is the raw robosuite env; through
    :class:`~torchrl_hdp.envs.robosuite.RobosuiteEnv` pass its ``robosuite_env`` and step with
    ``robosuite_to_action10(action)``.

    Args:
        mode: only ``"proficient"``.
        seed: the experts' common ``(mode, seed)`` signature; the Tilt script draws nothing at
            random, so every seed gives the same actions.
        max_push_steps: passed to :class:`PushToWall`.
        min_pinch_tilt: tilt (rad) below which the pinch is not tried.
        tilt_kwargs: passed to :class:`TiltUp` (defaults: 80 degrees, hold 6 steps).
        pinch_kwargs: passed to :class:`PinchLift` (over :data:`THIN_PINCH` for thin boxes).
        thin: boxes thinner than this (m, full size) get :data:`THIN_PINCH`, others
            :data:`THICK_PINCH`.
        thinnest: boxes thinner than this get :data:`THINNEST_PINCH` instead.
        push_standoff: passed to :class:`PushToWall` as ``standoff``.
        push_kwargs: more :class:`PushToWall` arguments (e.g. ``{"low_below": 0.0}``: every box
            pushed at its thickness's height).
        max_retries: how often a box not upright after the tilt is pushed and tilted again.

    Example:
        >>> TiltExpert(mode="multi_human")
        Traceback (most recent call last):
        ...
        ValueError: TiltExpert has only mode='proficient', got 'multi_human'
        >>> import numpy as np
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> env = make_robosuite("tilt", seed=0)
        >>> expert = TiltExpert(min_pinch_tilt=np.pi, max_retries=0)  # never upright enough
        >>> expert.reset(env, 0)
        >>> while not expert.done and len(expert.phase) < 400:
        ...     last = expert.act(env); _ = env.step(last)
        >>> expert.done, expert.upright, expert.pinch is None, expert.phase_name  # gave up
        (True, False, True, 'hold')
        >>> bool((expert.act(env) == last).all())  # ... and holds its last action
        True
    """

    phase_names = PHASE_NAMES

    def __init__(
        self,
        mode: str = "proficient",
        seed: int = 0,
        *,
        max_push_steps: int = 100,
        min_pinch_tilt: float = MIN_PINCH_TILT,
        tilt_kwargs: dict | None = None,
        pinch_kwargs: dict | None = None,
        thin: float = 0.036,
        thinnest: float = 0.025,
        push_standoff: float = 0.03,
        push_kwargs: dict | None = None,
        max_retries: int = 1,
    ) -> None:
        if mode != "proficient":
            raise ValueError(f"TiltExpert has only mode='proficient', got {mode!r}")
        self.mode, self.seed = mode, int(seed)
        self.max_push_steps = int(max_push_steps)
        self.min_pinch_tilt = float(min_pinch_tilt)
        self.tilt_kwargs = {"tilt_target": np.radians(80.0), "hold_steps": 6,
                            "past_tipping": np.radians(4.0), **(tilt_kwargs or {})}  # fmt: skip
        self.pinch_kwargs = dict(pinch_kwargs or {})
        self.thin, self.thinnest = float(thin), float(thinnest)
        self.push_standoff = float(push_standoff)
        self.push_kwargs = dict(push_kwargs or {})
        self.max_retries = int(max_retries)
        self.phase: list[int] = []
        self.retries = 0
        self.misoperations: list[tuple[str, int, int]] = []
        self.push: PushToWall | None = None
        self.tilt: TiltUp | None = None
        self.pinch: PinchLift | None = None
        self.upright = False
        self._gave_up = False
        #: why the expert gave up (``None`` while it has not): the attempt then fails
        self.failure: str | None = None
        self._env = None
        self._last: np.ndarray | None = None

    @property
    def done(self) -> bool:
        """Whether the script has finished (it then repeats its last action).

        Example:
            >>> TiltExpert().done  # not started (the class example runs one to the end)
            False
        """
        return self._gave_up or (self.pinch is not None and self.pinch.done)

    @property
    def grasping(self) -> bool:
        """Whether the last action was one of the pinch's ``close`` or ``lift``.

        The env's success flag (box > 5 cm up, free of table and wall) counts as a demonstrated
        success only then: now and then the lip alone carries a box off the table for a few
        steps during the push or the tilt, which is not the task.

        Example:
            >>> expert = TiltExpert()
            >>> expert.phase = [0, 1, 2, 3, 4, 5, 6, 7]  # up to the insert
            >>> expert.grasping
            False
            >>> expert.phase.append(8)  # close
            >>> expert.grasping, expert.phase_name
            (True, 'close')
        """
        return bool(self.phase) and self.phase[-1] >= CLOSE

    def _new_push(self, env) -> PushToWall:
        kwargs = {"max_push_steps": self.max_push_steps, "standoff": self.push_standoff}
        return PushToWall(env, **{**kwargs, **self.push_kwargs})

    def reset(self, env, episode_seed: int | None = None) -> None:
        """Start a new episode on ``env`` (already reset).

        Example:
            >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
            >>> env = make_robosuite("tilt", seed=0)
            >>> expert = TiltExpert()
            >>> expert.reset(env, 0)
            >>> expert.phase, expert.push.phase_name, expert.tilt is None, expert.done
            ([], 'approach', True, False)
            >>> expert.reset(make_robosuite("lift", seed=0))
            Traceback (most recent call last):
            ...
            ValueError: TiltExpert needs a Tilt env, got Lift
        """
        if type(env).__name__ != "Tilt":
            raise ValueError(f"TiltExpert needs a Tilt env, got {type(env).__name__}")
        self.push = self._new_push(env)  # raises on relative actions
        self.tilt = None
        self.pinch = None
        self.upright = False
        self.retries = 0
        self._gave_up = False
        self.failure = None
        self.phase = []
        self._env = env
        self._last = None

    def act(self, env) -> np.ndarray:
        """The next 7-D absolute action for ``env``.

        Example:
            >>> from torchrl_hdp.envs.robosuite_sim import eef_pose, make_robosuite
            >>> env = make_robosuite("tilt", seed=0)
            >>> expert = TiltExpert()
            >>> expert.reset(env, 0)
            >>> a = expert.act(env)
            >>> a.shape, float(a[-1]), expert.phase_name  # fingers closed: a point pusher
            ((7,), 1.0, 'approach')
            >>> bool(np.linalg.norm(a[:3] - eef_pose(env)[:3]) <= expert.push.speed + 1e-9)
            True
        """
        if self.push is None or env is not self._env:
            self.reset(env)
        if self.done:
            self.phase.append(self.phase[-1])
            return self._last.copy()
        try:
            return self._act(env)
        except StageFailed as err:  # the attempt fails, named; the arm holds still
            self._gave_up = True
            self.failure = err.reason
            if self._last is None:
                self._last = np.concatenate([eef_pose(env)[:3], self.push.rotvec, [1.0]])
            self.phase.append(self.phase[-1] if self.phase else 0)
            return self._last.copy()

    def _act(self, env) -> np.ndarray:
        if not self.push.done:
            action = self.push.act()
            self.phase.append(self.push.phases[-1])
        elif self.tilt is None or not self.tilt.done:
            if self.tilt is None:
                self.tilt = TiltUp(env, self.push.target, self.push.rotvec, **self.tilt_kwargs)
            action = self.tilt.act()
            self.phase.append(self.tilt.phases[-1])
        else:
            if self.pinch is None:
                _, rot, half = box_state(env)
                self.upright = tilt_angle(rot) >= self.min_pinch_tilt
                if not self.upright and self.retries < self.max_retries:  # push and tilt again
                    self.retries += 1
                    self.push = self._new_push(env)
                    self.push.target = self.tilt.target.copy()  # go on from the last goal
                    self.tilt = None
                    return self.act(env)
                if not self.upright:  # fallen back or stalled: nothing to grasp
                    self._gave_up = True
                    self.failure = "not upright after the tilt"
                    self.phase.append(self.phase[-1])
                    self._last = self._last if self._last is not None else self.tilt.act()
                    return self._last.copy()
                thick = 2 * half[2]  # keep the upper finger off the wall
                if thick < self.thinnest:
                    preset = THINNEST_PINCH
                elif thick < self.thin:
                    preset = THIN_PINCH
                else:
                    preset = THICK_PINCH
                kwargs = {**preset, **self.pinch_kwargs}
                self.pinch = PinchLift(env, self.tilt.target, self.tilt.rotvec, **kwargs)
            action = self.pinch.act()
            self.phase.append(self.pinch.phases[-1])
        self._last = action.copy()
        return action
