"""EMA of the Actor and Guider weights with the paper's power schedule."""

from __future__ import annotations

import copy

import torch
from torch import nn

__all__ = ["EMA_MAX", "EMA_POWER", "PowerEMA", "power_ema_decay"]

#: the paper's (Diffusion Policy's) EMA schedule: power 3/4, decay capped at 0.9999
EMA_POWER, EMA_MAX = 0.75, 0.9999


def power_ema_decay(
    step: int, power: float = EMA_POWER, max_value: float = EMA_MAX, min_value: float = 0.0
) -> float:
    """Decay after ``step`` previous updates: 1 − (1 + s)^−σ, clipped (appendix EMA eq.).

    >>> power_ema_decay(0), round(power_ema_decay(15), 4)
    (0.0, 0.875)
    """
    value = 1.0 - (1.0 + step) ** (-power)
    return max(min_value, min(value, max_value))


class PowerEMA(nn.Module):
    """θ' ← (1 − (1+s)^−σ)·θ' + (1+s)^−σ·θ, the smoothing of the Actor and Guider.

    Holds a frozen copy of ``module`` (``self.ema``) updated by :meth:`step`,
    with σ = 0.75 and the decay capped at 0.9999 (paper appendix; Diffusion
    Policy's ``EMAModel``). The first update copies the weights (s = 0 gives
    decay 0). Buffers (e.g. BatchNorm statistics, noise schedules) are copied,
    not averaged. Like TorchRL's target-net updaters it has ``step()`` and
    ``init_()`` and saves its counter in the ``state_dict``; use ``self.ema``
    for evaluation and inference.

    Args:
        module: the trained network.
        power: σ of the schedule.
        max_value, min_value: clipping of the decay.
        update_after_step: updates before this many calls only copy the weights.

    Example:
        >>> net = nn.Linear(2, 2)
        >>> ema = PowerEMA(net)
        >>> ema.step()  # first update: a copy
        >>> bool(torch.equal(ema.ema.weight, net.weight))
        True
    """

    num_updates: torch.Tensor

    def __init__(
        self,
        module: nn.Module,
        power: float = EMA_POWER,
        max_value: float = EMA_MAX,
        min_value: float = 0.0,
        update_after_step: int = 0,
    ) -> None:
        super().__init__()
        self.power = float(power)
        self.max_value = float(max_value)
        self.min_value = float(min_value)
        self.update_after_step = int(update_after_step)
        # keep the online module out of this module's parameters/state_dict
        self.__dict__["online"] = module
        self.ema = copy.deepcopy(module).requires_grad_(False)
        self.register_buffer("num_updates", torch.zeros((), dtype=torch.long))

    @property
    def decay(self) -> float:
        """The decay the next :meth:`step` will use."""
        s = int(self.num_updates) - self.update_after_step
        return 0.0 if s <= 0 else power_ema_decay(s, self.power, self.max_value, self.min_value)

    def init_(self) -> None:
        """Copy the online weights into the EMA copy and reset the counter."""
        with torch.no_grad():
            for e, p in zip(self.ema.parameters(), self.online.parameters()):
                e.copy_(p)
        self.num_updates.zero_()

    @torch.no_grad()
    def step(self) -> None:
        """One EMA update; call after each optimiser step."""
        decay = self.decay
        ema_params = [p for p in self.ema.parameters() if p.dtype.is_floating_point]
        params = [p.detach() for p in self.online.parameters() if p.dtype.is_floating_point]
        if len(ema_params) != len(params):
            raise RuntimeError("PowerEMA: the online module's parameters changed since init")
        # θ' + (1 − d)(θ − θ') = d·θ' + (1 − d)·θ
        torch._foreach_lerp_(ema_params, params, 1.0 - decay)
        for e, b in zip(self.ema.buffers(), self.online.buffers()):
            e.copy_(b)
        self.num_updates += 1
