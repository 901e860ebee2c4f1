"""Push-T as a TorchRL environment (pymunk 7), faithful to the reference task.

The physics, geometry, reset distribution and coverage metric live in
:mod:`torchrl_hdp.envs.pusht_sim`; this module adds the TorchRL specs, the HDP contact keys and
rendering (drawn by :mod:`torchrl_hdp.envs.pusht_render`).

Observation keys (all float32 unless said):

=================  ==========  =====================================================================
key                shape       meaning
=================  ==========  =====================================================================
``observation``    (20,)       Diffusion Policy's low-dim obs: 9 keypoints (flattened x, y), then
                               agent x, y
``agent_pos``      (2,)        agent centre
``block_pose``     (3,)        block x, y (body origin) and theta wrapped to [0, 2 pi) (reference)
``keypoints``      (9, 2)      :data:`~torchrl_hdp.envs.pusht_sim.KEYPOINTS_LOCAL` in the world:
                               the T's 8 outline vertices, then its centre of gravity
``fingers``        (1, 2)      the agent as a one-finger end-effector (= ``agent_pos``)
``in_contact``     (1,) bool   the agent touched the block in any of the action's 10 substeps
                               (pymunk ``post_solve`` callback)
``contact_point``  (1, 2)      the last contact point of those substeps, on the block's surface,
                               world frame; 0 when not in contact
``object_pose``    (3,)        = ``block_pose`` (the key HDP's contact algorithm reads)
``coverage``       (1,)        area(T & goal) / area(goal)
``success``        (1,) bool   coverage > 0.95
=================  ==========  =====================================================================

``reward`` = clip(coverage / 0.95, 0, 1); ``terminated`` = success; ``truncated`` after
``max_steps`` (300) steps; ``done`` = terminated or truncated.

Actions are target positions ``(x, y)`` for the PD controller. Non-finite actions raise a
``ValueError``; finite actions outside the workspace are clipped to ``[0, 512]`` (the reference
does not clip; inside the workspace the two agree exactly).

Resetting: ``env.set_seed(s)`` makes the next reset the reference's initial state for seed ``s``
and the following resets seeds ``s + 1, s + 2, ...``. Seeded resets reproduce the reference
evaluation's physical initial state (its draws applied in its order: position, then angle; see
:func:`~torchrl_hdp.envs.pusht_sim.reference_pose`). A reset can instead be given a state, as the
reference's ``reset_to_state``: a TensorDict entry ``"reset_state"`` (5,) =
``[agent_x, agent_y, block_x, block_y, theta]`` (in the state spec, so it works through
``SerialEnv``/``ParallelEnv``; every output carries zeros there, meaning "none"), or
``env.reset(reset_state=...)`` on a single env; ``"reset_seed"`` (or ``reset_seed=``) picks a seed.
How a given state is read is the env's ``reset_state_convention``: ``"pose"`` (default) puts the
block exactly at the given pose, as an observation or a dataset records it (replaying data);
``"reference"`` applies it in the reference's order, as gym-pusht's ``reset_to_state`` and Diffusion
Policy's ``legacy=True`` env do (replaying the reference's reset vectors). The pose a given state
reaches is validated and an impossible one raises ``ValueError``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

# the drawing has its own module; render_pusht stays importable from here
from torchrl_hdp.envs.pusht_render import render_pusht
from torchrl_hdp.envs.pusht_sim import (
    AGENT_RADIUS,
    KEYPOINTS_LOCAL,
    RESET_CONVENTIONS,
    SUCCESS_THRESHOLD,
    WALL_HI,
    WALL_LO,
    WALL_RADIUS,
    WINDOW_SIZE,
    PushTSim,
    block_polygons,
    reference_initial_state,
    reference_pose,
    t_polygon,
)

__all__ = ["PushTEnv", "render_pusht", "validate_pusht_state"]

_TWO_PI = 2.0 * math.pi
_KP_LIST = [(float(u), float(v)) for u, v in KEYPOINTS_LOCAL]


def validate_pusht_state(agent_pos: Sequence[float], block_pose: Sequence[float]) -> None:
    """Raise ``ValueError`` if the agent/block state is physically impossible.

    Impossible: non-finite values, the T overlapping a wall or lying outside the workspace,
    the agent overlapping a wall, or the agent overlapping the T.

    Example:
        >>> validate_pusht_state((100.0, 100.0), (256.0, 256.0, 0.0))
    """
    vals = [float(v) for v in (*agent_pos, *block_pose)]
    if len(vals) != 5 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"Push-T state must be 5 finite numbers, got {vals}")
    ax, ay = vals[:2]
    inner_lo, inner_hi = WALL_LO + WALL_RADIUS, WALL_HI - WALL_RADIUS
    poly = t_polygon(vals[2:])
    x0, y0, x1, y1 = poly.bounds
    if x0 < inner_lo or y0 < inner_lo or x1 > inner_hi or y1 > inner_hi:
        raise ValueError(
            f"impossible Push-T pose: the block at {vals[2:]} overlaps the walls "
            f"(its bounds {tuple(round(b, 1) for b in poly.bounds)} leave [{inner_lo}, {inner_hi}])"
        )
    r = AGENT_RADIUS
    if min(ax, ay) < inner_lo + r or max(ax, ay) > inner_hi - r:
        raise ValueError(f"impossible Push-T pose: the agent at {(ax, ay)} overlaps the walls")
    from shapely.geometry import Point

    if poly.distance(Point(ax, ay)) < r:
        raise ValueError(
            f"impossible Push-T pose: the agent at {(ax, ay)} overlaps the block at {vals[2:]}"
        )


def check_reset_convention(convention: str) -> str:
    """``convention`` if it is one of ``"pose"`` / ``"reference"``, else a ``ValueError``.

    Example:
        >>> check_reset_convention("reference")
        'reference'
    """
    if convention not in RESET_CONVENTIONS:
        raise ValueError(
            f"reset_state_convention must be one of {RESET_CONVENTIONS} ('pose': the block exactly "
            f"at the given pose; 'reference': the reference's order), got {convention!r}"
        )
    return convention


def given_reset_state(state: Any, convention: str) -> list[float]:
    """A given ``reset_state`` as 5 floats, after checking the pose it reaches is possible.

    Example:
        >>> given_reset_state(torch.tensor([100.0, 100.0, 256.0, 300.0, 0.0]), "pose")
        [100.0, 100.0, 256.0, 300.0, 0.0]
    """
    state = [float(v) for v in torch.as_tensor(state).reshape(-1).tolist()]
    if len(state) != 5:
        raise ValueError(
            f"reset_state must be [agent_x, agent_y, block_x, block_y, theta] (5 numbers), "
            f"got {len(state)}: {state}"
        )
    pose = state[2:] if convention == "pose" else reference_pose(state).tolist()
    validate_pusht_state(state[:2], pose)
    return state


def observation_arrays(
    sim: PushTSim, cov: float, extra: tuple[float, bool, bool] | None = None
) -> tuple[np.ndarray, np.ndarray, tuple[float, float] | None]:
    """One float32 row (52,) and one bool row (5,) holding every output key of a step.

    Layout: observation 0:20 | keypoints 20:38 | agent_pos | fingers | block_pose |
    object_pose | contact_point 48:50 | coverage 50 | reward 51; bools: in_contact,
    success, terminated, truncated, done. Also returns the contact point (or None).
    ``extra = (reward, terminated, truncated)`` after a step, None after a reset.
    """
    ax, ay = sim.agent_pos
    bx, by, th = sim.block_pose
    th_w = th % _TWO_PI
    c, s = math.cos(th), math.sin(th)
    touched = sim.touched
    cp = sim.contact_point if touched else None
    success = cov > SUCCESS_THRESHOLD
    # One float and one bool buffer, cut into views later: building a dozen small
    # tensors separately costs more than the physics step itself.
    kp: list[float] = []
    for u, v in _KP_LIST:
        kp += (c * u - s * v + bx, s * u + c * v + by)
    vals = kp + [ax, ay] + kp + [ax, ay, ax, ay, bx, by, th_w, bx, by, th_w]
    vals += [cp[0], cp[1]] if cp is not None else [0.0, 0.0]
    vals += [cov, 0.0 if extra is None else extra[0]]
    terminated = success if extra is not None else False
    truncated = extra[2] if extra is not None else False
    bools = np.array([touched, success, terminated, truncated, terminated or truncated])
    return np.array(vals, dtype=np.float32), bools, cp


def split_observation(
    f: np.ndarray, bools: np.ndarray, with_reward: bool
) -> dict[str, torch.Tensor]:
    """The output keys as tensor views of :func:`observation_arrays`' rows (any leading dims)."""
    lead = f.shape[:-1]
    fn = torch.from_numpy  # views cut in numpy: torch slicing costs ~5 us a view
    out = {
        "observation": fn(f[..., 0:20]),
        "keypoints": fn(f[..., 20:38].reshape(*lead, 9, 2)),
        "agent_pos": fn(f[..., 38:40]),
        "fingers": fn(f[..., 40:42].reshape(*lead, 1, 2)),
        "block_pose": fn(f[..., 42:45]),
        "object_pose": fn(f[..., 45:48]),
        "contact_point": fn(f[..., 48:50].reshape(*lead, 1, 2)),
        "coverage": fn(f[..., 50:51]),
        "in_contact": fn(bools[..., 0:1]),
        "success": fn(bools[..., 1:2]),
        "terminated": fn(bools[..., 2:3]),
        "truncated": fn(bools[..., 3:4]),
        "done": fn(bools[..., 4:5]),
    }
    if with_reward:
        out["reward"] = fn(f[..., 51:52])
    return out


