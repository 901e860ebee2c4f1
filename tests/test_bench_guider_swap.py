"""benchmarks/bench_guider_swap.py: the checks that make one swapped Guider valid for every run
(identical normalisers), and the arm's config keeps the run's labels and optimiser."""

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from benchmarks import bench_guider_swap as swap
from torchrl_hdp.data import Normaliser
from torchrl_hdp.recipe import compose


def _fitted(obs_max: float) -> dict:
    data = TensorDict(observation=torch.tensor([[0.0, 0.0], [obs_max, 4.0]]),
                      action=torch.tensor([[0.0], [2.0]]), batch_size=[2])
    return Normaliser().fit(data).state_dict()


def test_identical_normalisers_give_one_state():
    states = {"seed0": _fitted(10.0), "seed1": _fitted(10.0), "seed2": _fitted(10.0)}
    shared = swap.shared_normaliser(states)
    # min-max to [-1, 1]: obs dim 0 spans 0..10, so its scale is 2 / 10
    assert shared["obs_scale"].tolist() == pytest.approx([0.2, 0.5])


def test_a_differing_normaliser_is_named():
    states = {"seed0": _fitted(10.0), "seed1": _fitted(10.0), "seed2": _fitted(12.0)}
    with pytest.raises(SystemExit, match="seed2: normaliser entry 'obs_lo|seed2: normaliser "
                                         "entry 'obs_scale"):
        swap.shared_normaliser(states)


def test_missing_entry_is_named():
    partial = {k: v for k, v in _fitted(10.0).items() if k != "act_scale"}
    with pytest.raises(SystemExit, match="seed1: normaliser entry 'act_scale'"):
        swap.shared_normaliser({"seed0": _fitted(10.0), "seed1": partial})


def test_arm_config_keeps_the_runs_labels(tmp_path, monkeypatch):
    run_cfg = compose("pusht", "hdp", "cpu", ["task.contact_sensing=distance"])
    OmegaConf.save(run_cfg, tmp_path / "config.yaml")
    monkeypatch.setattr(swap, "OUT", tmp_path / "out")
    cfg = swap.guider_config(tmp_path, "n400")
    assert cfg.task == run_cfg.task and cfg.model == run_cfg.model  # labels and networks
    assert (cfg.data.n_demos, cfg.train.pretrain_steps, cfg.train.actor_steps) == (400, 12000, 0)
    assert cfg.loss.eta == 0.0 and cfg.train.seed == 10  # the Guider alone, a new seed
    for key in ("lr_guider", "batch_size", "warmup_steps", "weight_decay", "betas"):
        assert cfg.train.get(key) == run_cfg.train.get(key)
    assert cfg.train.out_dir == str(tmp_path / "out" / "n400")


def test_docstring_examples():
    import doctest

    assert doctest.testmod(swap).failed == 0
