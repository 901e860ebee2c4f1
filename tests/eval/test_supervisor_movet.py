"""MoveTSupervisor's rules on constructed Move-T states (a stub policy: only the rules run).

The T and the gripper are placed, never driven: each test's expectation follows from the
placement (edge distances, contact sequences, the push geometry), not from a rollout.
"""

from __future__ import annotations

import doctest
import importlib
import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from torchrl_hdp.envs.movet_geometry import END_ZONE, T_OUTLINE, TARGET_POSE
from torchrl_hdp.eval.prompts import PromptQueue
from torchrl_hdp.eval.supervisor_movet import (
    CLOSED_PAD_OFFSET,
    FACE_FROM_SITE,
    OPEN_PAD_OFFSET,
    PAD_ABOVE_SITE,
    MoveTState,
    MoveTSupervisor,
    goal_distance,
    movet_queue,
    table_edge_distance,
)
from torchrl_hdp.experts.movet import push_model_rollout

PUSH_Z = 0.814  # the push demonstrator's grip-site height (table top + 14 mm)


class _Stub(TensorDictModuleBase):
    """Stands in for a PromptedPolicy: owns a Move-T queue, plans nothing (a Guider contact
    given in the input passes through as the policy's output)."""

    def __init__(self, queue: PromptQueue | None = None) -> None:
        super().__init__()
        self.queue = queue if queue is not None else movet_queue(1)
        self.in_keys, self.out_keys = ["fingers"], ["prompt"]

    def forward(self, td):
        return self.queue(td)


def _td(t_pose, eef=(0.0, -0.25, 0.9), eef_yaw=math.pi / 2, *, init=False, fingers=None,
        touching=(False, False), contact=None, replanned=False) -> TensorDict:
    """One step of one env: the T at planar ``t_pose``, the grip site at ``eef`` pointing down
    with its closing axis at ``eef_yaw`` (quaternion xyzw of a half turn about the horizontal
    axis at heading eef_yaw / 2)."""
    x, y, yaw = t_pose
    eef_q = [math.cos(eef_yaw / 2), math.sin(eef_yaw / 2), 0.0, 0.0]
    pads = fingers if fingers is not None else [eef, eef]
    td = TensorDict(
        object_pose=torch.tensor([[x, y, 0.815, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]]),
        eef_pose=torch.tensor([[*eef, *eef_q]]), fingers=torch.tensor([pads]),
        in_contact=torch.tensor([list(touching)]), is_init=torch.tensor([[init]]),
        batch_size=[1])
    if contact is not None:
        td.set("guider_contact", torch.tensor([contact], dtype=torch.float32))
        td.set("replanned", torch.tensor([[replanned]]))
    return td


def _supervisor(**kw) -> MoveTSupervisor:
    return MoveTSupervisor(_Stub(), **kw)


@pytest.mark.parametrize("name", ["torchrl_hdp.eval.supervisor_base",
                                  "torchrl_hdp.eval.supervisor_movet"])
