"""A run's configuration: composed from YAML files by method, task and preset, then checked.

``configs/`` (package data) holds one file per choice, the way Diffusion Policy's Hydra configs
and TorchRL's sota-implementations are laid out::

    base.yaml                   what every task shares
    task/<task>.yaml            pusht | lift | can | square | tilt | movet (``defaults:`` names the
                                shared files it builds on: task/_robomimic, task/_robosuite)
    method/<method>.yaml        hdp | dp (Diffusion Policy: no Guider, no Critic)
    preset/<preset>.yaml        smoke | cpu | cpu_long | paper, the part every task shares ...
    preset/<preset>/<name>.yaml ... and the part of one task (or of a file its task builds on)

:func:`compose` merges them in that order, then the command line's ``section.key=value``
overrides. Every value lives in one file; an unknown method, task, preset, section or key is
an error (``SystemExit``) that lists the valid ones, and :func:`validate_config` checks every
leaf's type and range before any work starts. OmegaConf alone does this (no Hydra): the
composition is a dozen lines, there is no global state, and the errors are ours.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from torchrl_hdp.train.config import COMPILE_MODES

__all__ = ["CONFIG_DIR", "DATASETS", "METHODS", "MOVET_DATASETS", "PRESETS", "TASKS", "compose",
           "parse_cli", "point_encoder", "validate_config"]

CONFIG_DIR = Path(__file__).resolve().with_name("configs")
TASKS = ("pusht", "lift", "can", "square", "tilt", "movet")
METHODS = ("hdp", "dp")
PRESETS = ("cpu", "cpu_long", "paper", "smoke")
#: ``data.dataset`` of the robosuite tasks -> the demonstrator's mode
DATASETS = {"ph": "proficient", "mh": "multi_human"}
#: Move-T's ``data.dataset`` -> the demonstrator modes it holds (each demo one mode; the paper's
#: push 128, grasp 64 and both = those 192 together)
MOVET_DATASETS = {"push": ("push",), "grasp": ("grasp",), "both": ("push", "grasp")}
#: the paper's name for the standard PointNet with BatchNorm
ENCODER_ALIASES = {"pointnet_bn": "pointnet"}
#: command-line names that stand for a config key (``dataset=mh`` is ``data.dataset=mh``)
SHORTCUTS = {"dataset": "data.dataset"}

# Ranges by leaf name, checked after the types (which the composed defaults give). A key absent
# here only has its type checked. "pos" > 0, "nonneg" >= 0, "unit" in [0, 1], "nonempty" a
# non-empty string, or a tuple of allowed strings; ``leaf@section`` narrows a name to a section.
_RANGES: dict[str, Any] = {
    **dict.fromkeys(["batch_size", "log_every", "ckpt_every", "n_seeds", "num_envs", "T_o",
                     "T_p", "T_a", "T_r", "max_steps", "n_demos", "n_res_blocks",
                     "guider_steps", "guider_samples", "actor_steps", "guider_ddim", "actor_ddim",
                     "actor_epochs", "n_points",
                     "point_embed_dim", "workers", "n_fingers", "contact_dim", "obs_dim",
                     "action_dim", "down_dims", "guider_hidden", "critic_hidden"], "pos"),
    **dict.fromkeys(["pretrain_steps", "eval_every", "warmup_steps",
                     "n_rendered", "periodic_seeds", "eta", "weight_decay",
                     "rendered_points", "R", "tau_l", "tau_r_deg", "tau_f", "finger_radius",
                     "contact_margin", "seed"], "nonneg"),
    **dict.fromkeys(["lr_guider", "lr_critic", "lr_actor"], "pos"),
    **dict.fromkeys(["gamma", "tau@loss", "ema_power"], "unit"),
    **dict.fromkeys(["out_dir", "root"], "nonempty"),
    "denoising": ("oneshot", "iterative"),
    "plan_weights": ("fp32", "fp16", "int8"),
    "schedule": ("sequential", "joint"),
    "contact_scheme": ("phased", "nearest", "none"),
    "contact_sensing": ("collision", "distance"),
    "noise": ("official", "paper"),
    "compile@train": (False, True, *COMPILE_MODES),
}
_RANGE_TEXT = {"pos": "> 0", "nonneg": ">= 0", "unit": "in [0, 1]", "nonempty": "(non-empty)"}


def _load(name: str, chain: list[str]) -> DictConfig:
    """``configs/<name>.yaml`` over the files its ``defaults`` list names; ``chain`` collects
    the names loaded (most general first): the keys of the preset's per-task files."""
    cfg = OmegaConf.load(CONFIG_DIR / f"{name}.yaml")
    parents = cfg.pop("defaults", [])
    out = OmegaConf.create()
    for parent in parents:
        out = OmegaConf.merge(out, _load(str(parent), chain))
    chain.append(name.rpartition("/")[2])
    return OmegaConf.merge(out, cfg)


