"""Tests of the phased objective contacts (Algorithms 1-4, eq. 411).

Hand-built episodes carry their answer derived step by step in comments; the
vectorised implementation is also compared with a slow, literal transcription
of Algorithms 2-4 written below (independent rotation code, python loops).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from torchrl_hdp.data.contacts import (
    phased_objective_contacts,
    pose_distance,
    pose_similarity,
)

R = 10.0

# ----------------------------------------------------------------------------- literal reference


def _qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _rotate(pose, v, inverse=False):
    """Rotate v by the pose's rotation (q v q* for SE(3), a 2x2 matrix for SE(2))."""
    if len(pose) == 3:
        th = -pose[2] if inverse else pose[2]
        return np.array([math.cos(th) * v[0] - math.sin(th) * v[1],
                         math.sin(th) * v[0] + math.cos(th) * v[1]])
    q = tuple(pose[3:7])
    if inverse:
        q = (-q[0], -q[1], -q[2], q[3])
    qc = (-q[0], -q[1], -q[2], q[3])
    out = _qmul(_qmul(q, (v[0], v[1], v[2], 0.0)), qc)
    return np.array(out[:3])


def _to_local(pose, p):
    d = len(p)
    return _rotate(pose, np.asarray(p) - np.asarray(pose[:d]), inverse=True)


def _to_world(pose, p):
    d = len(p)
    return _rotate(pose, p) + np.asarray(pose[:d])


def _similar(a, b, tau_l, tau_r):
    if len(a) == 3:
        dl = math.dist(a[:2], b[:2])
        dr = abs((a[2] - b[2] + math.pi) % (2 * math.pi) - math.pi)
    else:
        dl = math.dist(a[:3], b[:3])
        # relative rotation q_a^-1 q_b, its angle 2 atan2(|v|, |w|)
        qa_inv = (-a[3], -a[4], -a[5], a[6])
        rel = _qmul(qa_inv, tuple(b[3:7]))
        dr = 2 * math.atan2(math.sqrt(rel[0] ** 2 + rel[1] ** 2 + rel[2] ** 2), abs(rel[3]))
    return dl < tau_l and dr < tau_r


def slow_labels(fingers, flags, pose, *, T_r, tau_l, tau_r, tau_f, final_contact=False,
                contact_points=None):
    """Algorithms 2-4 line by line (future indices clamped at N - 1, as documented)."""
    N, F, D = fingers.shape
    points = fingers if contact_points is None else contact_points
    flags = [list(map(bool, row)) for row in flags]
    if final_contact:
        for i in range(max(0, N - T_r), N):
            flags[i] = [True] * F
            points = points.copy()
            points[i] = fingers[i]
    zero = ([False] * F, [np.zeros(D) for _ in range(F)])
    # Algorithm 2 (Record)
    c_f = [False] * F
    C_o, P, P_I = [], [], []
    for i in range(N):
        new_c_f = flags[i]
        c_p = [_to_local(pose[i], points[i, f]) if new_c_f[f] else np.zeros(D) for f in range(F)]
        C_o.append((list(new_c_f), c_p))
        if new_c_f != c_f:
            P.append(pose[i])
            P_I.append(i)
        c_f = new_c_f
    # Algorithm 3 (Merge)
    i = 0
    while i < len(P) - 1:
        if _similar(P[i], P[i + 1], tau_l, tau_r):
            for j in range(P_I[i], P_I[i + 1]):
                C_o[j] = zero
            del P[i], P_I[i]
        else:
            i += 1
    del C_o[0]
    C_o.append(zero)
    # Algorithm 4 (Configure)
    C, C2, Rw = [], [], []
    p_, d, r = 0, True, 0.0
    for i in range(N):
        if d and r == R:
            d = False
        if not d and p_ + 1 < len(P):
            if _similar(pose[i], P[p_ + 1], tau_l, tau_r):
                p_ += 1
                d = True
        i_ = max(P_I[p_], i) if P else i
        flag, local = C_o[i_]
        nxt = min(i + T_r, N - 1)
        C.append(np.concatenate([_to_world(pose[i], local[f]) * flag[f] for f in range(F)]
                                + [np.array(flag, float)]))
        C2.append(np.concatenate([_to_world(pose[nxt], local[f]) * flag[f] for f in range(F)]
                                 + [np.array(flag, float)]))
        r = 0.0
        for n in range(1, T_r + 1):
            m = min(i + n, N - 1)
            if all((not flag[f]) or np.linalg.norm(fingers[m, f] - _to_world(pose[m], local[f]))
                   < tau_f for f in range(F)):
                r = R
                break
        Rw.append(r)
    return np.array(C), np.array(C2), np.array(Rw), P_I


