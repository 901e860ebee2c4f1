"""What Move-T adds to the robosuite tasks' parts: two demonstrator modes, its env, its metrics.

The builder (:mod:`torchrl_hdp.recipe.parts`) calls these through the same names as
:mod:`torchrl_hdp.recipe.robosuite`'s (whose cloud, checks and noise bound it reuses):

* demos: one folder per mode, ``<data.root>/push`` and ``<data.root>/grasp`` (``_imperfect``
  with ``data.imperfect``), generated where missing on
  :class:`~torchrl_hdp.envs.movet.MoveTEnv` (:func:`~torchrl_hdp.experts.collect.run_movet_demo`:
  the end-zone hold is in the demo); ``data.dataset=both`` reads both folders, so the push and
  grasp datasets' demos are the both dataset's;
* the stored cloud is the env's pre-built T cloud; contacts are labelled with ``final_contact``
  (``task.final_contact``: the last finger positions are the stage-2 objective contact);
* evaluation on ``MoveTEnv(action_layout="10d")`` (the Actor's 10-D Pos+6DRot+Close, the paper's
  Move-T row), scored at each episode's last step (:func:`episode_metrics`, :func:`metrics`);
* rerun files of test episodes with the target T, the end zone, the IoU and which stage each
  plan's objective contact is for (:func:`contact_stage`).
"""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase

from torchrl_hdp.data import load_dataset, load_meta
from torchrl_hdp.experts.collect import robosuite_demos
from torchrl_hdp.recipe.config import MOVET_DATASETS, point_encoder
from torchrl_hdp.recipe.robosuite import (
    OBSERVATION_KEYS,
    check_dataset,
    load_points,
    noise_bound,
    policy_inputs,
    prepare_episodes,
)
from torchrl_hdp.recipe.robosuite import describe as robosuite_describe

__all__ = ["DEFAULT_DEMOS", "FINAL_KEYS", "OBSERVATION_KEYS", "TABLE", "contact_stage",
           "episode_metrics",
           "demo_counts", "describe", "load_episodes", "make_env_fn", "metrics", "mode_root",
           "noise_bound", "visualise"]

#: the paper's dataset sizes (its Move-T table): push 128, grasp 64 (both: those 192)
DEFAULT_DEMOS = {"push": 128, "grasp": 64}
#: scored at an episode's last step, the paper's Move-T metric (``final_<key>`` per seed)
FINAL_KEYS = ("iou", "stage1_success", "success")
TABLE = (("preset", "preset", ""), ("task", "task", ""), ("dataset", "dataset", ""),
         ("steps", "steps", ""), ("demos", "demos", ""), ("test seeds", "per_seed", ""),
         ("final IoU", "final_iou", ".3f"), ("stage 1", "stage1_rate", ".2f"),
         ("stage 2", "stage2_rate", ".2f"))


def demo_counts(dataset: str, n_demos: int | None) -> dict[str, int]:
    """Demos per mode of ``data.dataset``: the paper's sizes, or ``n_demos`` split 2:1 between
    push and grasp for ``both`` (as 128:64).

    Example:
        >>> demo_counts("both", None), demo_counts("both", 2), demo_counts("grasp", 5)
        ({'push': 128, 'grasp': 64}, {'push': 1, 'grasp': 1}, {'grasp': 5})
    """
    modes = MOVET_DATASETS[dataset]
    if n_demos is None:
        return {m: DEFAULT_DEMOS[m] for m in modes}
    n = int(n_demos)
    if len(modes) == 1:
        return {modes[0]: n}
    if n < 2:
        raise SystemExit(f"data.dataset=both needs data.n_demos >= 2 (a demo of each mode), "
                         f"got {n}")
    push = min(n - 1, max(1, round(n * 2 / 3)))
    return {"push": push, "grasp": n - push}


def mode_root(cfg: DictConfig, mode: str) -> Path:
    """The folder of ``mode``'s demos: ``<data.root>/<mode>`` (``_imperfect`` appended).

    Example:
        >>> from torchrl_hdp.recipe import compose
        >>> mode_root(compose("movet", overrides=["data.imperfect=true"]), "push").as_posix()
        'outputs/data/movet/push_imperfect'
    """
    return Path(cfg.data.root) / f"{mode}{'_imperfect' if cfg.data.imperfect else ''}"


