"""Numerics: rotations, the eight translational laws with their observers, thrust/attitude
extraction and the attitude law. Pure functions on arrays and tuples; no file I/O, no pandas,
no plotting.

The names below are imported on first use (:mod:`quadlog._lazy`): a module of the package
(``quadlog.core.signal``) is imported without the compiled laws.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from quadlog._lazy import lazy_names

if TYPE_CHECKING:
    from quadlog.core.attitude import attitude_torque, force_to_attitude
    from quadlog.core.laws import (
        METHODS,
        desired_force,
        law_params,
        method_id,
        observer_init,
        observer_update,
        run_law,
    )
    from quadlog.core.rotations import quat_to_rot, rot_to_quat

__all__ = [
    "METHODS",
    "attitude_torque",
    "desired_force",
    "force_to_attitude",
    "law_params",
    "method_id",
    "observer_init",
    "observer_update",
    "quat_to_rot",
    "rot_to_quat",
    "run_law",
]

__getattr__ = lazy_names(
    __name__,
    {
        "attitude_torque": "quadlog.core.attitude",
        "force_to_attitude": "quadlog.core.attitude",
        "METHODS": "quadlog.core.laws",
        "desired_force": "quadlog.core.laws",
        "law_params": "quadlog.core.laws",
        "method_id": "quadlog.core.laws",
        "observer_init": "quadlog.core.laws",
        "observer_update": "quadlog.core.laws",
        "run_law": "quadlog.core.laws",
        "quat_to_rot": "quadlog.core.rotations",
        "rot_to_quat": "quadlog.core.rotations",
    },
)
