"""torchrl_hdp: Hierarchical Diffusion Policy as TorchRL-native components.

>>> from torchrl_hdp import Guider, Actor, Critic, HDPPolicy
"""

from .diffusion import NoiseSchedule, SamplerConfig
from .modules import Actor, Critic, Guider, HDPPolicy, ObservationEncoder

__version__ = "0.1.0"

__all__ = [
    "Actor",
    "Critic",
    "Guider",
    "HDPPolicy",
    "NoiseSchedule",
    "ObservationEncoder",
    "SamplerConfig",
    "__version__",
]
