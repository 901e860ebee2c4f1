"""The one diffusion core: a noise schedule and its samplers (no networks, no keys)."""

from .samplers import (
    Denoiser,
    SamplerConfig,
    ddim_sample,
    ddim_timesteps,
    ddpm_sample,
    sample,
)
from .schedule import NoiseSchedule, betas_for

__all__ = [
    "Denoiser",
    "NoiseSchedule",
    "SamplerConfig",
    "betas_for",
    "ddim_sample",
    "ddim_timesteps",
    "ddpm_sample",
    "sample",
]
