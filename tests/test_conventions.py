"""Frames named by their axis letters (a lab's z-up world, ENU, NED; FLU, FRD): the signed
permutations agree with the ROS constants, attitudes convert as ``R_ned_frd = W R B^T``, and
names that are not right-handed frames are refused."""

from __future__ import annotations

import numpy as np
import pytest

from quadlog.conventions import (
    B_FLU_FRD,
    T_ENU_NED,
    body_matrix,
    body_to_frd,
    quat_enu_flu_to_ned_frd,
    quat_to_ned_frd,
    world_matrix,
    world_to_ned,
)
from quadlog.core.rotations import quat_to_rot


def test_the_general_frames_agree_with_the_ros_ones() -> None:
    np.testing.assert_array_equal(world_matrix("enu"), T_ENU_NED)
    np.testing.assert_array_equal(body_matrix("flu"), B_FLU_FRD)
    np.testing.assert_array_equal(world_matrix("nwu"), np.diag([1.0, -1.0, -1.0]))
    rng = np.random.default_rng(4)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    np.testing.assert_allclose(quat_to_ned_frd(q, "enu", "flu"), quat_enu_flu_to_ned_frd(q))
    # any triple: R_ned_frd = W R B^T, checked by matrices
    for world, body in (("nwu", "flu"), ("wsu", "rfu"), ("esd", "frd")):
        want = np.einsum("ij,njk,lk->nil", world_matrix(world), quat_to_rot(q), body_matrix(body))
        got = quat_to_rot(quat_to_ned_frd(q, world, body))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    for bad, why in (("xyz", "unknown"), ("nnu", "twice"), ("nwd", "left-handed")):
        with pytest.raises(ValueError, match=why):
            world_matrix(bad)
    # vectors: the signed permutation itself, bitwise
    v = np.random.default_rng(5).normal(size=(20, 3))
    np.testing.assert_array_equal(world_to_ned(v, "wsu"), v @ world_matrix("wsu").T)
    np.testing.assert_array_equal(body_to_frd(v, "rfu"), v @ body_matrix("rfu").T)


def test_the_compiled_quaternion_product_gives_the_numpy_bits() -> None:
    """Long logs multiply through the compiled kernel, short ones through numpy: the same
    operations in the same order, so every bit agrees, signed zeros, infinities and
    subnormals included (a fused multiply-add or another summation order would differ in the
    last bits); a NaN is a NaN in both (its sign bit, which no comparison sees, may differ)."""
    from quadlog import conventions
    from quadlog.core.rotations import qmul_rows

    rng = np.random.default_rng(11)
    n = conventions._QMUL_COMPILED_FROM + 17
    a = rng.normal(size=(n, 4)) * 10.0 ** rng.integers(-300, 300, size=(n, 1))
    b = rng.normal(size=(n, 4))
    special = [0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -1e308, 1.0 / 3.0]
    a[:64] = rng.choice(special, size=(64, 4))
    b[32:96] = rng.choice(special, size=(64, 4))
    a[100], b[100] = [-0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]  # products that are -0.0
    with np.errstate(all="ignore"):
        want = conventions._qmul_numpy(a, b)
        got = qmul_rows(a, b)
        # a broadcast constant (how the frame changes call it)
        c = np.broadcast_to(np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0]), a.shape)
        want_c, got_c = conventions._qmul_numpy(c, a), conventions._qmul(c, a)
    for g, w in ((got, want), (got_c, want_c)):
        nan = np.isnan(w)
        assert np.array_equal(np.isnan(g), nan)
        assert g[~nan].tobytes() == w[~nan].tobytes()
    assert np.isnan(want).any() and np.signbit(want[100, 0]) and want[100, 0] == 0  # they ran
