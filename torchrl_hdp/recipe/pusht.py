"""What only Push-T needs: its demos, their check, the eval envs and the 2-D drawings.

The builder (:mod:`torchrl_hdp.recipe.parts`) calls these through the same names as
:mod:`torchrl_hdp.recipe.robosuite`'s; everything else about a run is shared.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from omegaconf import DictConfig
from torchrl.envs import EnvBase

from torchrl_hdp.data import Normaliser, load_meta
from torchrl_hdp.experts.collect import pusht_demos

__all__ = ["OBSERVATION_KEYS", "check_dataset", "describe", "load_episodes", "make_env_fn",
           "noise_bound", "visualise"]

OBSERVATION_KEYS = ("observation",)
#: the run's line on stdout: (column, eval.json key, format); ``per_seed`` counts the test seeds
TABLE = (("preset", "preset", ""), ("steps", "steps", ""), ("demos", "demos", ""),
         ("test seeds", "per_seed", ""), ("score (mean max reward)", "score", ".3f"),
         ("success", "success_rate", ".2f"))


def load_episodes(cfg: DictConfig) -> tuple[list, int, list]:
    """``(episodes, obs_dim, extra sample-time transforms)``: the scripted demos of ``data.root``
    (written where missing), checked, with contacts sensed by ``task.contact_sensing``.

    Example:
        >>> from torchrl_hdp.recipe import compose
        >>> eps, obs_dim, _ = load_episodes(compose("pusht", preset="smoke"))  # doctest: +SKIP
        >>> len(eps), obs_dim  # doctest: +SKIP
        (2, 20)
    """
    from torchrl_hdp.envs.pusht_sim import t_outline_points
    from torchrl_hdp.recipe.parts import sense_contacts

    t, d = cfg.task, cfg.data
    episodes = pusht_demos(d.root, d.n_demos, seed=d.seed, imperfect=d.imperfect,
                           max_steps=t.max_steps)
    check_dataset(episodes, d.root, cfg)
    episodes = sense_contacts(episodes, t.contact_sensing, t_outline_points(1.0),
                              radius=t.finger_radius, margin=t.contact_margin)
    return episodes, int(t.obs_dim), []


def check_dataset(episodes: list, root: str, cfg: DictConfig) -> None:
    """A dataset of another task (or other dims) is a ``SystemExit`` naming what differs.

    Example:
        >>> check_dataset([], "outputs/data/lift_ph", compose("pusht"))  # doctest: +SKIP
        Traceback (most recent call last):
        SystemExit: outputs/data/lift_ph: meta.json names task 'lift', expected 'pusht'
    """
    meta = load_meta(root)
    if meta.get("task") != "pusht":
        raise SystemExit(f"{root}: meta.json names task {meta.get('task')!r}, expected 'pusht'")
    t = cfg.task
    want = {"observation": (t.obs_dim,), "action": (t.action_dim,),
            "fingers": (t.n_fingers, 2), "in_contact": (t.n_fingers,), "object_pose": (3,)}
    for i, ep in enumerate(episodes):
        for key, shape in want.items():
            if key not in ep.keys():
                raise SystemExit(f"{root}: episode {i} has no {key!r} (keys: {sorted(ep.keys())})")
            if tuple(ep[key].shape[1:]) != shape:
                raise SystemExit(f"{root}: episode {i} {key!r} has per-step shape "
                                 f"{tuple(ep[key].shape[1:])}, the config expects {shape}")


def noise_bound(cfg: DictConfig, normaliser: Normaliser) -> float:
    """Minor action noise is clipped to half a finger radius, in normalised action units
    (eq. 431; one scale for both axes, the mean of x's and y's).

    Example:
        >>> import torch
        >>> from omegaconf import OmegaConf
        >>> n = Normaliser()
        >>> n.act_scale = torch.tensor([0.01, 0.03])
        >>> round(noise_bound(OmegaConf.create({"task": {"finger_radius": 15.0}}), n), 6)
        0.15
    """
    return 0.5 * cfg.task.finger_radius * float(normaliser.act_scale.mean())


def make_env_fn(cfg: DictConfig) -> tuple[Callable[[int], EnvBase], Any]:
    """``(seed -> PushTEnv, seeds -> BatchedPushTEnv or None)`` for evaluation.

    Example:
        >>> make_env, batched = make_env_fn(compose("pusht", preset="smoke"))  # doctest: +SKIP
        >>> make_env(100000).max_steps  # doctest: +SKIP
        16
    """
    from torchrl_hdp.envs.pusht import PushTEnv
    from torchrl_hdp.envs.pusht_batched import BatchedPushTEnv

    t, e = cfg.task, cfg.eval

    def make_env(seed: int) -> PushTEnv:
        return PushTEnv(seed=seed, max_steps=t.max_steps)

    batched = None
    if e.get("batched", True) and not e.parallel:  # one TorchRL step for all envs
        def batched(seeds: list[int]) -> BatchedPushTEnv:
            return BatchedPushTEnv(seeds, max_steps=t.max_steps)
    return make_env, batched


def describe(cfg: DictConfig) -> dict[str, Any]:
    """The run's identity fields in ``eval.json`` (Push-T's runs are named by their folder).

    Example:
        >>> describe(None)
        {}
    """
    return {}


def visualise(cfg: DictConfig, rollouts: Any, seeds: list[int], out: Path) -> list[Path]:
    """A few re-rolled test episodes: one ``rerun/eval_seed<k>.rrd`` each, and a PNG grid.

    Example:
        >>> visualise(cfg, rollouts, [100000], Path("run"))  # doctest: +SKIP
        [PosixPath('run/rerun/eval_seed100000.rrd'), PosixPath('run/rollouts.png')]
    """
    from torchrl_hdp.viz import log_pusht_rollout, plot_rollout_grid

    t = cfg.task
    paths = [log_pusht_rollout(rollouts, out / "rerun" / f"eval_seed{seed}.rrd", episode=i,
                               T_o=t.T_o, T_a=t.T_a) for i, seed in enumerate(seeds)]
    plot_rollout_grid(rollouts, out / "rollouts.png", n=len(seeds), seeds=seeds)
    return [*paths, out / "rollouts.png"]
