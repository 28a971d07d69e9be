"""The drag-model family, fitted by least squares; the wind with a calibrated model.

Numerics only: arrays in, dataclasses out (no I/O, no pandas).

Per fitted body axis ``a`` of log ``k`` (NED/FRD, DESIGN.md section 1), with the body airspeed
``u = R^T (v - w_k)`` and its norm ``|u|``:

    acc_a [+ k_T T  (a = z)] = -(d_a s u_a + c_a |u| u_a) + b_{k,a}

============ =============================== ==============================================
form         ``s``                           ``c_a``
============ =============================== ==============================================
linear       1                               0          (the paper's ``D``)
quadratic    1                               fitted     (bluff-body term on ``|u|``, x, y)
rotor        ``sum(w) / rotor_ref``          0          (rotor drag scales with rotor speed)
aero         ``sum(w) / rotor_ref``          fitted     (x, y, z) and translational lift on z
============ =============================== ==============================================

``aero`` is the RotorPy-class rotor aerodynamics: each rotor's H-force ``-w_i K u_i`` sums to
``-K sum(w) u`` (the rotor form's term), the parasitic drag ``-c |u| u`` on the airspeed norm,
and each rotor's translational lift ``k_h (u_x^2 + u_y^2)`` along ``-b3``, which adds
``-k_L (u_x^2 + u_y^2)`` to ``acc_z`` (``k_L = 4 k_h / m``, 1/m; the rotors' own offsets
from the centre of mass add only terms in the body rate, ``w x r_i``, that the form leaves
out). The lift is a thrust the logged (commanded) thrust does not hold: the mixer maps a
commanded thrust to rotor speeds by ``k w^2`` alone, so ``sqrt(T)`` still gives the rotor
speeds and the lift is a force of its own on z. The equation of z is then

    acc_z + k_T T = -(d_3 s u_z + c_3 |u| u_z + k_L (u_x^2 + u_y^2)) + b_z

============ ==================================================================================
thrust map   the z axis's thrust term (``thrust_map`` of :func:`fit_model`)
============ ==================================================================================
scale        ``k_T T``                      (the default; every older file reads as this)
airspeed     ``k_T T + k_Tu |u| T``         (``= k_T (1 + k_u |u|) T``, ``k_u = k_Tu / k_T``:
                                            a rotor's thrust per command grows with airspeed)
============ ==================================================================================

The rotor form's ``w`` are measured rotor speeds (``rotor_speed_*``, rad/s), or, without them,
motor commands (``motor_command_*``, 0..1) through :func:`rotor_from_commands`: a rotor's
thrust is ``(1 - f) x + f x^2`` of its command ``x`` (PX4's ``THR_MDL_FAC`` = ``f``) and its
speed is proportional to the square root of its thrust, so ``w_i ~ sqrt((1 - f) x_i + f
x_i^2)``; only the ratio to ``rotor_ref`` enters, so the unknown constant cancels.

The rotor form's ``w`` without rotor speeds or commands is the collective thrust's square
root, ``w ~ sqrt(T / T_hover)`` (``rotor_input = "thrust"``; the logged thrust is the command,
so the rotors' lag and any thrust it misses enter the scale).

``acc`` is the body specific force, ``b_{k,a}`` the accelerometer offset of flight ``k``: its
own (``per-flight``), or that of its offset group ``g(k)`` (a vehicle configuration: sensor
mounting, firmware, controller), shared by the group's flights and fitted jointly with the
coefficients in the same least-squares solve (``fit_model(groups=...)``), then held for the
group's new flights. With groups the covariance has two levels: the HAC of the residuals
within each flight and the flight-to-flight scatter of a flight's own offset about its
group's (from the residual flight means), which also widens each held offset for a new
flight.
The quadratic term is fitted on the horizontal body axes only (as EKF2's ``BCOEF_X/Y``): on z
it is nearly collinear with the thrust map over flights at constant heading. ``T`` is the z
axis's thrust input (newtons with ``k_T = 1/m`` known, or a normalised thrust or
``sum w_i^2`` with the map ``k_T`` fitted; the map then absorbs the z offset, which is
collinear with it when the thrust barely varies). For a known wind every parameter enters linearly:
one least-squares solve per axis (:func:`fit_model`). With the model held, the wind of a new
flight enters through ``u`` (nonlinearly for the quadratic form) and is solved by Gauss-Newton,
constant or per time window (:func:`fit_wind`); its covariance is the HAC sandwich of the
wind's own scores plus the calibration's uncertainty propagated through
``dw/dtheta = (G'G)^-1 G' J_theta`` (coefficients, thrust map and the held offset, whose
variance includes the spread between calibration flights).

Model selection (:func:`select_model`) is by held-out error across flights: each calibration
flight in turn is left out, every form is fitted on the others, holds the left-out flight's
offset (its group's, or the others' mean) and fits its wind, which is compared with the known
one; the forms are ranked by that mean wind error (by the held-out specific-force RMS when a
fold's wind is not determined). The simplest form within the tie margin of the best is
chosen (``SELECT_TOLERANCE`` of it, and at least the standard error of a mean wind error);
tied forms whose held-out winds differ beyond both intervals are reported. The same held-out
wind errors floor a new flight's wind variance (``heldout_wind_rms``). A wind's airspeed is
judged against the calibrated range at the corner of its 95 % box that gives the highest (and
the lowest) airspeed (:attr:`WindFit.airspeed_p95_far`), not at the estimate.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from quadlog.core.jit import jit
from quadlog.identify.fit import andrews_bandwidth, hac_from_scores, quadratic_term

__all__ = [
    "FORMS",
    "MIN_FOLDS",
    "ROTOR_FORMS",
    "SELECT_TOLERANCE",
    "VERTICAL_MIN_RATIO",
    "DragModel",
    "FormsWind",
    "ModelData",
    "ModelSelection",
    "WindFit",
    "default_components",
    "fit_model",
    "fit_wind",
    "fit_wind_forms",
    "fold_winds",
    "heldout_wind_rms",
    "loo_folds",
    "model_equation",
    "predict",
    "rotor_from_commands",
    "rotor_kind",
    "select_model",
]

FORMS = ("linear", "quadratic", "rotor", "aero")
ROTOR_FORMS = ("rotor", "aero")  # the forms whose linear term scales with the rotor speed
THRUST_MAPS = ("scale", "airspeed")
SELECT_TOLERANCE = 0.02  # a richer form must lower the held-out RMS by more than 2 %
Z95 = 1.959963984540054
SINGULAR = 1e10  # condition number of G'G beyond which a window's wind is not determined
SUBSAMPLE = 100_000  # Gauss-Newton iterates on about this many samples before the full log
VERTICAL_MIN_RATIO = 0.1  # d3 below a tenth of the horizontal d: vertical wind not estimated
MIN_FOLDS = 3  # left-out flights for a held-out wind error to floor a new flight's interval


@dataclasses.dataclass(frozen=True)
class ModelData:
    """Samples of one flight: ``t`` (N,) s, ``acc`` (N, 3) body specific force (m/s^2), ``v``
    (N, 3) world velocity (m/s), ``r`` (N, 3, 3) attitude, optional ``thrust`` (N,) the z
    axis's thrust input with ``thrust_scale`` (1/m for newtons, None to fit the map), optional
    ``rotor`` (N,) sum of rotor speeds (rad/s, or of :func:`rotor_from_commands`) for the
    rotor form, ``rotor_source`` what it was built from (said in the outputs)."""

    t: NDArray[np.float64]
    acc: NDArray[np.float64]
    v: NDArray[np.float64]
    r: NDArray[np.float64]
    thrust: NDArray[np.float64] | None = None
    thrust_scale: float | None = None
    rotor: NDArray[np.float64] | None = None
    name: str = ""
    rotor_source: str | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclasses.dataclass(frozen=True)
class DragModel:
    """A calibrated force model. ``d`` (1/s) and ``c`` (1/m) per body axis (0 where not
    fitted or not in the form); ``thrust_scale`` the z axis's thrust map (None without z);
    ``offset`` (m/s^2) the accelerometer offset held for new flights (the calibration
    flights' mean; ``offsets`` per flight); ``cov`` the covariance of ``theta`` (named in
    ``theta_names``: coefficients, fitted thrust map, held offset); ``airspeed_range`` (m/s)
    the range of ``|u|`` the model was calibrated over. ``thrust_map`` ``"scale"`` or
    ``"airspeed"`` (then ``thrust_airspeed`` is ``k_Tu``, the map's ``|u| T`` coefficient);
    ``rotor_input`` ``"rotor_speeds"`` or ``"motor_commands"`` (with ``command_factor``, the
    ``f`` of :func:`rotor_from_commands`) for the rotor form."""

    form: str
    axes: tuple[int, ...]
    d: NDArray[np.float64]
    c: NDArray[np.float64]
    thrust_scale: float | None
    thrust_scale_fitted: bool
    rotor_ref: float | None
    offset: NDArray[np.float64]
    offsets: NDArray[np.float64]
    theta_names: list[str]
    cov: NDArray[np.float64]
    airspeed_range: tuple[float, float]
    n_samples: int
    rss: float = 0.0
    rmse: tuple[float, ...] = ()
    r2: tuple[float, ...] = ()
    flights: tuple[str, ...] = ()
    winds: NDArray[np.float64] | None = None
    thrust_map: str = "scale"
    thrust_airspeed: float = 0.0
    rotor_input: str | None = None
    command_factor: float = 0.0
    # offsets per vehicle configuration (``fit_model(groups=...)``): the group names, each
    # group's offset (G, 3), each calibration flight's group, and the sd (m/s^2, per axis;
    # NaN where the flights do not tell) of a flight's own offset about its group's; empty
    # and None for per-flight offsets (``offset`` is then their mean)
    offset_groups: tuple[str, ...] = ()
    group_offsets: NDArray[np.float64] | None = None
    flight_groups: tuple[str, ...] = ()
    offset_scatter: NDArray[np.float64] | None = None
    # the degrees of freedom of a new flight's own offset variance, per axis (NaN: none):
    # the group scatter's (flights less the flight-level parameters), or per flight the
    # flights' spread's (flights - 1); None for older files (the normal quantile)
    offset_dof: NDArray[np.float64] | None = None
    rotor_thrust: str | None = None  # rotor_input "thrust": the thrust column it was fed
    # 1/m: the aero form's translational lift k_L on z (acc_z gains -k_L (u_x^2 + u_y^2))
    lift: float = 0.0
    # (3,) m/s: the RMS of the calibration's leave-one-flight-out wind errors per world
    # component (NaN where not estimated; None: too few folds): a new flight's wind variance
    # is at least its square, so that the interval carries the form's misfit the
    # calibration flights themselves show
    heldout_wind_rms: NDArray[np.float64] | None = None
    heldout_folds: int = 0  # the left-out flights heldout_wind_rms is the RMS of
    # m/s^2: the mean over ``--model auto``'s left-out flights of the held-out RMS of the
    # specific force (over the fitted axes; :attr:`ModelSelection.heldout_rms`); None
    # without a selection. ``rmse`` is the in-sample RMS per fitted axis
    heldout_rms: float | None = None
    # the forms that tied with this one in ``--model auto``'s selection (each calibrated on
    # the same flights): a new flight's wind is fitted with each of them too, and this
    # form's interval widened to cover theirs (:func:`fit_wind_forms`)
    tied: tuple[DragModel, ...] = ()

    @property
    def offset_mode(self) -> str:
        """``group`` (one offset per vehicle configuration) or ``per-flight``."""
        return "group" if self.group_offsets is not None else "per-flight"

    def for_group(self, group: str | None) -> DragModel:
        """The model with ``group``'s offset held (``theta`` and ``cov`` restricted to that
        offset, named as a per-flight model's held offset), as :func:`fit_wind` takes it;
        ``None`` is the one group when there is one. A per-flight model is returned as it is
        for ``None``; naming a group for it, or a group it does not have, is a ValueError."""
        if self.group_offsets is None:
            if group is None:
                return self
            msg = (
                f"holds an offset per calibration flight (a new flight gets their mean), "
                f"no offset groups: there is no group {group!r}"
            )
            raise ValueError(msg)
        if group is None:
            if len(self.offset_groups) != 1:
                msg = (
                    f"holds an offset for each of the groups {', '.join(self.offset_groups)}: "
                    "name the new flight's"
                )
                raise ValueError(msg)
            group = self.offset_groups[0]
        if group not in self.offset_groups:
            msg = f"has no offset group {group!r} (its groups: {', '.join(self.offset_groups)})"
            raise ValueError(msg)
        g = self.offset_groups.index(group)
        keep: list[int] = []
        names: list[str] = []
        for i, n in enumerate(self.theta_names):
            if not n.startswith("offset_"):
                keep.append(i)
                names.append(n)
            elif n == f"offset_{n[7]}[{group}]":
                keep.append(i)
                names.append(n[:8])
        return dataclasses.replace(
            self,
            offset=self.group_offsets[g].copy(),
            theta_names=names,
            cov=self.cov[np.ix_(keep, keep)],
            tied=tuple(t.for_group(group) for t in self.tied),
        )

    def thrust_airspeed_relative(self) -> tuple[float, float] | None:
        """``k_u = k_Tu / k_T`` (1/(m/s)) and its standard deviation (delta method from the
        calibration's covariance); None without an airspeed map."""
        if self.thrust_map != "airspeed" or not self.thrust_scale:
            return None
        kt = float(self.thrust_scale)
        ku = self.thrust_airspeed / kt
        j = np.zeros(len(self.theta_names))
        j[self.theta_names.index("thrust_airspeed")] = 1.0 / kt
        if "thrust_scale" in self.theta_names:
            j[self.theta_names.index("thrust_scale")] = -self.thrust_airspeed / kt**2
        var = float(j @ self.cov @ j) if self.cov.shape[0] == j.shape[0] else float("nan")
        return ku, math.sqrt(max(var, 0.0))

    def coefficient_names(self) -> list[str]:
        out = []
        for a in self.axes:
            out.append(f"d{a + 1}")
            if (self.form == "quadratic" and a < 2) or self.form == "aero":
                out.append(f"c{a + 1}")
            if self.form == "aero" and a == 2:
                out.append("lift")
        return out

    def theta(self) -> NDArray[np.float64]:
        vals = []
        for n in self.theta_names:
            if n.startswith("offset_") and n.endswith("]"):  # a group's: offset_x[name]
                assert self.group_offsets is not None
                g = self.offset_groups.index(n[len("offset_x[") : -1])
                vals.append(float(self.group_offsets[g, "xyz".index(n[7])]))
            elif n.startswith("offset_"):
                vals.append(float(self.offset["xyz".index(n[-1])]))
            elif n == "thrust_scale":
                vals.append(float(self.thrust_scale or 0.0))
            elif n == "thrust_airspeed":
                vals.append(float(self.thrust_airspeed))
            elif n == "lift":
                vals.append(float(self.lift))
            else:
                arr = self.d if n[0] == "d" else self.c
                vals.append(float(arr[int(n[1]) - 1]))
        return np.asarray(vals, dtype=np.float64)


@dataclasses.dataclass(frozen=True)
class WindFit:
    """Wind per window: ``wind`` (W, 3) m/s NED (z is 0 and ``components == 2`` when it is
    not estimated), ``cov`` (W, 3, 3) with the calibration's uncertainty, ``cov_data`` the
    part from this flight's noise alone; ``windows`` (W, 2) s; ``airspeed_p95`` (W,) m/s."""

    wind: NDArray[np.float64]
    cov: NDArray[np.float64]
    cov_data: NDArray[np.float64]
    windows: NDArray[np.float64]
    components: int
    airspeed_p95: NDArray[np.float64]
    rmse: tuple[float, ...]
    n_samples: NDArray[np.int64]
    iterations: int
    # (W,) m/s: the 95th percentile of the airspeed with the wind at the corner of its 95 %
    # box that gives the highest one (inf where the interval is not finite): what the
    # calibrated-range gate judges, so that an underestimated wind cannot pass it
    airspeed_p95_far: NDArray[np.float64] | None = None
    # (W,) m/s: likewise the 5th percentile at the corner that gives the lowest (0 where the
    # interval is not finite): the gate at the calibrated range's low end
    airspeed_p5_far: NDArray[np.float64] | None = None
    # (W, 3): the effective degrees of freedom of each component's variance (Satterthwaite;
    # inf where every part is known or estimated from many samples): the 95 % interval is
    # Student's t with them, since a new flight's offset variance comes from few flights
    dof: NDArray[np.float64] | None = None

    def quantile(self) -> NDArray[np.float64]:
        """(W, 3) the 97.5 % quantile each component's interval takes: Student's t with
        :attr:`dof` (the normal's where it is infinite or not given)."""
        out = np.full(self.wind.shape, Z95)
        if self.dof is not None:
            out = t_quantile(self.dof)
        return out

    def ci95(self) -> NDArray[np.float64]:
        """(W, 3, 2) intervals; NaN for components not estimated."""
        sd = np.sqrt(np.clip(np.einsum("wii->wi", self.cov), 0.0, None))
        q = self.quantile()
        out = np.stack([self.wind - q * sd, self.wind + q * sd], axis=2)
        out[:, self.components :, :] = np.nan
        return out


def t_quantile(dof: NDArray[np.float64]) -> NDArray[np.float64]:
    """Student's t 97.5 % quantile for each of ``dof`` (the normal's, 1.96, where infinite)."""
    from scipy.stats import t as student_t  # numerics' own dependency; loaded when needed

    d = np.asarray(dof, dtype=np.float64)
    out = np.full(d.shape, Z95)
    fin = np.isfinite(d) & (d > 0)
    out[fin] = student_t.ppf(0.975, d[fin])
    return out


def rotor_from_commands(
    commands: NDArray[np.float64] | Sequence[NDArray[np.float64]], factor: float = 0.0
) -> NDArray[np.float64]:
    """``sum_i sqrt((1 - f) x_i + f x_i^2)`` over motor commands ``x_i`` (0..1, one row per
    motor or ``(k, N)``): a quantity proportional to the rotor-speed sum.

    PX4's thrust model (``THR_MDL_FAC`` = ``f``, ``src/lib/mixer_module/motor_params.c``):
    ``rel_thrust = f x^2 + (1 - f) x`` for the motor signal ``x``; rotor thrust is ``k w^2``,
    so ``w ~ sqrt(rel_thrust)``. PX4's ``actuator_motors.control[i]`` is already the relative
    thrust: the mixer applies the inverse of the thrust model after it (``FunctionMotors::
    updateValues``, ``src/lib/mixer_module/functions/FunctionMotors.hpp``, PX4-Autopilot
    commit 2a26f9a6), so for those commands ``f = 0``. Commands below 0 (or a NaN: stopped)
    count as 0.
    """
    if not 0.0 <= factor <= 1.0:
        msg = f"the thrust model factor must be from 0 to 1, got {factor}"
        raise ValueError(msg)
    x = np.nan_to_num(np.asarray(commands, dtype=np.float64), nan=0.0)
    x = np.clip(x, 0.0, None)
    out: NDArray[np.float64] = np.sum(np.sqrt((1.0 - factor) * x + factor * x * x), axis=0)
    return out


def _check_form(form: str, data: Sequence[ModelData]) -> None:
    if form not in FORMS:
        msg = f"model form must be one of {', '.join(FORMS)}, got {form!r}"
        raise ValueError(msg)
    if form in ROTOR_FORMS and any(d.rotor is None for d in data):
        msg = f"the {form} form needs rotor speeds (or motor commands) in every log"
        raise ValueError(msg)


def _airspeed(d: ModelData, w: NDArray[np.float64]) -> NDArray[np.float64]:
    out: NDArray[np.float64] = np.einsum("nji,nj->ni", d.r, d.v - w)
    return out


def lift_term(u: NDArray[np.float64]) -> NDArray[np.float64]:
    """The translational lift's regressor: ``u_x^2 + u_y^2``, the body airspeed in the rotor
    disc plane squared (``(n, 3)`` in, ``(n,)`` out)."""
    out: NDArray[np.float64] = u[:, 0] ** 2 + u[:, 1] ** 2
    return out


def _scale(d: ModelData, form: str, rotor_ref: float | None) -> NDArray[np.float64] | float:
    if form in ROTOR_FORMS:
        assert d.rotor is not None and rotor_ref is not None
        out: NDArray[np.float64] = d.rotor / rotor_ref
        return out
    return 1.0


def _target(d: ModelData, a: int, scale: float | None) -> NDArray[np.float64]:
    """Left-hand side of axis ``a``: ``acc_a`` (+ ``k_T T`` on z with the map known)."""
    y = d.acc[:, a].copy()
    if a == 2 and scale is not None:
        assert d.thrust is not None
        y += scale * d.thrust
    return y


def _axis_design(
    form: str,
    a: int,
    data: Sequence[ModelData],
    winds: NDArray[np.float64],
    rotor_ref: float | None,
    fit_scale: bool,
    thrust_map: str = "scale",
    offset_of: Sequence[int] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], list[str]]:
    """Design matrix, left-hand side and parameter names of axis ``a`` over all flights;
    ``offset_of[k]`` the offset column of flight ``k`` (its own by default; one per offset
    group, shared by the group's flights)."""
    nk = len(data)
    col_of = list(range(nk)) if offset_of is None else [int(g) for g in offset_of]
    n_off = max(col_of) + 1 if col_of else 0
    airspeed_map = a == 2 and thrust_map == "airspeed"
    quad = (form == "quadratic" and a < 2) or form == "aero"
    lift = form == "aero" and a == 2
    names = [f"d{a + 1}"] + ([f"c{a + 1}"] if quad else [])
    # the z offset and a fitted thrust map are collinear when the thrust barely varies (as in
    # level flight): the map absorbs the z offset instead (an error of b_z / g, well under 1 %
    # for an accelerometer), so that the map itself stays the applied thrust the WSO needs
    z_off = not (a == 2 and fit_scale)
    if z_off:
        names += [f"offset_{'xyz'[a]}[{g}]" for g in range(n_off)]
    if a == 2 and fit_scale:
        names.append("thrust_scale")
    if airspeed_map:
        names.append("thrust_airspeed")
    if lift:
        names.append("lift")
    xs = []
    ys = []
    for k, d in enumerate(data):
        u = _airspeed(d, winds[k])
        s = _scale(d, form, rotor_ref)
        cols = [-s * u[:, a]]
        if quad:
            cols.append(-quadratic_term(u, a))
        one = np.zeros((len(d), n_off if z_off else 0))
        if z_off:
            one[:, col_of[k]] = 1.0
        x = np.column_stack([*cols, one])
        if a == 2 and fit_scale:
            assert d.thrust is not None
            x = np.column_stack([x, -d.thrust])
        if airspeed_map:
            assert d.thrust is not None
            x = np.column_stack([x, -np.linalg.norm(u, axis=1) * d.thrust])
        if lift:
            x = np.column_stack([x, -lift_term(u)])
        xs.append(x)
        ys.append(_target(d, a, None if fit_scale or a != 2 else d.thrust_scale))
    return np.concatenate(xs), np.concatenate(ys), names


def fit_model(
    data: Sequence[ModelData],
    form: str,
    winds: NDArray[np.float64] | Sequence[Sequence[float]],
    axes: Sequence[int] = (0, 1),
    thrust_map: str = "scale",
    groups: Sequence[str] | None = None,
) -> DragModel:
    """Fit ``form`` on ``data`` with each flight's wind held at ``winds`` (K, 3) m/s NED.

    ``thrust_map`` ``"scale"`` (``k_T T`` on z) or ``"airspeed"`` (``k_T T + k_Tu |u| T``).
    ``groups``: the offset group of each flight (a vehicle configuration: one accelerometer
    offset shared by its flights, fitted jointly with the coefficients); None gives each
    flight an offset of its own (``per-flight``: a new flight then gets their mean).
    Every coefficient and offset enters linearly: one least-squares solve per axis; the
    covariance is the Newey-West sandwich over all parameters (lags within one flight, the
    bandwidth from the scores by Andrews' AR(1) rule); with groups, on the residuals within
    each flight plus the flight-to-flight scatter of the offset (from the residual flight
    means), which also widens each held group offset for a new flight.
    """
    _check_form(form, data)
    if thrust_map not in THRUST_MAPS:
        msg = f"thrust map must be one of {', '.join(THRUST_MAPS)}, got {thrust_map!r}"
        raise ValueError(msg)
    ax = tuple(sorted({int(a) for a in axes}))
    if thrust_map == "airspeed" and 2 not in ax:
        msg = "the airspeed thrust map is on the z axis: fit it with the z axis"
        raise ValueError(msg)
    w = np.asarray(winds, dtype=np.float64).reshape(len(data), 3)
    if 2 in ax and any(d.thrust is None for d in data):
        msg = "the z axis needs a thrust input in every log"
        raise ValueError(msg)
    nk = len(data)
    if groups is not None and len(groups) != nk:
        msg = f"{len(groups)} offset groups for {nk} flights"
        raise ValueError(msg)
    group_names = tuple(dict.fromkeys(str(g) for g in groups)) if groups is not None else ()
    col_of = [group_names.index(str(g)) for g in groups] if groups is not None else list(range(nk))
    n_off = max(col_of) + 1
    fit_scale = 2 in ax and any(d.thrust_scale is None for d in data)
    rotor_ref = None
    if form in ROTOR_FORMS:
        rotor_ref = float(np.median(np.concatenate([np.asarray(d.rotor) for d in data])))
        if not rotor_ref > 0:
            msg = "the rotor speeds' median is not positive"
            raise ValueError(msg)
    flight = np.concatenate([np.full(len(d), k) for k, d in enumerate(data)])
    bounds = np.cumsum([0, *(len(d) for d in data)])
    names: list[str] = []
    params: list[NDArray[np.float64]] = []
    scores: list[NDArray[np.float64]] = []
    breads: list[NDArray[np.float64]] = []
    between: list[NDArray[np.float64]] = []  # per axis: the flight-level part of the meat
    scatter = np.full(3, np.nan)  # m/s^2: sd of a flight's offset about its group's
    scatter_dof = np.full(3, np.nan)  # the degrees of freedom it is estimated with
    res = []
    r2: list[float] = []
    spread = None  # the per-flight fit's offsets, when the residuals cannot tell the scatter
    for a in ax:
        x, y, nm = _axis_design(form, a, data, w, rotor_ref, fit_scale, thrust_map, col_of)
        beta, *_ = np.linalg.lstsq(x, y, rcond=None)
        e = y - x @ beta
        names += nm
        params.append(np.asarray(beta, dtype=np.float64))
        meat_b = np.zeros((x.shape[1], x.shape[1]))
        has_off = any(n.startswith("offset_") for n in nm)
        if groups is not None and has_off:
            # a two-level error: each flight's own offset about its group's (constant over
            # the flight) and the noise within the flight; the first from the residual
            # flight means, with the degrees of freedom the flight-level parameters take
            means = np.array([e[i0:i1].mean() for i0, i1 in itertools.pairwise(bounds)])
            n_coef = len([n for n in nm if not n.startswith("offset_")])
            dof = nk - n_off - n_coef
            if dof > 0:
                scatter[a] = math.sqrt(float(np.sum(means**2)) / dof)
                scatter_dof[a] = dof
            elif n_off < nk:
                # too few flights to tell it from the residuals: the spread of per-flight
                # offsets about their group's mean stands in (an upper bound: a flight's own
                # offset also takes up drag), pooled over the groups
                if spread is None:
                    spread = fit_model(data, form, w, ax, thrust_map).offsets
                dev = spread[:, a] - np.array(
                    [
                        spread[[j for j in range(nk) if col_of[j] == col_of[k]], a].mean()
                        for k in range(nk)
                    ]
                )
                scatter[a] = math.sqrt(float(np.sum(dev**2)) / (nk - n_off))
                # an upper bound already: no Student widening on top (scatter_dof stays NaN)
            if math.isfinite(scatter[a]):
                sums = np.stack([x[i0:i1].sum(axis=0) for i0, i1 in itertools.pairwise(bounds)])
                meat_b = scatter[a] ** 2 * (sums.T @ sums)
            e = e - means[flight]  # the HAC on the residuals within each flight
        scores.append(x * e[:, None])
        breads.append(x.T @ x)
        between.append(meat_b)
        res.append(y - x @ beta)
        ss = float(np.sum((y - y.mean()) ** 2))
        ee = res[-1]
        r2.append(1.0 - float(ee @ ee) / ss if ss > 0 else float("nan"))
    sc = np.concatenate(scores, axis=1)
    p = sc.shape[1]
    bread = np.zeros((p, p))
    meat_between = np.zeros((p, p))
    i0 = 0
    for b, mb in zip(breads, between, strict=True):
        bread[i0 : i0 + b.shape[0], i0 : i0 + b.shape[0]] = b
        meat_between[i0 : i0 + b.shape[0], i0 : i0 + b.shape[0]] = mb
        i0 += b.shape[0]
    coef_cols = [i for i, n in enumerate(names) if n[0] in "dc" and not n.startswith("offset")]
    bw = andrews_bandwidth(sc[:, coef_cols])
    cov_all = hac_from_scores(sc, bw, flight, bread)
    if np.any(meat_between):
        b_inv = np.linalg.pinv(bread)
        cov_all = cov_all + b_inv @ meat_between @ b_inv
    theta = np.concatenate(params)
    val = dict(zip(names, theta, strict=True))
    d = np.zeros(3)
    c = np.zeros(3)
    col_offs = np.zeros((n_off, 3))
    for a in ax:
        d[a] = val[f"d{a + 1}"]
        c[a] = val.get(f"c{a + 1}", 0.0)
        for g in range(n_off):
            col_offs[g, a] = val.get(f"offset_{'xyz'[a]}[{g}]", 0.0)
    offs = col_offs[col_of]
    scale = None
    if 2 in ax:
        scale = float(val["thrust_scale"]) if fit_scale else data[0].thrust_scale
    # theta = coefficients, thrust map, held offsets (per-flight: their mean; with groups,
    # each group's): a linear map T of all parameters
    tnames = [n for n in names if not n.startswith("offset")]
    off_axes = [a for a in ax if f"offset_{'xyz'[a]}[0]" in names]
    if groups is None:
        tnames += [f"offset_{'xyz'[a]}" for a in off_axes]
    else:
        tnames += [f"offset_{'xyz'[a]}[{g}]" for a in off_axes for g in group_names]
    t_map = np.zeros((len(tnames), p))
    for i, n in enumerate(tnames):
        if n.startswith("offset_") and groups is None:
            for k in range(nk):
                t_map[i, names.index(f"{n}[{k}]")] = 1.0 / nk
        elif n.startswith("offset_"):
            g = group_names.index(n[len("offset_x[") : -1])
            t_map[i, names.index(f"{n[: len('offset_x')]}[{g}]")] = 1.0
        else:
            t_map[i, names.index(n)] = 1.0
    cov = t_map @ cov_all @ t_map.T
    if groups is None and nk > 1:  # a new flight's offset is as uncertain as theirs differ
        for a in off_axes:
            i = tnames.index(f"offset_{'xyz'[a]}")
            cov[i, i] += float(np.var(offs[:, a], ddof=1))
    elif groups is not None:  # a new flight's own offset scatters about its group's
        for a in (a for a in off_axes if math.isfinite(scatter[a])):
            for gname in group_names:
                i = tnames.index(f"offset_{'xyz'[a]}[{gname}]")
                cov[i, i] += float(scatter[a] ** 2)
    speeds = np.concatenate(
        [np.linalg.norm(_airspeed(dd, w[k]), axis=1) for k, dd in enumerate(data)]
    )
    r = np.stack(res, axis=1)
    return DragModel(
        form=form,
        axes=ax,
        d=d,
        c=c,
        thrust_scale=scale,
        thrust_scale_fitted=fit_scale,
        rotor_ref=rotor_ref,
        offset=offs.mean(axis=0) if groups is None else col_offs.mean(axis=0),
        offsets=offs,
        theta_names=tnames,
        cov=cov,
        airspeed_range=(float(speeds.min()), float(speeds.max())),
        n_samples=int(r.shape[0]),
        rss=float(np.sum(r**2)),
        rmse=tuple(float(x) for x in np.sqrt(np.mean(r**2, axis=0))),
        r2=tuple(r2),
        flights=tuple(dd.name for dd in data),
        winds=w,
        thrust_map=thrust_map,
        thrust_airspeed=float(val.get("thrust_airspeed", 0.0)),
        lift=float(val.get("lift", 0.0)),
        rotor_input=_rotor_input(data) if form in ROTOR_FORMS else None,
        offset_groups=group_names,
        group_offsets=col_offs if groups is not None else None,
        flight_groups=tuple(str(g) for g in groups) if groups is not None else (),
        offset_scatter=scatter if groups is not None else None,
        offset_dof=scatter_dof if groups is not None else np.full(3, float(nk - 1)),
    )


def rotor_kind(source: str | None) -> str:
    """``motor_commands``, ``thrust`` or ``rotor_speeds``: what a rotor input came from."""
    src = source or ""
    if src.startswith("motor commands"):
        return "motor_commands"
    if src.startswith("thrust"):
        return "thrust"
    return "rotor_speeds"


def _rotor_input(data: Sequence[ModelData]) -> str:
    """``motor_commands`` when the rotor input came from commands, ``thrust`` from the
    collective thrust, else ``rotor_speeds``; the logs must agree (one ``rotor_ref``)."""
    kinds = {rotor_kind(dd.rotor_source) for dd in data}
    if len(kinds) > 1:
        msg = f"the logs' rotor inputs differ ({', '.join(sorted(kinds))})"
        raise ValueError(msg)
    return kinds.pop()


def predict(
    model: DragModel, d: ModelData, wind: NDArray[np.float64] | Sequence[float]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(y, pred)``, each (N, n_axes): the left-hand sides and the model's prediction with
    the held offset and the given wind (3,) m/s NED."""
    w = np.asarray(wind, dtype=np.float64)
    u = _airspeed(d, w)
    s = _scale(d, model.form, model.rotor_ref)
    ys = []
    ps = []
    for a in model.axes:
        ys.append(_target(d, a, model.thrust_scale))
        p = -(model.d[a] * s * u[:, a] + model.c[a] * quadratic_term(u, a)) + model.offset[a]
        if a == 2 and model.thrust_airspeed != 0.0:
            assert d.thrust is not None
            p = p - model.thrust_airspeed * np.linalg.norm(u, axis=1) * d.thrust
        if a == 2 and model.lift != 0.0:
            p = p - model.lift * lift_term(u)
        ps.append(p)
    return np.stack(ys, axis=1), np.stack(ps, axis=1)


def default_components(model: DragModel) -> int:
    """3 when the vertical wind is observable, else 2: the z axis fitted and ``d3`` both 2
    sigma above 0 and at least ``VERTICAL_MIN_RATIO`` of the smaller horizontal ``d`` (below
    that the vertical wind moves the forces so little that a thrust map's smallest error or a
    motor lag masquerades as one)."""
    if 2 not in model.axes or "d3" not in model.theta_names:
        return 2
    i = model.theta_names.index("d3")
    sd = math.sqrt(max(float(model.cov[i, i]), 0.0))
    floor = VERTICAL_MIN_RATIO * float(min(model.d[0], model.d[1]))
    return 3 if model.d[2] - 2.0 * sd > 0 and model.d[2] >= floor else 2


def _window_index(t: NDArray[np.float64], window: float | None) -> NDArray[np.int64]:
    if window is None:
        return np.zeros(t.shape[0], dtype=np.int64)
    out: NDArray[np.int64] = np.floor((t - t[0]) / window).astype(np.int64)
    return out


def fit_wind(
    model: DragModel,
    d: ModelData,
    window: float | None = None,
    components: int | None = None,
    max_iter: int = 30,
    tol: float = 1e-7,
) -> WindFit:
    """The wind of flight ``d`` with ``model`` (coefficients, thrust map, offset) held.

    Constant over the flight, or one per ``window`` seconds. ``components`` 3 (with the z
    axis in the model and ``d3`` clearly above zero: the default) or 2 (horizontal; the
    vertical wind held at 0: with ``d3`` about 0 it barely changes the forces). Gauss-Newton
    from zero wind (one step is exact for the linear forms), iterated on an evenly strided
    subsample of about ``SUBSAMPLE`` samples and then finished on all of them.
    """
    if d.thrust is None and 2 in model.axes:
        msg = "the model has a z axis and the log no thrust input"
        raise ValueError(msg)
    if model.form in ROTOR_FORMS and d.rotor is None:
        msg = f"the {model.form} form needs rotor speeds (or motor commands) in the log"
        raise ValueError(msg)
    nc = components if components is not None else default_components(model)
    win = _window_index(d.t, window)
    # drop empty windows by relabelling (the windows of a time-ordered log are non-decreasing:
    # relabelled by their runs, without a sort)
    if window is None:
        nw = 1
    elif win.size and bool(np.all(win[1:] >= win[:-1])):
        brk = np.empty(win.shape[0], dtype=bool)
        brk[0] = False
        np.not_equal(win[1:], win[:-1], out=brk[1:])
        win = np.cumsum(brk, dtype=np.int64)
        nw = int(win[-1]) + 1
    else:
        used, win = np.unique(win, return_inverse=True)
        nw = int(used.size)
    if nw == 1:
        starts = np.zeros(1, dtype=np.int64)
    else:
        starts = np.flatnonzero(np.r_[True, np.diff(win) != 0])
    ax = model.axes
    y = np.stack([_target(d, a, model.thrust_scale) for a in ax], axis=1)
    s = _scale(d, model.form, model.rotor_ref)
    # the scale per sample, or one value for all (no per-sample copy of a constant)
    s_c = np.ascontiguousarray(np.atleast_1d(np.asarray(s, dtype=np.float64)))
    dv = model.d[list(ax)]
    cv = model.c[list(ax)]
    # the airspeed thrust map's k_Tu |u| T on z: e_z gains k_Tu T |u|, G_z gains k_Tu T (v-w)/|u|
    ktu = np.asarray([model.thrust_airspeed if a == 2 else 0.0 for a in ax], dtype=np.float64)
    # the aero form's translational lift k_L (u_x^2 + u_y^2) on z: e_z gains k_L (u_x^2 +
    # u_y^2), G_z gains 2 k_L (u_x R[:, 0] + u_y R[:, 1])
    klv = np.asarray([model.lift if a == 2 else 0.0 for a in ax], dtype=np.float64)
    nonlinear = model.form in ("quadratic", "aero") or bool(np.any(ktu != 0.0))
    off = model.offset[list(ax)]
    axl = list(ax)
    wind = np.zeros((nw, 3))
    it = 0

    # the calibration's uncertainty: d w / d theta = (G'G)^-1 G' J_theta, J_theta = d e / d theta
    # (e = y - pred, pred = -(d s u + c |u| u) + b); G' J_theta per window, column by column,
    # accumulated in the compiled pass over all samples together with G'G, G'e and the scores
    th_axis = np.zeros(len(model.theta_names), dtype=np.int64)
    th_kind = np.zeros(len(model.theta_names), dtype=np.int64)
    for j, name in enumerate(model.theta_names):
        if name.startswith("offset_"):
            th_axis[j], th_kind[j] = axl.index("xyz".index(name[-1])), _TH_OFFSET
        elif name == "thrust_scale":
            assert d.thrust is not None
            th_axis[j], th_kind[j] = axl.index(2), _TH_THRUST
        elif name == "thrust_airspeed":
            assert d.thrust is not None
            th_axis[j], th_kind[j] = axl.index(2), _TH_THRUST_U
        elif name == "lift":
            th_axis[j], th_kind[j] = axl.index(2), _TH_LIFT
        else:
            th_axis[j] = axl.index(int(name[1]) - 1)
            th_kind[j] = _TH_D if name[0] == "d" else _TH_C
    thrust = d.thrust if d.thrust is not None else np.zeros(1)

    # Gauss-Newton (compiled normal equations) on an evenly strided subsample first, then on
    # all samples. On all samples each pass also gives the scores, G'G and G' J_theta at its
    # wind: the pass whose step is below the tolerance (or the one step of a form linear in
    # the wind) is the last, its statistics those of the wind before that final step (which
    # moves the wind by less than tol: the linearisation point of the covariance)
    n_all = d.t.shape[0]
    stride = max(1, n_all // SUBSAMPLE)
    ax_arr = np.asarray(axl, dtype=np.int64)
    win64 = np.ascontiguousarray(win, dtype=np.int64)
    if stride > 1:
        for _ in range(max_iter):
            it += 1
            gtg, gte, cnt = _wind_normal(
                d.r, d.v, y, s_c, thrust, ktu, klv, win64, wind, dv, cv, off, ax_arr, nc, stride, nw
            )
            if np.any(cnt < 3 * nc):  # a window the subsample misses: all samples
                break
            step = np.einsum("wij,wj->wi", np.linalg.pinv(gtg), gte)  # pinv: a flat window
            wind[:, :nc] += step
            if float(np.max(np.abs(step))) < tol * (1.0 + float(np.max(np.abs(wind)))):
                break
            if not nonlinear:  # linear in the wind: one step is the solution
                break

    def final() -> tuple[NDArray[np.float64], ...]:
        """Scores, airspeeds, G'G, G'e, G'J_theta and the SSE at the current wind."""
        return _wind_final(
            d.r,
            d.v,
            y,
            s_c,
            thrust,
            ktu,
            klv,
            win64,
            wind,
            dv,
            cv,
            off,
            ax_arr,
            nc,
            nw,
            th_axis,
            th_kind,
        )

    for _ in range(max_iter):
        it += 1
        sc, un, bread_all, gte, gj, sse = final()
        step = np.einsum("wij,wj->wi", np.linalg.pinv(bread_all), gte)
        wind[:, :nc] += step
        if float(np.max(np.abs(step))) < tol * (1.0 + float(np.max(np.abs(wind)))):
            break
        if not nonlinear:  # one step is the solution: the statistics at it
            sc, un, bread_all, gte, gj, sse = final()
            break
    cov = np.zeros((nw, 3, 3))
    cov_data = np.zeros((nw, 3, 3))
    dof = np.full((nw, 3), np.inf)
    new_offset = _new_offset_parts(model)
    counts = np.zeros(nw, dtype=np.int64)
    p95 = np.zeros(nw)
    ends = [*starts[1:].tolist(), n_all]
    for k, (i0, i1) in enumerate(zip(starts.tolist(), ends, strict=True)):
        bread = bread_all[k]
        sk = sc[i0:i1]
        counts[k] = i1 - i0
        p95[k] = float(np.percentile(un[i0:i1], 95))
        if not np.linalg.cond(bread) < SINGULAR:  # a wind direction the data do not see
            cov_data[k, :nc, :nc] = np.diag(np.full(nc, np.inf))
            cov[k, :nc, :nc] = cov_data[k, :nc, :nc]
            continue
        cd = hac_from_scores(sk, andrews_bandwidth(sk), None, bread)
        m = np.linalg.solve(bread, gj[k])
        cov_data[k, :nc, :nc] = cd
        cov[k, :nc, :nc] = cd + m @ model.cov @ m.T
        # Satterthwaite: a new flight's own offset variance is estimated from few flights
        # (offset_dof[a] degrees of freedom), and so, through the flight-to-flight scatter
        # in the calibration's sandwich, is the rest of the calibration's part (taken with
        # the fewest of those degrees of freedom); the data's own part is known
        den = np.zeros(nc)
        rest = np.diag(m @ model.cov @ m.T).copy()
        for i_th, var_i, dof_i in new_offset:
            part = m[:, i_th] ** 2 * var_i
            den += part**2 / dof_i
            rest -= part
        if new_offset:
            den += np.clip(rest, 0.0, None) ** 2 / min(x[2] for x in new_offset)
        total = np.diag(cov[k, :nc, :nc]).copy()
        dof[k, :nc] = np.where(den > 0, total**2 / np.where(den > 0, den, 1.0), np.inf)
        if model.heldout_wind_rms is not None:  # the held-out errors' floor (stays PSD)
            floor = np.nan_to_num(model.heldout_wind_rms[:nc] ** 2, nan=0.0)
            cov[k, :nc, :nc] += np.diag(np.clip(floor - np.diag(cov[k, :nc, :nc]), 0.0, None))
            if model.heldout_folds > 0:  # where the floor holds, its folds are the dof
                dof[k, :nc] = np.where(floor > total, model.heldout_folds, dof[k, :nc])
    far = np.full(nw, np.inf)
    far_low = np.zeros(nw)
    quant = t_quantile(dof)
    for k, (i0, i1) in enumerate(zip(starts.tolist(), ends, strict=True)):
        sd = np.sqrt(np.clip(np.diag(cov[k])[:nc], 0.0, None))
        if np.all(np.isfinite(sd)):
            far[k], far_low[k] = _far_airspeeds(d.v[i0:i1], wind[k], quant[k, :nc] * sd)
    t0 = d.t[starts]
    t1 = d.t[np.asarray(ends) - 1]
    return WindFit(
        wind=wind,
        cov=cov,
        cov_data=cov_data,
        windows=np.stack([t0, t1], axis=1),
        components=nc,
        airspeed_p95=p95,
        rmse=tuple(float(x) for x in np.sqrt(sse / max(n_all, 1))),
        n_samples=counts,
        iterations=it,
        airspeed_p95_far=far,
        airspeed_p5_far=far_low,
        dof=dof,
    )


def _new_offset_parts(model: DragModel) -> list[tuple[int, float, float]]:
    """``(theta index, variance, dof)`` of a new flight's own offset per held offset axis:
    the group scatter's square, or per flight the flights' offsets' variance (what
    :func:`fit_model` adds to the held offset's variance), with their degrees of freedom."""
    if model.offset_dof is None:
        return []
    out = []
    for i, n in enumerate(model.theta_names):
        if not (n.startswith("offset_") and len(n) == len("offset_x")):
            continue
        a = "xyz".index(n[-1])
        dof_a = float(model.offset_dof[a])
        if model.offset_scatter is not None:
            var_a = float(model.offset_scatter[a]) ** 2
        elif len(model.offsets) > 1:
            var_a = float(np.var(model.offsets[:, a], ddof=1))
        else:
            continue
        if math.isfinite(var_a) and math.isfinite(dof_a) and dof_a > 0 and var_a > 0:
            out.append((i, var_a, dof_a))
    return out


@dataclasses.dataclass(frozen=True)
class FormsWind:
    """A flight's wind with the chosen form and with each form tied with it: ``fit`` the
    chosen form's, its interval widened (where the tied forms reach beyond it) to cover
    every tied form's 95 % interval, the far-end airspeeds judged with that interval;
    ``own`` the chosen form's before the widening; ``tied`` each tied form's (by name)."""

    fit: WindFit
    own: WindFit
    tied: dict[str, WindFit]


def fit_wind_forms(
    model: DragModel, d: ModelData, window: float | None = None, components: int | None = None
) -> FormsWind:
    """:func:`fit_wind` with ``model`` and with each of ``model.tied``; the model-form
    uncertainty carried into the interval: per window and component, the chosen form's
    standard deviation is raised to ``max_f (|w_f - w| + q_f sd_f) / q`` (``q`` each fit's
    97.5 % quantile, :meth:`WindFit.quantile`), the smallest symmetric interval about the
    chosen wind that covers every tied form's 95 % interval (the covariance scaled by it,
    so its correlations stay), and the calibrated-range gate's far-end airspeeds recomputed
    with it. Without tied forms ``fit`` is ``own``. ``components`` as :func:`fit_wind`'s."""
    own = fit_wind(model, d, window, components=components)
    tied = {t.form: fit_wind(t, d, window, components=own.components) for t in model.tied}
    if not tied:
        return FormsWind(own, own, {})
    nc = own.components
    cov = own.cov.copy()
    assert own.airspeed_p95_far is not None and own.airspeed_p5_far is not None
    far, far_low = own.airspeed_p95_far.copy(), own.airspeed_p5_far.copy()
    ends = np.cumsum(own.n_samples)
    starts = ends - own.n_samples
    q_own = own.quantile()[:, :nc]
    q_tied = {f: tf.quantile()[:, :nc] for f, tf in tied.items()}
    for k in range(own.wind.shape[0]):
        sd = np.sqrt(np.clip(np.diag(cov[k])[:nc], 0.0, None))
        if not np.all(np.isfinite(sd)):
            continue
        half = q_own[k] * sd
        for f, tf in tied.items():
            sd_t = np.sqrt(np.clip(np.diag(tf.cov[k])[:nc], 0.0, None))
            reach = np.abs(tf.wind[k, :nc] - own.wind[k, :nc]) + q_tied[f][k] * sd_t
            half = np.where(np.isfinite(reach), np.maximum(half, reach), np.inf)
        if not np.all(np.isfinite(half)):
            cov[k, :nc, :nc] = np.diag(np.full(nc, np.inf))
            far[k], far_low[k] = np.inf, 0.0
            continue
        need = half / q_own[k]  # the standard deviation whose interval is that half-width
        f = np.divide(need, sd, out=np.ones(nc), where=sd > 0)
        cov[k, :nc, :nc] *= np.outer(f, f)
        for j in np.flatnonzero(sd == 0):  # no variance of its own: the tied forms' reach
            cov[k, j, j] = need[j] ** 2
        i0, i1 = int(starts[k]), int(ends[k])
        far[k], far_low[k] = _far_airspeeds(d.v[i0:i1], own.wind[k], half)
    fit = dataclasses.replace(own, cov=cov, airspeed_p95_far=far, airspeed_p5_far=far_low)
    return FormsWind(fit, own, tied)


def _far_airspeeds(
    v: NDArray[np.float64], wind: NDArray[np.float64], half: NDArray[np.float64]
) -> tuple[float, float]:
    """The highest 95th-percentile and the lowest 5th-percentile airspeed ``|v - w'|`` (m/s;
    the body norm is the world norm) over the corners ``w'`` of the box ``wind +- half``
    (``half`` on the estimated components, the first ``len(half)``)."""
    nc = half.shape[0]
    high, low = 0.0, math.inf
    for signs in itertools.product((-1.0, 1.0), repeat=nc):
        w = wind.copy()
        w[:nc] += np.asarray(signs) * half
        p5, p95 = np.percentile(np.linalg.norm(v - w, axis=1), [5, 95])
        high, low = max(high, float(p95)), min(low, float(p5))
    return high, low


@jit
def _wind_normal(
    r: NDArray[np.float64],
    v: NDArray[np.float64],
    y: NDArray[np.float64],
    s: NDArray[np.float64],
    thrust: NDArray[np.float64],
    ktu: NDArray[np.float64],
    klv: NDArray[np.float64],
    win: NDArray[np.int64],
    wind: NDArray[np.float64],
    dv: NDArray[np.float64],
    cv: NDArray[np.float64],
    off: NDArray[np.float64],
    axl: NDArray[np.int64],
    nc: int,
    stride: int,
    nw: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Per window ``G'G``, ``G'e`` and the sample count over every ``stride``-th sample: one
    pass of the Gauss-Newton step of :func:`fit_wind`. With ``slope_a = d_a s + c_a |u|``,
    ``pred_a = -slope_a u_a + b_a`` and ``G_a = d pred_a / d w = R (slope_a e_a + c_a u_a u /
    |u|) = slope_a R e_a + c_a u_a / |u| (v - w)``, plus ``k_Tu,a T (v - w) / |u|`` with the
    airspeed thrust map (``pred_z`` has ``- k_Tu |u| T``; ``ktu`` is 0 on the other axes), and
    ``2 k_L (u_x R e_x + u_y R e_y)`` with the aero form's lift (``pred_z`` has ``- k_L (u_x^2 +
    u_y^2)``; ``klv`` is ``k_L`` on z, 0 on the other axes);
    ``s`` has one entry per sample or one for all."""
    na = axl.shape[0]
    gtg = np.zeros((nw, nc, nc))
    gte = np.zeros((nw, nc))
    cnt = np.zeros(nw, dtype=np.int64)
    g = np.empty(3)
    va = np.empty(3)
    u = np.empty(3)
    for k in range(0, r.shape[0], stride):
        w = win[k]
        cnt[w] += 1
        for j in range(3):
            va[j] = v[k, j] - wind[w, j]
        for i in range(3):
            u[i] = va[0] * r[k, 0, i] + va[1] * r[k, 1, i] + va[2] * r[k, 2, i]
        un = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        inv = 1.0 / un if un > 0.0 else 0.0
        for i in range(na):
            a = axl[i]
            slope = dv[i] * s[k if s.shape[0] > 1 else 0] + cv[i] * un
            e = y[k, i] + slope * u[a] - off[i]
            ct = 0.0
            if ktu[i] != 0.0:
                ct = ktu[i] * thrust[k]
                e += ct * un
            e += klv[i] * (u[0] * u[0] + u[1] * u[1])
            for j in range(nc):
                g[j] = slope * r[k, j, a] + (cv[i] * u[a] + ct) * inv * va[j]
                g[j] += 2.0 * klv[i] * (u[0] * r[k, j, 0] + u[1] * r[k, j, 1])
            for j in range(nc):
                gte[w, j] += g[j] * e
                for m in range(nc):
                    gtg[w, j, m] += g[j] * g[m]
    return gtg, gte, cnt


# the kinds of calibrated parameter in ``theta`` (the column of J_theta each contributes)
_TH_D, _TH_C, _TH_OFFSET, _TH_THRUST, _TH_THRUST_U, _TH_LIFT = 0, 1, 2, 3, 4, 5


@jit
def _wind_final(
    r: NDArray[np.float64],
    v: NDArray[np.float64],
    y: NDArray[np.float64],
    s: NDArray[np.float64],
    thrust: NDArray[np.float64],
    ktu: NDArray[np.float64],
    klv: NDArray[np.float64],
    win: NDArray[np.int64],
    wind: NDArray[np.float64],
    dv: NDArray[np.float64],
    cv: NDArray[np.float64],
    off: NDArray[np.float64],
    axl: NDArray[np.int64],
    nc: int,
    nw: int,
    th_axis: NDArray[np.int64],
    th_kind: NDArray[np.int64],
) -> tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
]:
    """One pass at the fitted winds (the equations of :func:`_wind_normal`): the per-sample
    scores ``sum_a G_a e_a`` (N, nc), ``|u|`` (N,), per window ``G'G`` (W, nc, nc), ``G'e``
    (W, nc) and ``G' J_theta`` (W, nc, P), and the residual sum of squares per axis (A,).
    ``J_theta``'s column of parameter ``p`` on axis ``th_axis[p]`` is ``s u_a`` (d), ``|u|
    u_a`` (c), ``-1`` (offset), ``T`` (thrust map), ``|u| T`` (its airspeed term) or ``u_x^2 +
    u_y^2`` (the lift), by ``th_kind[p]``."""
    n = r.shape[0]
    na = axl.shape[0]
    npar = th_axis.shape[0]
    sc = np.zeros((n, nc))
    unorm = np.empty(n)
    gtg = np.zeros((nw, nc, nc))
    gj = np.zeros((nw, nc, npar))
    gte = np.zeros((nw, nc))
    sse = np.zeros(na)
    g = np.empty((na, nc))
    va = np.empty(3)
    u = np.empty(3)
    for k in range(n):
        w = win[k]
        for j in range(3):
            va[j] = v[k, j] - wind[w, j]
        for i in range(3):
            u[i] = va[0] * r[k, 0, i] + va[1] * r[k, 1, i] + va[2] * r[k, 2, i]
        un = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        unorm[k] = un
        inv = 1.0 / un if un > 0.0 else 0.0
        sk = s[k if s.shape[0] > 1 else 0]
        for i in range(na):
            a = axl[i]
            slope = dv[i] * sk + cv[i] * un
            e = y[k, i] + slope * u[a] - off[i]
            ct = 0.0
            if ktu[i] != 0.0:
                ct = ktu[i] * thrust[k]
                e += ct * un
            e += klv[i] * (u[0] * u[0] + u[1] * u[1])
            sse[i] += e * e
            for j in range(nc):
                g[i, j] = slope * r[k, j, a] + (cv[i] * u[a] + ct) * inv * va[j]
                g[i, j] += 2.0 * klv[i] * (u[0] * r[k, j, 0] + u[1] * r[k, j, 1])
                sc[k, j] += g[i, j] * e
                gte[w, j] += g[i, j] * e
            for j in range(nc):
                for m in range(nc):
                    gtg[w, j, m] += g[i, j] * g[i, m]
        for p in range(npar):
            i = th_axis[p]
            kind = th_kind[p]
            if kind == 0:
                col = sk * u[axl[i]]
            elif kind == 1:
                col = un * u[axl[i]]
            elif kind == 2:
                col = -1.0
            elif kind == 3:
                col = thrust[k]
            elif kind == 4:
                col = un * thrust[k]
            else:
                col = u[0] * u[0] + u[1] * u[1]
            for j in range(nc):
                gj[w, j, p] += g[i, j] * col
    return sc, unorm, gtg, gte, gj, sse


@dataclasses.dataclass(frozen=True)
class ModelSelection:
    """Leave-one-flight-out scores: per form, per left-out flight, the held-out RMS of the
    specific force (m/s^2, over the fitted axes), the wind error ``|w_hat - w|`` (m/s) of a
    wind fit with the held model, that wind and its 95 % interval; ``score`` what ranked the
    forms (``wind``: the mean wind error, or ``force``: the mean RMS), ``chosen`` the
    selected form, ``folds`` the left-out flights scored (a flight whose offset group has no
    other flight cannot be: its offset is unknown without it)."""

    chosen: str
    forms: tuple[str, ...]
    heldout_rms: dict[str, list[float]]
    wind_error: dict[str, list[float]]
    wind_estimate: dict[str, list[list[float]]]
    skipped: dict[str, str]
    score: str = "force"
    wind_ci95: dict[str, list[list[list[float]]]] = dataclasses.field(default_factory=dict)
    folds: tuple[int, ...] = ()
    score_note: str = ""

    def mean_rms(self, form: str) -> float:
        return float(np.mean(self.heldout_rms[form]))

    def mean_wind_error(self, form: str) -> float:
        return float(np.mean(self.wind_error[form]))

    def mean_score(self, form: str) -> float:
        """The figure the forms are ranked by (m/s for ``wind``, m/s^2 for ``force``)."""
        return self.mean_wind_error(form) if self.score == "wind" else self.mean_rms(form)

    def margin(self, tolerance: float = SELECT_TOLERANCE) -> float:
        """How far above the best score a form still ties with it: ``tolerance`` of the
        best, and with the wind score at least the standard error of a mean wind error (the
        best form's held-out winds' mean standard deviation over the root of the number of
        folds): a difference the held-out winds' own noise makes is no difference."""
        best_form = min(self.forms, key=self.mean_score)
        best = self.mean_score(best_form)
        out = tolerance * best
        if self.score == "wind" and self.folds:
            sds = [
                (ci[1] - ci[0]) / (2.0 * Z95)
                for fold in self.wind_ci95[best_form]
                for ci in fold
                if all(math.isfinite(x) for x in ci)
            ]
            if sds:
                out = max(out, float(np.mean(sds)) / math.sqrt(len(self.folds)))
        return out

    def tied(self, tolerance: float = SELECT_TOLERANCE) -> list[str]:
        """The forms within :meth:`margin` of the best score (the chosen one among them)."""
        best = min(self.mean_score(f) for f in self.forms)
        lim = best + self.margin(tolerance)
        return [f for f in self.forms if self.mean_score(f) <= lim]

    def disagreements(self, forms: Sequence[str]) -> list[tuple[str, str, int, int]]:
        """``(form_a, form_b, fold, component)`` wherever two of ``forms`` give a left-out
        flight winds whose 95 % intervals do not overlap (their difference beyond both)."""
        out = []
        for fa, fb in itertools.combinations(forms, 2):
            for i in range(len(self.folds)):
                for j in range(3):
                    ca, cb = self.wind_ci95[fa][i][j], self.wind_ci95[fb][i][j]
                    if not (all(map(math.isfinite, ca)) and all(map(math.isfinite, cb))):
                        continue
                    if ca[0] > cb[1] or cb[0] > ca[1]:
                        out.append((fa, fb, self.folds[i], j))
        return out


def loo_folds(n: int, groups: Sequence[str] | None) -> list[int]:
    """The flights a leave-one-flight-out can score: all of them with per-flight offsets;
    with groups, those whose group has another flight (the left-out flight's offset is its
    group's, unknown without one)."""
    labels = None if groups is None else [str(g) for g in groups]
    return [k for k in range(n) if labels is None or labels.count(labels[k]) > 1]


def fold_winds(
    data: Sequence[ModelData],
    form: str,
    winds: NDArray[np.float64] | Sequence[Sequence[float]],
    axes: Sequence[int] = (0, 1),
    thrust_map: str = "scale",
    groups: Sequence[str] | None = None,
) -> tuple[list[int], list[float], list[list[float]], list[list[list[float]]]]:
    """Leave one flight out with ``form``: each scorable flight (:func:`loo_folds`) is left
    out, the form fitted on the others with their known winds, and the left-out flight's
    wind fitted with the held model (its offset: its group's, or the others' mean). Returns
    the folds, each fold's held-out specific-force RMS (m/s^2, with its known wind), wind
    (3,) and that wind's 95 % interval (3, 2; NaN where not estimated)."""
    w = np.asarray(winds, dtype=np.float64).reshape(len(data), 3)
    labels = None if groups is None else [str(g) for g in groups]
    folds = loo_folds(len(data), labels)
    rms: list[float] = []
    est: list[list[float]] = []
    ci: list[list[list[float]]] = []
    for k in folds:
        train = [dd for i, dd in enumerate(data) if i != k]
        tg = None if labels is None else [g for i, g in enumerate(labels) if i != k]
        mdl = fit_model(train, form, np.delete(w, k, axis=0), axes, thrust_map, tg)
        held = mdl.for_group(None if labels is None else labels[k])
        y, p = predict(held, data[k], w[k])
        rms.append(float(np.sqrt(np.mean((y - p) ** 2))))
        wf = fit_wind(held, data[k])
        est.append(wf.wind[0].tolist())
        ci.append(wf.ci95()[0].tolist())
    return folds, rms, est, ci


def heldout_wind_rms(
    folds: Sequence[int],
    estimates: Sequence[Sequence[float]],
    ci95: Sequence[Sequence[Sequence[float]]],
    winds: NDArray[np.float64] | Sequence[Sequence[float]],
) -> NDArray[np.float64] | None:
    """Per world component the RMS (m/s) of the left-out flights' wind errors (NaN for a
    component not estimated): the calibration's own measure of how far a new flight's wind
    is off, form misfit included. None with fewer than :data:`MIN_FOLDS` folds."""
    if len(folds) < MIN_FOLDS:
        return None
    w = np.asarray(winds, dtype=np.float64).reshape(-1, 3)
    out = np.full(3, np.nan)
    for j in range(3):
        if all(math.isfinite(c[j][0]) and math.isfinite(c[j][1]) for c in ci95):
            err = [e[j] - w[k, j] for k, e in zip(folds, estimates, strict=True)]
            out[j] = math.sqrt(float(np.mean(np.square(err))))
    return out


def select_model(
    data: Sequence[ModelData],
    winds: NDArray[np.float64] | Sequence[Sequence[float]],
    axes: Sequence[int] = (0, 1),
    forms: Sequence[str] = FORMS,
    tolerance: float = SELECT_TOLERANCE,
    thrust_map: str = "scale",
    groups: Sequence[str] | None = None,
) -> ModelSelection:
    """Choose the form by leave-one-flight-out error (needs at least two flights).

    Each flight in turn is left out, every form is fitted on the others (``groups`` as in
    :func:`fit_model`) and holds its offset (its group's; per flight, the others' mean):
    the left-out flight's wind is fitted with the held model and compared with its known
    wind (:func:`fold_winds`). The forms are ranked by the mean of that wind error when every
    fold gives a finite wind, else by the held-out specific-force RMS (with the known wind);
    the simplest form within :meth:`ModelSelection.margin` of the best is chosen."""
    if len(data) < 2:
        msg = "model selection by held-out error needs at least two flights"
        raise ValueError(msg)
    w = np.asarray(winds, dtype=np.float64).reshape(len(data), 3)
    folds = loo_folds(len(data), groups)
    if not folds:
        msg = (
            "model selection by held-out error needs an offset group with at least two "
            "flights (a left-out flight's offset is its group's)"
        )
        raise ValueError(msg)
    rms: dict[str, list[float]] = {}
    werr: dict[str, list[float]] = {}
    west: dict[str, list[list[float]]] = {}
    wci: dict[str, list[list[list[float]]]] = {}
    skipped: dict[str, str] = {}
    for form in forms:
        if form in ROTOR_FORMS and any(dd.rotor is None for dd in data):
            skipped[form] = "no rotor speeds, motor commands or thrust in every log"
            continue
        _, rms[form], west[form], wci[form] = fold_winds(data, form, w, axes, thrust_map, groups)
        werr[form] = [
            float(np.linalg.norm([e[j] - w[k, j] for j in range(3) if math.isfinite(ci[j][0])]))
            for k, e, ci in zip(folds, west[form], wci[form], strict=True)
        ]
    ranked = list(rms)
    finite = all(
        math.isfinite(x) and all(math.isfinite(c) for c in ci[j])
        for f in ranked
        for x, ci in zip(werr[f], wci[f], strict=True)
        for j in range(2)
    )
    score = "wind" if finite else "force"
    note = (
        "the left-out flights' winds with the held model against their known winds"
        if finite
        else "a left-out flight's wind is not determined by some form (singular fit): "
        "ranked by the held-out specific force instead"
    )
    sel = ModelSelection(
        ranked[0], tuple(ranked), rms, werr, west, skipped, score, wci, tuple(folds), note
    )
    return dataclasses.replace(sel, chosen=sel.tied(tolerance)[0])


def model_equation(form: str, thrust_map: str = "scale") -> str:
    """The model's equation in words (for the JSON output)."""
    s = " sum(w)/rotor_ref" if form in ROTOR_FORMS else ""
    q = " + c_a |u| u_a" if form in ("quadratic", "aero") else ""
    lift = " [+ k_L (u_x^2 + u_y^2) on z: translational lift]" if form == "aero" else ""
    t = "k_T T + k_Tu |u| T" if thrust_map == "airspeed" else "k_T T"
    return f"acc_a [+ {t} on z] = -(d_a{s} u_a{q}{lift}) + offset_a, u = R^T (v - w)"
