"""Numerics: rotations, the eight translational laws with their observers, thrust/attitude
extraction and the attitude law. Pure functions on arrays and tuples; no file I/O, no pandas,
no plotting.
"""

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
