"""A scripted Push-T demonstrator that plans pushes with the simulator as its model.

Each *plan* samples candidate pushes: a contact point on the T's outline, the pre-push point one
agent radius (+3 px) outside it along the edge's outward normal, a push direction (the inward
normal turned by up to +-0.5 rad) and a push length (log-uniform, 3-100 px, at most 20 px per
step). When the agent already touches the T, *continued* pushes in random directions from its
exact current state are sampled too. Every candidate is simulated on a private
:class:`~torchrl_hdp.envs.pusht_sim.PushTSim` (the simulator is the model) and scored by the mean
distance of the T's 9 keypoints to the goal's; candidates are ranked by cost decrease per step
(travel estimate + push steps), and one of the *near-best* is chosen at random (the
demonstrator is multimodal: similar starts give different contact sequences).

Execution: the agent travels to the pre-push point without touching the T (straight when the
segment keeps one agent radius of clearance, otherwise along the T's outline inflated by 23 px,
cutting corners where a straight line stays clear), pushes, and plans again.

``imperfect=True`` adds what multi-human data has: hesitations (the agent holds still for a few
steps), overshoots (a push executed 1.4-2x longer than planned, corrected by the next plans),
accidental light touches of the T that barely move it, and small action jitter.

The expert is a :class:`~torchrl_hdp.experts.base.ScriptedExpert`: :meth:`PushTExpert.reset`
after ``env.reset()``, :meth:`PushTExpert.act` every step; :meth:`PushTExpert.run_episode` is
that loop on a :class:`~torchrl_hdp.envs.pusht.PushTEnv`, returning a TorchRL rollout.

Example:
    >>> ep = PushTExpert(seed=0).run_episode(seed=0, max_steps=40)
    >>> sorted({PHASE_NAMES[p] for p in ep["expert_phase"][:, 0].tolist()})  # a clean expert
    ['approach', 'push']
    >>> start, end = ep["block_pose"][0].tolist(), ep["next", "block_pose"][-1].tolist()
    >>> plan_cost(end) < plan_cost(start)  # the pushes bring the T's keypoints nearer the goal
    True
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import shapely
import torch
from shapely.geometry import LineString, Point
from shapely.ops import nearest_points
from tensordict import TensorDictBase

from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.envs.pusht_sim import (
    AGENT_RADIUS,
    GOAL_POSE,
    KEYPOINTS_LOCAL,
    SUCCESS_THRESHOLD,
    T_OUTLINE,
    PushTSim,
    pose_to_world,
    t_polygon,
)
from torchrl_hdp.experts.base import ScriptedExpert

__all__ = ["PushTExpert", "plan_cost", "PHASE_NAMES"]

# What the expert was doing at each step (recorded as "expert_phase"): ground truth for checking
# contact labelling (e.g. accidental touches should be merged away by the phased-contact step).
PHASE_APPROACH, PHASE_PUSH, PHASE_HESITATE, PHASE_TOUCH = 0, 1, 2, 3
PHASE_NAMES = {0: "approach", 1: "push", 2: "hesitate", 3: "accidental_touch"}

_GOAL_KP = pose_to_world(KEYPOINTS_LOCAL, GOAL_POSE)
_LO, _HI = 23.0, 489.0  # where the agent's centre may go without touching the walls
_PRE = AGENT_RADIUS + 3.0  # pre-push distance from the edge
_RING = AGENT_RADIUS + 8.0  # clearance of the detour around the T
_LOCAL_T = t_polygon((0.0, 0.0, 0.0))
shapely.prepare(_LOCAL_T)


def plan_cost(pose: tuple[float, float, float]) -> float:
    """Mean distance (px) of the T's 9 keypoints at ``pose`` to the goal's keypoints.

    Example:
        >>> round(plan_cost(GOAL_POSE), 6)
        0.0
        >>> x, y, th = GOAL_POSE
        >>> round(plan_cost((x + 10.0, y, th)), 6)  # shifted 10 px: every keypoint 10 px off
        10.0
    """
    kp = pose_to_world(KEYPOINTS_LOCAL, pose)
    return float(np.mean(np.hypot(kp[:, 0] - _GOAL_KP[:, 0], kp[:, 1] - _GOAL_KP[:, 1])))


def _edges() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Outline edges: start points, directions, lengths, outward normals (T's frame)."""
    a = T_OUTLINE
    b = np.roll(T_OUTLINE, -1, axis=0)
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / length[:, None]
    n = np.stack([u[:, 1], -u[:, 0]], axis=1)
    # Orient each normal outwards: a point just outside along it must not be inside the T.
    mid = (a + b) / 2
    for i in range(len(n)):
        if _LOCAL_T.contains(Point(*(mid[i] + n[i]))):
            n[i] = -n[i]
    return a, u, length, n


