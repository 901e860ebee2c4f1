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

import math
from collections.abc import Callable, Generator
from typing import Any, ClassVar

import numpy as np
import shapely
from shapely.geometry import LineString

from torchrl_hdp.envs.movet import (
    HORIZONS,
    MAX_STEPS,
    T_HALF_HEIGHT,
    T_OUTLINE,
    TABLE_TOP_Z,
    MoveT,
    footprint_iou,
    movet_action_to_robosuite,
    t_polygon,
)
from torchrl_hdp.envs.robosuite_sim import contacts_from_data, finger_geom_ids, object_geom_ids
from torchrl_hdp.experts.base import PICK_AND_PLACE_PHASES, GeneratorExpert

__all__ = ["MoveTExpert", "PHASE_NAMES", "MODES", "MISOPERATIONS", "IOU_GOAL", "YAW_RANGE",
           "push_model_rollout"]  # fmt: skip

PHASE_NAMES = dict(enumerate((*PICK_AND_PLACE_PHASES, "push", "retreat", "end_zone", "hold",
                               "touch", "overshoot")))  # fmt: skip
_PHASE = {v: k for k, v in PHASE_NAMES.items()}
MODES = ("push", "grasp")
MISOPERATIONS = ("touch", "overshoot")
#: the demonstrators work until the IoU passes this (margin over the 0.8 success threshold)
IOU_GOAL = 0.9
#: unwrapped grip-site yaw the wrist reaches (rad; home is pi/2, measured with margins)
YAW_RANGE = (-0.4, 5.0)

_TOP = TABLE_TOP_Z
_PUSH_Z = _TOP + 0.014  # fingertips 5 mm above the table (they reach 9 mm below the grip site)
_GRASP_Z = _TOP + 0.013  # pads centred on the T's mid-height
_TRAVEL_Z = _TOP + 2 * T_HALF_HEIGHT + 0.045  # fingertips 3.5 cm over the T's top
_CARRY_DZ = 0.025
_MAX_LEAD = 0.015  # how far a push's command may run ahead of the grip site
_NO_OFFSET = np.zeros(2)
_FACE = 0.028  # the closed fingers' outer face, from the grip site along the closing axis
_CLEAR = 0.036  # low travel keeps the grip site this far from the T's outline
#: the T's centre of mass in its frame: the bar's and the stem's centres weighted by area
_COM = np.array([0.0, (0.0064 * 0.02 - 0.0048 * 0.06) / 0.0112])
_OUTLINE = np.asarray(T_OUTLINE)
#: the MuJoCo box-plane contact corners of the T's bottom (bar, stem), T frame, weights by area
_CORNERS = np.array([[-0.08, 0.0], [0.08, 0.0], [0.08, 0.04], [-0.08, 0.04],
                     [-0.02, 0.0], [0.02, 0.0], [0.02, -0.12], [-0.02, -0.12]])  # fmt: skip
_CORNER_W = np.array([0.0064] * 4 + [0.0048] * 4) / (4 * 0.0112)
#: limit-surface radius c = m_max / f_max of the corner-carried friction (about the CoM)
_C = float(_CORNER_W @ np.hypot(*(_CORNERS - _COM).T))
_MU_FINGER = 1.0
_GRASPS = {  # part -> (grasp point in the T frame, closing axis heading relative to the T's x)
    "bar_left": (np.array([-0.05, 0.02]), math.pi / 2),
    "bar_right": (np.array([0.05, 0.02]), math.pi / 2),
    "stem": (np.array([0.0, -0.045]), 0.0),
}


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _rot(th: np.ndarray) -> np.ndarray:
    c, s = np.cos(th), np.sin(th)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def _vertices(pose: np.ndarray) -> np.ndarray:
    """The T's 8 outline vertices ``(..., 8, 2)`` at planar poses ``(..., 3)``."""
    return np.einsum("...ij,kj->...ki", _rot(pose[..., 2]), _OUTLINE) + pose[..., None, :2]


