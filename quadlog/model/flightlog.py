"""The aligned, validated flight log every analysis consumes.

One time base (``t``, float64 seconds from the first sample), NED world, FRD body, SI units.
Column names are those of the design reference and are used verbatim in Parquet, CSV and JSON:

==========================  =======  ============================================  =========
column(s)                   unit     frame                                          required
==========================  =======  ============================================  =========
t                           s        -                                              yes
p_x p_y p_z                 m        world                                          yes
v_x v_y v_z                 m/s      world                                          yes
q_w q_x q_y q_z             -        body to world (Hamilton, scalar first)         yes
omega_x omega_y omega_z     rad/s    body                                           no
acc_x acc_y acc_z           m/s^2    body, specific force (what an accelerometer    no
                                     reads)
thrust                      N        along -b3                                      no
rotor_speed_1..n            rad/s    -                                              no
motor_command_1..n          0..1     - (per motor: thrust over its maximum, as      no
                                     PX4's actuator_motors)
p_d_* v_d_* a_d_*, yaw_d    SI       world                                          no
wind_x wind_y wind_z        m/s      world (ground truth, simulator only)           no
==========================  =======  ============================================  =========

Further columns are allowed (the simulator adds ground truth ``p_true_*``, ``v_true_*``,
``q_true_*``, the desired force ``f_des_*`` and observer outputs); they are validated the same
way (1-D, finite, same length).
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
from collections.abc import Iterable, Iterator, Mapping
from typing import TYPE_CHECKING, Any, overload

import numpy as np
from numpy.typing import NDArray

from quadlog.errors import LogValidationError, MetadataError

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "MASS_RANGE",
    "OPTIONAL_GROUPS",
    "PLAUSIBLE_LIMITS",
    "QUAT_NORM_TOL",
    "REQUIRED_COLUMNS",
    "FlightLog",
    "LogMeta",
    "check_log",
    "frames_evidence",
    "implausible",
    "time_base_evidence",
]

REQUIRED_COLUMNS: tuple[str, ...] = (
    "t",
    "p_x",
    "p_y",
    "p_z",
    "v_x",
    "v_y",
    "v_z",
    "q_w",
    "q_x",
    "q_y",
    "q_z",
)

OPTIONAL_GROUPS: dict[str, tuple[str, ...]] = {
    "omega": ("omega_x", "omega_y", "omega_z"),
    "acc": ("acc_x", "acc_y", "acc_z"),
    "thrust": ("thrust",),
    "p_d": ("p_d_x", "p_d_y", "p_d_z"),
    "v_d": ("v_d_x", "v_d_y", "v_d_z"),
    "a_d": ("a_d_x", "a_d_y", "a_d_z"),
    "yaw_d": ("yaw_d",),
    "wind": ("wind_x", "wind_y", "wind_z"),
}

QUAT_NORM_TOL = 1e-5
"""Largest accepted deviation of ``|q|`` from 1 (float32 quaternions are within ~1e-7)."""


@dataclasses.dataclass
class LogMeta(Mapping[str, object]):
    """Metadata that travels with a log (Parquet key-value metadata, MCAP metadata records).

    ``true_d`` (1/s, the diagonal of D) and ``true_wind`` are ground truth, known only for
    simulated logs. ``extra`` holds everything else (frames, topic map, resampling settings,
    source files, software version, scenario definition).

    Also a read-only mapping of its fields (``meta["scenario"]``, ``dict(meta)``,
    ``meta.get("seed")``); the mapping has no item assignment.
    """

    vehicle: str | None = None
    mass: float | None = None
    method: str | None = None
    scenario: str | None = None
    seed: int | None = None
    true_d: list[float] | None = None
    true_wind: dict[str, Any] | None = None
    start_time_ns: int = 0
    derived: list[str] = dataclasses.field(default_factory=list)
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        """Types and ranges checked at the boundary: metadata read from a file is data."""
        _check_meta(self)
        # numpy scalars pass the checks; plain Python numbers keep the metadata JSON-able
        if self.seed is not None:
            self.seed = int(self.seed)
        self.start_time_ns = int(self.start_time_ns)
        if self.mass is not None:
            self.mass = float(self.mass)

    # the read-only mapping: the dataclass fields, in their order
    def __getitem__(self, key: str) -> object:
        if key not in _META_FIELDS:
            msg = f"LogMeta has no field {key!r} (fields: {', '.join(_META_FIELDS)})"
            raise KeyError(msg)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(_META_FIELDS)

    def __len__(self) -> int:
        return len(_META_FIELDS)

    def to_dict(self) -> dict[str, object]:
        """Plain JSON types (tuples become lists), so equality survives a file round trip."""
        out: dict[str, object] = json.loads(self.to_json())
        return out

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True, allow_nan=False)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LogMeta:
        names = {f.name for f in dataclasses.fields(cls)}
        known = {k: v for k, v in data.items() if k in names}
        rest = {k: v for k, v in data.items() if k not in names}
        meta = cls(**known)
        meta.extra.update(rest)
        return meta


_META_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(LogMeta))

# What no flying vehicle does: a value past these limits means wrong units, frames or a
# corrupt log, not a flight (a fit on it would give a number with no meaning, or not finish).
PLAUSIBLE_LIMITS: dict[str, tuple[float, str]] = {
    "p": (1e7, "m"),
    "v": (300.0, "m/s"),
    "acc": (1000.0, "m/s^2"),
    "omega": (200.0, "rad/s"),
}
MAX_THRUST_TO_WEIGHT = 100.0
MAX_SAMPLE_PERIOD_S = 10.0  # a median step over this: t is not seconds (ns, ms?) or not a flight
MIN_SAMPLE_PERIOD_S = 1e-5
MAX_GAP_S = 3600.0
"""The longest gap between two samples of one flight log (s): a sample further from every other
is a damaged time stamp (or two logs in one), not a pause in a flight."""


SPECIFIC_FORCE_Z = (-13.0, -6.5)
"""The flight's mean specific force on world z (NED, m/s^2): about -g (the accelerometer reads
the reaction to gravity, up); +g means a z-up world or a z-flipped body read as NED/FRD."""
MOVING_STD = 0.3  # m/s: an axis along which (smoothed) d/dt of position says the vehicle moved
SMOOTH_S = 0.25  # s: both signals averaged over this before they are compared (position noise
# differentiated at a high rate would otherwise pull the slope towards zero)


def frames_evidence(log: FlightLog) -> str | None:
    """Why ``log``'s frames or units look wrong by physics, naming the evidence, or None.

    Two checks, each only where the log can tell: the mean specific force in the world frame
    (IMU rotated by the attitude) must be about ``-g`` on the down axis; and velocity must
    follow d/dt of position (least-squares slope 0.5-2) along every axis it moved on.
    """
    from quadlog.core.rotations import quat_to_rot

    if log.has("acc") and len(log) >= 10:
        f = np.einsum("nij,nj->ni", quat_to_rot(log.q), log.vec("acc"))
        fz = float(np.mean(f[:, 2]))
        lo, hi = SPECIFIC_FORCE_Z
        if not lo <= fz <= hi:
            hint = (
                "the world's z axis points up, or the body's down (a ROS ENU/FLU log read as "
                "NED/FRD, or a mixed convention)"
                if 6.5 <= fz <= 13.0
                else "the accelerometer is not in m/s^2 or not a specific force"
            )
            return (
                f"the specific force rotated into the world averages {fz:.3g} m/s^2 on z, where "
                f"NED gives -9.81 (hover and flight alike): {hint}"
            )
    if len(log) >= 10:
        t = log.t
        k = max(1, round(SMOOTH_S / float(np.median(np.diff(t)))))
        kernel = np.ones(k) / k

        def smooth(x: NDArray[np.float64]) -> NDArray[np.float64]:
            out: NDArray[np.float64] = np.convolve(x, kernel, mode="valid")
            return out

        dp = np.gradient(log.p, t, axis=0)
        v = log.v
        for j, c in enumerate("xyz"):
            dps, vs = smooth(dp[:, j]), smooth(v[:, j])
            if dps.size < 10 or float(np.std(dps)) < MOVING_STD:
                continue
            slope = float(np.sum(vs * dps) / np.sum(dps**2))
            if not 0.5 <= slope <= 2.0:
                return (
                    f"velocity {c} does not follow d/dt of position {c} (slope {slope:.3g}, "
                    "expected 1): its frame (world or body) or sign is declared wrong"
                )
    return None


def time_base_evidence(t: NDArray[np.float64]) -> str | None:
    """Why the time base ``t`` (seconds) cannot be a flight log's, or None: a median sample
    period that is not a flight log's (t not in seconds), or a gap over :data:`MAX_GAP_S`
    between two samples adjacent in time.

    The times are taken as a set (sorted), so a damaged stamp gives the same answer whether the
    container kept the samples in their written order (a CSV row, an MCAP message) or sorted
    them by time (a ROS 1 bag's index). Non-finite times are left to the FlightLog's own
    check, which names the sample.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.shape[0] < 2 or not np.all(np.isfinite(t)):
        return None
    ts = np.sort(t, kind="stable")
    gaps = np.diff(ts)
    step = float(np.median(gaps))
    if not MIN_SAMPLE_PERIOD_S <= step <= MAX_SAMPLE_PERIOD_S:
        return (
            f"the median sample period is {step:.3g} s, not a flight log's "
            f"({MIN_SAMPLE_PERIOD_S:g} .. {MAX_SAMPLE_PERIOD_S:g} s); is t in seconds?"
        )
    k = int(np.argmax(gaps))
    if gaps[k] <= MAX_GAP_S:
        return None
    return (
        f"the time base jumps by {gaps[k]:.6g} s, from t = {ts[k]:.3f} to t = {ts[k + 1]:.3f} s: "
        f"a damaged time stamp (no flight log has a gap over {MAX_GAP_S:g} s)"
    )


def check_log(log: FlightLog, frame_check: bool = True) -> str | None:
    """The checks every log gets after its container and profile, whichever they were: the
    time base (:func:`time_base_evidence`; monotonic and finite are the FlightLog's own) and,
    when ``frame_check``, the frames by physics (:func:`frames_evidence`). None: it passes."""
    why = time_base_evidence(log.t)
    if why is not None:
        return f"column 't': {why}"
    return frames_evidence(log) if frame_check else None


def implausible(log: FlightLog, mass: float | None = None) -> str | None:
    """Why ``log`` holds values no flying vehicle has (naming the column, the sample, the value
    and the limit), or None. Thrust is checked against ``mass`` (else ``log.meta.mass``).

    A log whose reader names its vehicle (``meta.extra["vehicle_class"]``, the ArduPilot
    profile) is refused unless it is a multicopter's, naming the vehicle; one that says it never
    left the ground (``meta.extra["airborne_s"] == 0``) is refused too."""
    kind = log.meta.extra.get("vehicle_class")
    if kind is not None and kind != "multicopter":
        what = log.meta.extra.get("vehicle_description") or "no firmware named"
        article = "an" if str(kind)[:1] in "aeiou" else "a"
        return (
            f"the log is {article} {kind}'s ({what}), not a multicopter's: quadlog identifies, "
            "replays and tunes multicopters only ('quadlog info' describes the log)"
        )
    if log.meta.extra.get("airborne_s") == 0:
        return (
            "the vehicle never leaves the ground in this log (airborne 0 s: never more than "
            "1 m above its ground level): there is no flight to fit"
        )
    for prefix, (limit, unit) in PLAUSIBLE_LIMITS.items():
        for c in ("x", "y", "z"):
            name = f"{prefix}_{c}"
            if name not in log:
                continue
            a = np.abs(log[name])
            k = int(np.argmax(a))
            if a[k] > limit:
                return (
                    f"column {name!r} at sample {k}: {log[name][k]:.6g} {unit} is beyond what a "
                    f"flying vehicle does (|{prefix}| > {limit:g} {unit}); wrong units or frames?"
                )
    m = mass if mass is not None else log.meta.mass
    if "thrust" in log and m is not None and m > 0:
        ratio = float(np.max(np.abs(log["thrust"]))) / (m * 9.80665)
        if ratio > MAX_THRUST_TO_WEIGHT:
            return (
                f"column 'thrust': {ratio:.3g} x the weight of {m:g} kg "
                f"(over {MAX_THRUST_TO_WEIGHT:g} x); is it in newtons?"
            )
    why = time_base_evidence(log.t)
    return None if why is None else f"column 't': {why}"


MASS_RANGE = (1e-3, 1e4)
"""Vehicle masses quadlog accepts, kg (a gram to ten tonnes)."""


def _is_int(x: object) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def _is_num(x: object) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(float(x))


def _check_meta(m: LogMeta) -> None:
    def bad(key: str, want: str, got: object) -> MetadataError:
        return MetadataError(key, f"must be {want}, got {got!r:.80}")

    for key in ("vehicle", "method", "scenario"):
        v = getattr(m, key)
        if v is not None and not isinstance(v, str):
            raise bad(key, "a string or null", v)
    lo, hi = MASS_RANGE
    if m.mass is not None and not (_is_num(m.mass) and lo <= float(m.mass) <= hi):
        raise bad("mass", f"a number of kg from {lo:g} to {hi:g}", m.mass)
    if m.seed is not None and not _is_int(m.seed):
        raise bad("seed", "a whole number or null", m.seed)
    if m.true_d is not None and (
        not isinstance(m.true_d, list | tuple)
        or len(m.true_d) != 3
        or not all(_is_num(x) and 0.0 <= float(x) < math.inf for x in m.true_d)
    ):
        raise bad("true_d", "three non-negative numbers (1/s) or null", m.true_d)
    if m.true_wind is not None and not isinstance(m.true_wind, dict):
        raise bad("true_wind", "a table or null", m.true_wind)
    if not _is_int(m.start_time_ns):
        raise bad("start_time_ns", "a whole number of nanoseconds", m.start_time_ns)
    if not isinstance(m.derived, list) or not all(isinstance(x, str) for x in m.derived):
        raise bad("derived", "a list of column names", m.derived)
    if not isinstance(m.extra, dict):
        raise bad("extra", "a table", m.extra)
    for key in ("true_wind", "extra"):
        found = _non_finite(getattr(m, key), key)
        if found is not None:
            raise MetadataError(found[0], f"must be a finite number, got {found[1]!r}")


def _non_finite(x: object, where: str) -> tuple[str, float] | None:
    """(key path, value) of the first NaN or infinity inside ``x`` (JSON has neither)."""
    if isinstance(x, float) and not math.isfinite(x):
        return where, x
    if isinstance(x, dict):
        items: Iterable[tuple[object, object]] = x.items()
    elif isinstance(x, list | tuple):
        items = enumerate(x)
    else:
        return None
    for k, v in items:
        found = _non_finite(v, f"{where}.{k}" if isinstance(k, str) else f"{where}[{k}]")
        if found is not None:
            return found
    return None


class FlightLog:
    """Columns of equal length plus :class:`LogMeta`; validated on construction.

    Parameters
    ----------
    columns : mapping of column name to a 1-D array (converted to float64).
    meta : metadata; a fresh :class:`LogMeta` when omitted.
    source : a name (file, topic) used in error messages.

    Raises
    ------
    LogValidationError
        Naming the column and the first bad sample: a required column missing, columns of
        different lengths, time not strictly increasing, non-finite values, or quaternions
        that are not unit length.
    """

    __slots__ = ("_cols", "meta", "source")

    def __init__(
        self,
        columns: Mapping[str, NDArray[np.generic] | list[float]],
        meta: LogMeta | None = None,
        source: str = "",
    ) -> None:
        self.source = source
        self.meta = meta if meta is not None else LogMeta()
        self._cols: dict[str, NDArray[np.float64]] = {}
        for name, values in columns.items():
            arr = np.asarray(values)
            if arr.dtype.kind not in "fiub":
                raise LogValidationError(name, None, f"is not numeric (dtype {arr.dtype})", source)
            arr = arr.astype(np.float64, copy=False)
            if arr.ndim != 1:
                raise LogValidationError(name, None, f"must be 1-D, has shape {arr.shape}", source)
            self._cols[name] = arr
        self._validate()

    @classmethod
    def from_validated(
        cls, columns: Mapping[str, NDArray[np.float64]], meta: LogMeta, source: str = ""
    ) -> FlightLog:
        """A FlightLog from float64 columns that passed validation before (the ingest cache).

        Skips re-validation; columns are used as given (possibly read-only memory maps).
        """
        obj = cls.__new__(cls)
        obj.source = source
        obj.meta = meta
        obj._cols = dict(columns)
        return obj

    # -- validation -------------------------------------------------------------------------
    def _validate(self) -> None:
        src = self.source
        for name in REQUIRED_COLUMNS:
            if name not in self._cols:
                have = ", ".join(sorted(self._cols)) or "none"
                raise LogValidationError(name, None, f"required column missing (have: {have})", src)
        n = self._cols["t"].shape[0]
        if n < 1:
            raise LogValidationError("t", None, "log has no samples", src)
        for name, arr in self._cols.items():
            if arr.shape[0] != n:
                msg = f"has {arr.shape[0]} samples, 't' has {n}"
                raise LogValidationError(name, None, msg, src)
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise LogValidationError(
                    name, int(bad[0]), f"value {arr[bad[0]]} is not finite", src
                )
        t = self._cols["t"]
        step = np.diff(t)
        bad = np.flatnonzero(step <= 0.0)
        if bad.size:
            k = int(bad[0]) + 1
            what = "repeats" if step[k - 1] == 0.0 else "goes backwards"
            msg = f"time {what}: t[{k}] = {float(t[k])!r} after t[{k - 1}] = {float(t[k - 1])!r}"
            raise LogValidationError("t", k, msg, src)
        qn = np.sqrt(sum(self._cols[c] ** 2 for c in ("q_w", "q_x", "q_y", "q_z")))
        bad = np.flatnonzero(np.abs(qn - 1.0) > QUAT_NORM_TOL)
        if bad.size:
            k = int(bad[0])
            msg = f"quaternion is not unit length (|q| = {qn[k]:.6g})"
            raise LogValidationError("q_w", k, msg, src)

    # -- access -----------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self._cols["t"].shape[0])

    def __contains__(self, name: object) -> bool:
        return name in self._cols

    @overload
    def __getitem__(self, key: str) -> NDArray[np.float64]: ...

    @overload
    def __getitem__(self, key: slice | NDArray[np.bool_] | NDArray[np.integer]) -> FlightLog: ...

    def __getitem__(
        self, key: str | slice | NDArray[np.bool_] | NDArray[np.integer]
    ) -> NDArray[np.float64] | FlightLog:
        """A column by name (``log["p_x"]``), or the samples of a slice, boolean mask or index
        array as a new FlightLog (``log[100:200]``, ``log[log.t > 5]``; times and metadata kept
        as they are, so ``t`` starts where the selection does)."""
        if isinstance(key, str):
            try:
                return self._cols[key]
            except KeyError:
                msg = f"column {key!r} not in log (have: {', '.join(self.columns)})"
                raise KeyError(msg) from None
        return self._select(key)

    def _select(self, key: slice | NDArray[np.bool_] | NDArray[np.integer]) -> FlightLog:
        if isinstance(key, slice):
            if key.step is not None and key.step <= 0:
                msg = f"a slice keeps time increasing: step must be positive, got {key.step}"
                raise ValueError(msg)
            cols = {n: a[key] for n, a in self._cols.items()}
        else:
            idx = np.asarray(key)
            if idx.dtype == np.bool_:
                if idx.shape != (len(self),):
                    msg = f"boolean mask has shape {idx.shape}, the log {len(self)} samples"
                    raise IndexError(msg)
                idx = np.flatnonzero(idx)
            elif idx.dtype.kind not in "iu":
                msg = f"select samples by slice, boolean mask or integer indices, not {idx.dtype}"
                raise TypeError(msg)
            cols = {n: a[idx] for n, a in self._cols.items()}
        # a selection of valid samples stays valid, except that it may be empty or reorder time
        return FlightLog(
            cols, dataclasses.replace(self.meta, extra=dict(self.meta.extra)), self.source
        )

    def between(self, t0: float, t1: float) -> FlightLog:
        """The samples with ``t0 <= t < t1`` (seconds on the log's own time base).

        Raises :class:`~quadlog.errors.LogValidationError` when no sample falls in the window.
        """
        if not t1 > t0:
            msg = f"between({t0}, {t1}): the end must be after the start"
            raise ValueError(msg)
        t = self._cols["t"]
        lo, hi = np.searchsorted(t, [t0, t1], side="left")
        return self._select(slice(int(lo), int(hi)))

    def __iter__(self) -> Iterator[str]:
        return iter(self._cols)

    def __repr__(self) -> str:
        dur = self.duration
        return f"FlightLog(n={len(self)}, duration={dur:.3f} s, columns={len(self._cols)})"

    @property
    def columns(self) -> list[str]:
        return list(self._cols)

    @property
    def t(self) -> NDArray[np.float64]:
        return self._cols["t"]

    @property
    def duration(self) -> float:
        t = self._cols["t"]
        return float(t[-1] - t[0])

    def has(self, group: str) -> bool:
        """Whether all columns of an optional group (``'acc'``, ``'thrust'``, ...) are present."""
        return all(c in self._cols for c in OPTIONAL_GROUPS.get(group, (group,)))

    def vec(self, prefix: str, suffixes: tuple[str, ...] = ("x", "y", "z")) -> NDArray[np.float64]:
        """Stack ``prefix_x, prefix_y, prefix_z`` into an ``(N, 3)`` array."""
        return np.stack([self[f"{prefix}_{s}"] for s in suffixes], axis=1)

    @property
    def p(self) -> NDArray[np.float64]:
        return self.vec("p")

    @property
    def v(self) -> NDArray[np.float64]:
        return self.vec("v")

    @property
    def q(self) -> NDArray[np.float64]:
        return self.vec("q", ("w", "x", "y", "z"))

    def to_dict(self) -> dict[str, NDArray[np.float64]]:
        return dict(self._cols)

    def to_frame(self) -> pd.DataFrame:
        """The columns as a pandas DataFrame (metadata in ``attrs``)."""
        import pandas as pd

        frame = pd.DataFrame(self._cols)
        frame.attrs["quadlog"] = self.meta.to_dict()
        return frame

    def equals(self, other: FlightLog) -> bool:
        """Exact equality of columns (names, order-insensitive, values bitwise) and metadata."""
        if set(self._cols) != set(other._cols):
            return False
        for name, arr in self._cols.items():
            if not np.array_equal(arr, other._cols[name]):
                return False
        return self.meta.to_dict() == other.meta.to_dict()
