"""Faults of issue 24 in the dataset files: real memmaps on disk, cut and flipped.

2. a truncated ``*.memmap`` (tensordict would grow it back with zeros, then write the zeros
   back) and flipped bytes inside one are errors naming the episode and the file, and the
   file on disk is left as it was;
9. unclear dataset and importer errors: odd folder names, integer observations, a corrupt
   ``meta.json``, a Push-T zarr without keypoints, an HDF5 path that is missing or not HDF5.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from torchrl_hdp.data import load_dataset, load_meta, make_replay_buffer, write_episode, write_meta


def _episode(n: int = 40, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        observation=torch.rand(n, 20, generator=g) + 1.0,
        action=torch.rand(n, 2, generator=g) + 1.0,
        batch_size=[n],
    )


@pytest.fixture
def root(tmp_path: Path) -> Path:
    for i in range(3):
        write_episode(tmp_path, i, _episode(seed=i))
    write_meta(tmp_path, {"task": "demo"})
    return tmp_path


def _memmap(root: Path, i: int, key: str = "action") -> Path:
    return root / "episodes" / f"episode_{i:06d}" / f"{key}.memmap"


# ---------------------------------------------------------------- 2. integrity
def test_truncated_memmap_is_refused_and_not_grown_back(root):
    path = _memmap(root, 1)
    os.truncate(path, 64)
    with pytest.raises(ValueError, match=r"episode 1: .*action.memmap has 64 bytes.* need 320"):
        load_dataset(root)
    assert path.stat().st_size == 64  # nothing was written back


def test_flipped_bytes_inside_a_memmap_are_refused(root):
    path = _memmap(root, 2, "observation")
    with open(path, "r+b") as fh:  # same size, other bytes: only a checksum can tell
        fh.seek(100)
        byte = fh.read(1)
        fh.seek(100)
        fh.write(bytes([byte[0] ^ 0xFF]))
    with pytest.raises(
        ValueError,
        match=r"episode 2: .*observation.memmap does not match its "
        r"checksum",
    ):
        load_dataset(root)


def test_intact_dataset_loads_with_its_values(root):
    eps = load_dataset(root)
    assert [ep.shape[0] for ep in eps] == [40, 40, 40]
    torch.testing.assert_close(eps[1]["action"], _episode(seed=1)["action"])


# ---------------------------------------------------------------- 9. unclear errors
@pytest.mark.parametrize("name", ["episode_000001 (copy)", "episode_000001_old", "notes"])
def test_stray_folder_in_episodes_is_named(root, name):
    import shutil

    shutil.copytree(root / "episodes" / "episode_000001", root / "episodes" / name)
    with pytest.raises(ValueError, match=r"unexpected entry .*episode_NNNNNN"):
        load_dataset(root)


def test_integer_observations_are_named(tmp_path):
    ep = _episode()
    ep["observation"] = ep["observation"].long()
    with pytest.raises(TypeError, match=r"episode 0: 'observation' is torch.int64.*floating"):
        make_replay_buffer([ep], T_o=2, T_p=4, T_r=2, batch_size=2, storage="tensor")


def test_corrupt_meta_json_names_the_file(root):
    (root / "meta.json").write_text('{"task": "demo", ')
    with pytest.raises(ValueError, match=r"meta.json is not valid JSON"):
        load_meta(root)


def test_pusht_observation_without_keypoints_names_what_is_missing():
    from torchrl_hdp.data import pusht_observation

    td = TensorDict(state=torch.zeros(3, 5), action=torch.zeros(3, 2), batch_size=[3])
    with pytest.raises(KeyError, match=r"needs \['keypoint'\]"):
        pusht_observation(td)


def test_hdf5_importers_name_a_missing_file_and_a_non_hdf5_one(tmp_path):
    pytest.importorskip("h5py")
    from torchrl_hdp.apps.robomimic_convert import read_env_args
    from torchrl_hdp.data import import_robomimic_hdf5

    fake = tmp_path / "fake.hdf5"
    fake.write_text("this is not HDF5")
    with pytest.raises(ValueError, match=r"fake.hdf5: not an HDF5 file"):
        import_robomimic_hdf5(fake)
    with pytest.raises(ValueError, match=r"fake.hdf5: not an HDF5 file"):
        read_env_args(fake)
    with pytest.raises(FileNotFoundError, match=r"nope.hdf5: no such file"):
        read_env_args(tmp_path / "nope.hdf5")