_EDGE_A, _EDGE_U, _EDGE_LEN, _EDGE_N = _edges()


@dataclass
class _Push:
    p0: np.ndarray  # pre-push point (world)
    targets: list[tuple[float, float]]  # push targets (world), then the release target
    normal: np.ndarray  # outward normal at the contact (world)
    cost: float
    cont: bool = False  # continued push: starts from the current state, no travel


class PushTExpert(ScriptedExpert):
    """Sampling-based push planner for Push-T (see the module docstring).

    :meth:`reset` after ``env.reset()`` and :meth:`act` every step on a
    :class:`~torchrl_hdp.envs.pusht.PushTEnv` (it reads and plans with ``env.sim``); the phase
    code of every action is in :attr:`phase` (:data:`PHASE_NAMES`); :attr:`done` once the T
    covers the goal (coverage > 0.95: the env's success).

    Args:
        seed: seed of the expert's own random choices (candidate sampling, near-best pick,
            imperfections). Episodes are deterministic given (expert seed, episode seed).
        imperfect: add hesitations, overshoots, accidental touches and jitter.
        n_candidates: candidate pushes simulated per plan.
        near_best: a candidate is "near-best" if its cost is within
            ``max(0.3 px, near_best * (current cost - best cost))`` of the best.

    Example:
        >>> env = PushTEnv(max_steps=100); _ = env.set_seed(4); _ = env.reset()
        >>> expert = PushTExpert(seed=1)
        >>> expert.reset(env, 4)
        >>> a = expert.act(env)
        >>> a.shape, expert.phase_name  # first the travel to a pre-push point
        ((2,), 'approach')
        >>> expert.reset(env, 4)
        >>> bool((expert.act(env) == a).all())  # deterministic given both seeds
        True
    """

    phase_names = PHASE_NAMES

    def __init__(
        self,
        seed: int = 0,
        imperfect: bool = False,
        n_candidates: int = 64,
        near_best: float = 0.15,
    ) -> None:
        self.seed = int(seed)
        self.imperfect = bool(imperfect)
        self.n_candidates = int(n_candidates)
        self.near_best = float(near_best)
        self.model = PushTSim()
        self.phase: list[int] = []
        self._env: PushTEnv | None = None
        self._script = None

    # ------------------------------------------------------------------ ScriptedExpert
    def reset(self, env: PushTEnv, episode_seed: int | None = None) -> None:
        """Start a new episode on ``env`` (already reset to the start of ``episode_seed``).

        The expert's random choices are seeded by (expert seed, episode seed, imperfect).

        Example:
            >>> env = PushTEnv(); _ = env.set_seed(0); _ = env.reset()
            >>> expert = PushTExpert()
            >>> expert.reset(env, 0)
            >>> expert.phase, expert.done
            ([], False)
        """
        ep = 0 if episode_seed is None else int(episode_seed)
        rng = np.random.default_rng([self.seed, ep, int(self.imperfect)])
        self.phase = []
        self._env = env
        self._script = self._actions(env, rng)

    def act(self, env: PushTEnv) -> np.ndarray:
        """The next agent target ``(x, y)`` in pixels for ``env``'s current state.

        Example:
            >>> env = PushTEnv(); _ = env.set_seed(0); _ = env.reset()
            >>> expert = PushTExpert()
            >>> expert.reset(env, 0)
            >>> a = expert.act(env)
            >>> bool(((a >= 0) & (a <= 512)).all()), expert.phase
            (True, [0])
        """
        if self._script is None or env is not self._env:
            self.reset(env)
        phase, a = next(self._script)
        self.phase.append(phase)
        return np.asarray(a, dtype=np.float64)

    @property
    def done(self) -> bool:
        """Whether the T covers the goal (coverage > 0.95): nothing is left to push.

        Example:
            >>> env = PushTEnv(); _ = env.set_seed(0); _ = env.reset()
            >>> expert = PushTExpert()
            >>> expert.reset(env, 0)
            >>> expert.done
            False
            >>> env.sim.reset_to([100.0, 100.0, *GOAL_POSE])  # the T on its goal
            >>> expert.done
            True
        """
        return self._env is not None and self._env.sim.coverage() > SUCCESS_THRESHOLD

    # ------------------------------------------------------------------ planning
    def _sample_candidates(self, rng: np.random.Generator, n: int):
        probs = _EDGE_LEN / _EDGE_LEN.sum()
        edge = rng.choice(len(probs), size=n, p=probs)
        t = rng.uniform(0.0, 1.0, size=n) * _EDGE_LEN[edge]
        c = _EDGE_A[edge] + _EDGE_U[edge] * t[:, None]
        nrm = _EDGE_N[edge]
        delta = rng.uniform(-0.5, 0.5, size=n)
        length = np.exp(rng.uniform(math.log(3.0), math.log(100.0), size=n))
        return c, nrm, delta, length

    def plan(self, sim: PushTSim, rng: np.random.Generator) -> _Push | None:
        """Simulate candidate pushes from ``sim``'s state; return a near-best one at random.

        Two kinds of candidates: *fresh* pushes (travel to a pre-push point, then push; the model
        starts with the agent at rest there) and, when the agent already touches or nearly
        touches the T, *continued* pushes from the agent's exact current state. Candidates are
        ranked by cost decrease per step (travel estimate + push steps); a candidate that
        reaches coverage > 0.95 in the model wins outright.

        Example:
            >>> sim = PushTSim(); sim.reset_to([100, 100, 200, 300, 0.5])
            >>> PushTExpert().plan(sim, np.random.default_rng(0)) is not None
            True
        """
        bx, by, th = sim.block_pose
        pose = (bx, by, th)
        now = plan_cost(pose)
        full = sim.get_full_state()
        agent = np.array(full[:2])
        poly = t_polygon(pose)
        near_block = poly.distance(Point(*agent)) < AGENT_RADIUS + 6.0
        c_l, n_l, delta, length = self._sample_candidates(rng, self.n_candidates)
        p0_l = c_l + n_l * _PRE
        # Pre-push points must be clear of the whole T (the pocket under the bar is tight).
        clear = shapely.distance(_LOCAL_T, shapely.points(p0_l)) >= _PRE - 0.5
        p0 = pose_to_world(p0_l, pose)
        inside = np.all((p0 >= _LO) & (p0 <= _HI), axis=1)
        c, s = math.cos(th), math.sin(th)
        rot = np.array([[c, -s], [s, c]])
        n_w = n_l @ rot.T
        model = self.model
        cands: list[_Push] = []
        steps: list[float] = []
        n_cont = self.n_candidates // 2 if near_block else 0
        for j in range(len(p0) + n_cont):
            if j < len(p0):
                i = j
                if not (clear[i] and inside[i]):
                    continue
                ang = math.atan2(-n_w[i, 1], -n_w[i, 0]) + delta[i]
                start = p0[i]
                model.set_full_state([*start, 0.0, 0.0, *full[4:7], 0.0, 0.0, 0.0])
                travel = np.linalg.norm(agent - start)
                if LineString([agent, start]).distance(poly) < AGENT_RADIUS + 1.5:
                    travel = travel * 1.6 + 40.0  # detour around the T
                n_travel = 0.0 if travel < 3.0 else 3.0 + travel / 30.0
                normal = n_w[i]
            else:  # continue from the current state, pushing in a random direction
                i = j - len(p0)
                ang = rng.uniform(-math.pi, math.pi)
                start = agent
                model.set_full_state(full)
                n_travel = 0.0
                q = nearest_points(poly, Point(*agent))[0]
                away = agent - np.array([q.x, q.y])
                normal = away / max(np.linalg.norm(away), 1e-6)
                if float(np.dot([math.cos(ang), math.sin(ang)], normal)) > -0.2:
                    continue  # not a push into the block
            d = np.array([math.cos(ang), math.sin(ang)])
            k = max(1, math.ceil(length[i] / 20.0))
            targets = [tuple(start + d * length[i] * (m + 1) / k) for m in range(k)]
            for tgt in targets:
                model.step(tgt)
            cost = plan_cost(model.block_pose)
            if cost < 4.0 and model.coverage() > 0.955:
                cost = -1.0
            cands.append(
                _Push(np.array(start, dtype=float), targets, np.array(normal), cost, j >= len(p0))
            )
            steps.append(n_travel + k)
        if not cands:
            return None
        costs = np.array([x.cost for x in cands])
        if (costs < 0).any():
            pool = np.flatnonzero(costs < 0)
            st = np.array(steps)[pool]
            pool = pool[st <= st.min() + 1]
        else:
            rate = (now - costs) / np.array(steps)
            if rate.max() > 0:
                pool = np.flatnonzero(rate >= rate.max() * (1.0 - self.near_best))
            else:
                pool = np.flatnonzero(costs <= costs.min() + 0.3)
        return cands[int(rng.choice(pool))]

    # ------------------------------------------------------------------ navigation
    @staticmethod
    def _nav_target(agent: np.ndarray, goal: np.ndarray, pose) -> np.ndarray:
        """Next PD target towards ``goal`` that keeps the agent off the T."""
        poly = t_polygon(pose)
        if LineString([agent, goal]).distance(poly) >= AGENT_RADIUS + 1.5:
            return goal
        dist = poly.distance(Point(*agent))
        if dist < AGENT_RADIUS + 4.0:  # too close to detour safely: step straight away first
            q = nearest_points(poly, Point(*agent))[0]
            away = agent - np.array([q.x, q.y])
            nrm = np.linalg.norm(away)
            away = away / nrm if nrm > 1e-6 else np.array([0.0, -1.0])
            return np.clip(agent + away * 15.0, _LO, _HI)
        ring = shapely.segmentize(poly.buffer(_RING, quad_segs=4).exterior, 5.0)
        pts = np.asarray(ring.coords)[:-1]
        ok = np.all((pts >= _LO) & (pts <= _HI), axis=1)
        m = len(pts)
        ia = int(np.argmin(np.hypot(*(pts - agent).T)))
        ip = int(np.argmin(np.hypot(*(pts - goal).T)))
        fwd = [(ia + j) % m for j in range((ip - ia) % m + 1)]
        bwd = [(ia - j) % m for j in range((ia - ip) % m + 1)]
        options = [p for p in (fwd, bwd) if ok[p].all()] or [fwd, bwd]
        path = min(options, key=len)
        if len(path) <= 2:  # already beside the goal on the detour ring
            return goal
        # Shortcut: head for the farthest ring point (up to 150 px on) reachable in a straight
        # line that keeps the agent 3 px off the T.
        ahead = pts[path[1 : min(len(path), 31)]]
        segs = shapely.linestrings(np.stack([np.broadcast_to(agent, ahead.shape), ahead], 1))
        visible = np.flatnonzero(shapely.distance(poly, segs) >= AGENT_RADIUS + 3.0)
        return ahead[visible[-1]] if len(visible) else pts[path[min(len(path) - 1, 4)]]

    # ------------------------------------------------------------------ episode
    def run_episode(
        self,
        seed: int,
        max_steps: int = 300,
        env: PushTEnv | None = None,
    ) -> TensorDictBase:
        """Run one demonstration from the reference's initial state ``seed``.

        Returns a TensorDict of batch ``(N,)`` in TorchRL rollout layout: the state at t
        (``observation``, ``agent_pos``, ``block_pose``, ``keypoints``, ``fingers``,
        ``in_contact``, ``contact_point``, ``object_pose``, ``coverage``), ``action`` at t,
        ``reward`` (after the action, also under ``next``), the full next state under ``next``,
        ``seed`` (N, 1) int64 and ``expert_phase`` (N, 1) int64 (see ``PHASE_NAMES``: approach,
        push, hesitate, accidental touch). The episode stops at success (coverage > 0.95) or
        ``max_steps``.

        Example:
            >>> ep = PushTExpert(seed=0).run_episode(seed=2, max_steps=3)
            >>> ep["next", "coverage"].shape, ep["seed"][:, 0].tolist()
            (torch.Size([3, 1]), [2, 2, 2])
            >>> bool((ep["next", "agent_pos"][:-1] == ep["agent_pos"][1:]).all())  # t+1 follows t
            True
        """
        env = env if env is not None else PushTEnv(max_steps=max_steps)
        env.max_steps = max_steps
        env.set_seed(int(seed))
        td = env.reset().exclude("done", "terminated", "truncated")
        self.reset(env, int(seed))
        steps: list[TensorDictBase] = []
        while True:
            a = self.act(env)
            td.set("action", torch.tensor(a, dtype=torch.float32))
            td = env.step(td)
            steps.append(td.clone(False))
            if td["next", "done"].item():
                break
            td = td["next"].exclude("reward", "done", "terminated", "truncated")
        ep = torch.stack(steps, 0)
        ep.set("reward", ep["next", "reward"].clone())
        ep.set("seed", torch.full((ep.shape[0], 1), int(seed), dtype=torch.int64))
        ep.set("expert_phase", torch.tensor(self.phase, dtype=torch.int64).unsqueeze(-1))
        return ep

    def _actions(self, env: PushTEnv, rng: np.random.Generator):
        """Generator of ``(phase, action)``: plan, approach, push, repeat (reads ``env.sim``)."""
        sim = env.sim
        imperfect = self.imperfect
        jitter = 1.0 if imperfect else 0.0

        def agent() -> np.ndarray:
            return np.array(sim.agent_pos)

        def speed() -> float:
            v = sim.agent.velocity
            return math.hypot(v.x, v.y)

        while True:
            if imperfect and rng.random() < 0.08:  # hesitation
                hold = agent()
                for _ in range(int(rng.integers(2, 7))):
                    yield PHASE_HESITATE, tuple(hold + rng.normal(0, 0.5, 2))
            if imperfect and rng.random() < 0.10:
                for a in self._accidental_touch(sim, rng, agent):
                    yield PHASE_TOUCH, a
            push = self.plan(sim, rng)
            if push is None:  # nothing reachable: drift to the middle and try again
                yield PHASE_APPROACH, (256.0 + rng.normal(0, 20), 256.0 + rng.normal(0, 20))
                continue
            # Approach the pre-push point, re-deriving it from the block pose (static meanwhile).
            for _ in range(0 if push.cont else 60):
                a = agent()
                if np.linalg.norm(a - push.p0) < 3.0 and speed() < 50.0:
                    break
                tgt = self._nav_target(a, push.p0, sim.block_pose)
                yield PHASE_APPROACH, tuple(np.clip(tgt + rng.normal(0, jitter, 2), 0, 512))
            targets = list(push.targets)
            if imperfect and rng.random() < 0.15:  # overshoot: push farther than planned
                f = rng.uniform(1.4, 2.0)
                p0 = push.p0
                targets = [tuple(p0 + (np.array(t) - p0) * f) for t in targets]
            for t in targets:
                yield PHASE_PUSH, tuple(np.clip(np.array(t) + rng.normal(0, jitter, 2), 0, 512))

    def _accidental_touch(self, sim: PushTSim, rng: np.random.Generator, agent):
        """Brush the T lightly (the agent's rim reaches ~1 px past an edge), then back off."""
        pose = sim.block_pose
        c_l, n_l, _, _ = self._sample_candidates(rng, 8)
        pts = pose_to_world(c_l, pose)
        i = int(np.argmin(np.hypot(*(pts - agent()).T)))
        th = pose[2]
        rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        n_w = rot @ n_l[i]
        near = pts[i] + n_w * (AGENT_RADIUS + 3.0)
        if shapely.distance(t_polygon(pose), Point(*near)) < AGENT_RADIUS + 2.5:
            return
        if not np.all((near >= _LO) & (near <= _HI)):
            return
        for _ in range(40):
            a = agent()
            if np.linalg.norm(a - near) < 2.0:
                break
            yield tuple(self._nav_target(a, near, sim.block_pose))
        # Creep to a target 1 px past first contact: the rim touches, the T moves ~1 px at most.
        for _ in range(3):
            yield tuple(pts[i] + n_w * (AGENT_RADIUS - 1.0))
        yield tuple(pts[i] + n_w * (AGENT_RADIUS + 15.0))


def _summary(eps: list[TensorDictBase], times: list[float]) -> dict[str, float]:
    success = [bool(e["next", "success"][-1].item()) for e in eps]
    lengths = [e.shape[0] for e in eps]
    return {
        "success_rate": float(np.mean(success)),
        "mean_len": float(np.mean(lengths)),
        "mean_time_s": float(np.mean(times)),
    }


if __name__ == "__main__":  # quick smoke run: python -m torchrl_hdp.experts.pusht
    import sys

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    imperfect = len(sys.argv) > 2 and sys.argv[2] == "imperfect"
    ex = PushTExpert(seed=0, imperfect=imperfect)
    eps, times = [], []
    for s in range(n):
        t0 = time.perf_counter()
        eps.append(ex.run_episode(seed=s))
        times.append(time.perf_counter() - t0)
        e = eps[-1]
        print(s, e.shape[0], round(e["next", "coverage"].max().item(), 3), round(times[-1], 2))
    print(_summary(eps, times))
