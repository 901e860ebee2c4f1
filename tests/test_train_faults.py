"""Faults of issue 24 around the trainer: real checkpoints, real files, no mocks.

1. a diverged step never leaves a non-finite ``last.pt``, and the stop message names a file
   that exists (or says none was written);
3. a checkpoint of another dataset is refused with the difference named;
6. a damaged checkpoint is an error naming the file and the remedy;
10. a resumed run removes a killed run's temp files and the CSV rows logged after its last
    checkpoint.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
import torch
from tiny_hdp import tiny_buffer, tiny_networks

from torchrl_hdp.objectives import HDPLoss
from torchrl_hdp.train import TrainConfig, Trainer

pytest.importorskip("pymunk")
from torchrl_hdp.experts.pusht import PushTExpert  # noqa: E402

KEEP = ("observation", "action", "fingers", "in_contact", "object_pose")


@pytest.fixture(scope="module")
def episodes() -> list:
    expert = PushTExpert(seed=0)
    return [expert.run_episode(seed=s, max_steps=30).select(*KEEP) for s in (0, 1, 2)]


def build(episodes: list, out_dir: Path, extra: dict | None = None, **cfg) -> Trainer:
    torch.manual_seed(0)
    guider, actor, critic = tiny_networks()
    rb, norm = tiny_buffer(episodes)
    settings = dict(
        seed=0,
        pretrain_steps=4,
        actor_steps=4,
        batch_size=8,
        warmup_steps=0,
        log_every=1,
        ckpt_every=2,
        out_dir=str(out_dir),
        progress=False,
    )
    settings.update(cfg)
    config = TrainConfig(**settings, extra=extra or {})
    return Trainer(
        HDPLoss(guider, actor, critic, eta=1e-2),
        rb,
        config,
        normaliser=norm,
    )


def _nonfinite(path: Path) -> list[str]:
    state = torch.load(path, weights_only=False)
    tensors = list(state["loss"].items())
    for name, ema in state["emas"].items():
        tensors += [(f"ema.{name}.{k}", v) for k, v in ema.items() if isinstance(v, torch.Tensor)]
    return [
        k
        for k, v in tensors
        if isinstance(v, torch.Tensor) and v.is_floating_point() and not v.isfinite().all()
    ]


# ---------------------------------------------------------------- 1. the NaN stop
def test_diverged_weights_are_never_checkpointed(episodes, tmp_path):
    trainer = build(episodes, tmp_path, lr_guider=1e39, ckpt_every=1)
    with pytest.raises(FloatingPointError) as info:
        trainer.fit()
    ckpt = tmp_path / "last.pt"
    assert not ckpt.exists() or _nonfinite(ckpt) == []
    assert "nothing was saved" in str(info.value) or "is nan" in str(info.value)


def _steps(trainer: Trainer, n: int) -> None:
    for _ in range(n):
        trainer.train_step(trainer.rb.sample())
        trainer.step += 1


def test_good_checkpoint_survives_a_later_divergence(episodes, tmp_path):
    trainer = build(episodes, tmp_path)
    _steps(trainer, 1)
    trainer.save_checkpoint()
    for group in trainer.optimizers["guider"].param_groups:
        group["lr"] = 1e39
    _steps(trainer, 1)  # the loss was finite, the update was not
    with pytest.raises(FloatingPointError, match=r"last good checkpoint is .*last.pt \(step 1\)"):
        trainer.save_checkpoint()
    assert torch.load(tmp_path / "last.pt", weights_only=False)["step"] == 1
    assert _nonfinite(tmp_path / "last.pt") == []


def test_nan_stop_message_names_no_missing_file(episodes, tmp_path):
    trainer = build(episodes, tmp_path, lr_guider=1e39, ckpt_every=500)
    with pytest.raises(FloatingPointError) as info:
        trainer.fit()
    message = str(info.value)
    assert not (tmp_path / "last.pt").exists()
    assert "last.pt" not in message and "No checkpoint was written yet" in message


def test_a_non_finite_checkpoint_is_not_resumed(episodes, tmp_path):
    trainer = build(episodes, tmp_path)
    _steps(trainer, 1)
    trainer.save_checkpoint()
    state = torch.load(tmp_path / "last.pt", weights_only=False)
    name = next(iter(state["loss"]))
    state["loss"][name].fill_(float("inf"))  # what the old NaN stop could leave behind
    torch.save(state, tmp_path / "last.pt")
    with pytest.raises(ValueError, match=r"NaN/inf weight tensors .*move it away"):
        build(episodes, tmp_path).maybe_resume()


# ---------------------------------------------------------------- 5. the library's config
@pytest.mark.parametrize(
    "field",
    [
        {"batch_size": 0},
        {"log_every": 0},
        {"ckpt_every": -1},
        {"lr_actor": "abc"},
        {"actor_steps": -2},
        {"out_dir": ""},
        {"lr_guider": float("nan")},
    ],
)
def test_train_config_refuses_bad_values(field):
    name = next(iter(field))
    with pytest.raises(ValueError, match=rf"invalid TrainConfig: {name}="):
        TrainConfig(**field)


# ---------------------------------------------------------------- 3. another dataset
def _identity(episodes: list) -> dict:
    from torchrl_hdp.data.episodes import dataset_identity

    return dataset_identity(episodes)


def test_resume_with_another_dataset_is_refused(episodes, tmp_path):
    trainer = build(
        episodes[:2],
        tmp_path,
        extra={"dataset": _identity(episodes[:2])},
        pretrain_steps=2,
        actor_steps=0,
    )
    trainer.fit()
    grown = build(episodes, tmp_path, extra={"dataset": _identity(episodes)})
    with pytest.raises(ValueError, match="another dataset: the dataset has 3 episodes"):
        grown.maybe_resume()
    # the same episodes in another order: same count and lengths, other content
    reordered = build(
        [episodes[1], episodes[0]],
        tmp_path,
        extra={"dataset": _identity([episodes[1], episodes[0]])},
    )
    with pytest.raises(ValueError, match="episode 0's content differs"):
        reordered.maybe_resume()


def test_sampler_refuses_other_episode_boundaries():
    from torchrl_hdp.data import HDPWindowSampler

    saved = HDPWindowSampler([10, 20], T_o=2, T_p=4, T_r=2, seed=0).state_dict()
    same_total = HDPWindowSampler([15, 15], T_o=2, T_p=4, T_r=2, seed=0)
    with pytest.raises(ValueError, match="another dataset"):
        same_total.load_state_dict(saved)
    assert same_total.ends.tolist() == [15, 30]  # its own boundaries are kept


# ---------------------------------------------------------------- 6. damaged checkpoints
def _good_checkpoint(episodes: list, out: Path) -> Path:
    trainer = build(episodes[:2], out, pretrain_steps=2, actor_steps=0)
    trainer.fit()
    return out / "last.pt"


@pytest.mark.parametrize("damage", ["truncate", "garbage", "pickle_of_other", "no_config"])
def test_damaged_checkpoint_names_the_file_and_the_remedy(episodes, tmp_path, damage):
    path = _good_checkpoint(episodes, tmp_path)
    if damage == "truncate":
        with open(path, "r+b") as fh:
            fh.truncate(path.stat().st_size // 2)
    elif damage == "garbage":
        path.write_bytes(b"\x80\x04not a checkpoint at all")
    elif damage == "pickle_of_other":
        path.write_bytes(pickle.dumps([1, 2, 3]))
    else:
        state = torch.load(path, weights_only=False)
        del state["config"]
        torch.save(state, path)
    trainer = build(episodes[:2], tmp_path)
    with pytest.raises(ValueError) as info:
        trainer.maybe_resume()
    message = str(info.value)
    assert str(path) in message and "move it away" in message


# ---------------------------------------------------------------- 10. leftovers after a kill
def test_resume_removes_temp_files_and_duplicate_log_rows(episodes, tmp_path):
    trainer = build(episodes[:2], tmp_path, ckpt_every=2, pretrain_steps=2, actor_steps=0)
    trainer.fit()  # checkpoint at step 2, guider CSV rows for steps 1 and 2
    csv = next((tmp_path / "logs").rglob("loss_guider.csv"))
    with open(csv, "a") as fh:  # what a run killed mid-row after step 3 leaves behind
        fh.write("3,0.5\n4,0.")
    stale = tmp_path / ".last.pt.abc123.tmp"
    stale.write_bytes(b"half a checkpoint")
    (tmp_path / "rerun").mkdir()
    stale_rrd = tmp_path / "rerun" / ".eval_seed100000.rrd.x1y2.rrd.tmp"
    stale_rrd.write_bytes(b"half a recording")
    resumed = build(episodes[:2], tmp_path, ckpt_every=2, pretrain_steps=4, actor_steps=0)
    assert resumed.maybe_resume() and resumed.step == 2
    assert not stale.exists() and not stale_rrd.exists()
    resumed.fit()  # steps 3 and 4 again
    steps = [int(line.split(",")[0]) for line in csv.read_text().splitlines()]
    assert steps == [1, 2, 3, 4]  # each step once, no torn row