def _cost(pose: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Mean distance (m) of the T's outline vertices to the target's."""
    return np.linalg.norm(_vertices(pose) - _vertices(target), axis=-1).mean(-1)


def push_model_rollout(
    pose: np.ndarray, contact: np.ndarray, direction: np.ndarray, steps: int, step: float = 0.002
) -> np.ndarray:
    """Planar T poses ``(K, steps, 3)`` while a point pusher moves ``step`` m per step along
    ``direction`` from ``contact`` (world, on the outline), by the quasi-static model.

    ``pose`` ``(3,)`` the T's ``(x, y, yaw)``; ``contact`` ``(K, 2)``; ``direction`` ``(K, 2)``
    unit vectors. The contact force lies in the finger's friction cone (mu = 1) about the edge's
    inward normal; the T's twist is that of an ellipsoidal limit surface about its centre of mass
    (radius :data:`_C`): sticking when the pusher's velocity lies in the motion cone, else
    sliding along the cone's edge. A pusher that leaves its edge stops moving the T.

    Example:
        >>> pose = np.array([0.0, 0.0, 0.0])
        >>> # push the stem's end (0, -0.12) straight up through the centre of mass: no turn
        >>> out = push_model_rollout(pose, np.array([[0.0, -0.12]]), np.array([[0.0, 1.0]]), 10)
        >>> out[0, -1].round(4).tolist()
        [0.0, 0.02, 0.0]
    """
    k = len(contact)
    pose_k = np.repeat(np.asarray(pose, dtype=np.float64)[None], k, 0)
    # contact point and normal in the T frame (fixed edge)
    r0 = _rot(pose_k[:, 2])
    local = np.einsum("kji,kj->ki", r0, contact - pose_k[:, :2])
    edge_n, edge_a, edge_b = _edge_of(local)
    pusher = np.array(contact, dtype=np.float64)
    active = np.ones(k, dtype=bool)
    out = np.empty((k, steps, 3))
    for s in range(steps):
        rk = _rot(pose_k[:, 2])
        com = pose_k[:, :2] + np.einsum("kij,j->ki", rk, _COM)
        n = np.einsum("kij,kj->ki", rk, edge_n)  # inward normal, world
        t = np.stack([-n[:, 1], n[:, 0]], -1)
        r = pusher - com
        v = direction * step
        twists = []
        for sign in (1.0, -1.0):
            f = n + sign * _MU_FINGER * t
            w = (r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]) / _C**2
            vc = f + w[:, None] * np.stack([-r[:, 1], r[:, 0]], -1)
            twists.append((f, w, vc))
        (f1, w1, vc1), (f2, w2, vc2) = twists
        # v = a vc1 + b vc2
        det = vc1[:, 0] * vc2[:, 1] - vc1[:, 1] * vc2[:, 0]
        a = (v[:, 0] * vc2[:, 1] - v[:, 1] * vc2[:, 0]) / np.where(det == 0, 1e-12, det)
        b = (vc1[:, 0] * v[:, 1] - vc1[:, 1] * v[:, 0]) / np.where(det == 0, 1e-12, det)
        stick = (a >= 0) & (b >= 0)
        # sliding: the cone edge on v's side, scaled so the normal velocities agree
        use1 = a > b
        fe = np.where(use1[:, None], f1, f2)
        we = np.where(use1, w1, w2)
        vce = np.where(use1[:, None], vc1, vc2)
        kk = (n * v).sum(-1) / np.maximum((n * vce).sum(-1), 1e-9)
        lin = np.where(stick[:, None], a[:, None] * f1 + b[:, None] * f2, kk[:, None] * fe)
        ang = np.where(stick, a * w1 + b * w2, kk * we)
        pushing = active & ((n * v).sum(-1) > 0)
        lin, ang = lin * pushing[:, None], ang * pushing
        # rotate about the centre of mass, translate it
        com_new = com + lin
        th_new = pose_k[:, 2] + ang
        pose_k[:, :2] = com_new - np.einsum("kij,j->ki", _rot(th_new), _COM)
        pose_k[:, 2] = th_new
        pusher = pusher + v
        # the pusher stays on its edge segment or the push is over
        loc = np.einsum("kji,kj->ki", _rot(th_new), pusher - pose_k[:, :2])
        along = ((loc - edge_a) * (edge_b - edge_a)).sum(-1) / (
            (edge_b - edge_a) ** 2
        ).sum(-1)
        active &= (along > 0.0) & (along < 1.0)
        out[:, s] = pose_k
    return out


def _edge_of(local: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For points on the outline (T frame), the inward normal and ends of the nearest edge."""
    a = _OUTLINE
    b = np.roll(_OUTLINE, -1, axis=0)
    ab = b - a
    u = np.clip(((local[:, None] - a) * ab).sum(-1) / (ab**2).sum(-1), 0, 1)
    d = np.linalg.norm(local[:, None] - (a + u[..., None] * ab), axis=-1)
    e = d.argmin(1)
    seg = ab[e] / np.linalg.norm(ab[e], axis=-1, keepdims=True)
    # the outline is counter-clockwise: the inward normal is the edge turned left
    return np.stack([-seg[:, 1], seg[:, 0]], -1), a[e], b[e]


def _edge_candidates(spacing: float = 0.01, margin: float = 0.012):
    """Contact points (T frame) along each edge, ``margin`` from its ends; inward normals."""
    pts, normals = [], []
    for i in range(len(_OUTLINE)):
        a, b = _OUTLINE[i], _OUTLINE[(i + 1) % len(_OUTLINE)]
        length = float(np.linalg.norm(b - a))
        u = (b - a) / length
        for s in np.arange(margin, length - margin + 1e-9, spacing):
            pts.append(a + s * u)
            normals.append(np.array([-u[1], u[0]]))
    return np.array(pts), np.array(normals)


_CAND_PTS, _CAND_N = _edge_candidates()


class MoveTExpert(GeneratorExpert):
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

    # ------------------------------------------------------------------ state
    def _eef_pos(self) -> np.ndarray:
        return np.array(self._env.sim.data._data.site_xpos[self._site])

    def _eef_yaw(self) -> float:
        x_axis = self._env.sim.data._data.site_xmat[self._site].reshape(3, 3)[:, 0]
        return math.atan2(x_axis[1], x_axis[0])

    def _t_pose(self) -> np.ndarray:
        return np.array(self._env.t_pose2d())

    def _touching(self) -> bool:
        flags, _ = contacts_from_data(self._env.sim.data._data, self._fingers, self._obj_geoms)
        return bool(flags.any())

    def _steps_left(self) -> int:
        return self.max_steps - len(self.phase)

    # ------------------------------------------------------------------ motion
    def _action(self) -> np.ndarray:
        a5 = np.array([*self._cmd, self._yaw, self._grip])
        return movet_action_to_robosuite(a5)

    def _near_yaw(self, heading: float, period: float = math.pi) -> float:
        """The yaw equal to ``heading`` modulo ``period`` nearest the current one, in range."""
        base = self._yaw + _wrap((heading - self._yaw) * (2 * math.pi / period)) * (
            period / (2 * math.pi)
        )
        cands = [base + k * period for k in range(-4, 5)]
        ok = [c for c in cands if YAW_RANGE[0] <= c <= YAW_RANGE[1]]
        return min(ok or cands, key=lambda c: abs(c - self._yaw))

    def _move(self, goal: Callable[[], tuple[np.ndarray, float]], phase: str, speed: float,
              tol: float = 0.004, max_steps: int = 60, settle: int = 0) -> Generator:  # fmt: skip
        """Drive the command toward ``goal()`` (position, unwrapped yaw; re-read each step)."""
        code = _PHASE[phase]
        done_for = 0
        for _ in range(max_steps):
            pos, yaw = goal()
            delta = pos - self._cmd
            dist = float(np.linalg.norm(delta))
            self._cmd = self._cmd + delta * min(1.0, speed / max(dist, 1e-9))
            dyaw = yaw - self._yaw
            self._yaw += float(np.clip(dyaw, -self.rot_speed, self.rot_speed))
            yield code, self._action()
            err = float(np.linalg.norm(self._eef_pos() - pos))
            if dist <= speed and abs(dyaw) <= self.rot_speed and err < tol:
                done_for += 1
                if done_for > settle:
                    return

    def _to(self, pos, yaw: float, phase: str, speed: float | None = None, **kw) -> Generator:
        p = np.asarray(pos, dtype=np.float64)
        yield from self._move(lambda: (p, yaw), phase, speed or self.speed, **kw)

    def _hold(self, phase: str, steps: int, grip: float | None = None) -> Generator:
        if grip is not None:
            self._grip = grip
        for _ in range(steps):
            yield _PHASE[phase], self._action()

    def _travel(self, xy: np.ndarray, z: float, yaw: float, phase: str = "approach") -> Generator:
        """Go to ``(xy, z)``: straight when low and the path keeps clear of the T, else over it."""
        here = self._eef_pos()
        if here[2] < z + 0.02:
            path = LineString([tuple(here[:2]), tuple(xy)])
            if path.distance(t_polygon(self._t_pose())) > _CLEAR:
                yield from self._to([*xy, z], yaw, phase, tol=0.004)
                return
            yield from self._to([*here[:2], _TRAVEL_Z], self._yaw, phase, tol=0.01)
        up = max(self._cmd[2], _TRAVEL_Z)
        yield from self._to([*xy, up], yaw, phase, tol=0.01)
        yield from self._to([*xy, z], yaw, "descend", speed=min(self.speed, 0.015))

    def _misop(self, kind: str) -> bool:
        """Whether to inject ``kind`` now (each drawn misoperation once)."""
        if kind in self._misops and not any(m[0] == kind for m in self.misoperations):
            return len(self.phase) >= self._misops[kind]
        return False

    def _record(self, kind: str, start: int) -> None:
        self.misoperations.append((kind, start, len(self.phase) - 1))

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
        up = max(here[2], _TRAVEL_Z)
        yield from self._to([*here[:2], up], self._yaw, "retreat", tol=0.01)
        yield from self._to([ex, ey, up], self._yaw, "end_zone", tol=0.006, max_steps=80)
        yield from self._hold("hold", self.hold_steps)

    # push mode -----------------------------------------------------------
    def _push_mode(self) -> Generator:
        self._grip = 1.0
        for _ in range(80):
            pose = self._t_pose()
            if footprint_iou(pose, self._target) >= IOU_GOAL or self._steps_left() < 90:
                break
            if self._misop("touch"):
                yield from self._touch()
                continue
            plan = self._plan_push(pose)
            if plan is None:
                break
            contact, normal, direction, length = plan
            if self._misop("overshoot"):
                start = len(self.phase)
                yield from self._push(contact, normal, direction,
                                      length * float(self._rng.uniform(1.6, 2.2)), "overshoot")
                self._record("overshoot", start)
            else:
                yield from self._push(contact, normal, direction, length, "push")

    def _plan_push(self, pose: np.ndarray):
        """The next push (world contact, inward normal, direction, length) or ``None``."""
        rng = self._rng
        r = _rot(pose[2])
        pts = _CAND_PTS @ r.T + pose[:2]
        normals = _CAND_N @ r.T
        angles = np.array([-0.3, -0.15, 0.0, 0.15, 0.3])
        ca, sa = np.cos(angles), np.sin(angles)
        dirs = np.stack([normals[:, None, 0] * ca - normals[:, None, 1] * sa,
                         normals[:, None, 0] * sa + normals[:, None, 1] * ca], -1)  # fmt: skip
        contact = np.repeat(pts, len(angles), 0)
        normal = np.repeat(normals, len(angles), 0)
        dirs = dirs.reshape(-1, 2)
        # keep pushes whose pre-push point is over the table and whose closed fingers (a box
        # 2 x 2.8 cm behind the face, 2.1 cm wide) start clear of the T
        pre = contact - normal * (_FACE + 0.012)
        tang = np.stack([-normal[:, 1], normal[:, 0]], -1)
        ok = (np.abs(pre[:, 0]) < 0.27) & (np.abs(pre[:, 1]) < 0.37)
        poly = t_polygon(pose).buffer(0.003)
        for a, b in ((1, 1), (1, -1), (-1, 1), (-1, -1), (1, 0), (-1, 0)):
            q = pre + normal * (a * (_FACE - 0.001)) + tang * (b * 0.0105)
            ok &= ~shapely.contains_xy(poly, q[:, 0], q[:, 1])
        contact, normal, dirs, pre = contact[ok], normal[ok], dirs[ok], pre[ok]
        steps = 40
        traj = push_model_rollout(pose, contact, dirs, steps)
        cost = _cost(traj, self._target)  # (K, steps)
        best_s = cost.argmin(1)
        best = cost[np.arange(len(cost)), best_s]
        c0 = float(_cost(pose, self._target))
        gain = c0 - best
        here = self._eef_pos()[:2]
        travel = np.linalg.norm(pre - here, axis=1) / self.speed + 6.0
        push_steps = (best_s + 1) * 0.002 / self.slow + 3.0
        score = gain / (travel + push_steps)
        if not (gain > 1e-4).any():
            return None
        top = score.max()
        near = np.flatnonzero((score >= 0.8 * top) & (gain > 1e-4))
        i = int(rng.choice(near))
        length = (best_s[i] + 1) * 0.002
        return contact[i], normal[i], dirs[i], float(length)

    def _push(self, contact, normal, direction, length: float, phase: str) -> Generator:
        yaw = self._near_yaw(math.atan2(normal[1], normal[0]))
        pre = contact - normal * (_FACE + 0.012)
        yield from self._travel(pre, _PUSH_Z, yaw)
        # the face is 12 mm off the edge: advance that, then the push itself, until the grip
        # site (not the command: under load the arm lags it by a few mm) has covered both
        start = self._eef_pos()[:2]
        total = 0.012 / max(float(direction @ normal), 0.5) + length
        cmd = start.copy()
        for _ in range(int(math.ceil(total / self.slow)) + 12):
            done = float((self._eef_pos()[:2] - start) @ direction)
            if done >= total:
                break
            lead = float((cmd - self._eef_pos()[:2]) @ direction)
            if lead < _MAX_LEAD:
                room = total + _MAX_LEAD - float((cmd - start) @ direction)
                cmd = cmd + direction * min(self.slow, room)
            self._cmd = np.array([*cmd, _PUSH_Z])
            yield _PHASE[phase], self._action()
        # back off along the normal before the next move
        xy = self._eef_pos()[:2] - normal * 0.012
        yield from self._to([*xy, _PUSH_Z], self._yaw, "retreat", speed=self.slow * 2, tol=0.006,
                            max_steps=4)  # fmt: skip

    def _release(self) -> Generator:
        """Open until the fingers have left the T (and 2 steps more), at most 10 steps."""
        self._grip = -1.0
        clear = 0
        for _ in range(10):
            yield _PHASE["release"], self._action()
            clear = 0 if self._touching() else clear + 1
            if clear >= 2:
                return

    def _touch(self) -> Generator:
        """An open finger advances on an edge until it touches the T, then withdraws."""
        start = len(self.phase)
        pose = self._t_pose()
        i = int(self._rng.integers(len(_CAND_PTS)))
        r = _rot(pose[2])
        contact, normal = _CAND_PTS[i] @ r.T + pose[:2], _CAND_N[i] @ r.T
        grip = self._grip
        yaw = self._near_yaw(math.atan2(normal[1], normal[0]) + math.pi / 2)
        pre = contact - normal * 0.03
        yield from self._travel(pre, _PUSH_Z, yaw, phase="touch")
        for _ in range(12):
            if self._touching():
                break
            self._cmd = self._cmd + np.array([*(normal * 0.002), 0.0])
            yield _PHASE["touch"], self._action()
        back = self._cmd - np.array([*(normal * 0.03), 0.0])
        yield from self._to(back, self._yaw, "touch", speed=self.slow * 2, tol=0.008, max_steps=6)
        self._grip = grip
        self._record("touch", start)

    # grasp mode ----------------------------------------------------------
    def _grasp_mode(self) -> Generator:
        for attempt in range(4):
            pose = self._t_pose()
            if footprint_iou(pose, self._target) >= IOU_GOAL or self._steps_left() < 110:
                return
            if attempt:
                self.retries += 1
            if self._misop("touch"):
                yield from self._touch()
            yield from self._grasp_and_place(pose)

    def _choose_grasp(self, pose: np.ndarray) -> tuple[np.ndarray, float]:
        """Grasp point (world) and an unwrapped yaw such that the carry stays in the wrist range."""
        turn = _wrap(self._target[2] - pose[2])
        options = []
        lo, hi = YAW_RANGE
        for part, (_, rel) in _GRASPS.items():
            for k in range(-4, 5):
                yaw0 = pose[2] + rel + k * math.pi
                if lo <= yaw0 <= hi and lo <= yaw0 + turn <= hi:
                    options.append((part, yaw0))
        parts = sorted({p for p, _ in options})
        part = str(self._rng.choice(parts))
        yaw0 = min((y for p, y in options if p == part), key=lambda y: abs(y - self._yaw))
        local = _GRASPS[part][0]
        return _rot(pose[2]) @ local + pose[:2], yaw0

    def _grasp_and_place(self, pose: np.ndarray) -> Generator:
        point, yaw0 = self._choose_grasp(pose)
        self._grip = -1.0
        yield from self._travel(point, _GRASP_Z + 0.03, yaw0)
        yield from self._to([*point, _GRASP_Z], yaw0, "descend", speed=0.01)
        yield from self._hold("grasp", 4, grip=1.0)
        yield from self._to([*point, _GRASP_Z + _CARRY_DZ], self._yaw, "lift", speed=0.01,
                            tol=0.006)  # fmt: skip
        # where the gripper has the T: the measured T pose in the grip frame
        t_now = self._t_pose()
        g_xy, g_yaw = self._eef_pos()[:2], self._eef_yaw()
        if self._env.sim.data._data.xpos[self._env.tblock_body_id][2] < _TOP + T_HALF_HEIGHT + 0.01:
            yield from self._hold("release", 3, grip=-1.0)  # not held: open and retry
            return
        del t_now, g_xy, g_yaw

        def goal(offset: np.ndarray = _NO_OFFSET) -> tuple[np.ndarray, float]:
            # gripper pose that puts the T, as held now (measured), on the target
            t_now, g_xy, g_yaw = self._t_pose(), self._eef_pos()[:2], self._eef_yaw()
            rel_xy = _rot(-g_yaw) @ (t_now[:2] - g_xy)
            rel_yaw = _wrap(t_now[2] - g_yaw)
            gy = self._target[2] - rel_yaw
            gxy = self._target[:2] - _rot(gy) @ rel_xy + offset
            yaw = self._yaw + _wrap(gy - self._yaw)
            return np.array([*gxy, _GRASP_Z + _CARRY_DZ]), yaw

        if self._misop("overshoot"):
            start = len(self.phase)
            d = goal()[0][:2] - self._eef_pos()[:2]
            u = d / max(np.linalg.norm(d), 1e-9)
            off = u * float(self._rng.uniform(0.03, 0.05))
            yield from self._move(lambda: goal(off), "overshoot", self.speed, tol=0.01)
            self._record("overshoot", start)
        yield from self._move(goal, "transport", self.speed, tol=0.004, max_steps=80)
        yield from self._move(goal, "transport", 0.004, tol=0.002, max_steps=10, settle=1)
        place = goal()[0]
        place[2] = _GRASP_Z + 0.002
        yield from self._to(place, self._yaw, "place", speed=0.008, tol=0.004, max_steps=8)
        yield from self._release()
        here = self._eef_pos()
        yield from self._to([*here[:2], _TRAVEL_Z], self._yaw, "retreat", speed=0.015, tol=0.01)