def compose(task: str, method: str = "hdp", preset: str = "cpu",
            overrides: Sequence[str] = ()) -> DictConfig:
    """The configuration of ``task`` trained by ``method`` at ``preset``, with ``overrides``.

    Raises ``SystemExit`` for an unknown choice (listing the valid ones), an override of a key
    the task does not have (listing the valid keys), or a bad value (:func:`validate_config`).

    Example:
        >>> cfg = compose("pusht", "dp", "smoke", ["train.seed=3"])
        >>> cfg.train.seed, cfg.data.n_demos, cfg.model.use_guider, cfg.loss.eta
        (3, 2, False, 0)
        >>> compose("square", preset="smoke").data.root
        'outputs/data/smoke_square_ph'
    """
    for kind, value, valid in (("task", task, TASKS), ("method", method, METHODS),
                               ("preset", preset, PRESETS)):
        if value not in valid:
            raise SystemExit(f"unknown {kind} {value!r}; valid {kind}s: {list(valid)}")
    chain: list[str] = []
    cfg = OmegaConf.merge(OmegaConf.load(CONFIG_DIR / "base.yaml"), _load(f"task/{task}", chain))
    defaults = cfg.copy()  # the schema: types and keys every later layer must keep to
    layers = [(OmegaConf.load(CONFIG_DIR / "method" / f"{method}.yaml"), f"method {method!r}"),
              (OmegaConf.load(CONFIG_DIR / "preset" / f"{preset}.yaml"), f"preset {preset!r}")]
    for name in chain:
        path = CONFIG_DIR / "preset" / preset / f"{name}.yaml"
        if path.exists():
            layers.append((OmegaConf.load(path), f"preset {preset!r} ({path.name})"))
    dotlist = list(overrides)
    for item in dotlist:
        if item.split("=", 1)[0] == "task.name":
            raise SystemExit(f"task.name is chosen with task=NAME (valid tasks: {list(TASKS)}), "
                             f"not overridden ({item!r})")
    layers.append((OmegaConf.from_dotlist(dotlist), "the command line"))
    OmegaConf.set_struct(cfg, True)
    for layer, source in layers:
        for key in _leaf_keys(layer):
            section, _, leaf = key.rpartition(".")
            parent = OmegaConf.select(cfg, section) if section else cfg
            if parent is None:
                raise SystemExit(f"unknown config section {section!r} in {key!r} (from {source}); "
                                 f"valid sections: {sorted(cfg)}")
            if not isinstance(parent, DictConfig) or leaf not in parent:
                valid = sorted(parent.keys()) if isinstance(parent, DictConfig) else sorted(cfg)
                raise SystemExit(f"unknown config key {key!r} (from {source}); valid keys "
                                 f"{'in ' + repr(section) if section else 'at the top'}: {valid}")
        cfg = OmegaConf.merge(cfg, layer)
    validate_config(cfg, defaults)
    for key in _leaf_keys(defaults):  # paths: ``~`` is the user's home, as in a shell
        value = OmegaConf.select(cfg, key)
        if key.rpartition(".")[2] in ("out_dir", "root") and str(value).startswith("~"):
            OmegaConf.update(cfg, key, os.path.expanduser(value))
    return cfg


