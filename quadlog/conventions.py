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
    "body_to_frd",
    "enu_to_ned",
    "flu_to_frd",
    "frd_to_flu",
    "ned_to_enu",
    "quat_enu_flu_to_ned_frd",
    "quat_ned_frd_to_enu_flu",
    "quat_to_ned_frd",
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


def _qmul(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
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


def world_to_ned(vec: NDArray[np.float64], world: str) -> NDArray[np.float64]:
    """World vectors from a declared frame (``"enu"`` or ``"ned"``) to NED."""
    if world == "ned":
        return np.asarray(vec, dtype=np.float64)
    if world == "enu":
        return enu_to_ned(vec)
    msg = f"unknown world frame {world!r}; use 'enu' or 'ned'"
    raise ValueError(msg)


def body_to_frd(vec: NDArray[np.float64], body: str) -> NDArray[np.float64]:
    """Body vectors from a declared frame (``"flu"`` or ``"frd"``) to FRD."""
    if body == "frd":
        return np.asarray(vec, dtype=np.float64)
    if body == "flu":
        return flu_to_frd(vec)
    msg = f"unknown body frame {body!r}; use 'flu' or 'frd'"
    raise ValueError(msg)


def quat_to_ned_frd(q: NDArray[np.float64], world: str, body: str) -> NDArray[np.float64]:
    """Attitude (body to world, scalar first) in declared frames to FRD->NED, ``w >= 0``.

    ``R_ned_frd = T_w R B_b`` with ``T_w = T_ENU_NED`` for an ENU world (identity for NED) and
    ``B_b = B_FLU_FRD`` for an FLU body (identity for FRD). Mixed declarations such as a z-up
    world with a z-down body (the Blackbird data) are handled the same way.
    """
    for name, val, ok in (("world", world, ("enu", "ned")), ("body", body, ("flu", "frd"))):
        if val not in ok:
            msg = f"unknown {name} frame {val!r}; use {' or '.join(repr(o) for o in ok)}"
            raise ValueError(msg)
    qq = np.asarray(q, dtype=np.float64)
    if world == "enu":
        qq = _qmul(np.broadcast_to(_Q_T, qq.shape), qq)
    if body == "flu":
        qq = _qmul(qq, np.broadcast_to(_Q_B, qq.shape))
    return np.where(qq[..., :1] < 0.0, -qq, qq)
