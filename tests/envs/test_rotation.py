"""Rotation conversions against scipy and hand-derived formulas (torch and numpy inputs)."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
import torch

from torchrl_hdp.envs import rotation
from torchrl_hdp.envs.rotation import (
    action10_to_robosuite,
    axis_angle_to_matrix,
    axis_angle_to_quat,
    matrix_to_axis_angle,
    matrix_to_quat,
    matrix_to_rot6d,
    quat_to_axis_angle,
    quat_to_matrix,
    quat_to_rot6d,
    robosuite_to_action10,
    rot6d_to_matrix,
    rot6d_to_quat,
)

Rotation = pytest.importorskip("scipy.spatial.transform").Rotation


def _random_rotations(n: int, seed: int = 0) -> Rotation:
    return Rotation.random(n, random_state=seed)


def _same_quat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|<a, b>| = 1 for the same rotation (q and -q are one rotation)."""
    return np.abs((a * b).sum(-1))


@pytest.mark.parametrize("kind", ["numpy", "torch"])
def test_quat_matrix_against_scipy(kind):
    rots = _random_rotations(500)
    q = rots.as_quat()  # scipy is xyzw, as robosuite
    inp = q if kind == "numpy" else torch.from_numpy(q)
    m = np.asarray(quat_to_matrix(inp))
    np.testing.assert_allclose(m, rots.as_matrix(), atol=1e-12)
    back = np.asarray(matrix_to_quat(torch.from_numpy(m) if kind == "torch" else m))
    assert (back[:, 3] >= 0).all()
    np.testing.assert_allclose(_same_quat(back, q), 1.0, atol=1e-12)


def test_rot6d_round_trip_random_rotations():
    rots = _random_rotations(1000, seed=1)
    q = rots.as_quat()
    r6 = quat_to_rot6d(q)
    # the 6-D rotation is the matrix's first two columns, column-major
    m = rots.as_matrix()
    np.testing.assert_allclose(r6[:, :3], m[:, :, 0], atol=1e-12)
    np.testing.assert_allclose(r6[:, 3:], m[:, :, 1], atol=1e-12)
    q2 = rot6d_to_quat(r6)
    np.testing.assert_allclose(_same_quat(q2, q), 1.0, atol=1e-12)
    # the angle between the two rotations is ~0
    err = (Rotation.from_quat(q2) * rots.inv()).magnitude()
    assert err.max() < 1e-9


def test_rot6d_gram_schmidt_of_perturbed_columns_matches_hand_formula():
    """Gram-Schmidt by hand: b1 = a1/|a1|, b2 = (a2 - (b1.a2) b1)/|.|, b3 = b1 x b2."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(200, 6))
    m = rot6d_to_matrix(torch.from_numpy(a)).numpy()
    for k in range(len(a)):
        a1, a2 = a[k, :3], a[k, 3:]
        b1 = a1 / np.linalg.norm(a1)
        b2 = a2 - b1.dot(a2) * b1
        b2 /= np.linalg.norm(b2)
        np.testing.assert_allclose(m[k], np.stack([b1, b2, np.cross(b1, b2)], 1), atol=1e-12)
    np.testing.assert_allclose(m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape),
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-12)
    # scaled columns give the same rotation: the representation is scale-free
    np.testing.assert_allclose(matrix_to_rot6d(rot6d_to_matrix(3.0 * a)),
                               matrix_to_rot6d(m), atol=1e-12)  # fmt: skip


def test_axis_angle_against_scipy_including_edge_angles():
    rots = _random_rotations(500, seed=2)
    rv = rots.as_rotvec()
    np.testing.assert_allclose(axis_angle_to_matrix(rv), rots.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(matrix_to_axis_angle(rots.as_matrix()), rv, atol=1e-9)
    # near identity, the series branch must stay exact
    tiny = np.array([[1e-12, -2e-12, 3e-12], [0.0, 0.0, 0.0], [1e-9, 0.0, 0.0]])
    np.testing.assert_allclose(quat_to_axis_angle(axis_angle_to_quat(tiny)), tiny, atol=1e-20)
    # 180 degrees about a few axes: angle pi, axis up to sign
    for axis in np.eye(3).tolist() + [[1 / math.sqrt(2), 1 / math.sqrt(2), 0.0]]:
        m = Rotation.from_rotvec(np.array(axis) * math.pi).as_matrix()
        v = matrix_to_axis_angle(m)
        assert abs(np.linalg.norm(v) - math.pi) < 1e-9
        np.testing.assert_allclose(np.abs(v), np.abs(np.array(axis) * math.pi), atol=1e-7)


def test_float32_numpy_and_torch_agree():
    q = _random_rotations(64, seed=3).as_quat().astype(np.float32)
    a = quat_to_rot6d(q)
    b = quat_to_rot6d(torch.from_numpy(q))
    assert a.dtype == np.float32 and b.dtype == torch.float32
    np.testing.assert_allclose(a, b.numpy(), atol=1e-6)


def test_action_conversions_round_trip_and_layout():
    rng = np.random.default_rng(4)
    rots = _random_rotations(100, seed=4)
    a7 = np.concatenate(
        [rng.uniform(-0.5, 0.5, (100, 3)), rots.as_rotvec(), rng.choice([-1.0, 1.0], (100, 1))], 1
    )
    a10 = robosuite_to_action10(a7)
    assert a10.shape == (100, 10)
    np.testing.assert_array_equal(a10[:, :3], a7[:, :3])
    np.testing.assert_array_equal(a10[:, 9], a7[:, 6])
    np.testing.assert_allclose(a10[:, 3:9], matrix_to_rot6d(rots.as_matrix()), atol=1e-12)
    back = action10_to_robosuite(a10)
    np.testing.assert_allclose(back, a7, atol=1e-9)
    t = action10_to_robosuite(torch.from_numpy(a10))
    assert isinstance(t, torch.Tensor)
    np.testing.assert_allclose(t.numpy(), a7, atol=1e-9)


@pytest.mark.parametrize(
    "fn, shape",
    [(quat_to_matrix, (3,)), (rot6d_to_matrix, (5,)), (matrix_to_quat, (3, 4)),
     (action10_to_robosuite, (7,)), (robosuite_to_action10, (10,))],  # fmt: skip
)
def test_bad_shapes_raise(fn, shape):
    with pytest.raises(ValueError, match="must"):
        fn(np.zeros(shape))


def test_docstring_examples():
    result = doctest.testmod(rotation, extraglobs={"torch": torch})
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_down_rotation_points_down_with_the_closing_axis_at_yaw(yaw):
    from torchrl_hdp.envs.movet import down_rotation as reexported
    from torchrl_hdp.envs.rotation import down_rotation

    r = down_rotation(yaw)
    # by construction: x = (cos, sin, 0), z = (0, 0, -1), a proper rotation
    np.testing.assert_allclose(r[:, 0], [np.cos(yaw), np.sin(yaw), 0.0], atol=1e-12)
    np.testing.assert_allclose(r[:, 2], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert reexported is down_rotation  # Move-T's public name is kept