def label(fingers, flags, pose, **kw):
    kw.setdefault("R", R)
    return phased_objective_contacts(fingers, flags, pose, **kw)


def se2_episode(finger_xy, flags, obj_x, obj_y=None, theta=None):
    n = len(finger_xy)
    pose = np.zeros((n, 3))
    pose[:, 0] = obj_x
    if obj_y is not None:
        pose[:, 1] = obj_y
    if theta is not None:
        pose[:, 2] = theta
    fingers = np.asarray(finger_xy, float).reshape(n, 1, 2)
    return fingers, np.asarray(flags, bool).reshape(n, 1), pose


# ----------------------------------------------------------------------------- hand-built episodes

TH = dict(T_r=2, tau_l=0.5, tau_r=0.1, tau_f=0.25)


def test_clean_push():
    # A finger moves along x, touches the block (at rest at x = 0) at t = 3,
    # pushes it 1 per step during t = 4..6 and lets go at t = 7.
    fx = [0, 1, 2, 3, 4, 5, 6, 5, 5, 5]
    fingers, flags, pose = se2_episode(
        [(x, 0) for x in fx], [0, 0, 0, 1, 1, 1, 1, 0, 0, 0], [0, 0, 0, 0, 1, 2, 3, 3, 3, 3])
    lab = label(fingers, flags, pose, **TH)
    # Record: flags change at t = 3 (touch) and t = 7 (release): P_I = [3, 7],
    # poses x = 0 and x = 3 -> not similar, kept. Object-frame contact = 3 at t = 3..6.
    assert lab.subgoal_steps.tolist() == [3, 7]
    # Configure: t = 0..3 use i' = max(3, t) = 3 -> shifted C_o[3] = contact at t = 4
    # (local 3); world = obj_x(t) + 3 = 3. t = 4, 5: i' = t -> local 3 -> 4, 5.
    # t = 6: pose x = 3 matches P[1] -> p' = 1, i' = max(7, 6) = 7 -> C_o[8]: none.
    np.testing.assert_allclose(lab.objective_contact[:, 0], [3, 3, 3, 3, 4, 5, 0, 0, 0, 0])
    np.testing.assert_allclose(lab.objective_contact[:, 1], 0)
    np.testing.assert_allclose(lab.objective_contact[:, 2], [1, 1, 1, 1, 1, 1, 0, 0, 0, 0])
    # C' = local 3 with the pose at min(t + 2, 9): x(t+2) = 0, 0, 1, 2, 3, 3 -> 3, 3, 4, 5, 6, 6
    np.testing.assert_allclose(lab.next_objective_contact[:, 0], [3, 3, 4, 5, 6, 6, 0, 0, 0, 0])
    # Reward: t = 0: fingers at 1, 2 never reach 3 -> 0. t = 1: finger 3 at t = 3 -> R.
    # After the contact phase the objective is empty -> vacuously reached -> R.
    np.testing.assert_allclose(lab.reward, [0] + [R] * 9)
    assert lab.done.tolist() == [False] + [True] * 9


