"""Semantic mutators: ``hypothesis`` strategies that turn a valid configuration file or a valid
table into one with a value of the wrong type, out of range, NaN or infinite, an unknown key,
a huge string, a nested table where a value belongs, or a key gone.

Each kind of input starts from a valid base (a topic map, a drag file, gains, a vehicle, a
scenario, a pipeline, a log's metadata and its columns) that quadlog accepts; one or a few
mutations are applied at a drawn key path. ``draw_cases`` draws them with a fixed seed for the
full harness (``harness.py``); ``test_fuzz_semantic.py`` runs a derandomized few in the suite.
The answer must be exit 0 with a sane result or exit 2 with one line naming the key.
"""

from __future__ import annotations

import copy
import io
import json
import math
from collections.abc import Callable
from typing import Any

from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

__all__ = ["KINDS", "config_strategy", "draw_cases", "meta_strategy", "to_toml"]

# -- valid bases -------------------------------------------------------------------------------
MAP = {
    "topics": {
        "pose": "/quadlog/pose",
        "velocity": "/quadlog/velocity",
        "imu": "/quadlog/imu",
        "thrust": "/quadlog/thrust",
    },
    "frames": {"world": "enu", "body": "flu", "velocity": "world"},  # quadlog's own MCAP
    "align": {"rate": 100.0},
    "vehicle": {"mass": 0.65},
}
DRAG = {"drag": {"d": [0.28, 0.26, 0.0]}}
GAINS = {
    "gains": {
        "kp": [2.7, 2.6, 1.6],
        "kd": [10.8, 10.4, 6.4],
        "gamma": [0.07, 0.07, 0.07],
        "l_do": [0.4, 0.4, 0.4],
        "l_wso": [0.4, 0.4, 0.4],
    }
}
VEHICLE = {
    "name": "fuzzed",
    "drag": {"d": [0.28, 0.26, 0.0], "rotor_speed_dependent": False, "quadratic": [0.0] * 3},
    "gains": {
        "kp": [2.7, 2.6, 1.6],
        "kd": [10.8, 10.4, 6.4],
        "kr": [10.0, 10.0, 4.0],
        "kw": [40.0, 40.0, 16.0],
        "gamma": [0.07, 0.07, 0.07],
        "l_do": [0.4, 0.4, 0.4],
        "l_wso": [0.4, 0.4, 0.4],
        "attitude_form": "cascade",
    },
    "assumed": {
        "mass": 0.65,
        "inertia": [0.003, 0.003, 0.0052],
        "arm_length": 0.1,
        "thrust_to_weight": 4.0,
        "motor_time_constant": 0.025,
        "rotor_max_speed": 3000.0,
        "torque_coefficient": 0.012,
    },
}
SCENARIO = {
    "id": "fz",
    "title": "fuzzed hover",
    "vehicle": "5inch",
    "methods": ["wso", "baseline"],
    "proposed": "wso",
    "duration": 1.0,
    "metric_start": 0.5,
    "runs": 1,
    "trajectory": {"kind": "hover", "position": [0.0, 0.0, -1.0]},
    "wind": {"kind": "constant", "velocity": [2.0, -1.0, 0.0]},
}
PIPELINE = {
    "title": "fuzzed study",
    "tests": [{"scenario": "{in}/s.toml", "methods": ["wso"], "seeds": [0]}],
}
META = {"mass": 0.65, "seed": 1, "method": "baseline", "extra": {}}
# the keys a mutation may name besides the base's own (real keys elsewhere, near misses)
NEAR_KEYS = ["sedes", "rate", "mass", "d", "kp", "duration", "runs", "physics", "extra", "id"]

KINDS: dict[str, dict[str, Any]] = {
    "map": MAP,
    "drag": DRAG,
    "gains": GAINS,
    "vehicle": VEHICLE,
    "scenario": SCENARIO,
    "pipeline": PIPELINE,
}


# -- TOML text ---------------------------------------------------------------------------------
def _key(k: str) -> str:
    bare = k and all(c.isascii() and (c.isalnum() or c in "-_") for c in k)
    return k if bare else _string(k)


def _string(s: str) -> str:
    out = json.dumps(s, ensure_ascii=False)  # JSON's escapes are TOML's, but DEL is not allowed
    return out.replace("\x7f", "\\u007f")


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(str(k))} = {_value(x)}" for k, x in v.items()) + "}"
    msg = f"no TOML for {type(v).__name__}"
    raise TypeError(msg)


def to_toml(doc: dict[str, Any]) -> str:
    """TOML text of ``doc``: top-level scalars, then one ``[table]`` or ``[[array]]`` per key
    (deeper tables inline)."""
    lines = [f"{_key(k)} = {_value(v)}" for k, v in doc.items() if not _is_table(v)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{_key(k)}]")
            lines += [f"{_key(str(kk))} = {_value(vv)}" for kk, vv in v.items()]
        elif _is_table(v):
            for row in v:
                lines.append(f"[[{_key(k)}]]")
                lines += [f"{_key(str(kk))} = {_value(vv)}" for kk, vv in row.items()]
    return "\n".join(lines) + "\n"


def _is_table(v: Any) -> bool:
    return isinstance(v, dict) or (
        isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)
    )


# -- strategies --------------------------------------------------------------------------------
_text = st.text(st.characters(exclude_categories=["Cs"]), max_size=12)
_odd_numbers = st.sampled_from(
    [0, -1, -0.0, 1e-300, 5e-324, 1e300, -1e300, 2**63, 2**64, 10**30, 1e9, 1e12, 0.5, 1.7]
)
_floats = st.floats(allow_nan=True, allow_infinity=True)
_scalars = st.one_of(
    st.booleans(),
    st.integers(-(2**70), 2**70),
    _floats,
    _odd_numbers,
    st.sampled_from([math.nan, math.inf, -math.inf]),
    _text,
    st.sampled_from(["", "x" * 100_000, "[/b]", "../../ESCAPED", "/etc/passwd", "wso$\\foo$"]),
)


