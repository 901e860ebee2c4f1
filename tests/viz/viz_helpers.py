"""Shared pieces of the viz tests: one short real Push-T rollout, and an .rrd reader."""

from __future__ import annotations

import functools
from collections import defaultdict
from pathlib import Path

import torch
from tensordict import TensorDictBase

T_O, T_P, T_A = 2, 16, 8
N_STEPS = 20
SEEDS = (0, 1, 2)


@functools.lru_cache(maxsize=1)
def _rollout() -> TensorDictBase:
    from torchrl_hdp import Actor, Guider, HDPPolicy
    from torchrl_hdp.envs.pusht import PushTEnv
    from torchrl_hdp.eval import evaluate
    from torchrl_hdp.eval.policy import EnvPolicy

    torch.manual_seed(0)
    guider = Guider(20, 3, T_O, hidden_dims=(16,), num_diffusion_steps=3)
    actor = Actor(20, 2, 3, T_O, T_P, down_dims=(8, 16))
    planner = HDPPolicy(guider, actor, T_a=T_A)
    return evaluate(EnvPolicy(planner, None).multistep(), lambda s: PushTEnv(seed=s), SEEDS,
                    T_o=T_O, max_steps=N_STEPS, return_rollouts=True)["rollouts"]


def tiny_rollout() -> TensorDictBase:
    """A real [3, 20] PushTEnv rollout of an untrained HDPPolicy (a fresh copy each call)."""
    return _rollout().clone()


def read_rrd(path: Path) -> dict[str, dict]:
    """Read an .rrd back with rerun's own reader: per entity, its steps, columns and values."""
    from rerun.chunk import RrdReader

    store = RrdReader(path).stream().collect()
    out: dict[str, dict] = defaultdict(lambda: {"steps": [], "static": False, "columns": set(),
                                                "values": {}})
    for chunk in store.stream():
        entry = out[chunk.entity_path.lstrip("/")]
        batch = chunk.to_record_batch()
        names = batch.schema.names
        entry["static"] |= chunk.is_static
        entry["columns"] |= {n for n in names if ":" in n}
        steps = batch.column("step").to_pylist() if "step" in names else [None] * batch.num_rows
        entry["steps"] += [s for s in steps if s is not None]
        for n in names:
            if ":" in n:
                for s, v in zip(steps, batch.column(n).to_pylist()):
                    entry["values"].setdefault(n, {})[s] = v
    return dict(out)