def test_touch_without_moving_is_merged_away():
    # t = 2, 3: the finger touches the side of the block (local (2, 1)) and the
    # block does not move; t = 6..8: it pushes from local (2, 0), block x 0 -> 2.
    fxy = [(0, 1), (1, 1), (2, 1), (2, 1), (1, 0), (1, 0), (2, 0), (3, 0), (4, 0),
           (3, 0), (3, 0), (3, 0)]
    flags = [0, 0, 1, 1, 0, 0, 1, 1, 1, 0, 0, 0]
    obj_x = [0, 0, 0, 0, 0, 0, 0, 1, 2, 2, 2, 2]
    fingers, flags, pose = se2_episode(fxy, flags, obj_x)
    lab = label(fingers, flags, pose, **TH)
    # Record: P_I = [2, 4, 6, 9] with x = [0, 0, 0, 2]. Merge: P[0] ~ P[1] -> clear
    # C_o[2:4] (the touch) and drop 2; P[0] = pose@4 ~ pose@6 -> drop 4; 0 vs 2 kept.
    assert lab.subgoal_steps.tolist() == [6, 9]
    # t = 0..6: i' = 6 -> C_o[7] = push contact local (2, 0) -> world (2, 0), NOT the
    # touch at (2, 1). t = 7: i' = 7 -> C_o[8] local (2, 0), block at 1 -> (3, 0).
    # t = 8: block x = 2 matches P[1] = pose@9 -> p' = 1, i' = 9 -> C_o[10]: none.
    np.testing.assert_allclose(lab.objective_contact[:, 0], [2] * 7 + [3, 0, 0, 0, 0])
    np.testing.assert_allclose(lab.objective_contact[:, 1], 0)
    np.testing.assert_allclose(lab.objective_contact[:, 2], [1] * 8 + [0] * 4)
    # Reward (target (2, 0) while the block is at 0): t = 0..3 the finger is at
    # (1, 1), (2, 1), (2, 1), (1, 0), (1, 0) -> none within 0.25 -> 0; t = 4, 5 see
    # the finger at (2, 0) at t = 6 -> R; t = 6: finger (3, 0) vs 1 + 2 at t = 7 -> R;
    # t = 7: finger 4 vs 2 + 2 at t = 8 -> R; then empty objectives -> R.
    np.testing.assert_allclose(lab.reward, [0, 0, 0, 0] + [R] * 8)


def test_overshoot_then_correction():
    # Push 1 (from the left, local -1): block 0 -> 3 (one too far) during t = 2..5,
    # released at t = 6; the finger goes round; push 2 (from the right, local +1)
    # touches at t = 9 and pushes the block back to 2 at t = 10, released at t = 11.
    fx = [-3, -2, -1, 0, 1, 2, 1, 5, 5, 4, 3, 5, 5, 5]
    flags = [0, 0, 1, 1, 1, 1, 0, 0, 0, 1, 1, 0, 0, 0]
    obj_x = [0, 0, 0, 1, 2, 3, 3, 3, 3, 3, 2, 2, 2, 2]
    fingers, flags, pose = se2_episode([(x, 0) for x in fx], flags, obj_x)
    lab = label(fingers, flags, pose, **TH)
    # Record: P_I = [2, 6, 9, 11], x = [0, 3, 3, 2]. Merge: 0 vs 3 kept; pose@6 ~
    # pose@9 (block at rest while the finger goes round) -> drop 6, clear C_o[6:9];
    # pose@9 (3) vs pose@11 (2) kept. The correction is its own phase.
    assert lab.subgoal_steps.tolist() == [2, 9, 11]
    # t = 0, 1: i' = 2 -> C_o[3] = local -1 -> world -1. Reward t = 0: finger -1 at
    # t = 2 -> R; so at t = 1 d = false. t = 2..4: i' = t -> local -1 -> obj_x - 1.
    # t = 5: block x = 3 matches P[1] = pose@9 -> p' = 1, i' = 9 -> C_o[10] = the
    # correction contact local +1 (finger 3, block 2) -> world 3 + 1 = 4 at t = 5..8
    # (block at 3). t = 9: (d true, r_8 = R since finger 4 at t = 9) -> d = false,
    # block 3 vs P[2] (2) no; i' = 9 -> 4. t = 10: block 2 ~ P[2] -> p' = 2,
    # i' = max(11, 10) = 11 -> C_o[12]: none.
    np.testing.assert_allclose(
        lab.objective_contact[:, 0], [-1, -1, -1, 0, 1, 4, 4, 4, 4, 4, 0, 0, 0, 0])
    np.testing.assert_allclose(lab.objective_contact[:, 2], [1] * 10 + [0] * 4)
    # Reward at t = 5..8 (target 4): the finger is at 1, 5, 5, 4 at t = 6..9:
    # t = 5 sees 1, 5 -> 0; t = 6 sees 5, 5 -> 0; t = 7 sees 5, 4 -> R; t = 8 -> R.
    np.testing.assert_allclose(lab.reward[5:10], [0, 0, R, R, R])


