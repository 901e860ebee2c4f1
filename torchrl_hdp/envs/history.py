"""The env-side transforms an HDP policy needs: an init flag and T_o frames of history."""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.utils import NestedKey
from torchrl.envs import CatFrames, Compose, InitTracker, UnsqueezeTransform

__all__ = ["observation_history"]


def observation_history(
    T_o: int, in_keys: Sequence[NestedKey] = ("observation",)
) -> Compose:
    """InitTracker + a T_o-frame window on each key: (…, D) becomes (…, T_o, D).

    At reset the first frame is repeated (CatFrames' padding), matching the
    replay buffer's edge padding. ``MultiStepActorWrapper`` needs the
    ``is_init`` entry that InitTracker writes.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_hdp.envs.pusht import PushTEnv
        >>> env = TransformedEnv(PushTEnv(), observation_history(2))
        >>> env.reset()["observation"].shape
        torch.Size([2, 20])
    """
    keys = list(in_keys)
    return Compose(
        InitTracker(),
        UnsqueezeTransform(-2, in_keys=keys),
        CatFrames(T_o, dim=-2, in_keys=keys),
    )
