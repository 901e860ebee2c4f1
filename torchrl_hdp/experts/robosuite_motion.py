"""The robosuite demonstrators' shared layer: their phases, :class:`OperatorStyle` (how one
operator moves) and :class:`RobosuiteMotion`, the commanded grip-site pose driven toward goals at
a bounded speed - move, hold, hesitate, carry the held object, log a misoperation - that the Lift,
Can and Square scripts (:mod:`torchrl_hdp.experts.robosuite`) are made of.

:mod:`torchrl_hdp.experts.robosuite` describes the demonstrator and re-exports the public names.

Example:
    >>> style = OperatorStyle.multi_human(np.random.default_rng(0))
    >>> len(style.misoperations) >= 1, style.misoperations[0] in MISOPERATIONS
    (True, True)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from torchrl_hdp.envs.robosuite_sim import finger_contacts, object_pose
from torchrl_hdp.envs.rotation import down_rotation
from torchrl_hdp.experts.base import PICK_AND_PLACE_PHASES, GeneratorExpert

__all__ = ["PHASE_NAMES", "MISOPERATIONS", "OperatorStyle", "RobosuiteMotion"]

PHASE_NAMES = dict(enumerate((*PICK_AND_PLACE_PHASES, "retreat", "hesitate", "touch",
                               "failed_grasp", "overshoot")))  # fmt: skip
_PHASE = {v: k for k, v in PHASE_NAMES.items()}
MISOPERATIONS = ("touch", "failed_grasp", "overshoot")

_CARRY_GAIN = 0.35  # fraction of the object's position error added to the command per step


def _yaw_of(quat_xyzw: np.ndarray) -> float:
    return float(Rotation.from_quat(quat_xyzw).as_euler("xyz")[2])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass
class OperatorStyle:
    """How one operator moves: drawn per episode (fixed for ``proficient``).

    Attributes:
        speed: max translation of the commanded target per control step (m).
        slow: translation speed near the object (m/step).
        rot_speed: max yaw change per step (rad).
        approach_offset: horizontal offset (m) of the pre-grasp point from above the object
            (the approach direction).
        approach_height: height of the pre-grasp point above the grasp point (m).
        grasp_dz: grasp height offset (m) from the nominal grasp height.
        yaw_offset: gripper yaw offset (rad) from the nominal one where symmetry allows it.
        close_steps: twice the extra squeeze steps after both pads touch.
        hesitate: probability of a short pause at each phase change.
        jitter: std of the Gaussian noise added to the commanded position (m).
        overshoot: length of the transport overshoot (m, 0 for none).
        misoperations: the contact misoperations to inject, in order.

    Example:
        >>> OperatorStyle().misoperations, OperatorStyle().jitter  # proficient: no misoperation
        ((), 0.0)
    """

    speed: float = 0.02
    slow: float = 0.008
    rot_speed: float = 0.08
    approach_offset: np.ndarray = field(default_factory=lambda: np.zeros(2))
    approach_height: float = 0.08
    grasp_dz: float = 0.0
    yaw_offset: float = 0.0
    close_steps: int = 8
    hesitate: float = 0.0
    jitter: float = 0.0
    overshoot: float = 0.0
    misoperations: tuple = ()

    @classmethod
    def multi_human(cls, rng: np.random.Generator) -> OperatorStyle:
        """One operator of a multi-human dataset, drawn from ``rng``: its speeds, approach,
        grasp offsets, hesitations, jitter, an overshoot (half of them) and one or two of the
        ``touch`` / ``failed_grasp`` misoperations in a random order.

        Example:
            >>> a, b = (OperatorStyle.multi_human(np.random.default_rng(s)) for s in (1, 2))
            >>> a.speed != b.speed, 0.011 <= a.speed <= 0.024
            (True, True)
        """
        speed = float(rng.uniform(0.011, 0.024))
        ang = float(rng.uniform(0, 2 * math.pi))
        misops = [str(rng.choice(["touch", "failed_grasp"]))]
        if rng.random() < 0.35:
            misops.append("touch" if misops[0] == "failed_grasp" else "failed_grasp")
        rng.shuffle(misops)
        return cls(
            speed=speed,
            slow=float(rng.uniform(0.005, 0.011)),
            rot_speed=float(rng.uniform(0.05, 0.1)),
            approach_offset=float(rng.uniform(0.0, 0.08))
            * np.array([math.cos(ang), math.sin(ang)]),
            approach_height=float(rng.uniform(0.05, 0.14)),
            grasp_dz=float(rng.uniform(-0.006, 0.012)),
            yaw_offset=float(rng.uniform(-0.5, 0.5)),
            close_steps=int(rng.integers(4, 12)),
            hesitate=float(rng.uniform(0.0, 0.5)),
            jitter=float(rng.uniform(0.0, 0.0015)),
            overshoot=float(rng.uniform(0.03, 0.07)) if rng.random() < 0.5 else 0.0,
            misoperations=tuple(misops),
        )


class RobosuiteMotion(GeneratorExpert):
    """The commanded grip-site pose of a robosuite demonstrator and the motions scripts are made of.

    Holds the state :meth:`~torchrl_hdp.experts.robosuite.RobosuiteExpert.reset` sets (the env,
    the grip site, the commanded position and yaw, the gripper, the operator style, the
    episode's generator and misoperations); each motion is a generator of ``(phase code,
    robosuite 7-D absolute action)``. :class:`~torchrl_hdp.experts.robosuite.RobosuiteExpert` is
    the demonstrator built on it.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite
        >>> from torchrl_hdp.experts.robosuite import RobosuiteExpert
        >>> expert = RobosuiteExpert("lift")
        >>> expert.reset(make_robosuite("lift", seed=0), 0)
        >>> start = expert._cmd_pos.copy()
        >>> goal = start + np.array([0.0, 0.0, 0.05])
        >>> steps = list(expert._move(lambda: (goal, expert._cmd_yaw), "lift", 0.01,
        ...                           max_steps=3))
        >>> len(steps), round(float(expert._cmd_pos[2] - start[2]), 6)  # 1 cm a step, no more
        (3, 0.03)
    """

    style: OperatorStyle
    misoperations: list[tuple[str, int, int]]
    _rng: np.random.Generator
    _t: int

    # ------------------------------------------------------------------ state

    def _eef_pos(self) -> np.ndarray:
        return np.array(self._env.sim.data.site_xpos[self._site])

    def _eef_yaw(self) -> float:
        x_axis = self._env.sim.data.site_xmat[self._site].reshape(3, 3)[:, 0]
        return math.atan2(x_axis[1], x_axis[0])

    def _obj_pose(self) -> tuple[np.ndarray, np.ndarray]:
        pose = object_pose(self._env)
        return pose[:3], pose[3:]

    def _contacts(self) -> np.ndarray:
        return finger_contacts(self._env)[0]

    def _held(self) -> bool:
        return bool(self._contacts().all())

    # ------------------------------------------------------------------ actions

    def _action(self) -> np.ndarray:
        pos = self._cmd_pos
        if self.style.jitter > 0:
            pos = pos + self._rng.normal(0.0, self.style.jitter, 3)
        rot = down_rotation(self._cmd_yaw)
        ctrl = self._env.robots[0].part_controllers["right"]
        if getattr(ctrl, "input_ref_frame", "world") == "base":
            o_pos, o_ori = np.asarray(ctrl.origin_pos), np.asarray(ctrl.origin_ori)
            pos, rot = o_ori.T @ (pos - o_pos), o_ori.T @ rot
        rotvec = Rotation.from_matrix(rot).as_rotvec()
        return np.concatenate([pos, rotvec, [self._grip]]).astype(np.float64)

    def _move(
        self,
        goal: Callable[[], tuple[np.ndarray, float]],
        phase: str,
        speed: float,
        tol: float = 0.006,
        max_steps: int = 120,
        settle: int = 0,
    ) -> Generator:
        """Drive the commanded pose toward ``goal()`` (re-evaluated every step) at ``speed``."""
        code = _PHASE[phase]
        done_for = 0
        still = 0
        last = self._eef_pos()
        for _ in range(max_steps):
            pos, yaw = goal()
            delta = pos - self._cmd_pos
            dist = float(np.linalg.norm(delta))
            self._cmd_pos = self._cmd_pos + delta * min(1.0, speed / max(dist, 1e-9))
            dyaw = _wrap(yaw - self._cmd_yaw)
            rs = self.style.rot_speed
            self._cmd_yaw = _wrap(self._cmd_yaw + float(np.clip(dyaw, -rs, rs)))
            yield code, self._action()
            now = self._eef_pos()
            err = float(np.linalg.norm(now - pos))
            arrived = dist <= speed and abs(dyaw) <= rs
            # stalled: the target is commanded but the arm stopped short (load sag, blocked)
            still = still + 1 if arrived and np.linalg.norm(now - last) < 5e-4 else 0
            last = now
            if arrived and (err < tol or still >= 4):
                done_for += 1
                if done_for > settle:
                    return

    def _hold(self, phase: str, steps: int, grip: float | None = None) -> Generator:
        if grip is not None:
            self._grip = grip
        for _ in range(steps):
            yield _PHASE[phase], self._action()

    def _maybe_hesitate(self) -> Generator:
        if self.style.hesitate > 0 and self._rng.random() < self.style.hesitate:
            yield from self._hold("hesitate", int(self._rng.integers(3, 12)))

    def _misop(self, kind: str, gen: Generator) -> Generator:
        # logged on entry (last step -1 until it ends: the episode may end inside it)
        self.misoperations.append((kind, self._t, -1))
        i = len(self.misoperations) - 1
        yield from gen
        self.misoperations[i] = (kind, self.misoperations[i][1], self._t - 1)

    def _carry(self, goal_obj: Callable[[], np.ndarray], phase: str, speed: float, tol: float,
               max_steps: int = 150, settle: int = 0, yaw_goal: Callable[[], float] | None = None):
        """Move the gripper so that the *object* reaches ``goal_obj()`` (grip offset measured)."""

        def goal():
            # integral action on the object error: the command keeps moving until the object
            # (not the gripper) is there, which cancels the arm's sag under load
            obj, _ = self._obj_pose()
            yaw = self._cmd_yaw if yaw_goal is None else yaw_goal()
            return self._cmd_pos + _CARRY_GAIN * (goal_obj() - obj), yaw

        yield from self._move(goal, phase, speed, tol=tol, max_steps=max_steps, settle=settle)