def test_phase_reaches_subgoal_early():
    # Push 1 (local -1) moves the block 0 -> 3 by t = 5, then the finger keeps
    # pressing without moving it until t = 8 and lets go at t = 9; push 2 touches
    # the top at t = 11 (local (0, 1)) and pushes the block down by 1 at t = 12.
    fxy = [(-3, 0), (-2, 0), (-1, 0), (0, 0), (1, 0), (2, 0), (2, 0), (2, 0), (2, 0),
           (0, 2), (3, 2), (3, 1), (3, 0), (3, 3), (3, 3)]
    flags = [0, 0, 1, 1, 1, 1, 1, 1, 1, 0, 0, 1, 1, 0, 0]
    obj_x = [0, 0, 0, 1, 2, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3]
    obj_y = [0] * 12 + [-1] * 3
    fingers, flags, pose = se2_episode(fxy, flags, obj_x, obj_y)
    lab = label(fingers, flags, pose, **TH)
    # Record: P_I = [2, 9, 11, 13]; poses (0,0), (3,0), (3,0), (3,-1). Merge: pose@9
    # ~ pose@11 -> drop 9: P_I = [2, 11, 13].
    assert lab.subgoal_steps.tolist() == [2, 11, 13]
    # t = 5: the block is at (3, 0) = P[1] although phase 1 lasts until t = 8 ->
    # p' = 1, i' = 11 -> C_o[12] = local (0, 1) -> world (3, 1) for t = 5..10:
    # the objective switches early, the pressing at t = 6..8 is not an objective.
    np.testing.assert_allclose(lab.objective_contact[5:11, :2], [[3, 1]] * 6)
    np.testing.assert_allclose(lab.objective_contact[:5, 0], [-1, -1, -1, 0, 1])
    # t = 11: i' = 11 -> (3, 1); block at (3, 0) -> C' at t = 11 uses pose@13 -> (3, 0).
    np.testing.assert_allclose(lab.objective_contact[11, :3], [3, 1, 1])
    np.testing.assert_allclose(lab.next_objective_contact[11, :3], [3, 0, 1])


def _quat_z(angle):
    return [0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)]


def test_two_finger_grasp_se3():
    # The gripper closes on a block at the origin at t = 2 (fingers at local
    # (0, +-0.02, 0)), lifts it by 0.05 and yaws it by 30 deg per step for t = 3..6,
    # opens at t = 7; the block then stays at (0, 0, 0.2), yaw 120 deg.
    N = 10
    pose = np.zeros((N, 7))
    pose[:, 6] = 1.0
    for t in range(3, N):
        k = min(t, 6) - 2
        pose[t, 2] = 0.05 * k
        pose[t, 3:] = _quat_z(math.radians(30 * k))
    fingers = np.zeros((N, 2, 3))
    flags = np.zeros((N, 2), bool)
    for t in range(N):
        yaw = math.radians(30 * (min(max(t, 2), 6) - 2))
        c, s = math.cos(yaw), math.sin(yaw)
        half = 0.02 if 2 <= t <= 6 else 0.1
        for f, sign in enumerate((1, -1)):
            # local (0, sign * half, 0) rotated by yaw, plus the block position
            fingers[t, f] = [-s * sign * half, c * sign * half, pose[t, 2]]
        flags[t] = 2 <= t <= 6
    lab = label(fingers, flags, pose, T_r=2, tau_l=0.02, tau_r=math.radians(10), tau_f=0.004)
    # Record: both flags change at t = 2 and t = 7: P_I = [2, 7] (0.2 m apart, kept).
    assert lab.subgoal_steps.tolist() == [2, 7]
    # t = 0: i' = 2 -> C_o[3] = local (0, +-0.02, 0), identity pose -> (0, +-0.02, 0).
    np.testing.assert_allclose(lab.objective_contact[0], [0, .02, 0, 0, -.02, 0, 1, 1], atol=1e-6)
    # t = 3: C' uses the pose at t = 5: yaw 90 deg, z 0.15 -> (0, .02, 0) -> (-.02, 0, .15).
    np.testing.assert_allclose(
        lab.next_objective_contact[3], [-.02, 0, .15, .02, 0, .15, 1, 1], atol=1e-6)
    # t = 0: the fingers reach the contact at t = 2 -> R; t = 6: the block is at
    # pose@7 -> p' = 1, i' = 7 -> C_o[8]: open gripper, no objective.
    assert lab.reward[0] == R
    np.testing.assert_allclose(lab.objective_contact[6:], 0)


