"""HDP losses as TorchRL ``LossModule``s, and the EMA updater.

* :class:`GuiderLoss` — ε-MSE on the objective contact (eq. 42).
* :class:`HDPCriticLoss` — twin-critic TD on demo tuples (eqs. 49, 433).
* :class:`HDPActorLoss` — ε-MSE − η·Q(Â⁰) with oneshot (eq. 47) or iterative (eq. 46) Â⁰.
* :class:`HDPLoss` — the three composed, with the critic's ``SoftUpdate``.
* :class:`PowerEMA` — the power-schedule EMA of the Actor and Guider weights.
"""

from .actor import HDPActorLoss
from .critic import HDPCriticLoss
from .ema import PowerEMA, power_ema_decay
from .guider import GuiderLoss
from .hdp import HDPLoss

__all__ = [
    "GuiderLoss",
    "HDPActorLoss",
    "HDPCriticLoss",
    "HDPLoss",
    "PowerEMA",
    "power_ema_decay",
]
