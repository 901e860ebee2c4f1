"""PowerEMA against the appendix formula, computed by hand in python floats."""

import torch
from torch import nn

from torchrl_hdp.objectives.ema import PowerEMA, power_ema_decay


def test_decay_schedule_values():
    assert power_ema_decay(0) == 0.0
    assert abs(power_ema_decay(1) - (1 - 2**-0.75)) < 1e-12
    assert power_ema_decay(10**9) == 0.9999  # capped


def test_ema_follows_the_recurrence():
    torch.manual_seed(0)
    net = nn.Linear(1, 1, bias=False)
    ema = PowerEMA(net, power=0.75)
    values = [0.5, -1.0, 2.0, 3.0, 0.25, 1.5]
    expected = None
    for s, v in enumerate(values):
        with torch.no_grad():
            net.weight.fill_(v)
        ema.step()
        d = min(1 - (1 + s) ** -0.75, 0.9999) if s > 0 else 0.0
        expected = v if expected is None else d * expected + (1 - d) * v
        assert abs(ema.ema.weight.item() - expected) < 1e-6
    assert int(ema.num_updates) == len(values)


def test_ema_is_frozen_copies_buffers_and_round_trips():
    net = nn.Sequential(nn.Linear(3, 4), nn.BatchNorm1d(4))
    ema = PowerEMA(net)
    assert all(not p.requires_grad for p in ema.ema.parameters())
    net.train()(torch.randn(8, 3))  # moves running stats
    ema.step()
    assert torch.equal(ema.ema[1].running_mean, net[1].running_mean)
    # the online net is not part of the EMA's state dict
    assert not any(k.startswith("online") for k in ema.state_dict())
    clone = PowerEMA(nn.Sequential(nn.Linear(3, 4), nn.BatchNorm1d(4)))
    clone.load_state_dict(ema.state_dict())
    assert int(clone.num_updates) == 1
    assert torch.equal(clone.ema[0].weight, ema.ema[0].weight)


def test_update_after_step_copies_first():
    net = nn.Linear(1, 1, bias=False)
    ema = PowerEMA(net, update_after_step=3)
    for v in [1.0, 2.0, 3.0]:
        with torch.no_grad():
            net.weight.fill_(v)
        ema.step()
        assert ema.ema.weight.item() == v
