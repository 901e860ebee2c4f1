"""What every recipe shares: the config (YAML + preset + overrides), the CLI, the trainer set-up.

A recipe is ``recipes/<task>.py`` + ``recipes/<task>.yaml``; the YAML holds the defaults and a
``presets`` section (``smoke``, ``cpu``, ``paper``), the command line picks a preset
(``--preset NAME`` or ``preset=NAME``) and overrides leaves (``section.key=value``). Unknown
presets, sections and keys are errors that list the valid ones.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, ListConfig, OmegaConf

from torchrl_hdp import HDPPolicy
from torchrl_hdp._io import DirectoryBusy, DirectoryLock, atomic_path, remove_stale_tmp
from torchrl_hdp.data import ActionNoise, Normaliser
from torchrl_hdp.data.contacts import SENSING, distance_contacts
from torchrl_hdp.data.episodes import dataset_identity
from torchrl_hdp.eval import EnvPolicy
from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.train import (
    CheckpointError,
    TrainConfig,
    Trainer,
    check_signature,
    read_checkpoint,
)

__all__ = ["load_config", "parse_cli", "make_planner", "make_trainer", "sense_contacts",
           "signature_of", "start_run", "validate_config"]

#: the checkpoint's configuration signature (the dataset's identity is added by make_trainer)
SIGNATURE_SECTIONS = ["task", "model", "loss"]

# Ranges by leaf name, checked after the types (which the YAML defaults give). A key absent
# here only has its type checked. (kind, description): "pos" > 0, "nonneg" >= 0, "unit" in
# [0, 1], "nonempty" a non-empty string, or a tuple of allowed strings.
_RANGES: dict[str, Any] = {
    **dict.fromkeys(["batch_size", "log_every", "ckpt_every", "n_seeds", "num_envs", "T_o",
                     "T_p", "T_a", "T_r", "max_steps", "n_demos", "n_res_blocks",
                     "guider_steps", "actor_steps", "actor_epochs", "n_points", "point_embed_dim",
                     "workers", "n_fingers", "contact_dim", "obs_dim", "action_dim",
                     "down_dims", "guider_hidden", "critic_hidden"], "pos"),
    **dict.fromkeys(["pretrain_steps", "eval_every", "warmup_steps",
                     "n_rendered", "periodic_seeds", "eta", "weight_decay",
                     "rendered_points", "R", "tau_l", "tau_r_deg", "tau_f", "finger_radius",
                     "contact_margin", "seed"], "nonneg"),
    **dict.fromkeys(["lr_guider", "lr_critic", "lr_actor"], "pos"),
    **dict.fromkeys(["gamma", "tau@loss", "ema_power"], "unit"),
    **dict.fromkeys(["out_dir", "root"], "nonempty"),
    "denoising": ("oneshot", "iterative"),
    "schedule": ("sequential", "joint"),
    "contact_scheme": ("phased", "nearest", "none"),
    "contact_sensing": ("collision", "distance"),
    "noise": ("official", "paper"),
}
_RANGE_TEXT = {"pos": "> 0", "nonneg": ">= 0", "unit": "in [0, 1]", "nonempty": "(non-empty)"}


def load_config(yaml_path: str | Path, preset: str, overrides: list[str]) -> DictConfig:
    """The YAML defaults, merged with a preset and ``key=value`` overrides.

    Unknown presets and unknown keys are errors (``SystemExit``) that list the valid ones.

    Example:
        >>> cfg = load_config(Path(__file__).with_name("pusht.yaml"), "smoke", ["train.seed=3"])
        >>> cfg.train.seed, cfg.data.n_demos
        (3, 2)
    """
    base = OmegaConf.load(yaml_path)
    presets = base.pop("presets")
    defaults = copy.deepcopy(base)
    if preset not in presets:
        raise SystemExit(f"unknown preset {preset!r}; valid presets: {sorted(presets)}")
    OmegaConf.set_struct(base, True)
    for layer, name in ((presets[preset], f"preset {preset!r}"),
                        (OmegaConf.from_dotlist(overrides), "the command line")):
        for key in _leaf_keys(layer):
            section, _, leaf = key.rpartition(".")
            parent = OmegaConf.select(base, section) if section else base
            if parent is None:
                raise SystemExit(f"unknown config section {section!r} in {key!r} (from {name}); "
                                 f"valid sections: {sorted(base)}")
            if not isinstance(parent, DictConfig) or leaf not in parent:
                valid = sorted(parent.keys()) if isinstance(parent, DictConfig) else sorted(base)
                raise SystemExit(f"unknown config key {key!r} (from {name}); valid keys "
                                 f"{'in ' + repr(section) if section else 'at the top'}: {valid}")
        base = OmegaConf.merge(base, layer)
    validate_config(base, defaults)
    for key in _leaf_keys(defaults):  # paths: ``~`` is the user's home, as in a shell
        value = OmegaConf.select(base, key)
        if key.rpartition(".")[2] in ("out_dir", "root") and str(value).startswith("~"):
            OmegaConf.update(base, key, os.path.expanduser(value))
    return base


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "true or false"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, ListConfig)):
        inner = _type_name(value[0]).removeprefix("an ").removeprefix("a ") if len(value) else ""
        return f"a list of {inner}s" if inner else "a list"
    return type(value).__name__


def _expected(default: Any, kind: Any) -> str:
    """``"an integer > 0"``, ``"a list of integers > 0, like [128, 256]"``, ``"one of [...]"``."""
    if isinstance(kind, tuple):
        return f"one of {list(kind)}"
    text = _type_name(default) if default is not None else ""
    if kind is not None:
        text = f"{text} {_RANGE_TEXT[kind]}".strip()
    if isinstance(default, (list, ListConfig)) and len(default):
        text += f", like {list(default)}"
    return text


def _type_ok(value: Any, default: Any) -> bool:
    if default is None or value is None:
        return True  # a nullable entry (``null`` means "derived"); the recipe checks it
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, float):
        return (isinstance(value, (int, float)) and not isinstance(value, bool)
                and math.isfinite(value))
    if isinstance(default, str):
        return isinstance(value, str)
    if isinstance(default, (list, ListConfig)):
        return isinstance(value, (list, ListConfig)) and (
            not len(default) or all(_type_ok(v, default[0]) for v in value))
    return True


def _range_ok(kind: Any, value: Any) -> bool:
    if value is None:
        return kind != "nonempty"  # null means "derived" (e.g. data.n_demos), never a path
    values = list(value) if isinstance(value, (list, ListConfig)) else [value]
    if isinstance(kind, tuple):
        return all(v in kind for v in values)
    if kind == "nonempty":
        return all(isinstance(v, str) and v.strip() != "" for v in values)
    if isinstance(value, (list, ListConfig)) and not values:
        return False
    test = {"pos": lambda v: v > 0, "nonneg": lambda v: v >= 0, "unit": lambda v: 0 <= v <= 1}
    return all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)
                             and math.isfinite(v) and test[kind](v)) for v in values)


def validate_config(cfg: DictConfig, defaults: DictConfig) -> None:
    """Check every leaf's type (the YAML default's) and range before any work starts.

    Raises ``SystemExit`` listing every bad key with its value and the expected form, e.g.
    ``train.batch_size='abc': expected an integer > 0``. Cross-key rules (the executed
    actions ``T_a`` fit in the predicted chunk) are checked too.

    Example:
        >>> d = OmegaConf.create({"train": {"batch_size": 8, "out_dir": "x"}})
        >>> validate_config(OmegaConf.create({"train": {"batch_size": 0, "out_dir": "y"}}), d)
        Traceback (most recent call last):
        ...
        SystemExit: invalid configuration (1 key): train.batch_size=0: expected an integer > 0
    """
    problems = []
    for key in _leaf_keys(defaults):
        default = OmegaConf.select(defaults, key)
        value = OmegaConf.select(cfg, key)
        section, _, leaf = key.rpartition(".")
        top = key.split(".", 1)[0]
        kind = _RANGES.get(f"{leaf}@{top}", _RANGES.get(leaf))
        if not _type_ok(value, default) or (kind is not None and not _range_ok(kind, value)):
            problems.append(f"{key}={value!r}: expected {_expected(default, kind)}")
    t = cfg.get("task")
    horizons = [t.get(k) for k in ("T_o", "T_p", "T_a")] if t is not None else []
    if horizons and all(isinstance(h, int) and not isinstance(h, bool) for h in horizons):
        if not 1 <= t.T_a <= t.T_p - t.T_o + 1:
            problems.append(f"task.T_a={t.T_a}: the executed actions must fit in the predicted "
                            f"chunk after the observed steps, expected 1 <= T_a <= "
                            f"T_p - T_o + 1 = {t.T_p - t.T_o + 1}")
    if problems:
        raise SystemExit(f"invalid configuration ({len(problems)} key"
                         f"{'s' if len(problems) > 1 else ''}): " + "; ".join(problems))


def _leaf_keys(cfg: DictConfig, prefix: str = "") -> list[str]:
    keys = []
    for k, v in cfg.items():
        path = f"{prefix}{k}"
        keys += _leaf_keys(v, path + ".") if isinstance(v, DictConfig) else [path]
    return keys


def parse_cli(
    argv: list[str] | None, doc: str | None, *, shortcuts: Mapping[str, str] | None = None,
    default_preset: str = "cpu",
) -> tuple[str, list[str]]:
    """``(preset, overrides)`` from a recipe's command line.

    ``--preset NAME`` or Hydra-style ``preset=NAME`` (the last one wins); every other argument
    must look like ``section.key=value``. ``shortcuts`` maps top-level names to config keys
    (``{"task": "task.name"}`` lets ``task=can`` stand for ``task.name=can``).

    Example:
        >>> parse_cli(["preset=smoke", "task=can", "train.seed=1"], None,
        ...           shortcuts={"task": "task.name"})
        ('smoke', ['task.name=can', 'train.seed=1'])
    """
    parser = argparse.ArgumentParser(description=doc,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default=None, help="smoke | cpu (default) | paper")
    parser.add_argument("overrides", nargs="*", help="preset=NAME and section.key=value")
    args = parser.parse_args(argv)
    presets = [o.split("=", 1)[1] for o in args.overrides if o.startswith("preset=")]
    overrides = []
    for o in args.overrides:
        if o.startswith("preset="):
            continue
        if "=" not in o:
            raise SystemExit(f"override {o!r} must look like section.key=value")
        name, value = o.split("=", 1)
        if shortcuts and name in shortcuts:
            o = f"{shortcuts[name]}={value}"
        overrides.append(o)
    return args.preset or (presets[-1] if presets else default_preset), overrides


#: ``model`` keys that only change inference: not part of a checkpoint's signature
INFERENCE_KEYS = ("round_contacts",)


def make_planner(
    trainer: Trainer, normaliser: Normaliser, T_a: int,
    observation_keys: tuple[str, ...] = ("observation",), *,
    round_contacts: bool = True, n_fingers: int | None = None,
) -> EnvPolicy:
    """An env-unit policy from copies of the trainer's EMA Guider and Actor.

    ``round_contacts`` / ``n_fingers``: the Guider→Actor hand-off of :class:`HDPPolicy`
    (``model.round_contacts``, ``task.n_fingers``).

    Example:
        >>> make_planner.__name__
        'make_planner'
    """
    guider = trainer.ema_guider
    return EnvPolicy(HDPPolicy(copy.deepcopy(guider) if guider is not None else None,
                               copy.deepcopy(trainer.ema_actor), T_a=T_a,
                               round_contacts=round_contacts, n_fingers=n_fingers), normaliser,
                     observation_keys=observation_keys)


def signature_of(cfg: DictConfig) -> dict[str, Any]:
    """The checkpoint signature of ``cfg``: its task, model and loss sections, without the
    inference-only keys (the dataset's identity is added by :func:`make_trainer`).

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"task": {"T_o": 2}, "model": {"round_contacts": True},
        ...                         "loss": {}, "train": {"seed": 0}})
        >>> signature_of(cfg)
        {'task': {'T_o': 2}, 'model': {}, 'loss': {}}
    """
    signature = OmegaConf.to_container(OmegaConf.masked_copy(cfg, SIGNATURE_SECTIONS),
                                       resolve=True)
    for key in INFERENCE_KEYS:  # how the planner is used, not what was trained
        signature.get("model", {}).pop(key, None)
    return signature


def start_run(cfg: DictConfig) -> tuple[DirectoryLock, dict[str, Any] | None]:
    """Lock ``train.out_dir`` and read its checkpoint, before any data or model is built.

    Returns the held lock and the checkpoint to resume (``None`` for a new run). Another
    live run in the same folder, a damaged ``last.pt`` or one of another configuration is a
    ``SystemExit`` naming the holder, the file or the keys that differ; nothing in the folder
    is changed then (``config.yaml`` is written by :func:`make_trainer`, once the resume is
    accepted). Stale temporary files of a killed run are removed.

    Example:
        >>> start_run.__name__
        'start_run'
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


