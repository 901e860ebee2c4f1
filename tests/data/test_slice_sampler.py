"""HDPWindowSampler is a TorchRL SliceSampler; HDPWindows runs as a buffer transform after it."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SliceSampler

from torchrl_hdp.data import make_replay_buffer
from torchrl_hdp.data.replay_buffer import HDPWindows, HDPWindowSampler

T_O, T_P, T_R = 2, 3, 1  # W = T_r + max(T_o, T_p) = 4, window offsets -1, 0, 1, 2
W = 4


def _episodes(lengths=(3, 5)) -> list[TensorDict]:
    eps, start = [], 0
    for e, n in enumerate(lengths):
        frames = torch.arange(start, start + n, dtype=torch.float32)
        eps.append(
            TensorDict(
                observation=frames[:, None].expand(n, 2).clone(),
                action=frames[:, None].clone(),
                episode=torch.full((n,), e),
                batch_size=[n],
            )
        )
        start += n
    return eps


def _buffer(sampler, batch_size: int, transform=None) -> TensorDictReplayBuffer:
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(8), sampler=sampler, batch_size=batch_size
    )
    if transform is not None:
        rb.append_transform(transform)
    for ep in _episodes():
        rb.extend(ep)
    return rb


def test_is_a_slice_sampler_and_windows_are_clamped_by_hand():
    s = HDPWindowSampler([3, 5], T_o=T_O, T_p=T_P, T_r=T_R, seed=0)
    assert isinstance(s, SliceSampler) and s.slice_len == W
    # episode 0 = frames 0..2, episode 1 = frames 3..7; anchor t: frames t-1 .. t+2, clamped
    got = s.windows(torch.tensor([0, 2, 3, 5, 7])).tolist()
    assert got == [[0, 0, 1, 2], [1, 2, 2, 2], [3, 3, 4, 5], [4, 5, 6, 7], [6, 7, 7, 7]]


def test_episodes_found_in_the_storage_as_slice_sampler_does():
    # no episode_lengths: SliceSampler's own bookkeeping reads the "episode" entry
    found = HDPWindowSampler(T_o=T_O, T_p=T_P, T_r=T_R, seed=0)
    given = HDPWindowSampler([3, 5], T_o=T_O, T_p=T_P, T_r=T_R, seed=0)
    windows = HDPWindows(T_o=T_O, T_p=T_P, T_r=T_R)
    a = _buffer(found, 6, windows).sample()
    b = _buffer(given, 6, HDPWindows(T_o=T_O, T_p=T_P, T_r=T_R)).sample()
    assert found.ends.tolist() == [3, 8] and found.starts.tolist() == [0, 3]
    assert a.shape == (6,)
    torch.testing.assert_close(a["observation"], b["observation"])
    torch.testing.assert_close(a["next", "action"], b["next", "action"])
    # the tuple follows the contract: obs frames t-1, t; next obs frames t, t+1 (T_r = 1)
    obs, nxt = a["observation"][:, :, 0], a["next", "observation"][:, :, 0]
    assert (a["index"].shape == (6, W)) and (nxt[:, 0] == obs[:, 1]).all()


def test_a_new_episode_is_found_after_extend():
    s = HDPWindowSampler(T_o=T_O, T_p=T_P, T_r=T_R, seed=0)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(16), sampler=s, batch_size=4)
    rb.append_transform(HDPWindows(T_o=T_O, T_p=T_P, T_r=T_R))
    eps = _episodes((3, 5, 4))
    rb.extend(eps[0])
    rb.sample()
    assert s.ends.tolist() == [3]
    for ep in eps[1:]:
        rb.extend(ep)
    rb.sample()
    assert s.ends.tolist() == [3, 8, 12]


def test_plain_slice_sampler_works_only_outside_the_buffer():
    # TorchRL's SliceSampler: B slices of W frames, flat (B * W,)
    plain = _buffer(SliceSampler(slice_len=W, traj_key="episode"), 2 * W)
    batch = plain.sample()
    assert batch.shape == (2 * W,)
    out = HDPWindows(T_o=T_O, T_p=T_P, T_r=T_R)(batch)  # outside the buffer: fine
    assert out.shape == (2,) and out["action"].shape == (2, T_P, 1)
    # consecutive frames of one episode: anchor = slice start + T_o - 1
    torch.testing.assert_close(out["observation"][:, 1], out["next", "observation"][:, 0])
    # as a buffer transform: TorchRL writes the (B * W,) sampler info after the transforms
    inside = _buffer(
        SliceSampler(slice_len=W, traj_key="episode"), 2 * W, HDPWindows(T_o=T_O, T_p=T_P, T_r=T_R)
    )
    with pytest.raises(RuntimeError, match="Failed to set the metadata"):
        inside.sample()


def test_make_replay_buffer_sampler_state_round_trip():
    rb = make_replay_buffer(
        _episodes(), T_o=T_O, T_p=T_P, T_r=T_R, batch_size=4, storage="tensor", seed=1
    )
    state = rb.sampler.state_dict()
    first = rb.sample()["observation"]
    rb.sampler.load_state_dict(state)
    torch.testing.assert_close(rb.sample()["observation"], first)


def test_state_of_a_sampler_that_finds_its_episodes():
    found = HDPWindowSampler(T_o=T_O, T_p=T_P, T_r=T_R, seed=0)
    _buffer(found, 4, HDPWindows(T_o=T_O, T_p=T_P, T_r=T_R)).sample()
    state = found.state_dict()
    fresh = HDPWindowSampler(T_o=T_O, T_p=T_P, T_r=T_R, seed=5)
    fresh.load_state_dict(state)  # not looked yet: adopts the saved boundaries
    assert fresh.ends.tolist() == [3, 8] and fresh.starts.tolist() == [0, 3]
    torch.testing.assert_close(fresh.sample(None, 4)[0], found.sample(None, 4)[0])
    with pytest.raises(ValueError, match="another dataset"):
        HDPWindowSampler([8], T_o=T_O, T_p=T_P, T_r=T_R).load_state_dict(state)
