"""The frame conventions the ROS writers rely on (quadlog.conventions)."""

from __future__ import annotations

import numpy as np
import pytest

from quadlog.conventions import (
    B_FLU_FRD,
    T_ENU_NED,
    enu_to_ned,
    frd_to_flu,
    ned_to_enu,
    quat_enu_flu_to_ned_frd,
    quat_ned_frd_to_enu_flu,
)

S = np.sqrt(0.5)


def rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of scalar-first unit quaternions (body to world)."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def test_vector_maps() -> None:
    np.testing.assert_array_equal(ned_to_enu(np.array([1.0, 2.0, 3.0])), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(enu_to_ned(np.array([2.0, 1.0, -3.0])), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(frd_to_flu(np.array([1.0, 2.0, 3.0])), [1.0, -2.0, -3.0])


def test_level_facing_north_is_enu_yaw_plus_90() -> None:
    # NED identity: x_body points north. In ENU, north is +y, so the FLU->ENU attitude is a
    # +90 deg yaw about ENU z.
    q_enu = quat_ned_frd_to_enu_flu(np.array([1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(q_enu, [S, 0.0, 0.0, S], atol=1e-15)
    np.testing.assert_allclose(rot(q_enu) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(quat_enu_flu_to_ned_frd(q_enu), [1.0, 0.0, 0.0, 0.0], atol=1e-15)


def test_facing_east_is_enu_identity() -> None:
    q_ned = np.array([S, 0.0, 0.0, S])  # yaw +90 deg in NED: nose east
    np.testing.assert_allclose(quat_ned_frd_to_enu_flu(q_ned), [1.0, 0.0, 0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1])
def test_quaternion_maps_match_the_matrix_formula(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q_enu = quat_ned_frd_to_enu_flu(q)
    # R_ned_frd = T R_enu_flu B (DESIGN section 1)
    np.testing.assert_allclose(rot(q), T_ENU_NED @ rot(q_enu) @ B_FLU_FRD, atol=1e-14)
    assert np.all(q_enu[:, 0] >= 0.0)
    back = quat_enu_flu_to_ned_frd(q_enu)
    np.testing.assert_allclose(back * np.sign(q[:, :1]), q, atol=1e-15)