def test_true_rotation_angle_not_half():
    # A 15 deg rotation exceeds tau_r = 10 deg; half of it (7.5 deg) would not.
    a = np.array([0, 0, 0, *_quat_z(0.0)])
    b = np.array([0, 0, 0, *_quat_z(math.radians(15))])
    _, dr = pose_distance(a, b)
    assert dr == pytest.approx(math.radians(15))
    assert not pose_similarity(a, b, 0.02, math.radians(10))
    # q and -q are the same rotation
    assert pose_distance(a, -a)[1] == pytest.approx(0.0, abs=1e-6)
    # SE(2): wrapped difference
    assert pose_distance(np.array([0, 0, math.pi - 0.01]), np.array([0, 0, -math.pi + 0.01]))[1] \
        == pytest.approx(0.02)


def test_no_contact_and_contact_throughout():
    n = 7
    fingers = np.cumsum(np.ones((n, 1, 2)), axis=0)
    pose = np.zeros((n, 3))
    # never in contact: no subgoal, no objective, vacuous reward R everywhere
    lab = label(fingers, np.zeros((n, 1), bool), pose, **TH)
    assert lab.subgoal_steps.size == 0
    np.testing.assert_allclose(lab.objective_contact, 0)
    np.testing.assert_allclose(lab.reward, R)
    # in contact throughout: one subgoal at 0; the objective is the next step's contact
    lab = label(fingers, np.ones((n, 1), bool), pose, **TH)
    assert lab.subgoal_steps.tolist() == [0]
    np.testing.assert_allclose(lab.objective_contact[:-1, :2], fingers[1:, 0])
    np.testing.assert_allclose(lab.objective_contact[-1], 0)  # shifted-in (0, 0)
    # a single step
    lab = label(fingers[:1], np.ones((1, 1), bool), pose[:1], **TH)
    assert lab.objective_contact.shape == (1, 3)


def test_nearest_none_and_final_contact():
    fx = [0, 1, 2, 3, 4, 5]
    fingers, flags, pose = se2_episode([(x, 0) for x in fx], [0, 0, 1, 0, 1, 0], [0] * 6)
    # nearest: contact of the first later step in contact: t=0,1 -> t=2; t=2,3 -> t=4; else none
    lab = label(fingers, flags, pose, scheme="nearest", **TH)
    np.testing.assert_allclose(lab.objective_contact[:, 0], [2, 2, 4, 4, 0, 0])
    lab = label(fingers, flags, pose, scheme="none", **TH)
    np.testing.assert_allclose(lab.objective_contact, 0)
    np.testing.assert_allclose(lab.reward, 0)
    # Move-T option: the last T_r = 2 steps count as contact, so after the last phase the
    # objective is the final finger position (t = 4's contact is merged: block never moves).
    lab = label(fingers, np.zeros((6, 1), bool), pose, final_contact=True, **TH)
    assert lab.subgoal_steps.tolist() == [4]
    np.testing.assert_allclose(lab.objective_contact[:4, :3], [[5, 0, 1]] * 4)
    # recorded contact points replace the finger positions
    pts = fingers + np.array([0.0, 0.5])
    lab = label(fingers, flags, pose, scheme="nearest", contact_points=pts, **TH)
    np.testing.assert_allclose(lab.objective_contact[0, :2], [2, 0.5])


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda f, c, p: (f[:, :, :1], c, p), "'fingers'"),
        (lambda f, c, p: (f, c[:-1], p), "'in_contact'"),
        (lambda f, c, p: (f, c, p[:-1]), "'object_pose'"),
        (lambda f, c, p: (np.where(np.isnan(f) | True, np.nan, f), c, p), "'fingers'.*NaN"),
        (lambda f, c, p: (f, c, np.full_like(p, np.inf)), "'object_pose'.*NaN or inf"),
        (lambda f, c, p: (f, c, np.tile([0, 0, 0, 0, 0, 0, 1.0], (4, 1))), "SE\\(3\\)"),
        (lambda f, c, p: (f, c + 2, p), "'in_contact'"),
    ],
)
def test_validation_errors(change, match):
    f, c, p = se2_episode([(0, 0)] * 4, [0, 1, 1, 0], [0] * 4)
    f, c, p = change(f, c, p)
    with pytest.raises(ValueError, match=match):
        label(f, c, p, **TH)