def make_trainer(
    cfg: DictConfig, loss: HDPLoss, replay_buffer, normaliser: Normaliser,
    action_noise: ActionNoise | None, eval_fn: Callable[[Trainer, int], dict[str, float]] | None,
    train_section: Mapping | None = None, *, episodes: list | None = None,
    state: dict[str, Any] | None = None,
) -> Trainer:
    """The :class:`~torchrl_hdp.train.Trainer` of ``cfg.train``, resumed from its ``last.pt``.

    The ``task``, ``model`` and ``loss`` sections, and the identity of ``episodes`` (count,
    lengths, content digests), are the checkpoint's signature: a checkpoint written with other
    values or another dataset is refused (``SystemExit`` naming the difference; see
    ``Trainer.load_state_dict``); the inference-only ``model`` keys (``INFERENCE_KEYS``) are
    left out of it. ``state`` is the checkpoint :func:`start_run` read.
    ``config.yaml`` is written (atomically) only once the resume is accepted.
    ``train_section`` replaces ``cfg.train`` (a recipe that resolves some entries itself).

    Example:
        >>> make_trainer.__name__
        'make_trainer'
    """
    signature = signature_of(cfg)
    if episodes is not None:
        signature["dataset"] = dataset_identity(episodes)
    section = (dict(train_section) if train_section is not None
               else OmegaConf.to_container(cfg.train, resolve=True))
    trainer = Trainer(loss, replay_buffer, TrainConfig(**section, extra=signature),
                      normaliser=normaliser, action_noise=action_noise, eval_fn=eval_fn)
    try:
        resumed = trainer.maybe_resume(state)
    except CheckpointError as err:
        raise SystemExit(str(err)) from None
    if resumed:
        print(f"resumed from {Path(section['out_dir']) / Trainer.checkpoint_name} "
              f"at step {trainer.step}")
    with atomic_path(Path(section["out_dir"]) / "config.yaml") as tmp:
        OmegaConf.save(cfg, tmp)
    sys.stdout.flush()
    return trainer


