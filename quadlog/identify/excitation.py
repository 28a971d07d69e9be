"""What a flight lacks where the data leave a quantity undetermined, and what to fly instead.

One reason builder for ``identify`` and ``tune``: where a quantity is null (or "keep current")
and its 95 % interval is wider than it needs to be, the reason names the figure the flight
has (its heading span, its airspeed range), the figure it would need, and the ``quadlog
plan`` command that flies it.

The needed figure comes from the estimator's own covariance, not from a fixed rule. For a
parameter ``j`` with HAC variance ``V_j`` the flight's information is the whitened Jacobian
``J`` of the same model at the same samples (rows divided by each axis's residual RMS):
``kappa_j = V_j / [(J' J)^-1]_jj`` is what the residuals' noise and autocorrelation add to the
i.i.d. figure. A hypothetical flight of as many samples is given the variance
``kappa_j [(J_p' J_p)^-1]_jj`` with ``J_p`` its own Jacobian, so that the flight itself
(``J_p = J``) gives back its own interval exactly. Two hypothetical flights, tried in turn:

- **heading**: the same samples (attitudes, body airspeeds) with the headings spread evenly
  over a span ``S`` (each attitude turned about the vertical); the smallest ``S`` up to 360
  deg whose predicted half-width meets the target;
- **airspeed**: level flight over every heading and every direction relative to the nose,
  airspeeds spread evenly from 0 to ``V``; the smallest ``V`` up to ``MAX_AIRSPEED``;
- failing both, the factor on the airborne time at ``MAX_AIRSPEED`` (information grows with
  the number of samples).

Targets: a wind component's half-width at most the reported gate (``max_wind_ci``); a drag
term's at most half of its reference value (then its interval excludes zero with a margin;
the reference is the fitted value when positive, else a stated prior: the other axis's, the
vehicle's current parameter, the autopilot's default); an accelerometer offset's at most half
the plausible offset (``max_offset``). A flight whose intervals already meet them gets no
hint.

Numerics only: arrays and plain values in, text and numbers out (no I/O).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from quadlog.identify.fit import DragData, DragFit, quadratic_term

__all__ = [
    "MAX_AIRSPEED",
    "Excitation",
    "Flight",
    "Information",
    "Need",
    "Predict",
    "Target",
    "airspeed_range",
    "analyse",
    "heading_span",
    "identify_excitation",
    "identify_predict",
    "log_autopilot",
    "plan_command",
    "reference",
    "too_little",
    "yaw_of",
]

MAX_AIRSPEED = 20.0  # m/s: the fastest airspeed a hint asks for
DESIGN_SAMPLES = 2048  # samples of a hypothetical flight (scaled to the flight's count)
PLACEHOLDER = "VEHICLE"  # --vehicle when the log does not name one plan can use
HOME_PLACEHOLDER = "LAT,LON,ALT"  # --home: a mission is laid out round the take-off point

Predict = Callable[
    [Mapping[str, float], NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]
]
"""``predict(theta, r, v)``: the model's body x, y specific force ``(N, 2)`` for attitudes ``r``
``(N, 3, 3)`` and world velocities ``v`` ``(N, 3)`` of ONE log, with ``theta`` keyed by the
parameters' names without the per-log suffix (``bias_x``, not ``bias_x[0]``)."""


