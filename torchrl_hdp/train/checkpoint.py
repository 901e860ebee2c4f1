"""Reading, writing and checking :class:`~torchrl_hdp.train.Trainer` checkpoints.

A checkpoint is a plain dict (no pickled classes of this package): written atomically
(:func:`atomic_save`), read with errors that name the file and the remedy
(:func:`read_checkpoint`), refused when its signature is another run's
(:func:`check_signature`) or its weights are NaN/inf (:func:`nonfinite_tensors`).
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torchrl_hdp import distributed
from torchrl_hdp._io import atomic_path
from torchrl_hdp.data.episodes import describe_dataset_change

__all__ = ["CheckpointError", "atomic_save", "check_signature", "nonfinite_tensors",
           "read_checkpoint"]


def atomic_save(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save`` through :func:`torchrl_hdp._io.atomic_path`: never a half-written file."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: damaged, not ours, or of another run."""


_CHECKPOINT_KEYS = ("step", "config", "loss", "emas", "optimizers", "schedulers", "rng")


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Load a :class:`Trainer` checkpoint onto the CPU, or raise :class:`CheckpointError`.

    The error names the file, what is wrong with it and what to do: a truncated or corrupt
    file, or a file that is not a torchrl_hdp checkpoint, is never reported as a bare
    ``EOFError`` / ``UnpicklingError`` / ``KeyError``.

    Example:
        >>> import tempfile, pathlib
        >>> bad = pathlib.Path(tempfile.mkdtemp()) / "last.pt"
        >>> _ = bad.write_bytes(b"PK")
        >>> try:
        ...     read_checkpoint(bad)
        ... except CheckpointError as err:
        ...     print(str(err).split(":")[0])
        cannot read the checkpoint ....../last.pt
    """
    path = Path(path)
    remedy = (f"move it away (or delete it) to start this run over, or restore a good copy "
              f"of {path.name}")
    try:
        state = torch.load(path, weights_only=False, map_location="cpu")
    except FileNotFoundError:
        raise
    except Exception as err:  # EOFError, UnpicklingError, RuntimeError (zip), ...
        raise CheckpointError(
            f"cannot read the checkpoint {path}: {type(err).__name__}: {err}. The file is "
            f"damaged or not a torch checkpoint; {remedy}"
        ) from err
    if not isinstance(state, dict):
        raise CheckpointError(f"{path} is not a torchrl_hdp checkpoint (it holds a "
                              f"{type(state).__name__}, expected a dict); {remedy}")
    missing = [k for k in _CHECKPOINT_KEYS if k not in state]
    if missing:
        raise CheckpointError(f"{path} is not a torchrl_hdp Trainer checkpoint: it lacks "
                              f"{missing} (has {sorted(state)[:10]}); {remedy}")
    return state


def nonfinite_tensors(state: Any, prefix: str = "") -> list[str]:
    """Names of the floating-point tensors in a (nested) state dict with a NaN or an inf.

    Example:
        >>> nonfinite_tensors({"a": {"w": torch.tensor([1.0, float("nan")])}, "b": torch.ones(2)})
        ['a.w']
    """
    bad: list[str] = []
    if isinstance(state, torch.Tensor):
        if state.is_floating_point() and not bool(torch.isfinite(state).all()):
            bad.append(prefix.rstrip("."))
    elif isinstance(state, dict):
        for k, v in state.items():
            bad += nonfinite_tensors(v, f"{prefix}{k}.")
    elif isinstance(state, (list, tuple)):
        for i, v in enumerate(state):
            bad += nonfinite_tensors(v, f"{prefix}{i}.")
    return bad


def check_signature(saved: dict[str, Any], current: dict[str, Any], *,
                    dataset: bool = True) -> None:
    """Raise :class:`CheckpointError` when a checkpoint's signature is not this run's.

    A signature is ``TrainConfig.extra``: the recipe puts its task, model and loss sections
    there, and the :func:`~torchrl_hdp.data.episodes.dataset_identity` of its episodes under
    ``"dataset"``. The error names the keys that differ, or what changed in the dataset.
    ``dataset=False`` compares the configuration only (a check before the data is loaded).

    Example:
        >>> check_signature({"model": {"width": 8}}, {"model": {"width": 8}})
        >>> try:
        ...     check_signature({"model": {"width": 8}}, {"model": {"width": 16}})
        ... except CheckpointError as err:
        ...     print(str(err)[:60])
        the checkpoint was written with another configuration (1 key
    """
    saved, current = dict(saved), dict(current)
    saved_ds, current_ds = saved.pop("dataset", None), current.pop("dataset", None)
    flat_saved, flat_current = _flatten(saved), _flatten(current)
    diff = sorted(k for k in set(flat_saved) | set(flat_current)
                  if flat_saved.get(k) != flat_current.get(k))
    if diff:
        shown = ", ".join(f"{k}: {flat_saved.get(k)!r} -> {flat_current.get(k)!r}"
                          for k in diff[:8])
        raise CheckpointError(
            f"the checkpoint was written with another configuration ({len(diff)} keys "
            f"differ: {shown}); use another out_dir or the same config"
        )
    if dataset and (saved_ds is not None or current_ds is not None):
        change = describe_dataset_change(saved_ds, current_ds)
        if change is not None:
            raise CheckpointError(
                f"the checkpoint was trained on another dataset: {change}; use another "
                f"out_dir, or the dataset the run started with"
            )


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _rng_state(device: torch.device) -> dict[str, Any]:
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
             "python": random.getstate()}
    if device.type == "cuda":
        # the stream the run draws from, whichever GPU index it has (restored onto the
        # resuming run's device: rank r of any job resumes the stream of the writer)
        state["device"] = torch.cuda.get_rng_state(device)
    if (torch.cuda.is_available() and torch.cuda.is_initialized()
            and distributed.world_size() == 1):  # a rank must not touch the other GPUs
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any], device: torch.device) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    cuda = state.get("cuda")
    # a run resumed on another machine keeps its CPU streams; the GPU's only where it matches
    if (cuda is not None and torch.cuda.is_available() and distributed.world_size() == 1
            and len(cuda) == torch.cuda.device_count()):
        torch.cuda.set_rng_state_all(cuda)
    if device.type == "cuda" and state.get("device") is not None:
        torch.cuda.set_rng_state(state["device"], device)
