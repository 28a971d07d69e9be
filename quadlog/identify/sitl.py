"""The drag ArduPilot's software-in-the-loop simulator (SITL) gives its multicopter, and the EKF3
drag-fusion parameters that drag implies: the reference a ``tune --autopilot ardupilot`` on a
SITL log can be held to.

Numerics only. Sources read (ArduPilot/ardupilot, ``libraries/SITL``):

- ``SIM_Frame.cpp``, the frame model with rotor momentum drag (``mdrag_coef``, since Copter
  4.1), read as the public fork BaileySri/Open-Margins holds it (commit
  2702fab85308a7f38765263cf2d608fb789737d5; the 4.1.0-dev commit of the DeLorean logs,
  0b517cfc, is not in the index read): ``Frame::init`` sets the bluff-body area times drag
  coefficient from a reference test, ``drag_force = m g tan(refAngle)``, ``cos_tilt =
  cos(refAngle)``, ``airspeed_bf = refSpd cos_tilt``, ``ref_thrust = m g / cos_tilt``,
  ``momentum_drag = cos_tilt mdrag_coef airspeed_bf sqrt(ref_thrust rho_ref disc_area)``,
  ``areaCd = (drag_force - momentum_drag) / (0.5 rho_ref refSpd^2)``, and prints
  ``Suggested EK3_DRAG_BCOEF_* = m / areaCd, EK3_DRAG_MCOEF = momentum_drag / (m airspeed_bf)
  sqrt(1.225 / rho_ref)``; ``Frame::calculate_forces`` applies ``areaCd 0.5 rho u_a |u_a|``
  per body axis, with ``rho = get_air_density(altitude AMSL)``: in the version indexed as
  search-corpus file 28650951 the ISA pressure at that altitude (``AP_Baro::SimpleAtmosphere``)
  over ``287.26 (refTempC + 273.15)``, which :func:`sitl_air_density` computes (the fork above
  calls ``AP_Baro::get_air_density_for_alt_amsl``, the ISA density, 5 % higher at 600 m).
- ``SIM_Motor.cpp`` (``Motor::calculate_forces``): per motor the momentum drag
  ``mdrag_coef sqrt(rho true_prop_area) v_x (sqrt|T_y| + sqrt|T_z|)`` (x; y alike), with
  ``true_prop_area = disc_area / n_motors`` and ``T`` the motor's thrust: for ``n`` motors
  sharing ``m g / cos(tilt)`` the mass-normalised momentum drag is
  ``mdrag_coef sqrt(rho disc_area g / (m cos(tilt)))`` per m/s of body airspeed.
- ``SIM_Frame.h`` (ArduPilot/ardupilot commit 07b1fa1a09a5848348be5e03a92aca6dd82bfde9):
  the default model (``default_model``) every frame uses without a JSON model file: mass
  3.0 kg, refSpd 15.08 m/s, refAngle 45 deg, refAlt 593 m, refTempC 25 C, disc_area
  0.385 m^2, mdrag_coef 0.2, 4 motors.

Before this model (Copter 4.0 and older, ``SIM_Frame.cpp`` at commit
060581654e91296d26e1558b7c118b5052b9e60b) SITL's drag was linear and isotropic,
``-(g / terminal_velocity) v_air`` with ``terminal_velocity`` 15 m/s: ``D = 0.654 1/s``, no
bluff-body term (:func:`sitl_linear_drag`).

EKF3's prediction for the same airspeed, ``-(0.5 / BCOEF) rho_ekf u |u| - MCOEF dr u``
(:mod:`quadlog.identify.autopilot`, with ``dr`` and ``rho_ekf`` by the firmware's density
mapping), equals SITL's when ``MCOEF = momentum / dr`` and ``BCOEF = m rho_ekf / (areaCd
rho_sim)``: :func:`sitl_implied_ekf3`.
"""

from __future__ import annotations

import dataclasses
import math

__all__ = [
    "SITL_DEFAULT_MODEL",
    "SitlDrag",
    "sitl_air_density",
    "sitl_frame_drag",
    "sitl_implied_ekf3",
    "sitl_linear_drag",
]

GRAVITY = 9.80665
_ISA_R = 287.26  # J/(kg K): ArduPilot's ISA_GAS_CONSTANT
_SSL_PRESSURE = 101325.0
_RHO_SL = 1.225

SITL_DEFAULT_MODEL: dict[str, float] = {
    "mass": 3.0,
    "refSpd": 15.08,
    "refAngle": 45.0,
    "refAlt": 593.0,
    "refTempC": 25.0,
    "disc_area": 0.385,
    "mdrag_coef": 0.2,
    "num_motors": 4.0,
}
"""``SIM_Frame.h`` ``default_model`` (the fields the drag depends on)."""


