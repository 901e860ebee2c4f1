"""Plain ``nn.Module`` networks of HDP; they know nothing of TensorDict keys.

* :class:`ConditionalUnet1D`: the Actor's ε-network (1-D temporal UNet with FiLM).
* :class:`DenoisingMLP`: the Guider's ε-network; :class:`CriticMLP`: one Q-head.
* Point-cloud encoders (``make_point_encoder``): the paper's :class:`PointNetEncoder`
  and the baselines :class:`PointNetBN` and :class:`PointNet2Encoder`.
"""

from torchrl_hdp.nets.embeddings import DiffusionStepEncoder, SinusoidalPosEmb
from torchrl_hdp.nets.mlp import MLP, CriticMLP, DenoisingMLP
from torchrl_hdp.nets.pointnet import (
    POINT_ENCODERS,
    PointNetBN,
    PointNetEncoder,
    TNet,
    make_point_encoder,
)
from torchrl_hdp.nets.pointnet2 import PointNet2Encoder, farthest_point_sample, group_points
from torchrl_hdp.nets.unet1d import (
    ConditionalResidualBlock1D,
    ConditionalUnet1D,
    Conv1dBlock,
)

__all__ = [
    "ConditionalResidualBlock1D",
    "ConditionalUnet1D",
    "Conv1dBlock",
    "CriticMLP",
    "DenoisingMLP",
    "DiffusionStepEncoder",
    "MLP",
    "POINT_ENCODERS",
    "PointNet2Encoder",
    "PointNetBN",
    "PointNetEncoder",
    "SinusoidalPosEmb",
    "TNet",
    "farthest_point_sample",
    "group_points",
    "make_point_encoder",
]
