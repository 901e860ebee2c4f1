"""Export episodes to other tools' formats: Diffusion Policy's zarr replay buffer."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from .._io import atomic_dir

__all__ = ["PUSHT_ZARR_KEYS", "export_diffusion_policy_zarr"]

#: Diffusion Policy's Push-T layout from our Push-T episode keys:
#: state = [agent x, agent y, block x, block y, block angle].
PUSHT_ZARR_KEYS: Mapping[str, Sequence[NestedKey]] = {
    "state": ("agent_pos", "block_pose"),
    "keypoint": ("keypoints",),
    "action": ("action",),
}


def export_diffusion_policy_zarr(
    episodes: Sequence[TensorDictBase],
    path: str | os.PathLike,
    keys: Mapping[str, Sequence[NestedKey]] = PUSHT_ZARR_KEYS,
    *,
    overwrite: bool = False,
) -> Path:
    """Write episodes as a Diffusion Policy replay buffer (zarr v2, ``data/*`` + episode ends).

    ``keys`` maps each ``data/<name>`` array to the episode entries concatenated
    along the last dim (the default gives Push-T's ``state``, ``keypoint`` and
    ``action``, the layout of ``pusht_cchi_v7_replay.zarr``). The store is
    written to a temporary directory next to ``path`` and renamed, so a
    reader never sees half a dataset. Read it back with
    :func:`torchrl_hdp.data.import_diffusion_policy_zarr`.

    Example:
        >>> import tempfile, torch
        >>> from tensordict import TensorDict
        >>> ep = TensorDict(action=torch.zeros(4, 2), batch_size=[4])
        >>> p = export_diffusion_policy_zarr([ep, ep], tempfile.mkdtemp() + "/d.zarr",
        ...                                  {"action": ("action",)})
        >>> import zarr; zarr.open_group(p, mode="r")["meta/episode_ends"][:].tolist()
        [4, 8]
    """
    import zarr

    path = Path(path)
    if not episodes:
        raise ValueError("export_diffusion_policy_zarr needs at least one episode")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists (pass overwrite=True)")
    arrays: dict[str, list[np.ndarray]] = {name: [] for name in keys}
    for e, ep in enumerate(episodes):
        for name, entries in keys.items():
            parts = []
            for key in entries:
                if key not in ep.keys(True):
                    raise KeyError(f"episode {e}: missing {key!r}, needed for data/{name}")
                value = ep.get(key).detach().cpu().numpy()
                # (N,) scalars become (N, 1); (N, 9, 2) keypoints keep their shape
                parts.append(value if value.ndim > 2 else value.reshape(value.shape[0], -1))
            arrays[name].append(parts[0] if len(parts) == 1 else np.concatenate(parts, -1))
    ends = np.cumsum([ep.shape[0] for ep in episodes]).astype(np.int64)
    with atomic_dir(path) as tmp:  # a reader sees the old store or the new one, never a mix
        root = zarr.open_group(str(tmp), mode="w", zarr_format=2)
        data = root.create_group("data")
        for name, chunks in arrays.items():
            value = np.concatenate(chunks, 0).astype(np.float32)
            data.create_array(name, shape=value.shape, dtype=value.dtype)[:] = value
        meta = root.create_group("meta")
        meta.create_array("episode_ends", shape=ends.shape, dtype=ends.dtype)[:] = ends
    return path
