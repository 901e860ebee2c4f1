"""The paper's evaluation protocol: test seeds, max reward per episode, checkpoint summary."""

from __future__ import annotations

import json
import os
import statistics
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from .. import distributed
from .._io import atomic_path
from ..envs.history import observation_history

__all__ = ["TEST_SEED_START", "evaluate", "protocol_summary", "test_seeds", "write_json"]

#: Diffusion Policy / HDP evaluate on 50 test seeds starting at 100000.
TEST_SEED_START = 100_000


def test_seeds(n: int = 50, start: int = TEST_SEED_START) -> list[int]:
    """The paper's test seeds.

    >>> test_seeds(3)
    [100000, 100001, 100002]
    """
    return list(range(start, start + n))


test_seeds.__test__ = False  # not a pytest test


def evaluate(
    policy: TensorDictModuleBase,
    make_env: Callable[[int], EnvBase],
    seeds: Sequence[int],
    *,
    T_o: int = 2,
    max_steps: int = 300,
    num_envs: int = 10,
    parallel: bool = False,
    observation_keys: Sequence[str] = ("observation",),
    success_key: str = "success",
    exploration: ExplorationType = ExplorationType.RANDOM,
    make_batched_env: Callable[[list[int]], EnvBase] | None = None,
    return_rollouts: bool = False,
    split_ranks: bool = True,
    episode_metrics: Callable[[TensorDictBase], Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """Roll ``policy`` out once per seed and score each episode.

    The score of an episode is the maximum reward over its steps up to its
    first ``done`` (Push-T: reward = clip(coverage/0.95, 0, 1), so this is the
    paper's Push-T score); ``success`` is whether ``success_key`` was ever set
    (the success rate of the other tasks). Envs run ``num_envs`` at a time in
    a ``SerialEnv`` (or ``ParallelEnv``) so the policy plans for all of them in
    one batched call. ``policy`` is a receding-horizon executor (e.g.
    ``EnvPolicy.multistep()``). ``make_batched_env(seeds)``, when given, builds
    one env with ``batch_size=[len(seeds)]`` instead (e.g.
    :class:`~torchrl_hdp.envs.pusht_batched.BatchedPushTEnv`, which pays
    TorchRL's step machinery once for all of them).

    Returns a dict with ``per_seed`` (seed, score, success, length, and the
    entries ``episode_metrics(episode)`` returns, where ``episode`` is that env's
    first episode of the rollout, ``[length]`` steps with their ``next`` entries,
    e.g. Tilt's largest box tilt or Move-T's IoU at the last step), ``score``
    (mean), ``success_rate``; with ``return_rollouts``, also ``rollouts``: the
    rollouts themselves, one row per seed (``[len(seeds), max_steps]``), every
    step carrying the plan in force when ``policy`` is a
    :class:`~torchrl_hdp.modules.policy.ChunkExecutor` (``action_plan``,
    ``guider_contact``, ``objective_contact``, ``replanned``) — what
    :mod:`torchrl_hdp.viz` draws.

    Each batch of ``num_envs`` seeds draws the policy's noise from the global RNG seeded
    with its first seed (and the caller's RNG is restored after), so a seed's result does
    not depend on what ran before it. Under ``torchrun`` (a process group running,
    ``split_ranks``), the batches are dealt out to the ranks in turn and the results
    gathered on every rank: the same result, seed for seed, as one process.

    Example:
        >>> from torchrl_hdp.envs.pusht import PushTEnv
        >>> from torchrl_hdp.eval.policy import EnvPolicy
        >>> from torchrl_hdp import Actor, HDPPolicy
        >>> planner = HDPPolicy(None, Actor(20, 2, 0, down_dims=(16, 32)), T_a=8)
        >>> res = evaluate(EnvPolicy(planner, None).multistep(), lambda s: PushTEnv(seed=s),
        ...                [0, 1], max_steps=16, num_envs=2)
        >>> len(res["per_seed"]), 0.0 <= res["score"] <= 1.0
        (2, True)
        >>> res = evaluate(EnvPolicy(planner, None).multistep(), lambda s: PushTEnv(seed=s),
        ...                [0, 1], max_steps=12, return_rollouts=True)
        >>> res["rollouts"].shape, res["rollouts"]["action_plan"].shape
        (torch.Size([2, 12]), torch.Size([2, 12, 16, 2]))

        A per-episode number of your own (here the agent's largest x over the episode):

        >>> def max_x(ep):
        ...     return {"max_agent_x": float(ep["next", "observation"][:, -1, 18].max())}
        >>> res = evaluate(EnvPolicy(planner, None).multistep(), lambda s: PushTEnv(seed=s),
        ...                [0], max_steps=4, num_envs=1, episode_metrics=max_x)
        >>> sorted(res["per_seed"][0])
        ['length', 'max_agent_x', 'score', 'seed', 'success']
    """
    seeds = list(seeds)
    chunks = [seeds[start:start + num_envs] for start in range(0, len(seeds), num_envs)]
    world, me = (distributed.world_size(), distributed.rank()) if split_ranks else (1, 0)
    done_here: dict[int, tuple[list[dict[str, Any]], TensorDictBase | None]] = {}
    for c in range(me, len(chunks), world):  # this rank's batches of seeds
        chunk = chunks[c]
        if make_batched_env is not None:
            batched = make_batched_env(chunk)
        else:
            fns = [(lambda s=s: make_env(s)) for s in chunk]
            batched = (ParallelEnv if parallel and len(chunk) > 1 else SerialEnv)(len(chunk), fns)
        env = TransformedEnv(batched, observation_history(T_o, observation_keys))
        devices = [torch.cuda.current_device()] if torch.cuda.is_initialized() else []
        try:
            # the batch's own noise stream: the same whichever process runs it, and after what
            with torch.random.fork_rng(devices=devices), torch.no_grad(), \
                    set_exploration_type(exploration):
                torch.manual_seed(chunk[0])
                td = env.rollout(max_steps, policy, break_when_any_done=False)
        finally:
            env.close()
        done_here[c] = (_scores(td, chunk, success_key, episode_metrics),
                        td if return_rollouts else None)
    if world > 1:
        for part in distributed.all_gather_objects(done_here):
            done_here.update(part)
    per_seed = [row for c in range(len(chunks)) for row in done_here[c][0]]
    rollouts = [done_here[c][1] for c in range(len(chunks))] if return_rollouts else []
    result = {
        "per_seed": per_seed,
        "score": statistics.fmean(r["score"] for r in per_seed),
        "success_rate": statistics.fmean(float(r["success"]) for r in per_seed),
    }
    if return_rollouts:
        result["rollouts"] = torch.cat(rollouts) if len(rollouts) > 1 else rollouts[0]
    return result


def _scores(td: TensorDictBase, chunk: list[int], success_key: str,
            episode_metrics: Callable[[TensorDictBase], Mapping[str, Any]] | None = None,
            ) -> list[dict[str, Any]]:
    """Score, success, length and the ``episode_metrics`` of the first episode of each env of a
    batched rollout."""
    reward = td["next", "reward"].reshape(len(chunk), -1)
    done = td["next", "done"].reshape(len(chunk), -1)
    success = td["next", success_key].reshape(len(chunk), -1) if (
        "next", success_key) in td.keys(True) else torch.zeros_like(done)
    steps = torch.arange(reward.shape[1])
    rows = []
    for i, seed in enumerate(chunk):
        # envs auto-reset after done: only the first episode counts
        first = int(steps[done[i]].min()) if done[i].any() else reward.shape[1] - 1
        rows.append({
            "seed": seed,
            "score": float(reward[i, : first + 1].max()),
            "success": bool(success[i, : first + 1].any()),
            "length": first + 1,
        })
        if episode_metrics is not None:
            extra = dict(episode_metrics(td.reshape(len(chunk), -1)[i, : first + 1]))
            clash = sorted(set(extra) & set(rows[-1]))
            if clash:
                raise ValueError(f"episode_metrics returned {clash}, which evaluate already "
                                 f"writes per seed ({sorted(rows[-1])}): rename them")
            rows[-1].update(extra)
    return rows


def protocol_summary(histories: Sequence[Sequence[float]], last: int = 10) -> dict[str, float]:
    """Max and mean-of-last-``last`` checkpoint scores, averaged over training seeds.

    ``histories[s]`` is the list of checkpoint scores (in training order) of
    training seed ``s`` — the paper reports both numbers as "max / avg".

    >>> protocol_summary([[0.1, 0.5, 0.4], [0.3, 0.2, 0.6]], last=2)
    {'max': 0.55, 'last': 0.425, 'n_seeds': 2}
    """
    if not histories or any(len(h) == 0 for h in histories):
        raise ValueError("protocol_summary needs at least one score per training seed")
    best = statistics.fmean(max(h) for h in histories)
    tail = statistics.fmean(statistics.fmean(h[-last:]) for h in histories)
    return {"max": round(best, 6), "last": round(tail, 6), "n_seeds": len(histories)}


def write_json(obj: Any, path: str | os.PathLike) -> Path:
    """Write JSON atomically (temp file in the same folder, fsynced, then renamed; mode 0644).

    Under ``torchrun`` only rank 0 writes (every rank gets the path).
    """
    path = Path(os.path.expanduser(path))
    if not distributed.is_main():
        return path
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2))
    return path
