"""A simulated supervisor for Move-T: it prompts HDP when the T is about to leave the table or
the Guider's contacts oscillate (the paper's Move-T prompt experiment, Tab. "Prompt Guidance
Experiment Results in Move-T Task").

:class:`MoveTSupervisor` is :class:`~torchrl_hdp.eval.supervisor_base.Supervisor` with the
paper's two Move-T triggers:

* **edge** ("about to push the block out of the table"): the T's footprint is within
  ``edge_margin`` of a table edge (:func:`table_edge_distance`; negative once it overhangs) and
  the last ``edge_window`` steps brought it more than ``edge_approach`` closer;
* **oscillation** ("trajectory oscillation due to consecutive wrong objective contacts"): the
  Guider's contacts at the last ``osc_plans`` plans jump back and forth by more than
  ``osc_jump`` while the T's distance to its target (:func:`goal_distance`, the push
  demonstrator's cost) fell by less than ``min_progress``
  (:func:`~torchrl_hdp.eval.supervisor_base.oscillating`).

The prompt is the push demonstrator's next contact from the current state
(:meth:`MoveTSupervisor.prompt_for`): its planner (:class:`~torchrl_hdp.experts.movet.MoveTExpert`
in push mode, the quasi-static push model) picks a push (a point on the T's outline, the edge's
inward normal, a direction); the prompt is where the closed fingers' pads are when its outer face
first touches the T on that push — the front pad 2.04 cm behind the edge (the outer face is
:data:`FACE_FROM_SITE` from the grip site, the pads :data:`CLOSED_PAD_OFFSET` either side of it),
the pads :data:`PAD_ABOVE_SITE` above the demonstrator's push height — in the Move-T contact
layout the Actor is conditioned on, ``[left xyz, right xyz, flag_left, flag_right]`` (world,
metres), flagging the front finger only, as the push demos' labels do (the other finger's
position is zeroed). Which finger is in front follows the demonstrator's choice of wrist yaw
(the one of the gripper's two symmetric yaws nearest the current one, inside the wrist's range).
Once the T is placed (IoU above the demonstrator's :data:`~torchrl_hdp.experts.movet.IOU_GOAL`)
the next contact is the stage-2 one: both open fingers over the end zone.

Prompts are withdrawn as the base class says (reached / Guider agrees within ``agree`` /
a flagged finger touches the T within ``agree`` of its prompt position / ``patience`` steps);
at most ``max_prompts`` (3) per episode.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from tensordict import TensorDictBase

from ..envs.movet_geometry import (
    END_ZONE,
    T_OUTLINE,
    TABLE_FULL_SIZE,
    TABLE_TOP_Z,
    TARGET_POSE,
    TAU_F,
    footprint_iou,
    yaw_of_quat,
)
from ..experts.movet import IOU_GOAL, YAW_RANGE, MoveTExpert
from ..experts.movet_motion import FACE, PUSH_GAP, PUSH_Z, TRAVEL_Z
from .prompts import PromptedPolicy, PromptQueue
from .supervisor_base import ApproachRule, EpisodeState, Supervisor

__all__ = ["CLOSED_PAD_OFFSET", "FACE_FROM_SITE", "MOVET_WORKSPACE", "OPEN_PAD_OFFSET",
           "PAD_ABOVE_SITE", "MoveTState", "MoveTSupervisor", "goal_distance", "movet_queue",
           "table_edge_distance"]

#: the pads' centres along the closing axis from the grip site, closed / open gripper (m;
#: measured on robosuite's Panda: the left pad at -offset, the right at +offset)
CLOSED_PAD_OFFSET = 0.004
OPEN_PAD_OFFSET = 0.0435
#: the pads' centres sit this far above the grip site (m, measured, gripper pointing down)
PAD_ABOVE_SITE = 0.0036
#: the closed fingers' outer face, from the grip site along the closing axis (m; MuJoCo's
#: distance between the finger geoms and a T edge; the demonstrator's FACE adds a margin)
FACE_FROM_SITE = 0.0244
#: where a Move-T prompt may lie: over the table, up to 0.5 m above its top (x, y, z ranges)
MOVET_WORKSPACE = ((-TABLE_FULL_SIZE[0] / 2, TABLE_FULL_SIZE[0] / 2),
                   (-TABLE_FULL_SIZE[1] / 2, TABLE_FULL_SIZE[1] / 2),
                   (TABLE_TOP_Z, TABLE_TOP_Z + 0.5))

_OUTLINE = np.asarray(T_OUTLINE)


def _vertices(pose) -> np.ndarray:
    x, y, yaw = (float(v) for v in pose)
    c, s = math.cos(yaw), math.sin(yaw)
    return _OUTLINE @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def table_edge_distance(pose: tuple[float, float, float] | np.ndarray) -> float:
    """Distance (m) from the T's footprint at ``pose`` ``(x, y, yaw)`` to the nearest table edge:
    the smallest gap between an outline vertex and an edge, negative when the T overhangs.

    Example:
        >>> round(table_edge_distance((0.0, 0.0, 0.0)), 3)  # bar to x = +-0.3, stem to y = -0.4
        0.22
        >>> round(table_edge_distance((0.25, 0.0, 0.0)), 3)  # the bar's end 3 cm past the edge
        -0.03
    """
    v = _vertices(pose)
    hx, hy = TABLE_FULL_SIZE[0] / 2, TABLE_FULL_SIZE[1] / 2
    return float(min(hx - np.abs(v[:, 0]).max(), hy - np.abs(v[:, 1]).max()))


def goal_distance(pose: tuple[float, float, float] | np.ndarray,
                  target: tuple[float, float, float] = TARGET_POSE) -> float:
    """Mean distance (m) of the T's 8 outline vertices to the target's (the push demonstrator's
    cost; 0 on the target).

    Example:
        >>> x, y, yaw = TARGET_POSE
        >>> round(goal_distance((x + 0.03, y - 0.04, yaw)), 6)  # a pure shift: every vertex 5 cm
        0.05
    """
    return float(np.linalg.norm(_vertices(pose) - _vertices(target), axis=-1).mean())


def movet_queue(num_envs: int | None = None) -> PromptQueue:
    """The prompt queue for Move-T: 2 fingers in 3-D, reached within τ_f = 7.5 mm, prompts
    inside :data:`MOVET_WORKSPACE`.

    Example:
        >>> q = movet_queue(1)
        >>> q.push([0.0, 0.0, 0.82, 0.05, 0.0, 0.82, 0, 1]); q.active()[0].tolist()[3:]
        [0.05000000074505806, 0.0, 0.8199999928474426, 0.0, 1.0]
    """
    return PromptQueue(num_envs=num_envs, n_fingers=2, dim=3, tau_f=TAU_F,
                       workspace=MOVET_WORKSPACE)


class MoveTState(NamedTuple):
    """What the Move-T supervisor reads each step: the T's planar pose ``(x, y, yaw)``, the grip
    site's position ``(3,)`` and its closing axis's heading (rad)."""

    pose: tuple[float, float, float]
    eef: tuple[float, float, float]
    eef_yaw: float


class MoveTSupervisor(Supervisor):
    """Watches a Move-T :class:`~torchrl_hdp.eval.prompts.PromptedPolicy` and prompts it when
    the T is about to leave the table or the Guider's contacts oscillate (module docstring).

    Args:
        policy: the prompted policy; build its queue with :func:`movet_queue`.
        max_prompts: prompts per episode (the paper: at most 3).
        edge_margin, edge_window, edge_approach: the edge rule (m, steps, m).
        osc_plans, osc_jump, min_progress: the oscillation rule (plans, m, m).
        stall_steps: also prompt after this many steps without progress (``0``: off, the
            paper's two triggers only).
        patience, agree, cooldown: a prompt's life (steps, m, steps; see the base class).
        seed: the demonstrator's planner's own random stream (it draws among near-best pushes).
        rollout_steps: the rollouts' length (``evaluate``'s ``max_steps``; see the base class).

    Reads ``object_pose`` (the T: position + quaternion xyzw), ``eef_pose``, ``fingers`` and
    ``in_contact`` (:class:`~torchrl_hdp.envs.movet.MoveTEnv`'s keys).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hdp import Actor, Guider, HDPPolicy
        >>> from torchrl_hdp.eval import EnvPolicy
        >>> planner = HDPPolicy(Guider(13, 8, hidden_dims=(16,), num_diffusion_steps=2),
        ...                     Actor(13, 10, 8, down_dims=(8, 16)), T_a=8, n_fingers=2)
        >>> sup = MoveTSupervisor(PromptedPolicy(EnvPolicy(planner, None), movet_queue()))
        >>> def step(x):  # the T at (x, 0) heading +x, the gripper closed behind it
        ...     return TensorDict(object_pose=torch.tensor([[x, 0.0, 0.815, 0.0, 0.0, 0.0, 1.0]]),
        ...         eef_pose=torch.tensor([[x - 0.1, 0.0, 0.9, 1.0, 0.0, 0.0, 0.0]]),
        ...         fingers=torch.tensor([[[x - 0.1, 0.0, 0.9], [x - 0.1, 0.0, 0.9]]]),
        ...         in_contact=torch.zeros(1, 2, dtype=torch.bool), batch_size=[1])
        >>> for x in (0.1, 0.13, 0.16, 0.19, 0.22):  # pushed 3 cm a step toward the +x edge
        ...     _ = sup.observe(step(x))
        >>> sup.events[0][:3], sup.queue.pending()  # at the bar's end reaching the edge
        ((0, 5, 'edge'), [1])
    """

    def __init__(
        self,
        policy: PromptedPolicy,
        *,
        max_prompts: int = 3,
        edge_margin: float = 0.03,
        edge_window: int = 4,
        edge_approach: float = 0.004,
        osc_plans: int = 4,
        osc_jump: float = 0.05,
        min_progress: float = 0.005,
        stall_steps: int = 0,
        patience: int = 40,
        agree: float = 0.03,
        cooldown: int = 16,
        seed: int = 0,
        rollout_steps: int | None = None,
    ) -> None:
        q = policy.queue
        if (q.n_fingers, q.dim) != (2, 3):
            raise ValueError(f"MoveTSupervisor prompts 2 fingers in 3-D; the policy's queue has "
                             f"n_fingers={q.n_fingers}, dim={q.dim} (build it with movet_queue())")
        super().__init__(policy, state_keys=("object_pose", "eef_pose"), max_prompts=max_prompts,
                         osc_plans=osc_plans, osc_jump=osc_jump, min_progress=min_progress,
                         stall_steps=stall_steps, patience=patience, agree=agree,
                         cooldown=cooldown, rollout_steps=rollout_steps)
        self.edge = ApproachRule("edge", float(edge_margin), edge_window, float(edge_approach))
        self.planner = MoveTExpert("push", seed=seed)  # plans without a simulator

    # ------------------------------------------------------------------ the task's part
    def read(self, tensordict: TensorDictBase, n: int) -> list[MoveTState]:
        """Each env's :class:`MoveTState` from ``object_pose`` and ``eef_pose``."""
        obj = tensordict.get("object_pose").reshape(n, 7).double().cpu().numpy()
        eef = tensordict.get("eef_pose").reshape(n, 7).double().cpu().numpy()
        return [MoveTState((float(o[0]), float(o[1]), yaw_of_quat(o[3:])), tuple(e[:3].tolist()),
                           yaw_of_quat(e[3:])) for o, e in zip(obj, eef)]

    def cost(self, state: MoveTState) -> float:
        return goal_distance(state.pose)

    def task_trouble(self, s: EpisodeState) -> str | None:
        """``"edge"`` when the T is near a table edge and the last steps moved it toward it."""
        return "edge" if self.edge.fires(s.states, lambda x: table_edge_distance(x.pose)) else None

    def choose(self, s: EpisodeState, state: MoveTState) -> list[float] | None:
        return self.prompt_for(state)

    def prompt_for(self, state: MoveTState) -> list[float] | None:
        """The push demonstrator's next objective contact from ``state`` as a Move-T contact row
        ``[left xyz, right xyz, flag_left, flag_right]`` (see the module docstring), or
        ``None`` when it has no push that brings the T closer.

        Example:
            >>> from shapely.geometry import Point
            >>> from torchrl_hdp.envs.movet import t_polygon
            >>> sup = MoveTSupervisor.__new__(MoveTSupervisor)  # the planner alone, no policy
            >>> sup.planner = MoveTExpert("push", seed=0)
            >>> pose = (0.0, 0.1, math.pi / 4)  # the target's heading, 10 cm off in y
            >>> row = sup.prompt_for(MoveTState(pose, (0.0, -0.1, 0.9), math.pi / 2))
            >>> front = row[0:3] if row[6] else row[3:6]  # the one flagged finger
            >>> sorted(row[6:]), round(t_polygon(pose).exterior.distance(Point(front[:2])), 3)
            ([0.0, 1.0], 0.02)
            >>> row = sup.prompt_for(MoveTState(TARGET_POSE, (0.0, 0.0, 0.85), 0.0))  # placed
            >>> [round(v, 4) for v in row]  # both open fingers over the end zone, at travel height
            [-0.1935, 0.27, 0.8786, -0.1065, 0.27, 0.8786, 1.0, 1.0]
        """
        if footprint_iou(state.pose) >= IOU_GOAL:  # placed: the stage-2 contact comes next
            ex, ey, _ = END_ZONE
            axis = np.array([math.cos(state.eef_yaw), math.sin(state.eef_yaw)])
            z = max(state.eef[2], TRAVEL_Z) + PAD_ABOVE_SITE
            left = np.array([ex, ey]) - OPEN_PAD_OFFSET * axis
            right = np.array([ex, ey]) + OPEN_PAD_OFFSET * axis
            return [*map(float, left), z, *map(float, right), z, 1.0, 1.0]
        # the wrist's yaw is unwrapped inside YAW_RANGE (narrower than a turn: it is unique)
        yaw = state.eef_yaw
        yaw = yaw + 2 * math.pi if yaw + 2 * math.pi <= YAW_RANGE[1] else yaw
        plan = self.planner.plan_push(np.asarray(state.pose, dtype=np.float64),
                                      np.asarray(state.eef, dtype=np.float64), yaw)
        if plan is None:
            return None
        contact, normal, direction, _, yaw = plan
        # the demonstrator starts FACE + PUSH_GAP behind the contact and advances along
        # `direction`; its outer face touches the edge once it has covered this
        pre = contact - normal * (FACE + PUSH_GAP)
        site = pre + direction * (FACE + PUSH_GAP - FACE_FROM_SITE) / max(direction @ normal, 0.5)
        axis = np.array([math.cos(yaw), math.sin(yaw)])
        left = site - CLOSED_PAD_OFFSET * axis
        right = site + CLOSED_PAD_OFFSET * axis
        z = PUSH_Z + PAD_ABOVE_SITE
        right_front = float(axis @ normal) > 0  # the right pad lies along +axis, toward the T
        return [*map(float, left), z, *map(float, right), z, 0.0 if right_front else 1.0,
                1.0 if right_front else 0.0]