def _deep(depth: int) -> dict[str, Any]:
    d: dict[str, Any] = {"x": 1}
    for _ in range(depth):
        d = {"a": d}
    return d


bad_values = st.one_of(
    _scalars,
    st.lists(_scalars, max_size=5),
    st.lists(_odd_numbers | _floats, min_size=3, max_size=3),  # the right shape, wrong values
    st.dictionaries(_text, _scalars, max_size=3),
    st.integers(2, 60).map(_deep),
)


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path in ``doc`` (into tables, arrays of tables and lists)."""
    out = [prefix] if prefix else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


def _set(doc: Any, path: tuple[Any, ...], value: Any) -> None:
    for k in path[:-1]:
        doc = doc[k]
    doc[path[-1]] = value


def _delete(doc: Any, path: tuple[Any, ...]) -> None:
    for k in path[:-1]:
        doc = doc[k]
    if isinstance(doc, dict):
        del doc[path[-1]]
    else:
        doc.pop(path[-1])


def _tables(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if isinstance(doc, dict) else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _tables(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _tables(v, (*prefix, i))
    return out


@st.composite
def mutated(draw: st.DrawFn, base: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """``base`` with 1-3 mutations; returns (what was done, the document)."""
    doc = copy.deepcopy(base)
    done = []
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        op = draw(st.sampled_from(["set", "set", "set", "unknown", "delete"]))
        if op == "set" and paths:
            path = draw(st.sampled_from(paths))
            _set(doc, path, draw(bad_values))
            done.append("set " + ".".join(map(str, path)))
        elif op == "unknown" or not paths:
            tables = _tables(doc)
            where = draw(st.sampled_from(tables))
            key = draw(st.sampled_from(NEAR_KEYS) | _text.filter(bool))
            target = doc
            for k in where:
                target = target[k]
            target[key] = draw(bad_values)
            done.append("add " + ".".join(map(str, (*where, key))))
        else:
            path = draw(st.sampled_from(paths))
            _delete(doc, path)
            done.append("delete " + ".".join(map(str, path)))
    return "; ".join(done), doc


def config_strategy(kind: str) -> st.SearchStrategy[tuple[str, str]]:
    """(what was done, TOML text) of a mutated config file of ``kind``."""
    return mutated(KINDS[kind]).map(lambda r: (r[0], to_toml(r[1])))


def meta_strategy(base: dict[str, Any] | None = None) -> st.SearchStrategy[tuple[str, str]]:
    """(what was done, JSON text) of mutated log metadata (``quadlog`` key of a Parquet log);
    non-finite numbers come out as the bare ``NaN``/``Infinity`` tokens of Python's JSON."""
    return mutated(base or META).map(lambda r: (r[0], json.dumps(r[1], default=str)))


COLUMN_OPS = ("value", "scale", "drop", "as_int", "as_string", "reverse_t")


@st.composite
def column_mutation(draw: st.DrawFn, columns: list[str], n: int) -> tuple[str, Any]:
    """(what, function(cols dict) -> None): a valid table's column changed."""
    col = draw(st.sampled_from(columns))
    op = draw(st.sampled_from(COLUMN_OPS))
    i = draw(st.integers(0, n - 1))
    x = draw(_floats | _odd_numbers.map(float))

    def apply(cols: dict[str, Any]) -> None:
        import numpy as np

        if op == "value":
            cols[col] = cols[col].astype(np.float64)
            cols[col][i] = x
        elif op == "scale":
            cols[col] = cols[col] * x
        elif op == "drop":
            del cols[col]
        elif op == "as_int":
            cols[col] = np.nan_to_num(cols[col]).astype(np.int64)
        elif op == "as_string":
            cols[col] = cols[col].astype(str)
        else:
            cols["t"] = cols["t"][::-1].copy()

    return f"column {col} {op} {x!r} at {i}", apply


# -- drawing cases for the harness -------------------------------------------------------------
def _draw(strategy: st.SearchStrategy[Any], n: int, at: int) -> list[Any]:
    """``n`` examples of ``strategy`` with the fixed seed ``at`` (hypothesis's own search,
    run as a generator: every drawn example is kept, none is shrunk)."""
    out: list[Any] = []

    @seed(at)
    @settings(
        max_examples=n,
        database=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
        deadline=None,
    )
    @given(strategy)
    def collect(x: Any) -> None:
        out.append(x)

    collect()
    return out[:n]


def parquet_with(base: bytes, meta_text: str | None, change: Callable[[Any], None] | None) -> bytes:
    """``base`` (a quadlog Parquet log) with its metadata text replaced and/or columns changed."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(io.BytesIO(base))
    cols = {n: table[n].to_numpy().copy() for n in table.column_names}
    meta = (table.schema.metadata or {})[b"quadlog"].decode()
    if change is not None:
        change(cols)
    out = pa.Table.from_pydict(cols).replace_schema_metadata({"quadlog": meta_text or meta})
    buf = io.BytesIO()
    pq.write_table(out, buf)
    return buf.getvalue()


def draw_cases(
    n_per_kind: int, at: int, meta: dict[str, Any] | None = None
) -> dict[str, list[tuple[str, str]]]:
    """Mutated config texts per kind and mutated metadata texts, ``n_per_kind`` of each."""
    drawn = {kind: _draw(config_strategy(kind), n_per_kind, at + i) for i, kind in enumerate(KINDS)}
    drawn["meta"] = _draw(meta_strategy(meta), n_per_kind, at + 99)
    return drawn
