"""The Move-T demonstrator's push mode: a quasi-static pushing model of the T and the planner that
picks each push on it (:class:`PushMode`; see :mod:`torchrl_hdp.experts.movet` for the method).

Example:
    >>> import numpy as np
    >>> # push the bar's middle (0, 0.04) straight down through the centre of mass: no turn
    >>> out = push_model_rollout(np.zeros(3), np.array([[0.0, 0.04]]), np.array([[0.0, -1.0]]), 5)
    >>> out[0, -1].round(4).tolist()
    [0.0, -0.01, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Generator
from typing import NamedTuple

import numpy as np
import shapely

from torchrl_hdp.envs.movet_geometry import footprint_iou, t_polygon
from torchrl_hdp.experts.movet_motion import (
    _CAND_N,
    _CAND_PTS,
    _MAX_LEAD,
    _OUTLINE,
    _PHASE,
    FACE,
    IOU_GOAL,
    PUSH_GAP,
    PUSH_Z,
    MoveTMotion,
    _rot,
    near_yaw,
)

__all__ = ["PushMode", "PushPlan", "push_model_rollout"]

#: the T's centre of mass in its frame: the bar's and the stem's centres weighted by area
_COM = np.array([0.0, (0.0064 * 0.02 - 0.0048 * 0.06) / 0.0112])
#: the MuJoCo box-plane contact corners of the T's bottom (bar, stem), T frame, weights by area
_CORNERS = np.array([[-0.08, 0.0], [0.08, 0.0], [0.08, 0.04], [-0.08, 0.04],
                     [-0.02, 0.0], [0.02, 0.0], [0.02, -0.12], [-0.02, -0.12]])  # fmt: skip
_CORNER_W = np.array([0.0064] * 4 + [0.0048] * 4) / (4 * 0.0112)
#: limit-surface radius c = m_max / f_max of the corner-carried friction (about the CoM)
_C = float(_CORNER_W @ np.hypot(*(_CORNERS - _COM).T))
_MU_FINGER = 1.0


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


class PushPlan(NamedTuple):
    """One planned push (world frame, m): the ``contact`` on the T's outline, the edge's inward
    ``normal``, the pusher's unit ``direction``, the push's ``length`` and the unwrapped wrist
    ``yaw`` it is made with (the closing axis along the normal, :func:`near_yaw`)."""

    contact: np.ndarray
    normal: np.ndarray
    direction: np.ndarray
    length: float
    yaw: float


class PushMode(MoveTMotion):
    """Push mode: plan a push on the model, push with the closed fingers' outer face, back off,
    plan again, until the IoU passes :data:`~torchrl_hdp.experts.movet_motion.IOU_GOAL`.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset
        >>> from torchrl_hdp.experts.movet import MoveTExpert
        >>> env = make_robosuite("movet", seed=0, control_freq=5)
        >>> expert = MoveTExpert("push", seed=0)
        >>> _ = seeded_reset(env, 3); expert.reset(env, 3)
        >>> plan = expert.plan_push(expert._t_pose(), expert._eef_pos(), expert._yaw)
        >>> bool(plan.direction @ plan.normal > 0.9), bool(0.0 < plan.length <= 0.08)  # 0.3 rad
        (True, True)
    """

    def _push_mode(self) -> Generator:
        self._grip = 1.0
        for _ in range(80):
            pose = self._t_pose()
            if footprint_iou(pose, self._target) >= IOU_GOAL or self._steps_left() < 90:
                break
            if self._misop("touch"):
                yield from self._touch()
                continue
            plan = self.plan_push(pose, self._eef_pos(), self._yaw)
            if plan is None:
                break
            contact, normal, direction, length, _ = plan
            if self._misop("overshoot"):
                start = len(self.phase)
                yield from self._push(contact, normal, direction,
                                      length * float(self._rng.uniform(1.6, 2.2)), "overshoot")
                self._record("overshoot", start)
            else:
                yield from self._push(contact, normal, direction, length, "push")

    def plan_push(self, pose: np.ndarray, eef: np.ndarray, yaw: float) -> PushPlan | None:
        """The next push on the T at planar ``pose`` ``(x, y, yaw)`` for the grip site at ``eef``
        (its ``x, y`` read) with unwrapped wrist ``yaw``, or ``None`` when no push brings the T
        closer to the target.

        Draws from the demonstrator's stream; before :meth:`reset` it plans toward the task's
        target at the perfect demonstrator's speeds (a planner without a simulator).

        Example:
            >>> from shapely.geometry import Point
            >>> from torchrl_hdp.experts.movet import MoveTExpert
            >>> pose = np.array([0.0, 0.1, 0.8])
            >>> plan = MoveTExpert("push", seed=0).plan_push(pose, np.array([0.0, -0.1, 0.9]), 1.5)
            >>> round(t_polygon(pose).exterior.distance(Point(plan.contact)), 9)  # on the outline
            0.0
            >>> bool(plan.direction @ plan.normal > 0.95)  # within 0.3 rad of the normal
            True
            >>> round(abs(math.cos(plan.yaw - math.atan2(plan.normal[1], plan.normal[0]))), 6)
            1.0
        """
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
        pre = contact - normal * (FACE + PUSH_GAP)
        tang = np.stack([-normal[:, 1], normal[:, 0]], -1)
        ok = (np.abs(pre[:, 0]) < 0.27) & (np.abs(pre[:, 1]) < 0.37)
        poly = t_polygon(pose).buffer(0.003)
        for a, b in ((1, 1), (1, -1), (-1, 1), (-1, -1), (1, 0), (-1, 0)):
            q = pre + normal * (a * (FACE - 0.001)) + tang * (b * 0.0105)
            ok &= ~shapely.contains_xy(poly, q[:, 0], q[:, 1])
        contact, normal, dirs, pre = contact[ok], normal[ok], dirs[ok], pre[ok]
        steps = 40
        traj = push_model_rollout(pose, contact, dirs, steps)
        cost = _cost(traj, self._target)  # (K, steps)
        best_s = cost.argmin(1)
        best = cost[np.arange(len(cost)), best_s]
        c0 = float(_cost(pose, self._target))
        gain = c0 - best
        here = np.asarray(eef, dtype=np.float64)[:2]
        travel = np.linalg.norm(pre - here, axis=1) / self.speed + 6.0
        push_steps = (best_s + 1) * 0.002 / self.slow + 3.0
        score = gain / (travel + push_steps)
        if not (gain > 1e-4).any():
            return None
        top = score.max()
        near = np.flatnonzero((score >= 0.8 * top) & (gain > 1e-4))
        i = int(rng.choice(near))
        length = (best_s[i] + 1) * 0.002
        heading = math.atan2(normal[i][1], normal[i][0])
        return PushPlan(contact[i], normal[i], dirs[i], float(length), near_yaw(heading, yaw))

    def _push(self, contact, normal, direction, length: float, phase: str) -> Generator:
        yaw = self._near_yaw(math.atan2(normal[1], normal[0]))
        pre = contact - normal * (FACE + PUSH_GAP)
        yield from self._travel(pre, PUSH_Z, yaw)
        # the face is 12 mm off the edge: advance that, then the push itself, until the grip
        # site (not the command: under load the arm lags it by a few mm) has covered both
        start = self._eef_pos()[:2]
        total = PUSH_GAP / max(float(direction @ normal), 0.5) + length
        cmd = start.copy()
        for _ in range(int(math.ceil(total / self.slow)) + 12):
            done = float((self._eef_pos()[:2] - start) @ direction)
            if done >= total:
                break
            lead = float((cmd - self._eef_pos()[:2]) @ direction)
            if lead < _MAX_LEAD:
                room = total + _MAX_LEAD - float((cmd - start) @ direction)
                cmd = cmd + direction * min(self.slow, room)
            self._cmd = np.array([*cmd, PUSH_Z])
            yield _PHASE[phase], self._action()
        # back off along the normal before the next move
        xy = self._eef_pos()[:2] - normal * 0.012
        yield from self._to([*xy, PUSH_Z], self._yaw, "retreat", speed=self.slow * 2, tol=0.006,
                            max_steps=4)  # fmt: skip