def test_examples(name):
    torch.manual_seed(0)
    module = importlib.import_module(name)
    result = doctest.testmod(module, extraglobs={"torch": torch}, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_table_edge_distance_by_hand():
    # yaw 0 at the origin: the bar spans x in [-0.08, 0.08], 0.22 from the x = +-0.3 edges;
    # the stem reaches y = -0.12 (0.28 from y = -0.4), the bar's top y = 0.04 (0.36)
    assert table_edge_distance((0.0, 0.0, 0.0)) == pytest.approx(0.22)
    # yaw pi/2 at (0.2, 0.3): the stem points +x to x = 0.32 (2 cm over), the bar spans
    # y in [0.22, 0.38] (2 cm from y = 0.4)
    assert table_edge_distance((0.2, 0.3, math.pi / 2)) == pytest.approx(-0.02)


def test_goal_distance_by_hand():
    # a turn by a about the target's origin moves each vertex 2 r sin(a / 2)
    radii = [math.hypot(*v) for v in T_OUTLINE]
    a = 0.2
    x, y, yaw = TARGET_POSE
    want = float(np.mean(radii)) * 2 * math.sin(a / 2)
    assert goal_distance((x, y, yaw + a)) == pytest.approx(want)


def test_edge_rule_fires_for_a_t_heading_off_the_table_not_at_the_centre():
    # the T slides +x by 1 cm a step, heading 0: its bar's end is 0.12 - 0.01 k from the edge
    sup = _supervisor()
    fired = None
    for k in range(13):
        sup.observe(_td((0.10 + 0.01 * k, 0.0, 0.0), init=k == 0))
        if sup.events and fired is None:
            fired = k
    # by hand: the first step within 3 cm of the edge, 4 cm closer than 4 steps before
    dist = [0.12 - 0.01 * k for k in range(13)]
    want = next(k for k in range(4, 13) if dist[k] < 0.03 and dist[k - 4] - dist[k] > 0.004)
    assert fired == want == 10
    env, step, reason, prompt = sup.events[0]
    assert (env, step, reason) == (0, want + 1, "edge")
    assert len(prompt) == 8 and sup.queue.pending() == [1]

    # the same motion through the centre, and the T near the edge sliding back inward: quiet
    for path in ([(-0.06 + 0.01 * k, 0.0, 0.0) for k in range(13)],
                 [(0.22 - 0.01 * k, 0.0, 0.0) for k in range(13)]):
        sup = _supervisor()
        for k, pose in enumerate(path):
            sup.observe(_td(pose, init=k == 0))
        assert sup.events == []


def test_oscillating_guider_contacts_trigger_a_prompt_unless_the_t_progresses():
    # the Guider's contact jumps between the T's two sides at each plan (every 8 steps)
    # (both far from the T, so neither comes near the supervisor's prompt)
    a = [0.0, 0.0, 0.0, 0.25, 0.3, 0.818, 0.0, 1.0]  # the right finger at (0.25, 0.3)
    b = [-0.25, 0.3, 0.818, 0.0, 0.0, 0.0, 1.0, 0.0]  # the left finger at (-0.25, 0.3)
    still = (0.05, -0.1, 1.0)
    sup = _supervisor()
    fired = None
    for k in range(40):
        c = a if (k // 8) % 2 == 0 else b
        sup(_td(still, init=k == 0, contact=c, replanned=k % 8 == 0))
        if sup.events and fired is None:
            fired = k
    # plans at k = 0, 8, 16, 24 (A, B, A, B); judged at the step after the 4th
    assert fired == 25 and sup.events[0][2] == "oscillation"
    # the Guider coming round to the prompt withdraws it (it stays counted)
    prompt = sup.events[0][3]
    sup(_td(still, contact=prompt, replanned=True))  # recorded after this step's plan
    sup(_td(still))
    assert sup.events[-1][2] == "agreed" and sup.queue.pending() == [0]
    assert sup.prompts_per_episode() == [1]

    # the same contacts while the T slides 1 mm a step straight at its target: progress
    # (2.4 cm over the 24 steps of the 4 plans, more than min_progress = 5 mm), no prompt
    sup = _supervisor()
    tx, ty, tyaw = TARGET_POSE
    for k in range(40):
        c = a if (k // 8) % 2 == 0 else b
        sup(_td((tx + 0.1 - 0.001 * k, ty, tyaw), init=k == 0, contact=c, replanned=k % 8 == 0))
    assert sup.events == []


def test_at_most_three_prompts_per_episode_and_a_new_episode_starts_afresh():
    sup = _supervisor(patience=3, cooldown=2, rollout_steps=61)
    # the T creeps 2 mm a step toward the y = -0.4 edge, from 5 cm to 7 cm over it
    for k in range(60):
        sup.observe(_td((0.0, -0.23 - 0.002 * k, 0.0), init=k == 0))
    reasons = [e[2] for e in sup.events]
    assert reasons.count("edge") == 3 and reasons.count("timeout") == 3
    assert sup.prompts_per_episode() == [3]
    assert sup.episodes()[0].reasons == {"edge": 3}
    # an auto-reset at the rollout's 61st step: a new episode, not scored
    sup.queue.push([0.0, 0.0, 0.85, 0.0, 0.0, 0.0, 1, 0])
    sup.observe(_td((0.0, 0.0, 0.0), init=True))
    assert sup.queue.pending() == [0] and sup.prompts_per_episode() == [3, 0]
    assert sup.prompts_per_episode(first_only=True) == [3]
    # 61 calls later a new rollout: its first episode is scored
    sup.observe(_td((0.0, 0.0, 0.0), init=True))
    assert sup.prompts_per_episode(first_only=True) == [3, 0]


def test_a_touch_by_the_flagged_finger_near_the_prompt_ends_it():
    sup = _supervisor()
    for k in range(11):
        sup.observe(_td((0.10 + 0.01 * k, 0.0, 0.0), init=k == 0))
    prompt = np.array(sup.events[0][3])
    flagged = int(np.argmax(prompt[6:]))
    pads = [prompt[:3].tolist(), prompt[3:6].tolist()]
    pads[flagged] = (prompt[3 * flagged:3 * flagged + 3] + [0.02, 0.0, 0.0]).tolist()  # 2 cm
    pose = (0.20, 0.0, 0.0)
    other = [False, False]
    other[1 - flagged] = True
    sup.observe(_td(pose, fingers=pads, touching=tuple(other)))  # the other finger: no
    assert sup.queue.pending() == [1]
    sup.observe(_td(pose, fingers=pads, touching=(True, True)))  # 2 cm < agree = 3 cm
    assert sup.events[-1][2] == "touched" and sup.queue.pending() == [0]


@pytest.mark.parametrize("pose", [(0.0, 0.15, math.pi / 4), (0.1, -0.2, 2.5), (-0.05, 0.2, -1.0)])
def test_the_prompt_is_where_the_closed_fingers_meet_the_t(pose):
    sup = _supervisor()
    eef, eef_yaw = (0.0, -0.25, 0.9), math.pi / 2
    row = np.array(sup.prompt_for(MoveTState(pose, eef, eef_yaw)))
    flags = row[6:]
    assert sorted(flags.tolist()) == [0.0, 1.0]  # one finger pushes, as in the push demos
    front, back = (row[3:6], row[:3]) if flags[1] else (row[:3], row[3:6])
    assert front[2] == pytest.approx(PUSH_Z + PAD_ABOVE_SITE) == back[2]
    # the front pad lies (outer face - half the closed pads' gap) = 2.04 cm outside one edge of
    # the T, its foot on that edge; the back pad 8 mm farther along the same normal
    stand = FACE_FROM_SITE - CLOSED_PAD_OFFSET
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    outline = [np.array([x + c * u - s * v, y + s * u + c * v]) for u, v in T_OUTLINE]
    hits = []
    for i in range(len(outline)):
        p, q = outline[i], outline[(i + 1) % len(outline)]
        t = (q - p) / np.linalg.norm(q - p)
        out = np.array([t[1], -t[0]])  # counter-clockwise outline: outward is right of t
        along = float((front[:2] - p) @ t)
        if abs(float((front[:2] - p) @ out) - stand) < 1e-6 and 0 < along < np.linalg.norm(q - p):
            hits.append((p + along * t, out))
    assert len(hits) == 1, hits
    foot, out = hits[0]
    assert back[:2] - front[:2] == pytest.approx(2 * CLOSED_PAD_OFFSET * out, abs=1e-9)
    # (the push demos' labels put the flagged pad 1.8-2.2 cm off the T when a push begins)
    # the wrist turns the least: the closing axis (left -> right) within 90 deg of the current
    right, left = row[3:5], row[:2]
    heading = math.atan2(*(right - left)[::-1])
    assert math.cos(heading - eef_yaw) > 0
    # and pushing there, within 0.3 rad of the inward normal, brings the T closer to its target
    turns = np.linspace(-0.3, 0.3, 7)
    dirs = np.stack([-out[0] * np.cos(turns) + out[1] * np.sin(turns),
                     -out[1] * np.cos(turns) - out[0] * np.sin(turns)], -1)
    traj = push_model_rollout(np.array(pose), np.repeat(foot[None], 7, 0), dirs, 10)
    assert min(goal_distance(p) for p in traj[:, -1]) < goal_distance(pose)


def test_once_the_t_is_placed_the_prompt_is_the_end_zone():
    sup = _supervisor()
    row = sup.prompt_for(MoveTState(TARGET_POSE, (0.1, 0.0, 0.85), 0.0))
    ex, ey, _ = END_ZONE
    z = 0.8 + 0.03 + 0.045 + PAD_ABOVE_SITE  # the demonstrator's travel height, pads above it
    assert row == pytest.approx([ex - OPEN_PAD_OFFSET, ey, z, ex + OPEN_PAD_OFFSET, ey, z, 1, 1])


def test_a_push_t_queue_is_refused():
    with pytest.raises(ValueError, match="n_fingers=1, dim=2"):
        MoveTSupervisor(_Stub(PromptQueue(num_envs=1)))


def test_pad_and_face_offsets_match_the_simulator():
    pytest.importorskip("robosuite")
    import mujoco

    from torchrl_hdp.envs.movet import MoveTEnv, down_rotation, yaw_of_quat
    from torchrl_hdp.envs.robosuite_sim import finger_geom_ids, object_geom_ids

    env = MoveTEnv(seed=0, point_cloud=False)
    td = env.reset()
    env.robosuite_env.set_t_pose(0.2, 0.3, 0.0)  # clear of the gripper's way down
    xy = td["eef_pose"][:2].tolist()
    for grip, offset in ((1.0, CLOSED_PAD_OFFSET), (-1.0, OPEN_PAD_OFFSET)):
        for _ in range(20):  # hold the push height, closing (opening) the gripper
            td = env.step(td.set("action", torch.tensor([*xy, PUSH_Z, 0.7, grip])))["next"]
        e = td["eef_pose"].double().numpy()
        local = (td["fingers"].double().numpy() - e[:3]) @ down_rotation(yaw_of_quat(e[3:]))
        assert local[:, 0] == pytest.approx([-offset, offset], abs=1e-3)
        assert -local[:, 2] == pytest.approx([PAD_ABOVE_SITE] * 2, abs=2e-3)  # z column is down
        if grip > 0:  # the closed right finger's outer face: a T edge set D ahead of the site
            sim = env.robosuite_env
            m, d = sim.sim.model._model, sim.sim.data._data
            yaw = yaw_of_quat(e[3:])
            axis = np.array([math.cos(yaw), math.sin(yaw)])
            gap = 0.06
            org = e[:2] + (gap + 0.04) * axis  # the bar's top edge (local y = 0.04) faces it
            sim.set_t_pose(*org, yaw + math.pi / 2)
            _, right = finger_geom_ids(sim, pads_only=False)
            dist = min(mujoco.mj_geomDistance(m, d, int(g), int(t), 1.0, None)
                       for g in right for t in object_geom_ids(sim))
            assert gap - dist == pytest.approx(FACE_FROM_SITE, abs=1e-3)
            sim.set_t_pose(0.2, 0.3, 0.0)  # out of the way again
    env.close()