def test_quaternion_conventions():
    n = 4
    fingers = np.zeros((n, 1, 3))
    flags = np.zeros((n, 1), bool)
    pose_wxyz = np.tile([0, 0, 0, 1.0, 0, 0, 0], (n, 1))
    label(fingers, flags, pose_wxyz, quat_order="wxyz", **TH)
    with pytest.raises(ValueError, match="unit quaternion"):
        label(fingers, flags, pose_wxyz * 2, **TH)
    with pytest.raises(ValueError, match="unknown quaternion convention"):
        label(fingers, flags, pose_wxyz, quat_order="zyxw", **TH)
    with pytest.raises(ValueError, match="scheme"):
        label(fingers, flags, pose_wxyz, scheme="bogus", **TH)


# ----------------------------------------------------------------------------- random episodes


def random_episode(seed, se3=None):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    F = int(rng.integers(1, 4))
    se3 = bool(rng.integers(2)) if se3 is None else se3
    D = 3 if se3 else 2
    # contact flags in runs, so that phases exist
    flags = np.zeros((n, F), bool)
    for f in range(F):
        t = 0
        state = bool(rng.integers(2))
        while t < n:
            run = int(rng.integers(1, 8))
            flags[t : t + run, f] = state
            state = not state
            t += run
    # the object moves only when touched (sometimes barely), so merges happen
    step = rng.normal(size=(n, D)) * rng.choice([0.0, 0.05, 1.0], size=(n, 1))
    step *= flags.any(1, keepdims=True)
    pos = np.cumsum(step, axis=0)
    if se3:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        ang = np.cumsum(rng.normal(size=n) * 0.3 * flags.any(1))
        quat = np.concatenate([np.sin(ang / 2)[:, None] * axis, np.cos(ang / 2)[:, None]], 1)
        pose = np.concatenate([pos, quat], 1)
    else:
        pose = np.concatenate([pos, np.cumsum(rng.normal(size=(n, 1)) * 0.3, 0) * 1.0], 1)
    fingers = pos[:, None, :] + rng.normal(size=(n, F, D)) * rng.choice([0.01, 0.5])
    T_r = int(rng.integers(1, 6))
    thr = dict(T_r=T_r, tau_l=0.2, tau_r=0.2, tau_f=float(rng.choice([0.1, 0.5, 1.0])))
    return fingers, flags, pose, thr


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans())
def test_matches_literal_transcription(seed, final_contact):
    fingers, flags, pose, thr = random_episode(seed)
    lab = label(fingers, flags, pose, final_contact=final_contact, **thr)
    C, C2, Rw, P_I = slow_labels(fingers, flags, pose, final_contact=final_contact, **thr)
    assert lab.subgoal_steps.tolist() == P_I
    np.testing.assert_allclose(lab.objective_contact, C, atol=1e-4)
    np.testing.assert_allclose(lab.next_objective_contact, C2, atol=1e-4)
    np.testing.assert_allclose(lab.reward, Rw)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["phased", "nearest", "none"]))
