"""A run's folder: its lock, its checkpoint's signature, resuming, and loading a trained policy.

A checkpoint (``<out_dir>/last.pt``) carries the signature of the run that wrote it: the
``task``, ``model`` and ``loss`` sections (less the inference-only keys) and the identity of
its dataset. The same command resumes from it; a checkpoint of another configuration or
dataset is refused with the keys that differ, before anything in the folder changes.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from torchrl_hdp import HDPPolicy
from torchrl_hdp._io import DirectoryBusy, DirectoryLock, atomic_path, remove_stale_tmp
from torchrl_hdp.data import Normaliser
from torchrl_hdp.data.episodes import dataset_identity
from torchrl_hdp.eval import EnvPolicy
from torchrl_hdp.objectives.ema import PowerEMA
from torchrl_hdp.train import (
    CheckpointError,
    TrainConfig,
    Trainer,
    check_signature,
    read_checkpoint,
)

__all__ = ["INFERENCE_KEYS", "SIGNATURE_SECTIONS", "load_policy", "make_trainer",
           "signature_of", "start_run"]

#: the checkpoint's configuration signature (the dataset's identity is added by make_trainer)
SIGNATURE_SECTIONS = ["task", "model", "loss"]
#: ``model`` keys that only change inference: not part of a checkpoint's signature
INFERENCE_KEYS = ("round_contacts", "guider_samples", "plan_weights", "plan_compile",
                  "guider_ddim", "actor_ddim")


def signature_of(cfg: DictConfig) -> dict[str, Any]:
    """The checkpoint signature of ``cfg``: its task, model and loss sections, without the
    inference-only keys (the dataset's identity is added by :func:`make_trainer`).

    Push-T's ``task.name`` is left out: Push-T runs written before the builder had none, and
    their checkpoints keep resuming (the other tasks always had one).

    Example:
        >>> cfg = OmegaConf.create({"task": {"name": "pusht", "T_o": 2},
        ...                         "model": {"round_contacts": True}, "loss": {},
        ...                         "train": {"seed": 0}})
        >>> signature_of(cfg)
        {'task': {'T_o': 2}, 'model': {}, 'loss': {}}
    """
    signature = OmegaConf.to_container(OmegaConf.masked_copy(cfg, SIGNATURE_SECTIONS),
                                       resolve=True)
    for key in INFERENCE_KEYS:  # how the planner is used, not what was trained
        signature.get("model", {}).pop(key, None)
    if signature.get("task", {}).get("name") == "pusht":
        signature["task"].pop("name")
    return signature


def start_run(cfg: DictConfig) -> tuple[DirectoryLock, dict[str, Any] | None]:
    """Lock ``train.out_dir`` and read its checkpoint, before any data or model is built.

    Returns the held lock and the checkpoint to resume (``None`` for a new run). Another
    live run in the same folder, a damaged ``last.pt`` or one of another configuration is a
    ``SystemExit`` naming the holder, the file or the keys that differ; nothing in the folder
    is changed then (``config.yaml`` is written by :func:`make_trainer`, once the resume is
    accepted). Stale temporary files of a killed run are removed.

    Example:
        >>> import tempfile
        >>> cfg = OmegaConf.create({"task": {}, "model": {}, "loss": {},
        ...                         "train": {"out_dir": tempfile.mkdtemp()}})
        >>> lock, state = start_run(cfg)
        >>> state is None
        True
        >>> lock.release()
    """
    out = Path(cfg.train.out_dir)
    lock = DirectoryLock(out, "output directory (train.out_dir)")
    try:
        lock.acquire()
    except DirectoryBusy as err:
        raise SystemExit(str(err)) from None
    remove_stale_tmp(out)
    path = out / Trainer.checkpoint_name
    state = None
    if path.exists():
        try:
            state = read_checkpoint(path)
            check_signature(state["config"].get("extra", {}), signature_of(cfg), dataset=False)
        except CheckpointError as err:
            lock.release()
            raise SystemExit(f"{path}: {err}") from None
    return lock, state


def make_trainer(cfg: DictConfig, loss, data, eval_fn, *,
                 state: dict[str, Any] | None = None) -> Trainer:
    """The :class:`~torchrl_hdp.train.Trainer` of ``cfg.train`` over ``data``
    (:class:`~torchrl_hdp.recipe.parts.Data`), resumed from ``state`` (:func:`start_run`).

    The signature (:func:`signature_of` plus the identity of ``data.episodes``: count, lengths,
    content digests) is the checkpoint's: one written with other values or another dataset is
    refused (``SystemExit`` naming the difference). ``train.actor_epochs``, when set, gives
    ``actor_steps = epochs x ceil(dataset steps / batch_size)`` (the paper counts the Actor's
    training in epochs). ``config.yaml`` is written (atomically) once the resume is accepted
    (under ``torchrun`` by rank 0 alone).

    Example:
        >>> trainer = make_trainer(cfg, loss, data, None)  # doctest: +SKIP
        >>> trainer.cfg.total_steps  # doctest: +SKIP
        20
    """
    signature = signature_of(cfg)
    signature["dataset"] = dataset_identity(data.episodes)
    section = OmegaConf.to_container(cfg.train, resolve=True)
    epochs = section.pop("actor_epochs", None)
    if epochs:
        n_steps = sum(ep.shape[0] for ep in data.episodes)
        section["actor_steps"] = int(epochs) * -(-n_steps // section["batch_size"])
    trainer = Trainer(loss, data.replay_buffer, TrainConfig(**section, extra=signature),
                      normaliser=data.normaliser, action_noise=data.action_noise,
                      eval_fn=eval_fn)
    try:
        resumed = trainer.maybe_resume(state)
    except CheckpointError as err:
        raise SystemExit(str(err)) from None
    if trainer.is_main:  # under torchrun, rank 0 alone speaks and writes
        if resumed:
            print(f"resumed from {Path(section['out_dir']) / Trainer.checkpoint_name} "
                  f"at step {trainer.step}")
        with atomic_path(Path(section["out_dir"]) / "config.yaml") as tmp:
            OmegaConf.save(cfg, tmp)
        sys.stdout.flush()
    return trainer


def load_policy(run_dir: str | Path) -> tuple[EnvPolicy, dict]:
    """The trained planner of a run folder (its ``config.yaml`` and ``last.pt``; EMA weights,
    env units) and its resolved config.

    A folder without those files, or whose ``config.yaml`` does not describe ``last.pt``'s
    networks, is a ``SystemExit`` naming the file.

    Example:
        >>> policy, cfg = load_policy("outputs/pusht_cpu")  # doctest: +SKIP
        >>> cfg["task"]["tau_f"]  # doctest: +SKIP
        7.5
    """
    from torchrl_hdp.recipe.parts import make_modules

    run_dir = Path(run_dir)
    for name in ("config.yaml", "last.pt"):
        if not (run_dir / name).exists():
            raise SystemExit(f"{run_dir} is not a training run: no {name} (train one with "
                             f"`python recipes/pusht.py --preset cpu`)")
    cfg = OmegaConf.load(run_dir / "config.yaml")
    try:
        state = read_checkpoint(run_dir / "last.pt")
        # config.yaml must describe the networks in last.pt (the checkpoint's own signature)
        check_signature(state["config"].get("extra", {}), signature_of(cfg), dataset=False)
    except CheckpointError as err:
        raise SystemExit(f"{run_dir / 'last.pt'}: {err}") from None
    t = cfg.task
    normaliser = Normaliser(n_fingers=t.n_fingers, contact_obs_dims=list(t.contact_obs_dims))
    normaliser.load_state_dict(state["normaliser"])
    guider, actor, _ = make_modules(cfg, int(normaliser.obs_scale.shape[-1]))
    nets = {"actor": actor, "guider": guider}
    for name, net in nets.items():
        if net is None:
            continue
        ema = PowerEMA(net)
        ema.load_state_dict(state["emas"][name])
        nets[name] = copy.deepcopy(ema.ema).eval()
    planner = HDPPolicy(nets["guider"], nets["actor"], T_a=t.T_a, n_fingers=t.n_fingers,
                        round_contacts=cfg.model.get("round_contacts", True),
                        guider_samples=cfg.model.get("guider_samples", 1),
                        plan_weights=cfg.model.get("plan_weights", "fp32"),
                        plan_compile=cfg.model.get("plan_compile", False))
    return EnvPolicy(planner, normaliser), OmegaConf.to_container(cfg, resolve=True)
