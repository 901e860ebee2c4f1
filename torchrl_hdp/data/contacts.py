"""Phased objective contacts (paper Algorithms 1-4, eq. 411).

A pure function of one episode's arrays: finger positions, finger-object
contact flags and object poses. It returns, for every step ``t`` of the
episode, the objective contact ``C_t``, the same object-frame contact
re-expressed with the object pose at ``t + T_r`` (``C'_{t+T_r}``), and the
reward/done of the macro-transition ``t -> t + T_r``.

Conventions (the data contract of DESIGN.md / REFERENCE.md):

* contact layout ``[p_1 (D), ..., p_F (D), flag_1, ..., flag_F]``; positions of
  fingers that should not touch are 0;
* SE(2) poses are ``(x, y, theta)`` with fingers in 2-D; SE(3) poses are
  ``(x, y, z, qx, qy, qz, qw)`` (``quat_order="xyzw"``, robosuite's) or
  ``(x, y, z, qw, qx, qy, qz)`` (``quat_order="wxyz"``) with fingers in 3-D;
* episode end: the paper labels ``t in [0, N - T_r]``; we label all ``N`` steps
  by clamping every future index at ``N - 1`` (the episode is continued by
  repeating its last frame, which is also how the replay buffer pads windows).
  So ``C'_t`` uses the pose at ``min(t + T_r, N - 1)`` and the reward window is
  ``min(t + n, N - 1)`` for ``n = 1..T_r``;
* "every finger that should touch is within ``tau_f``" is vacuously true when
  no finger should touch (all flags 0), so such steps get reward ``R``, as in
  the authors' implementation. An episode without any contact therefore gets
  zero contacts and ``R`` everywhere; an episode in contact throughout has one
  subgoal (at step 0) and its objective is the next step's contact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

# pure moves: the pose helpers and the sensing rule have their own modules; this one keeps
# every name it always offered
from torchrl_hdp.data.contact_sensing import (  # noqa: F401  (SENSING: re-exported)
    SENSING,
    distance_contacts,
    label_statistics,
)
from torchrl_hdp.data.poses import (
    _check_finite,
    _rotations,
    canonical_pose,
    pose_distance,
    pose_similarity,
)

__all__ = [
    "ContactLabels",
    "distance_contacts",
    "label_statistics",
    "phased_objective_contacts",
    "pose_distance",
    "pose_similarity",
    "canonical_pose",
]

Scheme = Literal["phased", "nearest", "none"]


@dataclass(frozen=True)
class ContactLabels:
    """Per-step labels of one episode.

    Attributes:
        objective_contact: ``(N, F*D + F)`` float32, ``C_t`` in the world frame.
        next_objective_contact: ``(N, F*D + F)`` float32, the same object-frame
            contact expressed with the object pose at ``min(t + T_r, N - 1)``.
        reward: ``(N,)`` float32 in ``{0, R}``.
        done: ``(N,)`` bool, ``reward == R``.
        subgoal_steps: ``(K,)`` int64, the merged subgoal steps ``P_I``
            (empty for the ``nearest``/``none`` schemes).

    Example:
        >>> import numpy as np
        >>> lab = phased_objective_contacts(
        ...     np.zeros((5, 1, 2)), np.zeros((5, 1), bool), np.zeros((5, 3)),
        ...     T_r=2, R=10.0, tau_l=1.0, tau_r=0.1, tau_f=1.0)
        >>> lab.objective_contact.shape
        (5, 3)
    """

    objective_contact: np.ndarray
    next_objective_contact: np.ndarray
    reward: np.ndarray
    done: np.ndarray
    subgoal_steps: np.ndarray


# ----------------------------------------------------------------------------- validation


def _validate(fingers, in_contact, object_pose, contact_points, quat_order, T_r, R):
    fingers = np.asarray(fingers, dtype=np.float64)
    if fingers.ndim != 3:
        raise ValueError(f"'fingers': expected shape (N, F, D), got {tuple(fingers.shape)}")
    n, f, d = fingers.shape
    if n < 1 or f < 1:
        raise ValueError(f"'fingers': need N >= 1 steps and F >= 1 fingers, got {fingers.shape}")
    _check_finite("fingers", fingers)
    flags = np.asarray(in_contact)
    if flags.shape != (n, f):
        raise ValueError(
            f"'in_contact': expected shape (N, F) = {(n, f)}, got {tuple(flags.shape)}"
        )
    if flags.dtype != np.bool_:
        if not np.all(np.isin(flags, (0, 1))):
            raise ValueError("'in_contact': expected booleans (or 0/1 values)")
        flags = flags.astype(bool)
    pose = np.asarray(object_pose)
    if pose.ndim != 2 or pose.shape[0] != n:
        raise ValueError(
            f"'object_pose': expected shape (N, 3) or (N, 7) with N = {n} (as 'fingers'), "
            f"got {tuple(pose.shape)}"
        )
    pose = canonical_pose(pose, quat_order)
    want_d = 2 if pose.shape[1] == 3 else 3
    if d != want_d:
        raise ValueError(
            f"'fingers': {'SE(2)' if want_d == 2 else 'SE(3)'} object poses need D = {want_d}-D "
            f"finger positions, got D = {d}"
        )
    if contact_points is None:
        points = fingers
    else:
        points = np.asarray(contact_points, dtype=np.float64)
        if points.shape != fingers.shape:
            raise ValueError(
                f"'contact_points': expected shape {fingers.shape} (as 'fingers'), "
                f"got {tuple(points.shape)}"
            )
        _check_finite("contact_points", points)
    if int(T_r) != T_r or T_r < 1:
        raise ValueError(f"T_r must be a positive integer, got {T_r!r}")
    if not R > 0:
        raise ValueError(f"R must be positive, got {R!r}")
    return fingers, flags, pose, points


# ----------------------------------------------------------------------------- labelling


class _Episode:
    """Pre-computed arrays shared by the steps of Configure."""

    def __init__(self, fingers_local, pose, rot, local_ext, flag_ext, T_r, tau_f):
        self.n = fingers_local.shape[0]
        self.fingers_local = fingers_local  # (N, F, D) fingers in the object frame at t
        self.rot = rot  # (N, D, D)
        self.trans = pose[:, : fingers_local.shape[2]]  # (N, D)
        self.local_ext = local_ext  # (N + 1, F, D); row N = "no contact"
        self.flag_ext = flag_ext  # (N + 1, F)
        self.T_r = int(T_r)
        self.tau_f = tau_f

    def world(self, src: np.ndarray, at: np.ndarray) -> np.ndarray:
        """Object-frame contacts ``local_ext[src]`` expressed with the pose at ``at``."""
        local = self.local_ext[src]  # (M, F, D)
        # p_world = R p_local + t (broadcast product: faster than tiny batched matmuls)
        out = (self.rot[at][:, None] * local[:, :, None, :]).sum(-1) + self.trans[at][:, None]
        return out * self.flag_ext[src][..., None]

    def reach(self, times: np.ndarray, src: np.ndarray) -> np.ndarray:
        """Algorithm 4, lines 16-25: does every flagged finger get within tau_f in T_r steps?

        |f - (R c + t)| = |R^T (f - t) - c|: compared in the object frame at each
        future step, so no contact has to be rotated.
        """
        fut = np.minimum(times[:, None] + np.arange(1, self.T_r + 1), self.n - 1)  # (M, T_r)
        diff = self.fingers_local[fut] - self.local_ext[src][:, None]  # (M, T_r, F, D)
        close = np.einsum("...d,...d->...", diff, diff) < self.tau_f**2
        ok = close | ~self.flag_ext[src][:, None]
        return ok.all(-1).any(-1)


def _record(flags: np.ndarray) -> np.ndarray:
    """Algorithm 2: steps where the contact status of any finger changes (c_f starts false)."""
    prev = np.vstack([np.zeros((1, flags.shape[1]), bool), flags[:-1]])
    return np.flatnonzero((flags != prev).any(axis=1))


def _merge(p_idx: np.ndarray, pose: np.ndarray, local, flags, tau_l, tau_r):
    """Algorithm 3: drop subgoal i when P[i] ~ P[i+1] and clear contacts of phase i (in place)."""
    # eq. 411 between every pair of recorded subgoals, once (the loop only looks up)
    sub = pose[p_idx]
    sim = pose_similarity(sub[:, None], sub[None, :], tau_l, tau_r)
    keep = list(range(len(p_idx)))
    i = 0
    while i < len(keep) - 1:
        if sim[keep[i], keep[i + 1]]:
            # Algorithm 3, line 4: C_o[j] <- (0, 0) for j in [P_I[i], P_I[i+1])
            local[p_idx[keep[i]] : p_idx[keep[i + 1]]] = 0.0
            flags[p_idx[keep[i]] : p_idx[keep[i + 1]]] = False
            del keep[i]
        else:
            i += 1
    return p_idx[keep].astype(np.int64)


def _configure(ep: _Episode, p_idx: np.ndarray, pose: np.ndarray, tau_l, tau_r):
    """Algorithm 4: the (shifted) contact index i' = max(P_I[p'], i) and reward per step.

    The marker state machine is sequential in the subgoal counter p' but not in
    time: with p' = k held from step a_k, d turns false one step after the first
    reward under k, and p' advances at the first later step whose pose matches
    P[k+1]. Each phase is found with vectorised searches, so the loop runs over
    subgoals (few), not steps. Returns ``(src, reached)``: ``src`` indexes the
    unshifted contacts (shifted C_o[j] = local_ext[j + 1]).
    """
    n = ep.n
    steps = np.arange(n)
    k_count = len(p_idx)
    reach_now = ep.reach(steps, steps + 1)  # i >= P_I[p']: i' = i
    if k_count == 0:  # no contact change at all: the immediate next contact
        return steps + 1, reach_now
    # Algorithm 4, line 9: eq. 411 of every step's pose against every subgoal
    sim = pose_similarity(pose[None, :], pose[p_idx][:, None], tau_l, tau_r)  # (K, N)
    # i < P_I[k] uses i' = P_I[k]. p' = k only from a_k on, and pose a_k matches P[k]
    # (k >= 1), so only steps from the first match to P_I[k] are needed; one batch.
    lo = np.where(sim.any(1), sim.argmax(1), n)
    lo[0] = 0
    lo = np.minimum(lo, p_idx)
    lens = p_idx - lo
    early_t = np.concatenate([np.arange(lo[k], p_idx[k]) for k in range(k_count)])
    early_src = np.repeat(p_idx + 1, lens)
    early_r = ep.reach(early_t, early_src) if early_t.size else np.zeros(0, bool)
    offsets = np.concatenate([[0], np.cumsum(lens)])
    starts = [0]
    a, p = 0, 0
    while p < k_count - 1:
        hit = np.flatnonzero(early_r[offsets[p] + a - lo[p] : offsets[p + 1]])
        if hit.size == 0:
            first = max(a, p_idx[p])
            hit = np.flatnonzero(reach_now[first:]) + first - a
        if hit.size == 0:
            break
        b = a + int(hit[0]) + 1  # Algorithm 4, line 6: d <- false one step after r = R
        arrive = np.flatnonzero(sim[p + 1, b:])
        if arrive.size == 0:
            break
        a, p = b + int(arrive[0]), p + 1  # lines 10-12
        starts.append(a)
    phase = np.searchsorted(np.asarray(starts), steps, side="right") - 1
    src = np.maximum(p_idx[phase], steps) + 1  # line 15, shifted
    reached = reach_now.copy()
    early = steps < p_idx[phase]
    if early.any():  # steps still before their phase's subgoal step: from the batch
        t, k = steps[early], phase[early]
        reached[early] = early_r[offsets[k] + t - lo[k]]
    return src, reached


def phased_objective_contacts(
    fingers: np.ndarray,
    in_contact: np.ndarray,
    object_pose: np.ndarray,
    *,
    T_r: int,
    R: float,
    tau_l: float,
    tau_r: float,
    tau_f: float,
    scheme: Scheme = "phased",
    final_contact: bool = False,
    contact_points: np.ndarray | None = None,
    quat_order: str = "xyzw",
) -> ContactLabels:
    """Label one episode with objective contacts, next contacts and rewards.

    ``scheme="phased"`` is Algorithm 1: Record (phases split where any contact
    flag changes, the object pose at each change is a subgoal, contacts stored
    in the object frame), Merge (adjacent subgoals similar by eq. 411 are merged
    and the contacts of the removed phase cleared; then the one-step shift) and
    Configure (the objective contact switches to the next phase as soon as the
    object reaches the subgoal). ``"nearest"`` takes the contact of the first
    later step in contact (the scheme for recorded contacts, e.g. deformable
    objects); ``"none"`` gives zero contacts and zero reward.

    Args:
        fingers: ``(N, F, D)`` finger positions in the world frame.
        in_contact: ``(N, F)`` bool, finger ``f`` touches the object at step ``t``.
        object_pose: ``(N, 3)`` SE(2) or ``(N, 7)`` SE(3) object poses.

    Keyword Args:
        T_r: Q-learning action steps (reward window and the ``C'`` offset).
        R: maximum reward.
        tau_l, tau_r: eq. 411 thresholds (distance, angle in radians).
        tau_f: reach threshold between a finger and its objective contact.
        scheme: ``"phased"`` | ``"nearest"`` | ``"none"``.
        final_contact: Move-T option: flag every finger as in contact in the
            last ``T_r`` steps, so the final finger positions become the last
            objective contact.
        contact_points: optional ``(N, F, D)`` recorded contact points; by
            default the finger positions where in contact.
        quat_order: ``"xyzw"`` or ``"wxyz"`` for SE(3) poses.

    Returns:
        :class:`ContactLabels` for all ``N`` steps (future indices clamped at
        ``N - 1``, see the module docstring).

    Example:
        >>> import numpy as np
        >>> N = 6
        >>> fingers = np.zeros((N, 1, 2)); fingers[:, 0, 0] = np.arange(N)
        >>> touch = np.array([[0], [0], [1], [1], [0], [0]], bool)
        >>> pose = np.zeros((N, 3)); pose[3:, 0] = 1.0   # pushed by 1 at step 3
        >>> lab = phased_objective_contacts(fingers, touch, pose, T_r=2, R=10.0,
        ...                                 tau_l=0.5, tau_r=0.1, tau_f=0.5)
        >>> # C_0: the step-3 contact (1 to the right of the object), pose at t = 0
        >>> lab.objective_contact[0].tolist()
        [2.0, 0.0, 1.0]
        >>> lab.next_objective_contact[1].tolist()   # same contact, pose at t = 3
        [3.0, 0.0, 1.0]
    """
    if scheme not in ("phased", "nearest", "none"):
        raise ValueError(f"scheme must be 'phased', 'nearest' or 'none', got {scheme!r}")
    fingers, flags, pose, points = _validate(
        fingers, in_contact, object_pose, contact_points, quat_order, T_r, R
    )
    n, f, d = fingers.shape
    flags = flags.copy()
    points = points.copy()
    if final_contact:  # Move-T: the final finger positions are the last objective contact
        tail = max(0, n - int(T_r))
        flags[tail:] = True
        points[tail:] = fingers[tail:]
    rot = _rotations(pose)
    trans = pose[:, :d]
    # Algorithm 2, line 5: contact stored in the object frame, R^T (p - t)
    fingers_local = np.einsum("nfj,nji->nfi", fingers - trans[:, None, :], rot)
    if contact_points is None and not final_contact:
        local = fingers_local * flags[..., None]
    else:
        local = np.einsum("nfj,nji->nfi", points - trans[:, None, :], rot) * flags[..., None]

    subgoals = np.zeros(0, dtype=np.int64)
    if scheme == "none":
        src = np.full(n, n)
        local[:] = 0.0
        flags[:] = False
    elif scheme == "nearest":
        # first step s >= t + 1 with any contact (index n = "none")
        any_c = np.append(flags.any(axis=1), True)
        cand = np.where(any_c, np.arange(n + 1), n + 1)
        nxt = np.minimum.accumulate(cand[::-1])[::-1]
        src = np.minimum(nxt[1:], n)
    else:
        subgoals = _merge(_record(flags), pose, local, flags, tau_l, tau_r)
    local_ext = np.concatenate([local, np.zeros((1, f, d))], axis=0)
    flag_ext = np.concatenate([flags, np.zeros((1, f), bool)], axis=0)
    ep = _Episode(fingers_local, pose, rot, local_ext, flag_ext, T_r, tau_f)
    reached = None
    if scheme == "phased":
        src, reached = _configure(ep, subgoals, pose, tau_l, tau_r)

    steps = np.arange(n)
    nxt_t = np.minimum(steps + int(T_r), n - 1)
    flag = flag_ext[src].astype(np.float32)
    c_now = ep.world(src, steps).reshape(n, f * d)
    c_next = ep.world(src, nxt_t).reshape(n, f * d)
    if scheme == "none":
        reward = np.zeros(n, dtype=np.float32)
    else:
        if reached is None:
            reached = ep.reach(steps, src)
        reward = np.where(reached, np.float32(R), np.float32(0.0))
    return ContactLabels(
        objective_contact=np.concatenate([c_now, flag], axis=1).astype(np.float32),
        next_objective_contact=np.concatenate([c_next, flag], axis=1).astype(np.float32),
        reward=reward.astype(np.float32),
        done=reward == np.float32(R),
        subgoal_steps=subgoals,
    )
