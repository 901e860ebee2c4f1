"""TensorDict modules of HDP: observation encoder, Guider, Actor, Critic, HDPPolicy."""

from .actor import Actor
from .base import ConditionalDiffusionModule, ObservationModule
from .critic import Critic
from .encoder import ObservationEncoder
from .guider import Guider
from .policy import ChunkExecutor, HDPPolicy

__all__ = [
    "Actor",
    "ChunkExecutor",
    "ConditionalDiffusionModule",
    "Critic",
    "Guider",
    "HDPPolicy",
    "ObservationEncoder",
    "ObservationModule",
]