def load_episodes(cfg: DictConfig) -> tuple[list, int, list]:
    """``(episodes, obs_dim, extra sample-time transforms)``: the demos of each mode of
    ``data.dataset`` (push first), generated where missing, as
    :func:`torchrl_hdp.recipe.robosuite.load_episodes` gives them.

    Example:
        >>> eps, obs_dim, extra = load_episodes(compose("movet", preset="smoke"))  # doctest: +SKIP
        >>> len(eps), obs_dim  # doctest: +SKIP
        (2, 13)
    """
    d, m = cfg.data, cfg.model
    raw: list = []
    cloud = None
    for mode, n in demo_counts(d.dataset, d.n_demos).items():
        root = mode_root(cfg, mode)
        have = int(load_meta(root).get("n_demos", 0)) if (root / "meta.json").exists() else 0
        robosuite_demos(root, "movet", mode, max(n, have), data_seed=d.seed, workers=d.workers,
                        imperfect=bool(d.imperfect), log=print if cfg.train.progress else None)
        episodes = load_dataset(root)[:n]
        check_dataset(episodes, root, cfg)
        if point_encoder(cfg) is not None:  # enough points for the model (else: which file)
            load_points(root, n, int(m.n_points))
        cloud = load_points(root, n, None)  # the same T cloud in every folder
        raw += episodes
    return prepare_episodes(cfg, raw, cloud)


def make_env_fn(cfg: DictConfig, n_points: int | None = None) -> tuple[Any, None]:
    """``(seed -> env, None)``: ``MoveTEnv`` taking the Actor's 10-D actions, ending at stage-2
    success or a fall, with :func:`~torchrl_hdp.recipe.robosuite.policy_inputs`' transforms.

    Example:
        >>> make_env, _ = make_env_fn(compose("movet", preset="smoke"))  # doctest: +SKIP
        >>> make_env(100000).reset()["point_cloud"].shape  # doctest: +SKIP
        torch.Size([2, 64, 3])
    """
    from torchrl_hdp.envs.movet import MoveTEnv

    t, m = cfg.task, cfg.model

    def make_env(seed: int):
        return policy_inputs(cfg, MoveTEnv(
            seed=seed, action_layout="10d", point_cloud=point_encoder(cfg) is not None,
            n_points=n_points or m.n_points, max_steps=t.max_steps))

    return make_env, None


def describe(cfg: DictConfig) -> dict[str, Any]:
    """The run's identity fields in ``eval.json`` (the robosuite tasks' and ``imperfect``).

    Example:
        >>> from torchrl_hdp.recipe import compose
        >>> describe(compose("movet", "dp", overrides=["data.dataset=both"]))["dataset"]
        'both'
    """
    return {**robosuite_describe(cfg), "imperfect": bool(cfg.data.imperfect)}


def episode_metrics(episode: TensorDictBase) -> dict[str, float | bool]:
    """``final_<key>`` for each of :data:`FINAL_KEYS`: that ``("next", key)`` entry at the
    episode's last step (``evaluate``'s ``episode_metrics`` hook), a flag as a bool.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> nxt = TensorDict(iou=torch.tensor([[0.25], [0.75]]),
        ...                  stage1_success=torch.tensor([[False], [True]]),
        ...                  success=torch.tensor([[False], [False]]), batch_size=[2])
        >>> episode_metrics(TensorDict(next=nxt, batch_size=[2]))
        {'final_iou': 0.75, 'final_stage1_success': True, 'final_success': False}
    """
    last = episode[-1]
    out: dict[str, float | bool] = {}
    for key in FINAL_KEYS:
        value = last["next", key].reshape(-1)[0]
        out[f"final_{key}"] = bool(value) if value.dtype == torch.bool else float(value)
    return out


def metrics(per_seed: list[dict]) -> dict[str, float | None]:
    """Move-T's numbers from the test episodes' last steps (the paper's Move-T table):
    ``final_iou`` (mean IoU), ``stage1_rate`` (IoU > 0.8 with the T resting), ``stage2_rate``
    (also the gripper in the end zone), ``stage1_only_rate`` (stage 1 without stage 2: the
    paper's "Succ. (Stage 1)" row) and ``iou_stage2`` (mean IoU of the stage-2 episodes, ``None``
    without any).

    Example:
        >>> m = metrics([
        ...     {"final_iou": 0.9, "final_stage1_success": True, "final_success": True},
        ...     {"final_iou": 0.85, "final_stage1_success": True, "final_success": False},
        ...     {"final_iou": 0.2, "final_stage1_success": False, "final_success": False}])
        >>> m["final_iou"], m["stage1_rate"], m["stage2_rate"], m["stage1_only_rate"]
        (0.65, 0.6666666666666666, 0.3333333333333333, 0.3333333333333333)
        >>> m["iou_stage2"]
        0.9
    """
    iou = [r["final_iou"] for r in per_seed]
    s1 = [bool(r["final_stage1_success"]) for r in per_seed]
    s2 = [bool(r["final_success"]) for r in per_seed]
    won = [i for i, ok in zip(iou, s2) if ok]
    return {"final_iou": round(statistics.fmean(iou), 6),
            "stage1_rate": statistics.fmean(s1), "stage2_rate": statistics.fmean(s2),
            "stage1_only_rate": statistics.fmean(a and not b for a, b in zip(s1, s2)),
            "iou_stage2": round(statistics.fmean(won), 6) if won else None}