def yaw_of(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """The heading (rad) of each attitude ``r`` ``(N, 3, 3)``: the body x axis's azimuth."""
    out: NDArray[np.float64] = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    return out


def heading_span(q: NDArray[np.float64]) -> float:
    """Smallest arc (deg) that contains every heading of the quaternions ``q`` ``(N, 4)``."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return _span(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _span(yaw: NDArray[np.float64]) -> float:
    s = np.sort(np.mod(yaw, 2 * np.pi))
    if s.size < 2:
        return 0.0
    gaps = np.diff(np.r_[s, s[0] + 2 * np.pi])
    return float(np.degrees(2 * np.pi - np.max(gaps)))


def _arc_centre(yaw: NDArray[np.float64]) -> float:
    """The middle of the smallest arc holding every heading (rad)."""
    s = np.sort(np.mod(yaw, 2 * np.pi))
    if s.size < 2:
        return float(s[0]) if s.size else 0.0
    gaps = np.diff(np.r_[s, s[0] + 2 * np.pi])
    k = int(np.argmax(gaps))
    start = s[(k + 1) % s.size]
    return float(start + 0.5 * (2 * np.pi - gaps[k]))


def airspeed_range(
    r: NDArray[np.float64], v: NDArray[np.float64], wind: NDArray[np.float64] | None = None
) -> tuple[float, float]:
    """5th and 95th percentile (m/s) of the horizontal body airspeed ``|(u_x, u_y)|``, ``u = R^T
    (v - wind)`` (the ground speed without a wind)."""
    w = np.zeros(3) if wind is None else np.asarray(wind, dtype=np.float64)
    u = np.einsum("nji,nj->ni", r, v - w)
    h = np.hypot(u[:, 0], u[:, 1])
    return float(np.percentile(h, 5)), float(np.percentile(h, 95))


def log_autopilot(fmt: object, autopilot: object = None) -> str | None:
    """The autopilot that wrote a log, from its reader's ``format`` (``ulog``: PX4,
    ``dataflash``/``tlog``: ArduPilot) or its ``autopilot`` metadata; None when unknown."""
    if fmt == "ulog":
        return "px4"
    if fmt in ("dataflash", "tlog"):
        return "ardupilot"
    return str(autopilot) if isinstance(autopilot, str) and autopilot else None


@dataclasses.dataclass(frozen=True)
class Flight:
    """The samples a fit used, one log: attitudes ``r`` (N, 3, 3), world velocities ``v``
    (N, 3), weights (a sample the mean of ``weight`` firmware samples; None: 1), and the wind
    the fit found (held fixed where the model has no wind parameter)."""

    r: NDArray[np.float64]
    v: NDArray[np.float64]
    wind: NDArray[np.float64]
    weight: NDArray[np.float64] | None = None
    duration: float = 0.0  # s: the airborne time these samples cover
    wind_known: bool = True  # False: ``wind`` is zero for want of a determined one


@dataclasses.dataclass(frozen=True)
class Target:
    """What a quantity needs: its name in the fit (``d1``, ``wind_x``, ``mcoef``; per-log
    parameters without the suffix), the words for it, its half-width target and why."""

    name: str
    what: str
    target: float
    unit: str
    why: str
    kind: str  # "drag" or "wind" (which --for it calls for)


@dataclasses.dataclass(frozen=True)
class Need:
    """A quantity the flight does not determine well enough, with what would."""

    name: str
    what: str
    unit: str
    kind: str
    half_width: float  # its 95 % half-width now
    target: float  # the half-width it needs
    target_why: str
    knob: str  # "heading", "directions" (every heading at the speeds flown), "airspeed", "duration"
    heading_span: float  # deg, the flight's
    airspeed: tuple[float, float]  # m/s, the flight's 5th-95th percentile
    needed: float  # deg (heading), m/s (airspeed), or the factor on the airborne time
    predicted: float  # the half-width the hypothetical flight gives
    airborne_s: float
    speed_word: str = "airspeed"  # "ground speed" where the wind is not known

    def head(self) -> str:
        """What the flight has: its heading span and its (air)speed range."""
        lo, hi = self.airspeed
        return f"heading span {self.heading_span:.0f} deg, {self.speed_word} {lo:.1f}-{hi:.1f} m/s"

    def body(self) -> str:
        """What this quantity needs."""
        h = f"+-{_g(self.half_width)} {self.unit} now, +-{_g(self.predicted)} then"
        goal = f"needs +-{_g(self.target)}: {self.target_why}"
        if self.knob == "heading":
            return (
                f"at least {self.needed:.0f} deg needed for {self.what} (headings flown evenly; "
                f"{h}; {goal})"
            )
        if self.knob == "directions":
            return (
                f"{self.what} needs flight in every direction over every heading (at the "
                f"speeds flown, up to {self.needed:.1f} m/s; {h}; {goal})"
            )
        if self.knob == "airspeed":
            return (
                f"{self.what} needs airspeeds up to {self.needed:.1f} m/s (in every direction, "
                f"over every heading; {h}; {goal})"
            )
        return (
            f"{self.what} needs {self.needed:.1f} x this airborne time ({self.airborne_s:.0f} s) "
            f"even at airspeeds up to {MAX_AIRSPEED:g} m/s over every heading (+-"
            f"{_g(self.half_width)} {self.unit} now; {goal})"
        )

    def text(self) -> str:
        return f"{self.head()}; {self.body()}"

    def to_dict(self) -> dict[str, object]:
        return {
            "quantity": self.name,
            "what": self.what,
            "half_width_now": self.half_width,
            "half_width_needed": self.target,
            "unit": self.unit,
            "why": self.target_why,
            "missing": self.knob,
            "heading_span_deg": self.heading_span,
            "airspeed_p5_p95_m_s": list(self.airspeed),
            "airspeed_is": "ground speed" if self.speed_word == "ground speed" else "airspeed",
            "needed": self.needed,
            "needed_unit": {
                "heading": "deg",
                "airspeed": "m/s",
                "directions": "m/s",
                "duration": "x airborne time",
            }[self.knob],
            "half_width_predicted": self.predicted,
            "text": self.text(),
        }


def _g(x: float) -> str:
    return f"{x:.3g}" if math.isfinite(x) else "infinite"


@dataclasses.dataclass
class Excitation:
    """The needs of one fit and what the plan command is made of."""

    needs: dict[str, Need]
    heading_span: float
    airspeed: tuple[float, float]
    airborne_s: float
    vehicle: str | None = None
    autopilot: str | None = None
    purpose: str = "identify"  # "identify" or "tune"
    drag_file: str | None = None
    expected_wind: float | None = None  # m/s: the mean horizontal wind the fit determined

    def need(self, name: str) -> Need | None:
        """The need of the parameter ``name`` (a per-log suffix ``[k]`` is ignored)."""
        return self.needs.get(re.sub(r"\[\d+\]$", "", name))

    def clause(self, names: Sequence[str]) -> str | None:
        """What the flight has and what the needs of ``names`` ask for (each once), or None
        when none has a need."""
        bodies: list[str] = []
        head = ""
        for n in names:
            nd = self.need(n)
            if nd is not None and nd.body() not in bodies:
                bodies.append(nd.body())
                head = nd.head()
        return f"{head}; " + "; ".join(bodies) if bodies else None

    def command(self, names: Sequence[str]) -> str | None:
        """The ``quadlog plan`` command that flies what ``names`` need (None: nothing)."""
        needs = [nd for n in names if (nd := self.need(n)) is not None]
        if not needs:
            return None
        return plan_command(
            needs,
            self.airspeed,
            self.airborne_s,
            vehicle=self.vehicle,
            autopilot=self.autopilot,
            purpose=self.purpose,
            drag_file=self.drag_file,
            expected_wind=self.expected_wind,
        )

    def what_to_fly(self, names: Sequence[str]) -> dict[str, object] | None:
        """The JSON ``what_to_fly`` of ``names``: the command, the needs, and what to replace."""
        cmd = self.command(names)
        if cmd is None:
            return None
        keys = list(dict.fromkeys(re.sub(r"\[\d+\]$", "", n) for n in names))
        out: dict[str, object] = {
            "command": cmd,
            "needs": [self.needs[k].to_dict() for k in keys if k in self.needs],
            "assumes": "a flight as long as this one's airborne part, the same noise and "
            "autocorrelation of the residuals (the estimator's HAC covariance), headings or "
            "airspeeds spread evenly",
        }
        replace = []
        if PLACEHOLDER in cmd.split():
            replace.append(
                f"{PLACEHOLDER}: the vehicle's name (datasets/vehicles) or its vehicle TOML; the "
                "log does not name one"
            )
        if HOME_PLACEHOLDER in cmd.split():
            replace.append(
                f"{HOME_PLACEHOLDER}: the take-off point (deg, deg, m AMSL) the mission is laid "
                "out round; add --box X,Y,Z or --radius R for the room you have (plan says how "
                "long a leg at the speed asked for needs)"
            )
        if replace:
            out["replace"] = "; ".join(replace)
        return out


def plan_command(
    needs: Sequence[Need],
    airspeed: tuple[float, float] | None,
    airborne_s: float | None,
    *,
    vehicle: str | None,
    autopilot: str | None,
    purpose: str,
    drag_file: str | None = None,
    expected_wind: float | None = None,
) -> str:
    """``quadlog plan --vehicle NAME --for F [--drag FILE] [--max-speed V] [--expected-wind W]
    [--duration S] [--autopilot A] -o PLAN``: ``--for tune`` for tune, else ``drag``,
    ``wind``, or ``all`` when both are missing (no need: ``purpose`` as given); ``--max-speed``
    the fastest airspeed a need asks for (else the flight's own 95th percentile, none without
    one); ``--duration`` the flight's airborne time (times the factor a need asks for);
    ``-o`` a QGroundControl plan for an autopilot, else a trajectory CSV (offboard or motion
    capture); ``--vehicle`` the log's vehicle name when it is one word, else ``VEHICLE``."""
    kinds = {n.kind for n in needs}
    if purpose == "tune" or not needs:
        what = purpose
    elif kinds == {"wind"}:
        what = "wind"
    elif kinds == {"drag"}:
        what = "drag"
    else:
        what = "all"
    name = vehicle if vehicle and re.fullmatch(r"[A-Za-z0-9._/-]+", vehicle) else PLACEHOLDER
    parts = ["quadlog plan", f"--vehicle {name}", f"--for {what}"]
    if drag_file:
        parts.append(f"--drag {drag_file}" if " " not in drag_file else f"--drag '{drag_file}'")
    if airspeed is not None:
        speed = max([airspeed[1], *(n.needed for n in needs if n.knob == "airspeed")])
        if any(n.knob == "duration" for n in needs):
            speed = MAX_AIRSPEED
        parts.append(f"--max-speed {math.ceil(max(speed, 1.0) * 2.0) / 2.0:g}")
    if expected_wind is not None and math.isfinite(expected_wind):
        parts.append(f"--expected-wind {round(expected_wind, 1):g}")
    if airborne_s is not None:
        factor = max([1.0, *(n.needed for n in needs if n.knob == "duration")])
        if math.isfinite(factor):
            parts.append(f"--duration {max(10.0, math.ceil(factor * airborne_s / 10.0) * 10.0):g}")
    if autopilot in ("px4", "ardupilot"):
        parts += [f"--autopilot {autopilot}", f"--home {HOME_PLACEHOLDER}", "-o plan.plan"]
    else:
        parts.append("-o plan.csv")
    return " ".join(parts)


