"""An offline ``torchrl.trainers.Trainer`` run of 20 steps with what the library provides."""

import math

import pytest
import torch
from tiny_hdp import tiny_buffer, tiny_networks
from torchrl.objectives import SoftUpdate
from torchrl.record.loggers import CSVLogger

from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.objectives.ema import PowerEMA
from torchrl_hdp.trainers import OfflineCollector, make_offline_trainer

pytest.importorskip("pymunk")
from torchrl_hdp.experts.pusht import PushTExpert  # noqa: E402


def _copy(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def _moved(before: list[torch.Tensor], module: torch.nn.Module) -> bool:
    return all(not torch.equal(a, b) for a, b in zip(before, module.parameters()))


def test_offline_collector_counts_rounds_and_resumes():
    c = OfflineCollector(3)
    it = iter(c)
    next(it)
    state = c.state_dict()
    d = OfflineCollector(3)
    d.load_state_dict(state)
    # both continue after the first round, then are exhausted
    assert len(list(d)) == 2 and len(list(c)) == 2 and len(list(c)) == 0
    with pytest.raises(ValueError):
        OfflineCollector(0)


def _setup():
    torch.manual_seed(0)
    expert = PushTExpert(seed=0)
    keep = ("observation", "action", "fingers", "in_contact", "object_pose")
    episodes = [expert.run_episode(seed=s, max_steps=30).select(*keep) for s in (0, 1)]
    rb, _ = tiny_buffer(episodes)
    guider, actor, critic = tiny_networks()
    loss = HDPLoss(guider, actor, critic, eta=1e-2)
    # one parameter group per network: the paper's learning rates
    optimizer = torch.optim.AdamW(
        [
            {"params": list(loss.guider_loss.parameters()), "lr": 1e-3},
            {"params": list(loss.critic_loss.parameters()), "lr": 1e-3},
            {"params": list(loss.actor_loss.parameters()), "lr": 1e-4},
        ],
        weight_decay=1e-6,
        betas=(0.95, 0.999),
    )
    return rb, loss, optimizer, guider, actor


def _targets(loss) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in loss.target_qvalue_network_params.items(True, True)}


@pytest.mark.parametrize("steps_per_round", [1, 5])
def test_torchrl_trainer_runs_20_offline_steps(tmp_path, steps_per_round):
    rb, loss, optimizer, guider, actor = _setup()
    critic = loss.critic_loss
    emas = [PowerEMA(guider), PowerEMA(actor)]
    targets = _targets(loss)
    before = {n: _copy(m) for n, m in (("guider", guider), ("actor", actor), ("critic", critic))}
    logger = CSVLogger("hdp", log_dir=str(tmp_path))
    trainer = make_offline_trainer(
        loss,
        rb,
        optimizer,
        total_steps=20,
        steps_per_round=steps_per_round,
        updaters=[SoftUpdate(loss, tau=0.005), *emas],
        logger=logger,
        log_interval=0,
    )
    trainer.train()
    assert trainer._optim_count == 20
    for name, module in (("guider", guider), ("actor", actor), ("critic", critic)):
        assert _moved(before[name], module), name
    # SoftUpdate stepped after each optimiser step: every target moved
    after = _targets(loss)
    assert all(not torch.equal(after[k], targets[k]) for k in targets)
    # the EMAs were stepped after each optimiser step
    assert [int(e.num_updates) for e in emas] == [20, 20]
    # the loss entries were logged once per round, finite
    scalars = tmp_path / "hdp" / "scalars"
    for name in ("loss_guider", "loss_qvalue", "loss_actor_bc"):
        rows = (scalars / f"{name}.csv").read_text().strip().splitlines()
        assert len(rows) == 20 // steps_per_round, name
        assert all(math.isfinite(float(r.split(",")[-1])) for r in rows)


def test_the_papers_schedule_is_two_runs_with_parts():
    rb, loss, optimizer, guider, actor = _setup()
    critic = loss.critic_loss
    start = {n: _copy(m) for n, m in (("guider", guider), ("actor", actor), ("critic", critic))}
    updater = SoftUpdate(loss, tau=0.005)
    make_offline_trainer(
        loss, rb, optimizer, total_steps=10, parts=("guider", "critic"), updaters=[updater]
    ).train()
    # Guider + Critic trained, the Actor untouched
    assert _moved(start["guider"], guider) and _moved(start["critic"], critic)
    assert all(torch.equal(a, b) for a, b in zip(start["actor"], actor.parameters()))
    mid = {n: _copy(m) for n, m in (("guider", guider), ("critic", critic))}
    make_offline_trainer(loss, rb, optimizer, total_steps=10, parts=("actor",)).train()
    # then the Actor against the frozen Critic; the Guider and the Critic untouched
    assert _moved(start["actor"], actor)
    for name, module in (("guider", guider), ("critic", critic)):
        assert all(torch.equal(a, b) for a, b in zip(mid[name], module.parameters())), name


def test_the_guides_trainer_snippet_runs():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "training_loop.md").read_text()
    section = text[text.index("### In TorchRL's own `torchrl.trainers.Trainer`") :]
    start = section.index("```python\n") + len("```python\n")
    code = section[start : section.index("\n```", start)]
    assert code.count("total_steps=1000") == 2
    rb, loss, _, guider, actor = _setup()
    scope = {
        "torch": torch,
        "SoftUpdate": SoftUpdate,
        "rb": rb,
        "loss": loss,
        "guider": guider,
        "actor": actor,
        "adamw": {"betas": (0.95, 0.999), "weight_decay": 1e-6},
    }
    code = code.replace("total_steps=1000", "total_steps=3")
    exec(compile(code, "docs/training_loop.md", "exec"), scope)
    assert int(scope["ema_guider"].num_updates) == 3 and int(scope["ema_actor"].num_updates) == 3