def test_properties(seed, scheme):
    fingers, flags, pose, thr = random_episode(seed)
    n, F, D = fingers.shape
    lab = label(fingers, flags, pose, scheme=scheme, **thr)
    width = F * D + F
    assert lab.objective_contact.shape == lab.next_objective_contact.shape == (n, width)
    assert lab.reward.shape == lab.done.shape == (n,)
    assert set(np.unique(lab.reward)) <= {0.0, R}
    np.testing.assert_array_equal(lab.done, lab.reward == R)
    fl = lab.objective_contact[:, F * D :]
    assert set(np.unique(fl)) <= {0.0, 1.0}
    np.testing.assert_array_equal(fl, lab.next_objective_contact[:, F * D :])
    # positions of fingers that should not touch are 0
    pos = lab.objective_contact[:, : F * D].reshape(n, F, D)
    assert np.all(pos[fl == 0] == 0)
    # C' == C when the object does not move
    still = label(fingers, flags, np.repeat(pose[:1], n, axis=0), scheme=scheme, **thr)
    np.testing.assert_allclose(still.next_objective_contact, still.objective_contact, atol=1e-6)


# ----------------------------------------------------------------------------- distance sensing


def test_distance_contacts_se2_by_hand():
    from torchrl_hdp.data.contacts import distance_contacts

    # object at (10, 5) turned by 90 degrees: its local point (1, 0) sits at world (10, 6)
    points = np.array([[1.0, 0.0], [-1.0, 0.0]])
    pose = np.array([[10.0, 5.0, np.pi / 2]] * 3)
    fingers = np.array([[[10.0, 8.5]], [[10.0, 8.7]], [[13.0, 6.0]]])  # 2.5, 2.7, 3.0 away
    flags = distance_contacts(fingers, pose, points, radius=2.0, margin=0.6)
    assert flags[:, 0].tolist() == [True, False, False]
    assert distance_contacts(fingers, pose, points, radius=2.0, margin=1.0)[:, 0].tolist() == [
        True, True, True]


def test_distance_contacts_se3_two_fingers_by_hand():
    from torchrl_hdp.data.contacts import distance_contacts

    # 90 degrees about z (xyzw quaternion): local (1, 0, 0) -> world (0, 1, 1) around (0, 0, 1)
    q = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    pose = np.array([[0.0, 0.0, 1.0, *q]])
    fingers = np.array([[[0.0, 1.015, 1.0], [1.0, 0.0, 1.0]]])  # 1.5 cm off; far (1.41 m)
    flags = distance_contacts(fingers, pose, np.array([[1.0, 0.0, 0.0]]), radius=0.008,
                              margin=0.01)
    assert flags.tolist() == [[True, False]]
    with pytest.raises(ValueError, match="object_points"):
        distance_contacts(fingers, pose, np.zeros((4, 2)), radius=0.008, margin=0.01)


def test_distance_rule_on_a_hand_built_pusht_episode():
    """The T at (256, y_b, 0): its bar's top edge is the line y = y_b for x in [196, 316]. An agent
    of radius 15 at y_b - 17 has a 2 px gap (contact with the authors' 3 px margin), at y_b - 19 a
    4 px gap (none)."""
    from torchrl_hdp.data.contacts import distance_contacts, label_statistics
    from torchrl_hdp.envs.pusht_sim import t_outline_points

    # steps 2-3 push the T 5 px a step (+y); the agent then backs off
    block_y = np.array([256.0, 256.0, 256.0, 261.0, 266.0, 266.0])
    gap = np.array([41.0, 4.0, 2.0, 2.0, 10.0, 50.0])  # agent surface to the bar's top edge
    fingers = np.stack([np.full(6, 256.0), block_y - 15.0 - gap], -1)[:, None, :]
    pose = np.stack([np.full(6, 256.0), block_y, np.zeros(6)], -1)
    flags = distance_contacts(fingers, pose, t_outline_points(1.0), radius=15.0, margin=3.0)
    assert flags[:, 0].tolist() == [False, False, True, True, False, False]
    lab = phased_objective_contacts(fingers, flags, pose, T_r=2, R=10.0, tau_l=3.0,
                                    tau_r=np.radians(1.0), tau_f=7.5)
    # steps 0-1 aim at the step-2 contact, 17 px above the origin in the T's frame: (256, 239)
    assert lab.objective_contact[0].tolist() == pytest.approx([256.0, 239.0, 1.0])
    stats = label_statistics([flags], [lab])
    assert stats["contact_fraction"] == pytest.approx(2 / 6)