def too_little(
    vehicle: str | None, autopilot: str | None, purpose: str, airborne_s: float | None = None
) -> str:
    """What to fly when a log is too short or too slow to fit anything (no covariance to derive
    a figure from): ``fly: <the plan command>`` for the log's vehicle and autopilot, with
    ``airborne_s`` (s) as its duration when given, plan's own speeds."""
    cmd = plan_command([], None, airborne_s, vehicle=vehicle, autopilot=autopilot, purpose=purpose)
    tail = (
        f" ({PLACEHOLDER}: the vehicle's name or vehicle TOML)"
        if PLACEHOLDER in cmd.split()
        else ""
    )
    return f"fly: {cmd}{tail}"


# --- the information of a flight ---------------------------------------------------------------


def _key(name: str) -> tuple[str, int | None]:
    m = re.fullmatch(r"(.+)\[(\d+)\]", name)
    return (m.group(1), int(m.group(2))) if m else (name, None)


def _jacobian(
    predict: Predict,
    names: Sequence[str],
    theta: Mapping[str, float],
    flights: Sequence[Flight],
    sigma: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The whitened Jacobian (rows: x, y of each sample of each flight, divided by ``sigma``
    and times ``sqrt(weight)``) of ``predict`` in ``names`` (per-log names ``p[k]`` act on
    flight ``k`` only), by central differences."""
    sizes = [f.v.shape[0] for f in flights]
    offs = np.r_[0, np.cumsum(sizes)]
    jac = np.zeros((2 * int(offs[-1]), len(names)))
    scale = [
        (np.sqrt(f.weight) if f.weight is not None else np.ones(f.v.shape[0]))[:, None] / sigma
        for f in flights
    ]
    for j, n in enumerate(names):
        base, k = _key(n)
        step = 1e-6 * max(1.0, abs(theta[n]))
        for i, f in enumerate(flights):
            if k is not None and k != i:
                continue
            th = {_key(m)[0]: v for m, v in theta.items() if _key(m)[1] in (None, i)}
            hi, lo = dict(th), dict(th)
            hi[base] += step
            lo[base] -= step
            g = (predict(hi, f.r, f.v) - predict(lo, f.r, f.v)) / (2.0 * step)
            jac[2 * int(offs[i]) : 2 * int(offs[i + 1]), j] = (g * scale[i]).ravel()
    return jac


def _inv_diag(jac: NDArray[np.float64]) -> NDArray[np.float64]:
    out: NDArray[np.float64] = np.diag(np.linalg.pinv(jac.T @ jac))
    return out


def _turned(f: Flight, span_deg: float) -> Flight:
    """``f`` with its headings spread evenly over ``span_deg`` about their arc's middle (each
    attitude turned about the vertical; body airspeeds kept)."""
    yaw = yaw_of(f.r)
    n = yaw.size
    centre = _arc_centre(yaw)
    rel = np.mod(yaw - centre + np.pi, 2 * np.pi) - np.pi
    rank = np.empty(n)
    rank[np.argsort(rel, kind="stable")] = np.arange(n)
    new = centre + math.radians(span_deg) * ((rank + 0.5) / n - 0.5)
    dz = new - yaw
    c, s = np.cos(dz), np.sin(dz)
    rz = np.zeros((n, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    r = np.einsum("nij,njk->nik", rz, f.r)
    u = np.einsum("nji,nj->ni", f.r, f.v - f.wind)
    v = np.einsum("nij,nj->ni", r, u) + f.wind
    return dataclasses.replace(f, r=r, v=v)


def _level(speed: float, n: int, wind: NDArray[np.float64], weight: float) -> Flight:
    """Level flight over every heading, every direction relative to the nose, airspeeds evenly
    from 0 to ``speed`` (low-discrepancy sequences; deterministic)."""
    i = np.arange(n)
    yaw = 2 * np.pi * np.mod(i * 0.6180339887498949, 1.0)
    direction = 2 * np.pi * np.mod(i * 0.7548776662466927, 1.0)
    s = speed * (i + 0.5) / n
    c, sn = np.cos(yaw), np.sin(yaw)
    r = np.zeros((n, 3, 3))
    r[:, 0, 0], r[:, 0, 1], r[:, 1, 0], r[:, 1, 1], r[:, 2, 2] = c, -sn, sn, c, 1.0
    u = np.stack([s * np.cos(direction), s * np.sin(direction), np.zeros(n)], axis=1)
    v = np.einsum("nij,nj->ni", r, u) + wind
    return Flight(r, v, wind, np.full(n, weight))


def _subsample(f: Flight, n: int) -> Flight:
    step = max(1, -(-f.v.shape[0] // n))
    return dataclasses.replace(
        f, r=f.r[::step], v=f.v[::step], weight=None if f.weight is None else f.weight[::step]
    )


class Information:
    """The information of a fit of ``predict`` (parameters ``names`` at ``theta``, HAC
    covariance ``cov``, residual RMS ``sigma`` on x and y) on ``flights``, and what a
    hypothetical flight would give (module docstring): :meth:`half_widths`."""

    def __init__(
        self,
        predict: Predict,
        names: Sequence[str],
        theta: Mapping[str, float],
        cov: NDArray[np.float64],
        flights: Sequence[Flight],
        sigma: Sequence[float],
        design_theta: Mapping[str, float] | None = None,
    ) -> None:
        sig = np.asarray(sigma, dtype=np.float64)
        self.sigma = np.where(np.isfinite(sig) & (sig > 0), sig, 1.0)
        self.predict = predict
        names = list(names)
        self.n_total = sum(f.v.shape[0] for f in flights)
        # the flight's own information (subsampled alike when long, scaled back)
        cap = max(DESIGN_SAMPLES * 4 // max(len(flights), 1), 256)
        subs = [_subsample(f, cap) for f in flights]
        n_sub = sum(f.v.shape[0] for f in subs)
        jac = _jacobian(predict, names, theta, subs, self.sigma)
        inv_now = _inv_diag(jac) * (n_sub / self.n_total)
        var = np.diag(cov)
        with np.errstate(divide="ignore", invalid="ignore"):
            kappa = np.where((inv_now > 0) & np.isfinite(var), var / inv_now, np.nan)
        # one hypothetical flight: shared parameters, and one set of the per-log ones
        self.plan_names = list(dict.fromkeys(_key(n)[0] for n in names))
        self.kappa: dict[str, float] = {}
        for b in self.plan_names:
            ks = [kappa[i] for i, n in enumerate(names) if _key(n)[0] == b]
            ks = [k for k in ks if np.isfinite(k)]
            self.kappa[b] = float(np.mean(ks)) if ks else 1.0
        th_d = dict(design_theta or theta)
        self.theta = {
            b: float(np.mean([th_d[n] for n in names if _key(n)[0] == b])) for b in self.plan_names
        }

    def half_widths(self, flight: Flight) -> dict[str, float]:
        """The 95 % half-width of each parameter (per-log ones without their suffix) that the
        hypothetical ``flight`` (any number of samples: scaled to as many as the fit had) would
        give; the fitted flight itself gives back the fit's own."""
        inv = _inv_diag(_jacobian(self.predict, self.plan_names, self.theta, [flight], self.sigma))
        inv = inv * (flight.v.shape[0] / self.n_total)
        z = 1.959963984540054
        return {
            b: z * math.sqrt(max(self.kappa[b] * float(inv[i]), 0.0))
            for i, b in enumerate(self.plan_names)
        }


