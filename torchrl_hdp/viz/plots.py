"""PNG plots of a run: training curves and a grid of evaluated Push-T rollouts (matplotlib, Agg).

Figures are built with :class:`matplotlib.figure.Figure` and the Agg canvas directly (no
``pyplot`` state, no display, safe from threads); PNGs are written atomically (temp file, then
rename). Both functions return the figure so callers (and tests) can inspect it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon
from tensordict import TensorDictBase

from ..distributed import is_main
from ._io import atomic_path, episode_length, plan_steps, read_scalar_csvs, to_numpy
from ._pusht import AGENT_RADIUS, GOAL_POSE, WORKSPACE, contact_points, default_block_polygons

__all__ = ["plot_rollout_grid", "plot_training_curves"]


def _save_png(fig: Figure, png_path: str | os.PathLike, dpi: float) -> None:
    if not is_main():  # under torchrun, rank 0 alone writes files
        return
    FigureCanvasAgg(fig)
    with atomic_path(png_path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)


def _wants_log(values: np.ndarray) -> bool:
    v = values[np.isfinite(values)]
    return bool(v.size > 1 and (v > 0).all() and v.max() / v.min() > 20.0)


def plot_training_curves(
    csv_dir: str | os.PathLike,
    png_path: str | os.PathLike,
    *,
    ncols: int = 3,
    panel_size: tuple[float, float] = (4.0, 2.8),
    dpi: float = 100.0,
    smooth: int | None = None,
) -> Figure:
    """One subplot per scalar of a run (every CSV of a TorchRL ``CSVLogger``), saved as a PNG.

    ``csv_dir`` is the run's ``logs/hdp/scalars`` folder or any folder above it (read by
    :func:`~torchrl_hdp.viz._io.read_scalar_csvs`). A curve whose values are all positive and
    span more than a factor of 20 (losses, typically) gets a log y-axis. Noisy curves with many
    points also show a moving average (window ``smooth``, default ~2 % of the points).
    The figure is ``ncols`` panels wide, ``panel_size`` inches each, at ``dpi``.
    Raises ``FileNotFoundError`` when no CSV is found.

    Example:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (d / "loss_actor.csv").write_text("".join(f"{i},{1/(i+1)}\\n" for i in range(50)))
        >>> _ = (d / "eval").mkdir(); _ = (d / "eval" / "score.csv").write_text("0,0.1\\n49,0.6\\n")
        >>> fig = plot_training_curves(d, d / "curves.png")
        >>> [ax.get_title() for ax in fig.axes], fig.axes[0].get_yscale()
        (['eval/score', 'loss_actor'], 'linear')
    """
    curves = read_scalar_csvs(csv_dir)
    if not curves:
        raise FileNotFoundError(f"no scalar CSV under {csv_dir}")
    n = len(curves)
    ncols = max(1, min(ncols, n))
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(panel_size[0] * ncols, panel_size[1] * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax in axes.flat[n:]:
        fig.delaxes(ax)
    for ax, (name, (steps, values)) in zip(axes.flat, curves.items()):
        ax.plot(steps, values, lw=0.8, alpha=0.45 if len(values) > 50 else 1.0,
                marker="o" if len(values) <= 20 else None, ms=3)
        if len(values) > 50:
            w = smooth or max(2, len(values) // 50)
            kernel = np.ones(w) / w
            ax.plot(steps[w - 1:], np.convolve(values, kernel, mode="valid"), lw=1.4)
        if _wants_log(values):
            ax.set_yscale("log")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("step", fontsize=8)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    _save_png(fig, png_path, dpi)
    return fig


def _as_episodes(rollouts: TensorDictBase | Sequence[TensorDictBase]) -> list[TensorDictBase]:
    if isinstance(rollouts, TensorDictBase):
        if rollouts.batch_dims == 1:
            return [rollouts]
        if rollouts.batch_dims == 2:
            return list(rollouts.unbind(0))
        raise ValueError(f"expected rollouts of shape [n_envs, T] or [T], got {rollouts.shape}")
    out: list[TensorDictBase] = []
    for r in rollouts:
        out.extend(_as_episodes(r))
    return out


def _episode_summary(ep: TensorDictBase) -> dict[str, Any]:
    """First episode of one env's rollout (up to its first done): trail, poses, score."""
    T = episode_length(ep)
    keys = ep.keys(True)
    agent = to_numpy(ep.get("agent_pos")[:T].reshape(T, 2))
    block = to_numpy(ep.get("block_pose")[:T].reshape(T, 3))
    if ("next", "agent_pos") in keys:
        last = to_numpy(ep.get(("next", "agent_pos"))[T - 1].reshape(1, 2))
        agent = np.concatenate([agent, last])
        block_end = to_numpy(ep.get(("next", "block_pose"))[T - 1].reshape(3))
    else:
        block_end = block[-1]
    score = float(ep.get(("next", "reward"))[:T].max()) if ("next", "reward") in keys else None
    contacts = np.zeros((0, 2), dtype=np.float32)
    if "objective_contact" in keys:
        oc = to_numpy(ep.get("objective_contact")[:T])
        pts = [contact_points(oc[t]) for t in np.flatnonzero(plan_steps(ep, T))]
        if pts:
            contacts = np.concatenate(pts)
    return {"agent": agent, "block_start": block[0], "block_end": block_end,
            "score": score, "contacts": contacts, "length": T}


