"""Small helpers shared by the rerun loggers and the plots: atomic writes, scalar CSVs and the
reading of a rollout (its scored length, the steps where a plan was made); Push-T's scene is
:mod:`torchrl_hdp.viz._pusht`'s."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase

from .._io import atomic_path

__all__ = ["atomic_path", "episode_length", "plan_steps", "read_scalar_csvs", "to_numpy"]


def to_numpy(x: torch.Tensor) -> np.ndarray:
    """``x`` detached, on the CPU, as a float32 array.

    Example:
        >>> to_numpy(torch.tensor([1, 2])).dtype
        dtype('float32')
    """
    return x.detach().cpu().to(torch.float32).numpy()


def episode_length(ep: TensorDictBase, stop_at_done: bool = True) -> int:
    """Steps of one env's rollout ``[T]`` up to and including its first ``("next", "done")``
    (the episode that is scored: envs auto-reset after it); ``T`` without one or when not
    ``stop_at_done``.

    Example:
        >>> from tensordict import TensorDict
        >>> done = torch.tensor([[False], [False], [True], [False]])
        >>> episode_length(TensorDict({("next", "done"): done}, [4]))
        3
    """
    T = ep.shape[0]
    if stop_at_done and ("next", "done") in ep.keys(True):
        done = ep.get(("next", "done")).reshape(T)
        if done.any():
            return int(done.nonzero()[0]) + 1
    return T


def plan_steps(ep: TensorDictBase, T: int, T_a: int = 1) -> np.ndarray:
    """Boolean ``(T,)``: the steps of a rollout where a fresh plan was made.

    The ``replanned`` flag written by :class:`~torchrl_hdp.modules.policy.ChunkExecutor`, else
    ``counter == 1``, else every ``T_a`` steps (every step by default).

    Example:
        >>> from tensordict import TensorDict
        >>> ep = TensorDict(counter=torch.tensor([[1], [2], [1], [2]]), batch_size=[4])
        >>> plan_steps(ep, 4).tolist()
        [True, False, True, False]
    """
    keys = ep.keys(True)
    if "replanned" in keys:
        return ep.get("replanned").reshape(-1)[:T].cpu().numpy().astype(bool)
    if "counter" in keys:
        return (ep.get("counter").reshape(-1)[:T] == 1).cpu().numpy()
    return (np.arange(T) % max(1, T_a)) == 0


def read_scalar_csvs(csv_dir: str | os.PathLike) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Read every scalar CSV of a run: ``{name: (steps int64, values float64)}``, sorted by name.

    ``csv_dir`` is a TorchRL ``CSVLogger`` scalars folder (``<out>/logs/hdp/scalars``) or any
    folder above it; files are found recursively, and a name is the file's path relative to the
    ``scalars`` folder (or to ``csv_dir``) without ``.csv`` — ``eval/score.csv`` gives
    ``"eval/score"``. Lines are ``step,value`` (a non-numeric header line is skipped). A step
    logged twice (a resumed run re-logs the steps after its last checkpoint) keeps its last
    value; steps come out sorted.

    Example:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (d / "loss_actor.csv").write_text("0,1.0\\n1,0.5\\n1,0.4\\n")
        >>> steps, values = read_scalar_csvs(d)["loss_actor"]
        >>> steps.tolist(), values.tolist()
        ([0, 1], [1.0, 0.4])
    """
    root = Path(csv_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"no scalar CSV folder at {root}")
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for f in sorted(root.rglob("*.csv")):
        rel = f.relative_to(root)
        parts = rel.parts
        if "scalars" in parts[:-1]:
            last = max(i for i, p in enumerate(parts[:-1]) if p == "scalars")
            rel = Path(*parts[last + 1:])
        name = rel.with_suffix("").as_posix()
        by_step: dict[int, float] = {}
        for line in f.read_text().splitlines():
            fields = line.strip().split(",")
            if len(fields) < 2:
                continue
            try:
                step, value = int(float(fields[0])), float(fields[1])
            except ValueError:
                continue  # header or a torn last line
            by_step[step] = value
        if not by_step:
            continue
        steps = np.array(sorted(by_step), dtype=np.int64)
        out[name] = (steps, np.array([by_step[s] for s in steps.tolist()], dtype=np.float64))
    return dict(sorted(out.items()))
