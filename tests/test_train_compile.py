"""``train.compile``: the compiled loss step gives the eager step's losses, built once per phase,
with a bounded number of graphs while fresh batches come in.

The compiled tests use the ``aot_eager`` backend: dynamo's tracing, guards and AOTAutograd's
joint forward/backward graphs are inductor's, without its minutes of C++ codegen on this CPU
(the inductor run is the slow test at the end).
"""

import dataclasses

import pytest
import torch
from tensordict import TensorDict
from tiny_hdp import tiny_buffer, tiny_networks

from torchrl_hdp import Actor
from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.train import TrainConfig, Trainer
from torchrl_hdp.train.config import COMPILE_MODES, compile_mode

pytest.importorskip("pymunk")
from torchrl_hdp.experts.pusht import PushTExpert  # noqa: E402


@pytest.fixture(scope="module")
def episodes():
    expert = PushTExpert(seed=0)
    keep = ("observation", "action", "fingers", "in_contact", "object_pose")
    return [expert.run_episode(seed=s, max_steps=30).select(*keep) for s in (0, 1)]


def _trainer(episodes, out_dir, method: str, **cfg) -> Trainer:
    torch.manual_seed(0)
    guider, actor, critic = tiny_networks()
    if method == "dp":  # Diffusion Policy: an Actor without objective contact, no Guider/Critic
        actor = Actor(20, 2, 0, 2, 8, down_dims=(8, 16))
        loss = HDPLoss(None, actor, None, eta=0.0)
    else:
        loss = HDPLoss(guider, actor, critic, eta=1e-2)
    rb, norm = tiny_buffer(episodes)
    config = TrainConfig(seed=0, pretrain_steps=2, actor_steps=6, batch_size=8, warmup_steps=1,
                         log_every=1, ckpt_every=100, out_dir=str(out_dir), progress=False,
                         **cfg)
    return Trainer(loss, rb, config, normaliser=norm)


def _losses(trainer: Trainer, steps: int) -> list[dict[str, float]]:
    out = []
    for _ in range(steps):
        logs = trainer.train_step(trainer.rb.sample())  # a fresh batch every step
        trainer.step += 1
        out.append({k: v for k, v in logs.items() if k.startswith("loss_")})
    return out


def _assert_close(compiled: list[dict], eager: list[dict]) -> None:
    assert [sorted(c) for c in compiled] == [sorted(e) for e in eager]
    for c, e in zip(compiled, eager, strict=True):
        for name in e:
            assert c[name] == pytest.approx(e[name], rel=1e-5, abs=1e-6), name


@pytest.mark.parametrize("method", ["hdp", "dp"])
def test_compiled_step_equals_eager_and_graphs_stay_bounded(episodes, tmp_path, method):
    """HDP (Guider + Critic phase, then the Actor phase) and Diffusion Policy: same seed, same
    batches -> the same losses, step by step; one compiled callable per phase, and no new
    graph after each phase's first step."""
    eager = _losses(_trainer(episodes, tmp_path / "eager", method), 8)
    torch._dynamo.reset()
    counters = torch._dynamo.utils.counters
    before = counters["stats"]["unique_graphs"]  # the counter is per process, not per reset
    trainer = _trainer(episodes, tmp_path / "compiled", method, compile=True,
                       compile_backend="aot_eager")
    # each phase's first step compiles; its second one recompiles once, the modules' call
    # counters (ints they update per call) becoming graph inputs
    first = _losses(trainer, 4 if method == "hdp" else 2)
    graphs = counters["stats"]["unique_graphs"] - before
    assert graphs >= 1
    rest = _losses(trainer, 8 - len(first))
    assert counters["stats"]["unique_graphs"] - before == graphs  # fresh batches reuse them
    phases = {("guider", "critic"), ("actor",)} if method == "hdp" else {("actor",)}
    assert set(trainer.loss_steps) == phases
    _assert_close(first + rest, eager)
    assert graphs <= 12  # the pieces between graph breaks, bounded


def test_compiled_step_still_checks_its_inputs(episodes, tmp_path):
    """The checks run eagerly before the compiled call: a NaN names its entry as in eager."""
    torch._dynamo.reset()
    trainer = _trainer(episodes, tmp_path, "hdp", compile=True, compile_backend="aot_eager")
    batch = trainer.rb.sample()
    batch["observation"][0, 0, 0] = float("nan")
    counters = torch._dynamo.utils.counters
    graphs = counters["stats"]["unique_graphs"]
    with pytest.raises(ValueError, match=r"entry 'observation' holds 1 non-finite value"):
        trainer.train_step(batch)
    assert counters["stats"]["unique_graphs"] == graphs  # it failed before any tracing


def test_hdp_loss_check_runs_the_parts_checks():
    torch.manual_seed(0)
    loss = HDPLoss(*tiny_networks(), eta=1e-2)
    td = TensorDict({"observation": torch.randn(2, 2, 20), "objective_contact": torch.randn(2, 4),
                     "action": torch.randn(2, 8, 2)}, [2])
    with pytest.raises(ValueError, match="objective_contact"):
        loss.check(td, parts=("actor",))
    loss.actor_loss.check_inputs = False
    loss.check(td, parts=("actor",))  # the part's own switch is honoured


@pytest.mark.parametrize("value, mode", [(False, None), (True, "default"),
                                         ("max-autotune-no-cudagraphs",
                                          "max-autotune-no-cudagraphs")])
def test_compile_values(value, mode):
    assert compile_mode(TrainConfig(compile=value).compile) == mode
    assert mode is None or mode in COMPILE_MODES


@pytest.mark.parametrize("value", ["yes", 1, "fast", None])
def test_bad_compile_value_names_the_field_and_the_choices(value):
    with pytest.raises(ValueError, match=r"compile=.*expected false, true or one of "
                                         r"\['default', 'reduce-overhead'"):
        TrainConfig(compile=value)
    with pytest.raises(ValueError, match="compile_backend=''"):
        TrainConfig(compile_backend="")


def test_recipe_config_accepts_flags_and_modes_only():
    from torchrl_hdp.recipe import compose

    assert compose("pusht", "dp", "smoke").train.compile is False
    assert compose("pusht", "dp", "smoke", ["train.compile=max-autotune"]).train.compile == (
        "max-autotune")
    assert compose("pusht", "dp", "smoke", ["train.compile=true"]).train.compile is True
    with pytest.raises(SystemExit, match=r"train.compile=3: expected one of \[False, True, "
                                         r"'default'"):
        compose("pusht", "dp", "smoke", ["train.compile=3"])


@pytest.mark.slow  # an inductor compile of both phases' forward + backward: minutes here
def test_inductor_step_equals_eager(episodes, tmp_path):
    """inductor keeps torch's random ops (fallback_random): the eager k and ε, same losses."""
    eager = _losses(_trainer(episodes, tmp_path / "eager", "hdp"), 4)
    torch._dynamo.reset()
    trainer = _trainer(episodes, tmp_path / "ind", "hdp", compile=True)
    assert dataclasses.asdict(trainer.cfg)["compile_backend"] == "inductor"
    _assert_close(_losses(trainer, 4), eager)
