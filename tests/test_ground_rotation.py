"""The ground-floor quaternion -> matrix helper (torchrl_hdp._rotation), against matrices
written out by hand, and the two callers (data's contact geometry, envs' rotations) on it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torchrl_hdp._rotation import unit_quat_to_matrix

H = np.sqrt(0.5)
S3 = 1 / np.sqrt(3)
C = (  # (xyzw quaternion, its matrix by hand)
    ([0.0, 0.0, 0.0, 1.0], np.eye(3)),
    ([0.0, 0.0, H, H], [[0, -1, 0], [1, 0, 0], [0, 0, 1]]),  # +90 deg about z
    ([H, 0.0, 0.0, H], [[1, 0, 0], [0, 0, -1], [0, 1, 0]]),  # +90 deg about x
    ([0.0, H, 0.0, H], [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]),  # +90 deg about y
    ([1.0, 0.0, 0.0, 0.0], [[1, 0, 0], [0, -1, 0], [0, 0, -1]]),  # 180 deg about x
    # 120 deg about (1, 1, 1)/sqrt(3): x -> y -> z -> x, q = (sin 60 * axis, cos 60)
    ([0.5, 0.5, 0.5, 0.5], [[0, 0, 1], [1, 0, 0], [0, 1, 0]]),
    ([S3 * np.sin(np.pi / 3)] * 3 + [np.cos(np.pi / 3)], [[0, 0, 1], [1, 0, 0], [0, 1, 0]]),
)


@pytest.mark.parametrize("quat, matrix", C)
def test_hand_computed_matrices(quat, matrix):
    got = unit_quat_to_matrix(np.array(quat))
    np.testing.assert_allclose(got, np.array(matrix, dtype=np.float64), atol=1e-12)
    got_t = unit_quat_to_matrix(torch.tensor(quat, dtype=torch.float64))
    assert isinstance(got_t, torch.Tensor) and got_t.dtype == torch.float64
    np.testing.assert_allclose(got_t.numpy(), np.array(matrix, dtype=np.float64), atol=1e-12)


def test_batch_shape_kind_and_dtype():
    q = np.stack([np.array(c[0]) for c in C]).reshape(7, 1, 4).astype(np.float32)
    out = unit_quat_to_matrix(q)
    assert out.shape == (7, 1, 3, 3) and out.dtype == np.float32
    out_t = unit_quat_to_matrix(torch.from_numpy(q))
    assert out_t.shape == (7, 1, 3, 3) and out_t.dtype == torch.float32
    np.testing.assert_array_equal(out_t.numpy(), out)


def test_callers_use_it_unchanged():
    from torchrl_hdp.data.contacts import _rotations
    from torchrl_hdp.envs.rotation import quat_to_matrix

    rng = np.random.default_rng(0)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    pose = np.concatenate([rng.normal(size=(50, 3)), q], -1)
    np.testing.assert_array_equal(_rotations(pose), unit_quat_to_matrix(q))
    # envs' conversion normalises first: equal to the helper on the normalised quaternion
    scaled = 3.0 * q
    expected = unit_quat_to_matrix(scaled / np.linalg.norm(scaled, axis=-1, keepdims=True))
    np.testing.assert_array_equal(quat_to_matrix(scaled), expected)
    m = unit_quat_to_matrix(q)
    np.testing.assert_allclose(m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape),
                               atol=1e-12)