def contact_stage(contact: np.ndarray, n_fingers: int = 2) -> np.ndarray:
    """Which stage each objective contact ``(T, 4 F)`` is for: 2 when its flagged fingers'
    centre is over the end zone (1 cm margin: the open pads straddle the grip site), 1 when it
    is elsewhere (a contact on the T), 0 when no finger is flagged.

    Example:
        >>> from torchrl_hdp.envs.movet import END_ZONE
        >>> zone = [END_ZONE[0] - 0.03, END_ZONE[1], 0.9, END_ZONE[0] + 0.03, END_ZONE[1], 0.9]
        >>> contact_stage(np.array([zone + [1, 1], [0.0] * 6 + [1, 0], [0.0] * 8])).tolist()
        [2, 1, 0]
    """
    from torchrl_hdp.envs.movet import END_ZONE

    c = np.asarray(contact, dtype=np.float64).reshape(len(contact), -1)
    pts = c[:, : 3 * n_fingers].reshape(len(c), n_fingers, 3)
    flags = c[:, 3 * n_fingers:] > 0.5
    ex, ey, half = END_ZONE
    out = np.zeros(len(c), dtype=np.int64)
    for t in range(len(c)):
        if flags[t].any():
            x, y = pts[t][flags[t], :2].mean(0)
            inside = abs(x - ex) <= half + 0.01 and abs(y - ey) <= half + 0.01
            out[t] = 2 if inside else 1
    return out


def visualise(cfg: DictConfig, rollouts: Any, seeds: list[int], out: Path) -> list[Path]:
    """A few re-rolled test episodes in 3-D (``rerun/eval_seed<k>.rrd``), as the robosuite tasks'
    with the target T and the end zone on the table (``world/target``, ``world/end_zone``) and
    ``metrics/iou``, ``metrics/stage1_success`` and ``metrics/contact_stage`` (:func:`contact_stage`
    of the objective contact in force: stage-1 contacts on the T, the stage-2 one in the end zone).

    Example:
        >>> visualise(cfg, rollouts, [100000], Path("run"))  # doctest: +SKIP
        [PosixPath('run/rerun/eval_seed100000.rrd')]
    """
    import rerun as rr

    from torchrl_hdp.envs.movet import END_ZONE, TABLE_TOP_Z, TARGET_POSE, t_polygon
    from torchrl_hdp.viz.rerun_3d import log_robosuite_rollout

    t = cfg.task
    z = TABLE_TOP_Z + 0.001
    outline = [(x, y, z) for x, y in t_polygon(TARGET_POSE).exterior.coords]
    ex, ey, h = END_ZONE
    zone = [(ex - h, ey - h, z), (ex + h, ey - h, z), (ex + h, ey + h, z), (ex - h, ey + h, z),
            (ex - h, ey - h, z)]
    static = {"world/target": rr.LineStrips3D([outline], radii=0.002, colors=[(40, 170, 60)]),
              "world/end_zone": rr.LineStrips3D([zone], radii=0.002, colors=[(40, 90, 220)])}
    paths = []
    for i, seed in enumerate(seeds):
        ep = rollouts[i] if rollouts.ndim > 1 else rollouts
        series = {"iou": ep["next", "iou"].numpy(),
                  "stage1_success": ep["next", "stage1_success"].float().numpy()}
        if "objective_contact" in ep.keys():
            series["contact_stage"] = contact_stage(ep["objective_contact"].numpy(),
                                                    t.n_fingers)
        paths.append(log_robosuite_rollout(
            rollouts, out / "rerun" / f"eval_seed{seed}.rrd", episode=i, T_o=t.T_o, T_a=t.T_a,
            max_points=cfg.eval.rendered_points, application_id=f"torchrl_hdp_{t.name}",
            static=static, series=series))
    return paths
