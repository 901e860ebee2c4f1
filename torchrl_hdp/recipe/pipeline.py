"""One training run, end to end, for any task: :func:`run` and the recipes' :func:`main`."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import torch
from omegaconf import DictConfig

from torchrl_hdp import distributed
from torchrl_hdp.eval import test_seeds, write_json
from torchrl_hdp.recipe.checkpoint import make_trainer, start_run
from torchrl_hdp.recipe.config import TASKS, compose, parse_cli
from torchrl_hdp.recipe.parts import family, make_data, make_eval, make_loss, visualise

__all__ = ["main", "run", "table"]


def run(cfg: DictConfig, preset: str = "", state: dict | None = None) -> dict:
    """Train (or resume from ``state``, the checkpoint :func:`start_run` read) and evaluate.

    1. demos (generated where missing) -> normaliser, replay buffer of HDP tuples;
    2. Guider + Critic, then the Actor against the frozen Critic (``train.schedule``), with EMA
       weights, checkpoints and csv logs in ``train.out_dir``;
    3. the final evaluation on ``eval.n_seeds`` test seeds -> ``<out_dir>/eval.json``;
    4. training curves and ``eval.n_rendered`` re-rolled test episodes (PNG, rerun ``.rrd``).

    Returns ``eval.json``'s content. The caller holds ``train.out_dir``'s lock (:func:`main`).

    Example:
        >>> from torchrl_hdp.recipe import compose, start_run
        >>> cfg = compose("pusht", "dp", "smoke", ["train.out_dir=/tmp/dp_smoke"])
        >>> lock, state = start_run(cfg)  # doctest: +SKIP
        >>> run(cfg, "smoke", state)["steps"]  # doctest: +SKIP
        20
    """
    out = Path(cfg.train.out_dir)
    torch.manual_seed(cfg.train.seed)
    t0 = time.perf_counter()
    data = make_data(cfg)
    loss = make_loss(cfg, data.obs_dim)
    evaluation = make_eval(cfg, data.normaliser)
    trainer = make_trainer(cfg, loss, data, evaluation.periodic, state=state)
    trainer.fit()
    train_time = time.perf_counter() - t0

    t1 = time.perf_counter()
    final = evaluation.run(trainer, test_seeds(cfg.eval.n_seeds))
    fam = family(cfg)
    result = {
        "preset": preset, **fam.describe(cfg), "steps": trainer.step,
        "demos": len(data.episodes), "train_seconds": round(train_time, 1),
        "eval_seconds": round(time.perf_counter() - t1, 1),
        "success_rate": final["success_rate"], "score": final["score"],
        **(fam.metrics(final["per_seed"]) if hasattr(fam, "metrics") else {}),
        "periodic": trainer.eval_history, "per_seed": final["per_seed"],
    }
    write_json(result, out / "eval.json")
    visualise(cfg, trainer, evaluation, out)
    return result


def table(result: dict, columns: Sequence[tuple[str, str, str]]) -> str:
    """A markdown table of ``eval.json``'s numbers: one ``(column, key, format)`` per column
    (``per_seed`` is shown as its length, the number of test seeds).

    Example:
        >>> print(table({"preset": "smoke", "per_seed": [{}, {}], "score": 0.1234},
        ...             [("preset", "preset", ""), ("test seeds", "per_seed", ""),
        ...              ("score", "score", ".3f")]))
        | preset | test seeds | score |
        |---|---|---|
        | smoke | 2 | 0.123 |
    """
    cells = [format(len(result[k]) if k == "per_seed" else result[k], f) for _, k, f in columns]
    return (f"| {' | '.join(c for c, _, _ in columns)} |\n|{'---|' * len(columns)}\n"
            f"| {' | '.join(cells)} |")


def main(argv: Sequence[str] | None = None, *, task: str, tasks: Sequence[str] = TASKS,
         doc: str | None = None) -> dict:
    """A recipe's command line -> the run -> ``eval.json``'s content (and a table on stdout,
    printed by rank 0 alone under ``torchrun``).

    ``argv`` as :func:`~torchrl_hdp.recipe.config.parse_cli` reads it (``task`` when it names
    none; ``tasks`` the ones the recipe runs). ``train.out_dir`` is locked for the run, and a
    checkpoint there of another configuration is refused before any data or model is built.

    Example:
        >>> result = main(["preset=smoke"], task="pusht")  # doctest: +SKIP
        >>> result["steps"], len(result["per_seed"])  # doctest: +SKIP
        (20, 50)
    """
    task, method, preset, overrides = parse_cli(argv, doc, task=task, tasks=tasks)
    cfg = compose(task, method, preset, overrides)
    lock, state = start_run(cfg)  # refuses a busy folder or another run's checkpoint up front
    try:
        result = run(cfg, preset, state)
    finally:
        lock.release()
    out = Path(cfg.train.out_dir)
    if distributed.is_main():  # under torchrun: once, not once per rank
        print(f"\n{table(result, family(cfg).TABLE)}\nresults: {out / 'eval.json'}; "
              f"logs: {out / 'logs'}; rollouts: {out / 'rerun'}")
    return result
