"""Visualisation: rerun recordings (``.rrd``) of rollouts and training curves, and PNG plots.

* :func:`log_pusht_rollout` / :func:`log_training_curves` (:mod:`.rerun_log`): rerun files
  (rerun-sdk, imported on first use); :func:`log_robosuite_rollout` (:mod:`.rerun_3d`): the
  robosuite tasks in 3-D;
* :func:`plot_training_curves` / :func:`plot_rollout_grid` (:mod:`.plots`): PNGs
  (matplotlib, imported on first use);
* :class:`PlanRecorder` / :func:`collect_rollouts` (:mod:`.plan_recorder`): rollouts that keep
  the planner's predicted chunk and contacts, which TorchRL's ``MultiStepActorWrapper`` drops.
"""

from __future__ import annotations

from typing import Any

from .plan_recorder import PlanRecorder, collect_rollouts

__all__ = [
    "ENTITY_PATHS",
    "PlanRecorder",
    "collect_rollouts",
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