class _EpisodeState:
    __slots__ = ("step_count", "last_action", "last_contact", "device")

    def __init__(self) -> None:
        self.step_count = 0
        self.last_action: tuple[float, float] | None = None
        self.last_contact: tuple[float, float] | None = None
        self.device: torch.device | None = None


class PushTEnv(EnvBase):
    """Push-T (Diffusion Policy's reference task) as a TorchRL ``EnvBase``, with HDP's contact keys.

    See the module docstring for the observation keys, the reset/seed semantics and the action
    clipping. ``batch_size`` is ``[]``; batch with ``SerialEnv``/``ParallelEnv``.

    Args:
        seed: seed of the first reset (``None``: a random one). ``set_seed`` overrides it.
        max_steps: steps before ``truncated`` (reference: 300).
        shape_friction: shape friction (reference's effective value: 0, see ``pusht_sim``).
        render_size: default image side of :meth:`render`.
        reset_state_convention: how a given ``reset_state`` is read: ``"pose"`` (the block exactly
            at it) or ``"reference"`` (the reference's order); seeded resets are always the
            reference's.
        device: torch device of the outputs.

    Example:
        >>> env = PushTEnv(seed=0)
        >>> td = env.rollout(3)
        >>> td["next", "observation"].shape
        torch.Size([3, 20])
    """

    def __init__(
        self,
        *,
        seed: int | None = None,
        max_steps: int = 300,
        shape_friction: float = 0.0,
        render_size: int = WINDOW_SIZE,
        reset_state_convention: str = "pose",
        device: torch.device | str | None = "cpu",
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([]))
        self.reset_state_convention = check_reset_convention(reset_state_convention)
        self.max_steps = int(max_steps)
        self.render_size = int(render_size)
        self.sim = PushTSim(shape_friction=shape_friction)
        self._next_seed = int(np.random.SeedSequence().entropy % (2**31)) if seed is None else seed
        # Per-step mutable state lives in a plain object: every attribute set on an EnvBase
        # (an nn.Module) goes through Module.__setattr__, which costs more than a physics substep.
        self._ep = _EpisodeState()
        self._make_specs()
        self._ep.device = self.device

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        f32 = torch.float32
        ws = float(WINDOW_SIZE)
        self.observation_spec = Composite(
            observation=Unbounded(shape=(20,), dtype=f32),
            agent_pos=Unbounded(shape=(2,), dtype=f32),
            block_pose=Unbounded(shape=(3,), dtype=f32),
            keypoints=Unbounded(shape=(9, 2), dtype=f32),
            fingers=Unbounded(shape=(1, 2), dtype=f32),
            in_contact=Categorical(2, shape=(1,), dtype=torch.bool),
            contact_point=Unbounded(shape=(1, 2), dtype=f32),
            object_pose=Unbounded(shape=(3,), dtype=f32),
            coverage=Bounded(0.0, 1.0, shape=(1,), dtype=f32),
            success=Categorical(2, shape=(1,), dtype=torch.bool),
            shape=(),
        )
        self.action_spec = Bounded(0.0, ws, shape=(2,), dtype=f32)
        self.reward_spec = Bounded(0.0, 1.0, shape=(1,), dtype=f32)
        self.done_spec = Composite(
            done=Categorical(2, shape=(1,), dtype=torch.bool),
            terminated=Categorical(2, shape=(1,), dtype=torch.bool),
            truncated=Categorical(2, shape=(1,), dtype=torch.bool),
            shape=(),
        )
        # a reset input, so that batched envs (ParallelEnv's shared buffers) pass it on; every
        # output holds zeros = "no state requested" (the agent cannot be at (0, 0)), which
        # auto-resets carry harmlessly. Observed too, as TorchRL's own envs do with their state
        # entries, so that SerialEnv/ParallelEnv outputs match their specs
        self.state_spec = Composite(reset_state=Unbounded(shape=(5,), dtype=f32), shape=())
        self.observation_spec["reset_state"] = Unbounded(shape=(5,), dtype=f32)

    # ------------------------------------------------------------------ seeding / state
    @property
    def step_count(self) -> int:
        """Steps taken in the current episode.

        Example:
            >>> env = PushTEnv(seed=0); _ = env.reset(); env.step_count
            0
        """
        return self._ep.step_count

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self._next_seed = int(seed)

    def _observe(self, cov: float, extra: tuple[float, bool, bool] | None = None) -> TensorDictBase:
        """Build the output TensorDict; ``extra = (reward, terminated, truncated)`` after a step."""
        f, bools, self._ep.last_contact = observation_arrays(self.sim, cov, extra)
        out = split_observation(f, bools, with_reward=extra is not None)
        out["reset_state"] = torch.zeros(5)
        dev = self._ep.device
        if dev is not None and dev.type != "cpu":
            out = {k: v.to(dev) for k, v in out.items()}
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=dev)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        state = kwargs.pop("reset_state", None)
        seed = kwargs.pop("reset_seed", None)
        if tensordict is not None:
            if state is None and "reset_state" in tensordict.keys():
                state = tensordict.get("reset_state")
            if seed is None and "reset_seed" in tensordict.keys():
                seed = tensordict.get("reset_seed")
        if state is not None and not torch.as_tensor(state).any():
            state = None  # the zeros every output carries (see the state spec)
        if state is not None:
            state = given_reset_state(state, self.reset_state_convention)
            convention = self.reset_state_convention
        else:
            if seed is None:
                seed = self._next_seed
                self._next_seed += 1
            state = reference_initial_state(int(torch.as_tensor(seed).reshape(-1)[0]))
            convention = "reference"
        self.sim.reset_to(state, convention)
        self._ep.step_count = 0
        self._ep.last_action = None
        return self._observe(self.sim.coverage())

    def set_state(self, agent_pos: Sequence[float], block_pose: Sequence[float]) -> TensorDictBase:
        """Teleport the agent and the block (velocities zeroed) within the current episode.

        The state is validated (``ValueError`` for an impossible pose); the step counter is kept.
        Returns the observation TensorDict of the new state. To start a *new* episode from a state
        use ``env.reset(reset_state=[ax, ay, bx, by, theta])`` instead.

        Example:
            >>> env = PushTEnv(seed=0); _ = env.reset()
            >>> env.set_state((100.0, 100.0), (256.0, 256.0, math.pi / 4))["coverage"].item()
            1.0
        """
        validate_pusht_state(agent_pos, block_pose)
        ax, ay = (float(v) for v in agent_pos)
        bx, by, th = (float(v) for v in block_pose)
        self.sim.set_full_state([ax, ay, 0.0, 0.0, bx, by, th, 0.0, 0.0, 0.0])
        self.sim.touched, self.sim.contact_point = False, None
        return self._observe(self.sim.coverage())

    # ------------------------------------------------------------------ step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        a = action.reshape(-1).tolist()
        if len(a) != 2:
            raise ValueError(
                f"PushTEnv action must have 2 entries (x, y), got shape {action.shape}"
            )
        x, y = float(a[0]), float(a[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"PushTEnv action must be finite, got action={a}")
        cov, reward, truncated = self._advance(x, y, self.max_steps)
        return self._observe(cov, (reward, cov > SUCCESS_THRESHOLD, truncated))

    def _advance(self, x: float, y: float, max_steps: int) -> tuple[float, float, bool]:
        """One control step toward the target ``(x, y)``: ``(coverage, reward, truncated)``.

        The step logic of this env and of :class:`~torchrl_hdp.envs.pusht_batched.BatchedPushTEnv`
        (which calls it on each sub-env): the target is clipped to the workspace, the simulation
        steps, the reward is ``clip(coverage / SUCCESS_THRESHOLD, 0, 1)`` and the episode is
        truncated after ``max_steps`` steps (the caller's: the batched env passes its own).
        ``(x, y)`` must be finite (the callers check).
        """
        # Targets outside the workspace are clipped to it (documented; the reference does not).
        x = min(max(x, 0.0), float(WINDOW_SIZE))
        y = min(max(y, 0.0), float(WINDOW_SIZE))
        ep = self._ep
        ep.last_action = (x, y)
        self.sim.step((x, y))
        ep.step_count += 1
        cov = self.sim.coverage()
        reward = min(max(cov / SUCCESS_THRESHOLD, 0.0), 1.0)
        return cov, reward, ep.step_count >= max_steps

    # ------------------------------------------------------------------ visualisation
    def block_polygons(self, pose: Sequence[float] | None = None) -> list[np.ndarray]:
        """The block's two convex pieces (bar, stem), ``(4, 2)`` each, world frame.

        ``pose`` defaults to the current block pose; pass ``GOAL_POSE`` for the goal.

        Example:
            >>> env = PushTEnv(seed=0); _ = env.reset(); len(env.block_polygons())
            2
        """
        return block_polygons(self.sim.block_pose if pose is None else pose)

    def render(
        self,
        mode: str = "rgb_array",
        *,
        size: int | None = None,
        overlays: Mapping[str, Any] | None = None,
        show_contact: bool = True,
        show_action: bool = False,
    ) -> np.ndarray:
        """Render the current state to a uint8 ``(H, W, 3)`` array (no display needed).

        ``overlays`` is passed to :func:`render_pusht` (``objective_contact``, ``trajectory``,
        ``prompt``, ``action``); ``show_contact`` draws the current contact point,
        ``show_action`` the latest action.

        Example:
            >>> env = PushTEnv(seed=0); _ = env.reset()
            >>> env.render(size=96, overlays={"prompt": (256, 256)}).shape
            (96, 96, 3)
        """
        if mode != "rgb_array":
            raise ValueError(f"PushTEnv.render supports mode='rgb_array' only, got {mode!r}")
        ov = dict(overlays or {})
        if show_action and self._ep.last_action is not None:
            ov.setdefault("action", self._ep.last_action)
        return render_pusht(
            self.sim.agent_pos,
            self.sim.block_pose,
            size=size or self.render_size,
            contact_point=self._ep.last_contact if show_contact else None,
            overlays=ov,
        )