def sitl_air_density(alt_amsl_m: float, temp_c: float = 25.0) -> float:
    """SITL's air density (kg/m^3) at ``alt_amsl_m``: ``AP_Baro::SimpleAtmosphere``'s pressure
    ratio (troposphere, geopotential height) times 101325 Pa, over ``287.26 (temp_c +
    273.15)`` (``Frame::get_air_density``; the model's ``refTempC``, not the weather)."""
    r_earth = 6356.766  # km
    h = (alt_amsl_m / 1000.0) * r_earth / (alt_amsl_m / 1000.0 + r_earth)
    theta = (288.15 - 6.5 * h) / 288.15
    delta = float(theta ** (34.163195 / 6.5))
    return _SSL_PRESSURE * delta / (_ISA_R * (temp_c + 273.15))


@dataclasses.dataclass(frozen=True)
class SitlDrag:
    """SITL's drag per unit mass: ``momentum`` (1/s, at hover thrust; at a tilt ``theta`` it
    is ``momentum / sqrt(cos(theta))``), ``bluff`` (1/m: ``areaCd 0.5 rho / m``), at the air
    density ``rho`` (kg/m^3), and the firmware's own printed suggestion
    (``suggested_bcoef``, ``suggested_mcoef``, for its reference conditions)."""

    area_cd: float
    momentum: float
    bluff: float
    rho: float
    suggested_bcoef: float
    suggested_mcoef: float


def sitl_frame_drag(alt_amsl_m: float, model: dict[str, float] | None = None) -> SitlDrag:
    """The drag SITL's frame model (:data:`SITL_DEFAULT_MODEL` unless ``model`` is given)
    applies at ``alt_amsl_m`` (module docstring)."""
    m = {**SITL_DEFAULT_MODEL, **(model or {})}
    mass = m["mass"]
    ang = math.radians(m["refAngle"])
    rho_ref = sitl_air_density(m["refAlt"], m["refTempC"])
    drag_force = mass * GRAVITY * math.tan(ang)
    cos_tilt = math.cos(ang)
    airspeed_bf = m["refSpd"] * cos_tilt
    ref_thrust = mass * GRAVITY / cos_tilt
    momentum_drag = (
        cos_tilt * m["mdrag_coef"] * airspeed_bf * math.sqrt(ref_thrust * rho_ref * m["disc_area"])
    )
    if momentum_drag > drag_force:
        mdrag = m["mdrag_coef"] * drag_force / momentum_drag
        area_cd = 0.0
        momentum_drag = drag_force
    else:
        mdrag = m["mdrag_coef"]
        area_cd = (drag_force - momentum_drag) / (0.5 * rho_ref * m["refSpd"] ** 2)
    sugg_b = mass / area_cd if area_cd > 0 else 0.0
    sugg_m = momentum_drag / (mass * airspeed_bf) * math.sqrt(_RHO_SL / rho_ref)
    rho = sitl_air_density(alt_amsl_m, m["refTempC"])
    momentum = mdrag * math.sqrt(rho * m["disc_area"] * GRAVITY / mass)
    return SitlDrag(area_cd, momentum, area_cd * 0.5 * rho / mass, rho, sugg_b, sugg_m)


def sitl_implied_ekf3(
    drag: SitlDrag, eas2tas: float, form: str = "sqrt_eas2tas", tilt_deg: float = 0.0
) -> dict[str, float]:
    """``EK3_DRAG_MCOEF`` and ``EK3_DRAG_BCOEF_X/Y`` whose EKF3 prediction equals SITL's drag
    ``drag`` at a tilt of ``tilt_deg`` (the momentum term grows as ``1 / sqrt(cos)`` with the
    thrust), for an EKF that reads ``eas2tas`` and maps it by ``form``
    (:func:`quadlog.identify.autopilot.ekf3_density_form`: ``"sqrt_eas2tas"``, before 4.6,
    ``dr = sqrt(EAS2TAS)``, ``rho_ekf = 1.225 dr``; ``"rho"``, ``dr = 1 / EAS2TAS^2`` and
    ``rho_ekf = 1.225 dr``)."""
    dr = math.sqrt(eas2tas) if form == "sqrt_eas2tas" else 1.0 / eas2tas**2
    rho_ekf = _RHO_SL * dr
    mom = drag.momentum / math.sqrt(math.cos(math.radians(tilt_deg)))
    bcoef = 0.5 * rho_ekf / drag.bluff if drag.bluff > 0 else 0.0
    return {"EK3_DRAG_MCOEF": mom / dr, "EK3_DRAG_BCOEF_X": bcoef, "EK3_DRAG_BCOEF_Y": bcoef}


def sitl_linear_drag(terminal_velocity: float = 15.0) -> float:
    """Copter 4.0 and older: SITL's isotropic linear drag ``g / terminal_velocity`` (1/s)."""
    return GRAVITY / terminal_velocity