def sense_contacts(
    episodes: list, sensing: str, object_points, *, radius: float, margin: float,
    quat_order: str = "xyzw",
) -> list:
    """The episodes with ``in_contact`` by ``task.contact_sensing`` (``collision`` | ``distance``).

    ``collision`` keeps the simulator's flags; ``distance`` replaces them with the authors' rule
    (:func:`~torchrl_hdp.data.contacts.distance_contacts`: within ``radius + margin`` of the
    object's points). ``object_points`` is ``(M, D)``, or one cloud per episode ``(E, M, D)``.
    The files on disk are not touched.

    Example:
        >>> from tensordict import TensorDict
        >>> ep = TensorDict(fingers=torch.tensor([[[3.0, 0.0]]]), object_pose=torch.zeros(1, 3),
        ...                 in_contact=torch.zeros(1, 1, dtype=torch.bool), batch_size=[1])
        >>> out = sense_contacts([ep], "distance", np.array([[1.0, 0.0]]), radius=1.5, margin=0.6)
        >>> out[0]["in_contact"].tolist()
        [[True]]
    """
    if sensing not in SENSING:
        raise SystemExit(f"task.contact_sensing must be one of {SENSING}, got {sensing!r}")
    if sensing == "collision":
        return episodes
    points = np.asarray(object_points)
    out = []
    for k, ep in enumerate(episodes):
        cloud = points[k] if points.ndim == 3 else points
        flags = distance_contacts(ep["fingers"].numpy(), ep["object_pose"].numpy(), cloud,
                                  radius=radius, margin=margin, quat_order=quat_order)
        # a new td: the episode may be a view of the dataset's memmap files
        out.append(ep.exclude("in_contact").set("in_contact", torch.from_numpy(flags)))
    return out