def parse_cli(argv: Sequence[str] | None, doc: str | None = None, *, task: str,
              tasks: Sequence[str] = TASKS) -> tuple[str, str, str, list[str]]:
    """``(task, method, preset, overrides)`` from a recipe's command line.

    ``task=NAME`` (one of ``tasks``; ``task`` when absent), ``method=hdp|dp`` (default hdp),
    ``--preset NAME`` or ``preset=NAME`` (default cpu); the last one given wins. Every other
    argument must look like ``section.key=value`` (``dataset=mh`` stands for
    ``data.dataset=mh``).

    Example:
        >>> parse_cli(["preset=smoke", "task=can", "method=dp", "dataset=mh"], task="lift")
        ('can', 'dp', 'smoke', ['data.dataset=mh'])
    """
    parser = argparse.ArgumentParser(description=doc,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default=None, help="smoke | cpu (default) | cpu_long | paper")
    parser.add_argument("overrides", nargs="*",
                        help="task=NAME, method=hdp|dp, preset=NAME and section.key=value")
    args = parser.parse_args(argv)
    chosen = {"task": task, "method": "hdp", "preset": "cpu"}
    overrides = []
    for item in args.overrides:
        if "=" not in item:
            raise SystemExit(f"override {item!r} must look like section.key=value")
        name, value = item.split("=", 1)
        if name in chosen:
            chosen[name] = value
        else:
            overrides.append(f"{SHORTCUTS[name]}={value}" if name in SHORTCUTS else item)
    if args.preset is not None:
        chosen["preset"] = args.preset
    if chosen["task"] not in tasks:
        raise SystemExit(f"unknown task {chosen['task']!r}; valid tasks: {list(tasks)}")
    return chosen["task"], chosen["method"], chosen["preset"], overrides


def point_encoder(cfg: DictConfig) -> str | None:
    """The point-cloud encoder's library name, or ``None`` (``model.point_encoder=none``, or a
    task without a point cloud).

    Example:
        >>> point_encoder(OmegaConf.create({"model": {"point_encoder": "pointnet_bn"}}))
        'pointnet'
    """
    from torchrl_hdp.nets.pointnet import POINT_ENCODERS

    name = str(cfg.model.get("point_encoder", "none"))
    if name.lower() in ("none", "null"):
        return None
    name = ENCODER_ALIASES.get(name, name)
    if name not in POINT_ENCODERS:
        valid = ["none", *POINT_ENCODERS, *ENCODER_ALIASES]
        raise SystemExit(f"unknown model.point_encoder {cfg.model.point_encoder!r}; valid: "
                         f"{valid}")
    return name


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
        return True  # a nullable entry (``null`` means "derived"); the builder checks it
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
    """Check every leaf's type (the default's) and range, and the cross-key rules.

    Raises ``SystemExit`` listing every bad key with its value and the expected form, e.g.
    ``train.batch_size='abc': expected an integer > 0``. Cross-key rules: the executed actions
    ``T_a`` fit in the predicted chunk; no Guider means no Critic (``method=dp``); a robosuite
    task's ``data.dataset`` and ``model.point_encoder`` are known names.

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
        if isinstance(kind, tuple) and len({type(c) for c in kind}) > 1:
            ok = any(type(value) is type(c) and value == c for c in kind)  # flag or mode
        else:
            ok = _type_ok(value, default) and (kind is None or _range_ok(kind, value))
        if not ok:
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
    data, model = cfg.get("data", {}), cfg.get("model", {})
    movet = t is not None and t.get("name") == "movet"
    valid, meaning = ((MOVET_DATASETS, "push, grasp, or both modes' demos") if movet
                      else (DATASETS, "ph = proficient, mh = multi-human"))
    if "dataset" in data and data.dataset not in valid:
        raise SystemExit(f"unknown dataset {data.dataset!r}; valid datasets: {list(valid)} "
                         f"(data.dataset, or dataset=NAME: {meaning})")
    if "point_encoder" in model:
        point_encoder(cfg)  # validates the name
    if "use_guider" in model and not model.use_guider and cfg.loss.eta > 0:
        raise SystemExit("model.use_guider=false needs loss.eta=0 (the no-OC Critic is not "
                         "built); method=dp sets both (the Diffusion Policy baseline)")


def _leaf_keys(cfg: DictConfig, prefix: str = "") -> list[str]:
    keys = []
    for k, v in cfg.items_ex(resolve=False):  # a layer's ${...} may name another layer's key
        path = f"{prefix}{k}"
        keys += _leaf_keys(v, path + ".") if isinstance(v, DictConfig) else [path]
    return keys
