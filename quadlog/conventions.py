"""Frames, units and the quaternion convention, stated once for the whole package.

Every other module imports these names instead of restating them.

- World frame: NED (x north, y east, z down). Gravity is ``+G * E3``.
- Body frame: FRD (x forward, y right, z down). Collective thrust ``f >= 0`` acts along ``-b3``.
- Attitude: unit quaternion, Hamilton product, scalar first ``(w, x, y, z)``, rotating body
  vectors into the world frame: ``v_world = R(q) @ v_body``.
- Time: raw stamps are ``int64`` nanoseconds; an aligned log uses ``float64`` seconds from its
  first sample, with the absolute start kept in metadata.
- SI units, radians.
- Drag: ``D = diag(d1, d2, d3)`` is mass-normalised (1/s); the drag force is
  ``F_w = -m R D R^T (v - v_w)`` and ``Lambda = m R D R^T`` (kg/s).
- ROS data is ENU world / FLU body (REP-103) and is converted at the reader or writer, never
  later: ``p_ned = T p_enu`` and ``R_ned_frd = T R_enu_flu B`` with the matrices below.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "B_FLU_FRD",
    "E3",
    "MAX_DRAG_D",
    "NS_PER_S",
    "T_ENU_NED",
    "G",
    "body_matrix",
    "body_to_frd",
    "enu_to_ned",
    "flu_to_frd",
    "frd_to_flu",
    "ned_to_enu",
    "quat_enu_flu_to_ned_frd",
    "quat_ned_frd_to_enu_flu",
    "quat_to_ned_frd",
    "world_matrix",
    "world_to_ned",
]

G: float = 9.80665
"""Standard gravity, m/s^2."""

E3: NDArray[np.float64] = np.array([0.0, 0.0, 1.0])
"""Unit vector along world z (down in NED)."""

NS_PER_S: int = 1_000_000_000

MAX_DRAG_D = 10.0
"""The largest mass-normalised drag coefficient quadlog accepts (1/s). Quadrotors have 0.01-1
1/s (PX4's EKF2_MCOEF defaults to 0.15); a value past this is a unit or sign error."""

T_ENU_NED: NDArray[np.float64] = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""Maps ENU world vectors to NED (and back: it is its own inverse)."""

B_FLU_FRD: NDArray[np.float64] = np.diag([1.0, -1.0, -1.0])
"""Maps FLU body vectors to FRD (and back)."""

# Quaternions of the two fixed rotations (scalar first): T is a half turn about (1, 1, 0)/sqrt(2),
# B a half turn about x.
_Q_T = np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])
_Q_B = np.array([0.0, 1.0, 0.0, 0.0])


def _as_n3(a: NDArray[np.float64]) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape[-1] != 3:
        msg = f"expected vectors with 3 components, got shape {arr.shape}"
        raise ValueError(msg)
    return arr


def enu_to_ned(vec: NDArray[np.float64]) -> NDArray[np.float64]:
    """World vectors ENU -> NED, shape ``(..., 3)``."""
    a = _as_n3(vec)
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


ned_to_enu = enu_to_ned
"""World vectors NED -> ENU (the map is an involution)."""


def flu_to_frd(vec: NDArray[np.float64]) -> NDArray[np.float64]:
    """Body vectors FLU -> FRD, shape ``(..., 3)``."""
    a = _as_n3(vec)
    return np.stack([a[..., 0], -a[..., 1], -a[..., 2]], axis=-1)


frd_to_flu = flu_to_frd
"""Body vectors FRD -> FLU (the map is an involution)."""


_QMUL_COMPILED_FROM = 4096
"""Rows from which :func:`_qmul` runs compiled (the same operations in the same order, so the
same bits: a test holds it to that), sparing the numpy path's temporaries on long logs."""


def _qmul(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """The Hamilton product ``a * b`` of ``(..., 4)`` quaternions, scalar first."""
    if (
        a.ndim == 2
        and a.shape == b.shape
        and a.shape[0] >= _QMUL_COMPILED_FROM
        and a.dtype == np.float64
        and b.dtype == np.float64
    ):
        from quadlog.core.rotations import qmul_rows

        return qmul_rows(a, b)
    return _qmul_numpy(a, b)


def _qmul_numpy(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_enu_flu_to_ned_frd(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Attitude FLU->ENU to FRD->NED, ``(..., 4)`` scalar first: ``q_T * q * q_B``.

    The result is made to have a non-negative scalar part.
    """
    qq = np.asarray(q, dtype=np.float64)
    out = _qmul(_qmul(np.broadcast_to(_Q_T, qq.shape), qq), np.broadcast_to(_Q_B, qq.shape))
    return np.where(out[..., :1] < 0.0, -out, out)


def quat_ned_frd_to_enu_flu(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Attitude FRD->NED to FLU->ENU (inverse of :func:`quat_enu_flu_to_ned_frd`)."""
    qq = np.asarray(q, dtype=np.float64)
    # T and B are half turns, so their inverses are their conjugates: -q_T, -q_B (same rotation).
    out = _qmul(_qmul(np.broadcast_to(_Q_T, qq.shape), qq), np.broadcast_to(_Q_B, qq.shape))
    return np.where(out[..., :1] < 0.0, -out, out)


# Frames named by the directions of their x, y, z axes, one letter each (a lab export's z-up
# world, "nwu", or ENU; a body "flu" or "frd"): the signed permutation that maps their vectors
# into NED (world) or FRD (body). Only right-handed triples are frames.
_WORLD_AXES = {
    "n": (0, 1.0),
    "s": (0, -1.0),
    "e": (1, 1.0),
    "w": (1, -1.0),
    "d": (2, 1.0),
    "u": (2, -1.0),
}
_BODY_AXES = {
    "f": (0, 1.0),
    "b": (0, -1.0),
    "r": (1, 1.0),
    "l": (1, -1.0),
    "d": (2, 1.0),
    "u": (2, -1.0),
}


def _axes_matrix(name: object, kind: str) -> NDArray[np.float64]:
    letters = _WORLD_AXES if kind == "world" else _BODY_AXES
    target = "NED" if kind == "world" else "FRD"
    example = "'ned', 'enu' or 'nwu'" if kind == "world" else "'frd' or 'flu'"
    if not isinstance(name, str) or len(name) != 3 or any(c not in letters for c in name):
        msg = (
            f"unknown {kind} frame {name!r}: name it by the directions of its x, y and z axes, "
            f"one of {''.join(letters)} each, e.g. {example}"
        )
        raise ValueError(msg)
    m = np.zeros((3, 3))
    for col, c in enumerate(name):
        row, sign = letters[c]
        m[row, col] = sign
    if sorted(letters[c][0] for c in name) != [0, 1, 2]:
        msg = f"{kind} frame {name!r} names one axis twice; it is not a frame"
        raise ValueError(msg)
    if round(float(np.linalg.det(m))) != 1:
        msg = f"{kind} frame {name!r} is left-handed; {target} needs a right-handed frame"
        raise ValueError(msg)
    return m


def world_matrix(world: str) -> NDArray[np.float64]:
    """The matrix that maps vectors of world frame ``world`` (axis letters n/s/e/w/u/d, e.g.
    ``"enu"``, ``"nwu"``, ``"ned"``) into NED. ValueError names a frame that is not one."""
    return _axes_matrix(world, "world")


def body_matrix(body: str) -> NDArray[np.float64]:
    """The matrix that maps vectors of body frame ``body`` (axis letters f/b/r/l/u/d, e.g.
    ``"flu"``, ``"frd"``) into FRD. ValueError names a frame that is not one."""
    return _axes_matrix(body, "body")


def _signed_permutation_apply(
    m: NDArray[np.float64], vec: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``m @ v`` for a signed permutation ``m``, exactly (a copy and sign flips, no sums)."""
    a = _as_n3(vec)
    cols = []
    for row in range(3):
        col = int(np.flatnonzero(m[row])[0])
        cols.append(a[..., col] if m[row, col] > 0 else -a[..., col])
    return np.stack(cols, axis=-1)


def _quat_of_rotation(m: NDArray[np.float64]) -> NDArray[np.float64]:
    """The unit quaternion (scalar first, w >= 0) of a proper rotation matrix ``m``."""
    tr = float(np.trace(m))
    cand = [1.0 + tr, 1.0 + m[0, 0] - m[1, 1] - m[2, 2], 1.0 - m[0, 0] + m[1, 1] - m[2, 2]]
    cand.append(1.0 - m[0, 0] - m[1, 1] + m[2, 2])
    k = int(np.argmax(cand))
    s = 2.0 * np.sqrt(cand[k])
    if k == 0:
        q = [s / 4, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif k == 1:
        q = [(m[2, 1] - m[1, 2]) / s, s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif k == 2:
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s]
    else:
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4]
    out = np.asarray(q, dtype=np.float64)
    return -out if out[0] < 0 else out


def world_to_ned(vec: NDArray[np.float64], world: str) -> NDArray[np.float64]:
    """World vectors from a declared frame (``"enu"``, ``"ned"``, or any right-handed axis
    triple of :func:`world_matrix` such as ``"nwu"``) to NED, exactly (sign flips and a copy)."""
    if world == "ned":
        return np.asarray(vec, dtype=np.float64)
    if world == "enu":
        return enu_to_ned(vec)
    return _signed_permutation_apply(world_matrix(world), vec)


def body_to_frd(vec: NDArray[np.float64], body: str) -> NDArray[np.float64]:
    """Body vectors from a declared frame (``"flu"``, ``"frd"``, or any right-handed axis
    triple of :func:`body_matrix`) to FRD, exactly."""
    if body == "frd":
        return np.asarray(vec, dtype=np.float64)
    if body == "flu":
        return flu_to_frd(vec)
    return _signed_permutation_apply(body_matrix(body), vec)


def quat_to_ned_frd(q: NDArray[np.float64], world: str, body: str) -> NDArray[np.float64]:
    """Attitude (body to world, scalar first) in declared frames to FRD->NED, ``w >= 0``.

    ``R_ned_frd = T_w R B_b`` with ``T_w = T_ENU_NED`` for an ENU world (identity for NED) and
    ``B_b = B_FLU_FRD`` for an FLU body (identity for FRD); any other right-handed axis
    triple (:func:`world_matrix`, :func:`body_matrix`, e.g. a lab's z-up ``"nwu"`` world) by
    its own signed permutation. Mixed declarations such as a z-up world with a z-down body
    (the Blackbird data) are handled the same way. ValueError names an unknown frame.
    """
    qq = np.asarray(q, dtype=np.float64)
    if world == "enu":
        qq = _qmul(np.broadcast_to(_Q_T, qq.shape), qq)
    elif world != "ned":
        qw = _quat_of_rotation(world_matrix(world))
        qq = _qmul(np.broadcast_to(qw, qq.shape), qq)
    if body == "flu":
        qq = _qmul(qq, np.broadcast_to(_Q_B, qq.shape))
    elif body != "frd":
        # R B with B mapping the declared body's vectors to FRD: q * q(B)^-1
        qb = _quat_of_rotation(body_matrix(body).T)
        qq = _qmul(qq, np.broadcast_to(qb, qq.shape))
    return np.where(qq[..., :1] < 0.0, -qq, qq)
