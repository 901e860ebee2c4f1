"""Visualisation: rerun recordings (``.rrd``) of rollouts and training curves, and PNG plots.

* :func:`log_pusht_rollout` / :func:`log_training_curves` (:mod:`.rerun_log`): rerun files
  (rerun-sdk, imported on first use); :func:`log_robosuite_rollout` (:mod:`.rerun_3d`): the
  robosuite tasks in 3-D;
* :func:`plot_training_curves` / :func:`plot_rollout_grid` (:mod:`.plots`): PNGs
  (matplotlib, imported on first use);

Rollouts to draw come from :func:`torchrl_hdp.eval.evaluate` (``return_rollouts=True``): the
receding-horizon executor (:class:`~torchrl_hdp.modules.policy.ChunkExecutor`) writes the plan in
force and the contacts on every step.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "ENTITY_PATHS",
    "log_pusht_rollout",
    "log_robosuite_rollout",
    "log_training_curves",
    "plot_rollout_grid",
    "plot_training_curves",
]


_LAZY = {
    "ENTITY_PATHS": "rerun_log",
    "log_pusht_rollout": "rerun_log",
    "log_robosuite_rollout": "rerun_3d",
    "log_training_curves": "rerun_log",
    "plot_rollout_grid": "plots",
    "plot_training_curves": "plots",
}


def __getattr__(name: str) -> Any:
    # rerun-sdk and matplotlib are optional extras: import them only when used
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
