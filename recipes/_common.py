"""What every recipe shares: the config (YAML + preset + overrides), the CLI, the trainer set-up.

A recipe is ``recipes/<task>.py`` + ``recipes/<task>.yaml``; the YAML holds the defaults and a
``presets`` section (``smoke``, ``cpu``, ``paper``), the command line picks a preset
(``--preset NAME`` or ``preset=NAME``) and overrides leaves (``section.key=value``). Unknown
presets, sections and keys are errors that list the valid ones.
"""

from __future__ import annotations

import argparse
import copy
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_hdp import HDPPolicy
from torchrl_hdp.data import ActionNoise, Normaliser
from torchrl_hdp.data.contacts import SENSING, distance_contacts
from torchrl_hdp.eval import EnvPolicy
from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.train import TrainConfig, Trainer

__all__ = ["load_config", "parse_cli", "make_planner", "make_trainer", "sense_contacts"]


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
    return base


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


def make_planner(
    trainer: Trainer, normaliser: Normaliser, T_a: int,
    observation_keys: tuple[str, ...] = ("observation",),
) -> EnvPolicy:
    """An env-unit policy from copies of the trainer's EMA Guider and Actor.

    Example:
        >>> make_planner.__name__
        'make_planner'
    """
    guider = trainer.ema_guider
    return EnvPolicy(HDPPolicy(copy.deepcopy(guider) if guider is not None else None,
                               copy.deepcopy(trainer.ema_actor), T_a=T_a), normaliser,
                     observation_keys=observation_keys)


def make_trainer(
    cfg: DictConfig, loss: HDPLoss, replay_buffer, normaliser: Normaliser,
    action_noise: ActionNoise | None, eval_fn: Callable[[Trainer, int], dict[str, float]] | None,
    train_section: Mapping | None = None,
) -> Trainer:
    """The :class:`~torchrl_hdp.train.Trainer` of ``cfg.train``, resumed from its ``last.pt``.

    The ``task``, ``model`` and ``loss`` sections are the checkpoint's signature: a checkpoint
    written with other values is refused (see ``Trainer.load_state_dict``).
    ``train_section`` replaces ``cfg.train`` (a recipe that resolves some entries itself).

    Example:
        >>> make_trainer.__name__
        'make_trainer'
    """
    signature = OmegaConf.to_container(OmegaConf.masked_copy(cfg, ["task", "model", "loss"]),
                                       resolve=True)
    section = (dict(train_section) if train_section is not None
               else OmegaConf.to_container(cfg.train, resolve=True))
    trainer = Trainer(loss, replay_buffer, TrainConfig(**section, extra=signature),
                      normaliser=normaliser, action_noise=action_noise, eval_fn=eval_fn)
    if trainer.maybe_resume():
        print(f"resumed from {Path(section['out_dir']) / Trainer.checkpoint_name} "
              f"at step {trainer.step}")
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