def test_label_statistics_by_hand():
    from torchrl_hdp.data.contacts import ContactLabels, label_statistics

    # 4 tuples: flagged + reached, flagged + not, unflagged + R (vacuous), unflagged + 0
    oc = np.array([[1.0, 2.0, 1.0], [1.0, 2.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    reward = np.array([10.0, 0.0, 10.0, 0.0], dtype=np.float32)
    lab = ContactLabels(oc, oc, reward, reward == 10.0, np.array([0, 2]))
    touch = np.array([[True], [False], [False], [False]])
    s = label_statistics([touch], [lab])
    assert s["contact_fraction"] == 0.25 and s["reward_R_fraction"] == 0.5
    assert s["vacuous_R_fraction"] == 0.25 and s["phases_per_episode"] == 2.0


def _push_twice(flags_on: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One finger pushes an object along +x twice (steps 3-5 and 10-12 move it 5 units a step),
    backing off 10 units in between; ``flags_on`` are the steps flagged in contact."""
    x = np.array([0, 0, 0, 5, 10, 15, 15, 15, 15, 15, 20, 25, 30, 30], float)
    n = len(x)
    finger = x - 10.0
    finger[[2, 3, 4, 5, 9, 10, 11, 12]] = x[[2, 3, 4, 5, 9, 10, 11, 12]] - 1.0  # touching
    fingers = np.stack([finger, np.zeros(n)], -1)[:, None, :]
    pose = np.stack([x, np.zeros(n), np.zeros(n)], -1)
    flags = np.zeros((n, 1), bool)
    flags[flags_on] = True
    return fingers, flags, pose


def test_touch_sensed_after_the_object_moved_leaves_the_approach_unflagged():
    """Algorithms 2-4 by hand. Sensed after the push moved the object (a simulator's collision,
    steps 3-5 and 10-12), the gap's subgoal (pose 15 at step 6) and the next touch's (pose 20 at
    step 10) differ by 5 > tau_l: no merge, p' stays on the step-6 subgoal through the gap, and
    steps 6-8 aim at the next step's (absent) contact. Sensed one step earlier, before the object
    moves (the authors' distance rule: steps 2-5 and 9-12), the touch's pose equals the gap's, the
    gap merges, and the whole approach aims at the step-10 contact."""
    from torchrl_hdp.data.contacts import label_statistics

    kw = dict(T_r=2, R=10.0, tau_l=3.0, tau_r=0.1, tau_f=2.0)
    late = _push_twice([3, 4, 5, 10, 11, 12])
    lab = phased_objective_contacts(*late, **kw)
    assert lab.subgoal_steps.tolist() == [3, 6, 10, 13]
    assert lab.objective_contact[6:9, 2].tolist() == [0.0, 0.0, 0.0]
    assert lab.objective_contact[9, 2] == 1.0
    # approach steps 0, 1, 2, 6, 7, 8, 9: three of seven unflagged
    stats = label_statistics([late[1]], [lab])
    assert stats["approach_unflagged_fraction"] == pytest.approx(3 / 7)

    early = _push_twice([2, 3, 4, 5, 9, 10, 11, 12])
    lab = phased_objective_contacts(*early, **kw)
    assert lab.subgoal_steps.tolist() == [2, 9, 13]
    # steps 6-8 aim at the step-10 contact (C_o shifted: the contact of step 9 + 1), 1 unit
    # left of the object, expressed with the object at 15
    assert lab.objective_contact[6:9].tolist() == [[14.0, 0.0, 1.0]] * 3
    stats = label_statistics([early[1]], [lab])
    assert stats["approach_unflagged_fraction"] == 0.0