def plot_rollout_grid(
    rollouts: TensorDictBase | Sequence[TensorDictBase],
    png_path: str | os.PathLike,
    n: int = 4,
    *,
    ncols: int | None = None,
    seeds: Sequence[int] | None = None,
    block_polygons_fn: Callable[[Sequence[float]], Sequence[Any]] | None = None,
    goal_pose: Sequence[float] = GOAL_POSE,
    panel_size: float = 3.0,
    dpi: float = 100.0,
) -> Figure:
    """A grid of the first ``n`` episodes of Push-T rollouts, saved as a PNG.

    Each panel (world pixels, y down as the env renders): the goal T's outline (green, dashed),
    the block at the start (faint) and at the end (solid), the agent's trail (blue, start
    circle hollow, end filled), the objective contacts of every plan (orange crosses; present
    when the rollout was made with ``policy.multistep()``, e.g. ``evaluate(...,
    return_rollouts=True)``),
    and the episode's score (max reward up to its first ``done``) in the title.

    Args:
        rollouts: an ``env.rollout`` TensorDict ``[n_envs, T]`` (or ``[T]``), or a list of them.
        png_path: the PNG to write (atomically).
        n: how many episodes to draw (fewer if fewer are given).
        ncols: panels per row (default ``min(n, 4)``).
        seeds: labels for the titles (default the episode index).
        block_polygons_fn: ``pose -> [polygon (K, 2), ...]`` (default Push-T's T).
        panel_size, dpi: each panel is ``panel_size`` inches square, at ``dpi``.

    Example:
        >>> import tempfile, pathlib
        >>> from torchrl.envs import SerialEnv
        >>> from torchrl_hdp.envs.pusht import PushTEnv
        >>> td = SerialEnv(2, [lambda: PushTEnv(seed=0), lambda: PushTEnv(seed=1)]).rollout(5)
        >>> fig = plot_rollout_grid(td, pathlib.Path(tempfile.mkdtemp()) / "grid.png", n=2)
        >>> len(fig.axes), fig.axes[0].get_title().startswith("episode 0")
        (2, True)
    """
    polys = block_polygons_fn or default_block_polygons
    episodes = _as_episodes(rollouts)[: max(1, n)]
    if not episodes:
        raise ValueError("plot_rollout_grid needs at least one rollout")
    k = len(episodes)
    ncols = max(1, min(ncols or min(k, 4), k))
    nrows = math.ceil(k / ncols)
    fig = Figure(figsize=(panel_size * ncols, panel_size * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax in axes.flat[k:]:
        fig.delaxes(ax)
    goal = [np.asarray(p) for p in polys(goal_pose)]
    for i, (ax, ep) in enumerate(zip(axes.flat, episodes)):
        s = _episode_summary(ep)
        for p in goal:
            ax.add_patch(Polygon(p, closed=True, fill=False, ec="tab:green", ls="--", lw=1.2))
        for p in polys(s["block_start"].tolist()):
            ax.add_patch(Polygon(np.asarray(p), closed=True, fc="slategray", alpha=0.2, lw=0))
        for p in polys(s["block_end"].tolist()):
            ax.add_patch(Polygon(np.asarray(p), closed=True, fc="slategray", alpha=0.75,
                                 ec="black", lw=0.6))
        a = s["agent"]
        ax.plot(a[:, 0], a[:, 1], color="royalblue", lw=1.0, alpha=0.8)
        ax.add_patch(Circle(a[0], AGENT_RADIUS, fill=False, ec="royalblue", lw=1.0))
        ax.add_patch(Circle(a[-1], AGENT_RADIUS, fc="royalblue", alpha=0.9))
        c = s["contacts"]
        if len(c):
            ax.scatter(c[:, 0], c[:, 1], marker="x", s=28, c="darkorange", lw=1.5, zorder=5)
        label = seeds[i] if seeds is not None and i < len(seeds) else i
        score = "n/a" if s["score"] is None else f"{s['score']:.2f}"
        ax.set_title(f"episode {label} · score {score} · {s['length']} steps", fontsize=8)
        ax.set_xlim(0, WORKSPACE)
        ax.set_ylim(WORKSPACE, 0)  # y down, as the env renders
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    _save_png(fig, png_path, dpi)
    return fig
