"""Importers: Diffusion Policy zarr, robomimic HDF5 and TorchRL's LeRobot layout -> episodes.

Each importer returns a list of episode TensorDicts (batch ``(N,)``), ready for
:func:`~torchrl_hdp.data.write_episode` or
:func:`~torchrl_hdp.data.make_replay_buffer`. None needs the network. Missing
groups/keys raise ``KeyError`` naming the file and the key. Contact inputs
(``fingers``, ``in_contact``, ``object_pose``) are task geometry and come from
the task's own recipe (e.g. the Push-T dataset recipe), not from here.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

__all__ = [
    "import_diffusion_policy_zarr",
    "import_robomimic_hdf5",
    "robomimic_demo_names",
    "from_lerobot",
    "pusht_observation",
]


def pusht_observation(td: TensorDictBase) -> torch.Tensor:
    """Diffusion Policy's 20-D Push-T low-dim observation: 9 keypoints (flat) + agent xy.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict(keypoint=torch.zeros(3, 9, 2), state=torch.zeros(3, 5), batch_size=[3])
        >>> pusht_observation(td).shape
        torch.Size([3, 20])
    """
    missing = [k for k in ("keypoint", "state") if k not in td.keys()]
    if missing:
        raise KeyError(f"pusht_observation needs {missing} (Diffusion Policy's Push-T zarr: "
                       f"data/keypoint (N, 9, 2) and data/state (N, 5)); this data has "
                       f"{sorted(map(str, td.keys()))}")
    kp = td.get("keypoint")
    return torch.cat([kp.reshape(kp.shape[0], -1), td.get("state")[:, :2]], -1).float()


def _split(arrays: dict[str, np.ndarray], ends: np.ndarray, source: str) -> list[TensorDict]:
    ends = np.asarray(ends, dtype=np.int64).reshape(-1)
    n = {k: len(v) for k, v in arrays.items()}
    if len(set(n.values())) > 1:
        raise ValueError(f"{source}: data arrays have different lengths: {n}")
    total = next(iter(n.values()))
    if ends.size == 0 or np.any(np.diff(ends) <= 0) or ends[0] <= 0 or ends[-1] != total:
        raise ValueError(
            f"{source}: meta/episode_ends must be increasing, positive and end at {total}, "
            f"got {ends[:5]}...{ends[-1:] if ends.size else ''}"
        )
    starts = np.concatenate([[0], ends[:-1]])
    return [
        TensorDict({k: torch.as_tensor(np.asarray(v[a:b])) for k, v in arrays.items()},
                   batch_size=[int(b - a)])
        for a, b in zip(starts, ends)
    ]


def import_diffusion_policy_zarr(
    path: str | os.PathLike,
    *,
    keys: Sequence[str] | None = None,
    required: Sequence[str] = ("action",),
    observation_fn: Callable[[TensorDictBase], torch.Tensor] | None = None,
    action_key: str = "action",
) -> list[TensorDict]:
    """Read Diffusion Policy's zarr replay buffer (``data/*``, ``meta/episode_ends``).

    Every ``data/<key>`` array (or only ``keys``) becomes an entry of each
    episode, split at ``meta/episode_ends``. ``observation_fn`` (e.g.
    :func:`pusht_observation` for ``pusht_cchi_v7_replay.zarr``) fills
    ``observation``; ``data/<action_key>`` is stored as ``action`` (float32).

    Example:
        >>> import tempfile, numpy as np, zarr
        >>> p = tempfile.mkdtemp() + "/d.zarr"
        >>> g = zarr.open_group(p, mode="w", zarr_format=2)
        >>> g.create_group("data").create_array("action", shape=(5, 2), dtype="f4")[:] = 0
        >>> g.create_group("meta").create_array("episode_ends", shape=(2,), dtype="i8")[:] = [2, 5]
        >>> [ep.shape[0] for ep in import_diffusion_policy_zarr(p)]
        [2, 3]
    """
    import zarr

    source = str(path)
    if not os.path.exists(source):
        raise FileNotFoundError(f"{source}: no such zarr store")
    root = zarr.open_group(source, mode="r")
    for key in ("data", "meta", "meta/episode_ends"):
        if key not in root:
            raise KeyError(f"{source}: missing {key!r} (a Diffusion Policy replay buffer has "
                           "data/* and meta/episode_ends)")
    data = root["data"]
    names = list(data.array_keys()) if keys is None else list(keys)
    for key in set(names) | set(required):
        if key not in data:
            raise KeyError(f"{source}: missing 'data/{key}' (found {sorted(data.array_keys())})")
    arrays = {k: data[k][:] for k in names}
    episodes = _split(arrays, root["meta/episode_ends"][:], source)
    for ep in episodes:
        if action_key in ep.keys():
            ep.set("action", ep.get(action_key).float())
        if observation_fn is not None:
            ep.set("observation", observation_fn(ep))
    return episodes


def _demo_order(name: str) -> int:
    m = re.search(r"(\d+)$", name)
    return int(m.group(1)) if m else -1


def robomimic_demo_names(path: str | os.PathLike) -> list[str]:
    """The demo groups of a robomimic HDF5 file in the order :func:`import_robomimic_hdf5`
    returns their episodes (numeric: ``demo_2`` before ``demo_10``).

    Example:
        >>> import tempfile, h5py, numpy as np
        >>> p = tempfile.mkdtemp() + "/d.hdf5"
        >>> with h5py.File(p, "w") as f:
        ...     for i in (10, 2, 0):
        ...         f[f"data/demo_{i}/actions"] = np.zeros((1, 7))
        >>> robomimic_demo_names(p)
        ['demo_0', 'demo_2', 'demo_10']
    """
    import h5py

    with h5py.File(str(path), "r") as f:
        return sorted(f["data"].keys(), key=_demo_order)


def import_robomimic_hdf5(
    path: str | os.PathLike,
    *,
    obs_keys: Sequence[str] | None = None,
    observation_keys: Sequence[str] | None = None,
    require_states: bool = True,
    object_pose_key: str | None = None,
) -> list[TensorDict]:
    """Read a robomimic HDF5 file (``data/demo_i/{obs/*, actions, states}``).

    Each demo (in numeric order) becomes an episode with ``("obs", k)`` for the
    observation keys (all, or ``obs_keys``), ``action`` (float32), ``states``
    and, if present, ``rewards``/``dones``. ``observation_keys`` are
    concatenated (flattened) into ``observation``. ``object_pose_key`` (robomimic's
    low-dim ``"object"``, whose first 7 columns are the object's position and xyzw
    quaternion for Lift, Can and Square) is required in every demo and its first 7
    columns become ``object_pose`` (float32); a file without it, or with fewer
    columns, raises naming the file, the demo and the keys it has.

    Example:
        >>> import tempfile, h5py, numpy as np
        >>> p = tempfile.mkdtemp() + "/d.hdf5"
        >>> with h5py.File(p, "w") as f:
        ...     d = f.create_group("data/demo_0")
        ...     d["actions"] = np.zeros((4, 7)); d["states"] = np.zeros((4, 3))
        ...     d["obs/object"] = np.zeros((4, 10))
        >>> import_robomimic_hdf5(p, observation_keys=["object"])[0]["observation"].shape
        torch.Size([4, 10])
    """
    import h5py

    source = str(path)
    if not os.path.exists(source):
        raise FileNotFoundError(f"{source}: no such HDF5 file")
    if not h5py.is_hdf5(source):
        raise ValueError(f"{source}: not an HDF5 file (expected robomimic's layout "
                         f"data/demo_i/{{actions, obs, ...}})")
    episodes = []
    with h5py.File(source, "r") as f:
        if "data" not in f:
            raise KeyError(f"{source}: missing group 'data' (robomimic layout data/demo_i/...)")
        demos = sorted(f["data"].keys(), key=_demo_order)
        if not demos:
            raise KeyError(f"{source}: 'data' holds no demo_* groups")
        for demo in demos:
            g = f["data"][demo]
            needed = ["actions", "obs"] + (["states"] if require_states else [])
            for key in needed:
                if key not in g:
                    raise KeyError(f"{source}: data/{demo} has no {key!r}")
            names = list(g["obs"].keys()) if obs_keys is None else list(obs_keys)
            if object_pose_key is not None and object_pose_key not in g["obs"]:
                raise KeyError(
                    f"{source}: data/{demo}/obs has no object key {object_pose_key!r} "
                    f"(found {sorted(g['obs'].keys())}); a robomimic low-dim file stores the "
                    "object state (position, xyzw quaternion, ...) under 'object'"
                )
            if object_pose_key is not None and (
                g["obs"][object_pose_key].ndim != 2 or g["obs"][object_pose_key].shape[1] < 7
            ):
                raise ValueError(
                    f"{source}: data/{demo}/obs/{object_pose_key} has shape "
                    f"{g['obs'][object_pose_key].shape}; an object pose needs (T, >=7): "
                    "position 3 + quaternion xyzw 4"
                )
            for key in set(names) | set(observation_keys or ()):
                if key not in g["obs"]:
                    raise KeyError(f"{source}: data/{demo}/obs has no {key!r} "
                                   f"(found {sorted(g['obs'].keys())})")
            n = g["actions"].shape[0]
            for key in ["states", "rewards", "dones"] + [f"obs/{k}" for k in names]:
                if key in g and g[key].shape[0] != n:
                    raise ValueError(f"{source}: data/{demo}/{key} has {g[key].shape[0]} steps, "
                                     f"'actions' has {n}")
            td = TensorDict(batch_size=[n])
            td.set("action", torch.as_tensor(g["actions"][:]).float())
            for key in ("states", "rewards", "dones"):
                if key in g:
                    td.set(key, torch.as_tensor(g[key][:]))
            obs = TensorDict({k: torch.as_tensor(g["obs"][k][:]) for k in names}, batch_size=[n])
            td.set("obs", obs)
            if observation_keys:
                parts = [torch.as_tensor(g["obs"][k][:]).reshape(n, -1).float()
                         for k in observation_keys]
                td.set("observation", torch.cat(parts, -1))
            if object_pose_key is not None:
                pose = torch.as_tensor(g["obs"][object_pose_key][:, :7]).float()
                td.set("object_pose", pose)
            episodes.append(td)
    return episodes


def from_lerobot(
    source,
    *,
    episode_key: NestedKey = "episode",
    frame_key: NestedKey | None = "frame",
    observation_keys: Sequence[NestedKey] = (("observation", "state"),),
) -> list[TensorDict]:
    """Split a LeRobot-layout TensorDict (TorchRL's ``LeRobotExperienceReplay``) into episodes.

    ``source`` is a ``LeRobotExperienceReplay`` (its storage is read) or the flat
    ``[N]`` TensorDict of ``lerobot_columns_to_tensordict``. Frames are grouped
    by ``episode_key`` and ordered by ``frame_key`` if present;
    ``observation_keys`` are flattened and concatenated into a tensor
    ``observation`` (replacing the nested ``observation`` tree); other tensor
    leaves (``action``, ``("next", "reward")``...) are kept, strings dropped.

    Example:
        >>> import torch
        >>> from torchrl.data.datasets.lerobot import lerobot_columns_to_tensordict
        >>> td = lerobot_columns_to_tensordict({
        ...     "observation.state": torch.zeros(5, 3), "action": torch.zeros(5, 2),
        ...     "episode_index": torch.tensor([0, 0, 1, 1, 1])})
        >>> [ep["observation"].shape for ep in from_lerobot(td)]
        [torch.Size([2, 3]), torch.Size([3, 3])]
    """
    if not isinstance(source, TensorDictBase):
        storage = getattr(source, "storage", None) or getattr(source, "_storage", None)
        if storage is None:
            raise TypeError(
                f"expected a TensorDict or a LeRobotExperienceReplay, got {type(source)}"
            )
        source = storage[: len(storage)]
    flat = source.reshape(-1)
    keys = flat.keys(include_nested=True, leaves_only=True)
    if episode_key not in keys:
        raise KeyError(f"LeRobot data: missing episode key {episode_key!r}")
    for key in observation_keys:
        if key not in keys:
            raise KeyError(f"LeRobot data: missing observation key {key!r}")
    obs = torch.cat([flat.get(k).reshape(flat.shape[0], -1).float() for k in observation_keys], -1)
    out = TensorDict(batch_size=flat.shape)
    for key in keys:
        top = key if isinstance(key, str) else key[0]
        value = flat.get(key)
        if top == "observation" or not isinstance(value, torch.Tensor):
            continue
        out.set(key, value)
    out.set("observation", obs)
    ep = flat.get(episode_key).reshape(flat.shape[0], -1)[:, 0]
    order = torch.argsort(ep, stable=True)
    if frame_key is not None and frame_key in keys:
        frame = flat.get(frame_key).reshape(flat.shape[0], -1)[:, 0]
        order = torch.from_numpy(np.lexsort((frame.numpy(), ep.numpy())))
    out = out[order]
    ep = ep[order]
    episodes = []
    for value in torch.unique_consecutive(ep):
        episodes.append(out[ep == value].clone())
    return episodes