def analyse(
    predict: Predict,
    names: Sequence[str],
    theta: Mapping[str, float],
    cov: NDArray[np.float64],
    flights: Sequence[Flight],
    sigma: Sequence[float],
    targets: Sequence[Target],
    design_theta: Mapping[str, float] | None = None,
) -> Excitation:
    """The needs of the quantities ``targets`` (see the module docstring) of a fit of
    ``predict`` with parameters ``names`` at ``theta``, HAC covariance ``cov`` (in ``names``'
    order), on ``flights`` (the samples fitted, one per log) with residual RMS ``sigma`` (x, y).
    ``design_theta``: the parameters the hypothetical flights are evaluated at (a drag term
    at its reference value where the fit's is not positive); default ``theta``."""
    names = list(names)
    info = Information(predict, names, theta, cov, flights, sigma, design_theta)
    var = np.diag(cov)
    pooled = Flight(
        np.concatenate([f.r for f in flights]),
        np.concatenate([f.v for f in flights]),
        flights[0].wind,
        None
        if all(f.weight is None for f in flights)
        else np.concatenate(
            [f.weight if f.weight is not None else np.ones(f.v.shape[0]) for f in flights]
        ),
    )
    # the pooled flight's samples with the first log's wind: body airspeeds kept
    u_all = np.concatenate([np.einsum("nji,nj->ni", f.r, f.v - f.wind) for f in flights])
    pooled = dataclasses.replace(pooled, v=np.einsum("nij,nj->ni", pooled.r, u_all) + pooled.wind)
    pooled = _subsample(pooled, DESIGN_SAMPLES)
    mean_w = float(np.mean(pooled.weight)) if pooled.weight is not None else 1.0
    airborne = sum(f.duration for f in flights)
    span = _span(yaw_of(np.concatenate([f.r for f in flights])))
    speeds = airspeed_range(
        np.concatenate([f.r for f in flights]),
        np.concatenate([f.v - f.wind for f in flights]),
    )
    word = "airspeed" if all(f.wind_known for f in flights) else "ground speed"
    z = 1.959963984540054

    needs: dict[str, Need] = {}
    todo = []
    for t in targets:
        idx = [i for i, n in enumerate(names) if _key(n)[0] == t.name]
        if not idx:
            continue
        h_now = max(z * math.sqrt(max(float(var[i]), 0.0)) for i in idx)
        if not math.isfinite(h_now) or h_now > t.target:
            todo.append((t, h_now))
    known = [f.wind for f in flights if f.wind_known and np.any(f.wind != 0)]
    expected = float(np.mean([math.hypot(w[0], w[1]) for w in known])) if known else None
    if not todo:
        return Excitation({}, span, speeds, airborne, expected_wind=expected)
    cache: dict[tuple[str, float], dict[str, float]] = {}

    def by_heading(s: float) -> dict[str, float]:
        key = ("h", round(s, 3))
        if key not in cache:
            cache[key] = info.half_widths(_turned(pooled, s))
        return cache[key]

    def by_speed(v: float) -> dict[str, float]:
        key = ("v", round(v, 3))
        if key not in cache:
            cache[key] = info.half_widths(_level(v, DESIGN_SAMPLES, pooled.wind, mean_w))
        return cache[key]

    for t, h_now in todo:

        def need(
            knob: str, needed: float, predicted: float, t: Target = t, h: float = h_now
        ) -> Need:
            return Need(
                t.name,
                t.what,
                t.unit,
                t.kind,
                h,
                t.target,
                t.why,
                knob,
                span,
                speeds,
                needed,
                predicted,
                airborne,
                word,
            )

        def over_h(x: float, t: Target = t) -> float:
            return by_heading(x)[t.name] - t.target

        def over_v(x: float, t: Target = t) -> float:
            return by_speed(x)[t.name] - t.target

        if span < 355.0 and by_heading(360.0)[t.name] <= t.target:
            s = _bisect(over_h, span, 360.0)
            s = min(360.0, math.ceil(s / 5.0) * 5.0)
            needs[t.name] = need("heading", s, by_heading(s)[t.name])
        elif by_speed(MAX_AIRSPEED)[t.name] <= t.target:
            v = _bisect(over_v, 0.5, MAX_AIRSPEED)
            v = min(MAX_AIRSPEED, math.ceil(v * 2.0) / 2.0)
            if v <= speeds[1]:  # the speeds flown do: the directions and headings do not
                needs[t.name] = need("directions", speeds[1], by_speed(speeds[1])[t.name])
            else:
                needs[t.name] = need("airspeed", v, by_speed(v)[t.name])
        else:
            h_max = by_speed(MAX_AIRSPEED)[t.name]
            factor = (h_max / t.target) ** 2 if math.isfinite(h_max) else math.inf
            needs[t.name] = need("duration", factor, t.target)
    return Excitation(needs, span, speeds, airborne, expected_wind=expected)


def _bisect(f: Callable[[float], float], lo: float, hi: float, steps: int = 30) -> float:
    """The smallest ``x`` in ``[lo, hi]`` with ``f(x) <= 0`` (``f(hi) <= 0``; ``f``
    decreasing)."""
    if f(lo) <= 0:
        return lo
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if f(mid) <= 0:
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-3 * max(1.0, hi):
            break
    return hi


# --- identify's model (x and y; the z axis and its thrust held) --------------------------------


def identify_predict(quadratic: bool) -> Predict:
    """identify's horizontal model ``acc_a = -d_a u_a [- c_a |u| u_a] + b_a``, ``u = R^T (v -
    w)`` with ``w = (wind_x, wind_y, 0)`` (:mod:`quadlog.identify.fit`)."""

    def predict(
        th: Mapping[str, float], r: NDArray[np.float64], v: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        w = np.array([th.get("wind_x", 0.0), th.get("wind_y", 0.0), 0.0])
        u = np.einsum("nji,nj->ni", r, v - w)
        out = np.zeros((u.shape[0], 2))
        for a in (0, 1):
            if f"d{a + 1}" not in th:
                continue
            out[:, a] = -th[f"d{a + 1}"] * u[:, a] + th.get(f"bias_{'xy'[a]}", 0.0)
            if quadratic:
                out[:, a] -= th.get(f"c{a + 1}", 0.0) * quadratic_term(u, a)
        return out

    return predict


D_PRIOR = 0.1  # 1/s: a small multirotor's order (the paper's 0.26-0.32), when nothing is fitted
C_SPEED = 10.0  # m/s: with no quadratic term fitted, one equal to the linear one at this speed


def reference(fitted: float | None, prior: float, prior_why: str) -> tuple[float, str]:
    """The value a drag term's interval must tell from zero: its fitted value, or ``prior``
    when that is larger (a term fitted near zero or below it would ask for the impossible)."""
    if fitted is not None and fitted > prior:
        return fitted, "its fitted value"
    return prior, prior_why


def identify_excitation(
    fit: DragFit,
    train: Sequence[DragData],
    max_wind_ci: float,
    max_offset: float,
    max_wind: float = 25.0,
) -> Excitation | None:
    """The needs of an identify fit (:class:`quadlog.identify.fit.DragFit` on the
    :class:`~quadlog.identify.fit.DragData` ``train``) on x and y: d1, d2, c1, c2, the
    offsets and the horizontal wind. None when the fit has no horizontal axis."""
    data = list(train)
    hor = [a for a in fit.axes if a < 2]
    if not hor or not data:
        return None
    keep = []
    for n in fit.names:
        b, _ = _key(n)
        if b in ("d1", "d2", "c1", "c2", "bias_x", "bias_y", "wind_x", "wind_y"):
            keep.append(n)
    idx = [fit.names.index(n) for n in keep]
    theta = {n: fit.value(n) for n in keep}
    cov = fit.cov[np.ix_(idx, idx)]
    sigma = [
        float(np.sqrt(np.mean(fit.residuals[:, fit.axes.index(a)] ** 2))) if a in fit.axes else 1.0
        for a in (0, 1)
    ]
    flights = []
    for k, d in enumerate(data):
        w = np.array(
            [fit.value(f"wind_{c}[{k}]") if f"wind_{c}[{k}]" in fit.names else 0.0 for c in "xyz"]
        )
        # a wind the data do not determine (or beyond the physical bound) does not give the
        # flight's airspeeds: the hypothetical flights and the figures use the ground speed
        known = not fit.wind
        if fit.wind:
            halves = [
                0.5 * (fit.ci95(n)[1] - fit.ci95(n)[0])
                for c in "xy"
                if (n := f"wind_{c}[{k}]") in fit.names
            ]
            known = bool(halves) and max(halves) <= max_wind_ci and math.hypot(*w[:2]) <= max_wind
        if not known:
            w = np.zeros(3)
        dt = float(np.median(np.diff(d.t))) if len(d) > 1 else 0.0
        flights.append(Flight(d.r, d.v, w, None, dt * len(d), known))
    design = dict(theta)
    for n in keep:
        if n.startswith("wind_"):
            design[n] = float(flights[0].wind["xy".index(n[5])])
    targets: list[Target] = []
    d_refs = {}
    for a in hor:
        ref, src = reference(theta.get(f"d{a + 1}"), D_PRIOR, "a small multirotor's order")
        d_refs[a] = ref
        design[f"d{a + 1}"] = ref
        targets.append(
            Target(
                f"d{a + 1}",
                f"d{a + 1}",
                0.5 * ref,
                "1/s",
                f"half of {ref:.3g} 1/s ({src}), so that its interval excludes zero",
                "drag",
            )
        )
    if fit.quadratic:
        for a in hor:
            ref, src = reference(
                theta.get(f"c{a + 1}"),
                d_refs[a] / C_SPEED,
                f"d{a + 1} / {C_SPEED:g} m/s: as large as the linear term at that airspeed",
            )
            design[f"c{a + 1}"] = ref
            targets.append(
                Target(
                    f"c{a + 1}",
                    f"the quadratic term c{a + 1}",
                    0.5 * ref,
                    "1/m",
                    f"half of {ref:.3g} 1/m ({src}), so that its interval excludes zero",
                    "drag",
                )
            )
    if fit.bias:
        for a in hor:
            targets.append(
                Target(
                    f"bias_{'xy'[a]}",
                    f"the accelerometer offset {'xy'[a]}",
                    0.5 * max_offset,
                    "m/s^2",
                    f"half the largest plausible offset (+-{max_offset:g} m/s^2)",
                    "drag",
                )
            )
    if fit.wind:
        for c, word in (("x", "north"), ("y", "east")):
            targets.append(
                Target(
                    f"wind_{c}",
                    f"the wind ({c}, {word})",
                    max_wind_ci,
                    "m/s",
                    f"the reported wind's gate +-{max_wind_ci:g} m/s",
                    "wind",
                )
            )
    return analyse(
        identify_predict(fit.quadratic), keep, theta, cov, flights, sigma, targets, design
    )
