"""The fuzzing harness: quadlog's commands on mutated, special and semantically bad inputs.

quadlog's promise, checked per case: exit 0 with a sane answer, or exit 2 with one line naming
the file and the reason; inputs never changed; outputs only where asked; never a traceback, a
hang, or an internal error. Every case runs in a directory of its own (``in/`` its inputs,
``out/`` where it may write, a cache and HOME of its own) in a warm worker process (imports
done once), with a budget of ``timeout`` seconds and ``memory`` bytes that the parent enforces
(the worker is killed and restarted past either).

Outcome classes: ``ok`` (exit 0), ``refused`` (exit 2, one line), and the failures
``long_refusal`` (exit 2 with more than one line), ``internal`` (exit 1), ``traceback``,
``hang``, ``memory``, ``crash``, ``data_loss`` (an input changed), ``outside_write`` (a file
written outside ``out/`` and the cache), ``bad_json`` (``--json`` printed what is not JSON),
``absurd`` (exit 0 with a D over 10 1/s or a wind over 60 m/s: a number nobody should act on).

``python tests/fuzz/harness.py --cases 2000`` runs the full set and prints the counts per class
and command; the test suite runs a fixed sample (``tests/fuzz/test_fuzz_sample.py``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import importlib
import io
import json
import multiprocessing as mp
import os
import shutil
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

if not __package__:  # run as a script: the repository root makes ``tests`` importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.fuzz import semantic
from tests.paths import SHARED_DATA as SHARED

FAILURES = (
    "long_refusal",
    "internal",
    "traceback",
    "hang",
    "memory",
    "crash",
    "data_loss",
    "outside_write",
    "bad_json",
    "absurd",
)


# -- cases -------------------------------------------------------------------------------------
@dataclasses.dataclass
class Case:
    """One command on one prepared input set. ``args`` may name ``{in}`` and ``{out}``."""

    name: str
    command: str
    args: list[str]
    files: dict[str, bytes]  # relative path under in/ -> content
    special: str = ""  # "fifo", "devzero", "loop", "dir"
    json: bool = False


def _sim_seed(kind: str, suffix: str, tmp: Path) -> bytes:
    from quadlog.io import write_log
    from quadlog.sim import load_scenario, simulate

    scen, dur = {"hover": ("hover", 3.0), "wind": ("excitation-wind", 5.0)}[kind]
    log = simulate(
        load_scenario(scen), "wso" if kind == "wind" else "baseline", seed=1, duration=dur
    ).log
    p = tmp / f"seed_{kind}.{suffix}"
    write_log(log, p)
    return p.read_bytes()


def seed_files(tmp: Path, with_shared: bool = True) -> dict[str, bytes]:
    """Valid inputs to mutate: quadlog's own files in every format, small real files."""
    seeds = {
        "hover.mcap": _sim_seed("hover", "mcap", tmp),
        "hover.bag": _sim_seed("hover", "bag", tmp),
        "hover.parquet": _sim_seed("hover", "parquet", tmp),
        "hover.csv": _sim_seed("hover", "csv", tmp),
        "wind.mcap": _sim_seed("wind", "mcap", tmp),
        "wind.parquet": _sim_seed("wind", "parquet", tmp),
    }
    if with_shared and SHARED.is_dir():
        for rel in (
            "ulog/auterion_quad_dragfusion.ulg",
            "bags/ros1_rosbagjs/example-unsorted-chunks.bag",
            "bags/mcap_variants/waypoint_example_chunked_zstd.mcap",
            "bags/mcap_variants/waypoint_example_chunked_none.mcap",
        ):
            p = SHARED / rel
            if p.is_file():
                seeds[p.name] = p.read_bytes()
    return seeds


def _rosbag2_seed() -> dict[str, bytes] | None:
    d = SHARED / "bags" / "ros2_rosbag2" / "rosbag2_py" / "resources" / "talker"
    if not d.is_dir():
        cands = (
            sorted(p.parent for p in (SHARED / "bags" / "ros2_rosbag2").rglob("metadata.yaml"))
            if SHARED.is_dir()
            else []
        )
        if not cands:
            return None
        d = cands[0]
    return {f"bag2/{f.relative_to(d)}": f.read_bytes() for f in sorted(d.rglob("*")) if f.is_file()}


# byte mutators: (name, function(data, rng) -> data)
def _truncate(b: bytes, rng: np.random.Generator) -> bytes:
    return b[: int(rng.integers(0, max(1, len(b))))]


def _flip(b: bytes, rng: np.random.Generator) -> bytes:
    a = bytearray(b)
    for _ in range(int(rng.integers(1, 9))):
        i = int(rng.integers(0, len(a)))
        a[i] ^= 1 << int(rng.integers(0, 8))
    return bytes(a)


def _zero(b: bytes, rng: np.random.Generator) -> bytes:
    a = bytearray(b)
    i = int(rng.integers(0, len(a)))
    n = int(rng.integers(1, max(2, len(a) // 4)))
    a[i : i + n] = bytes(len(a[i : i + n]))
    return bytes(a)


MAGICS = [b"\x89MCAP0\r\n", b"#ROSBAG V2.0\n", b"PAR1", b"ULog\x01\x12\x35\x01", b"t,p_x\n"]


def _swap_magic(b: bytes, rng: np.random.Generator) -> bytes:
    m = MAGICS[int(rng.integers(0, len(MAGICS)))]
    return m + b[len(m) :]


def _huge_length(b: bytes, rng: np.random.Generator) -> bytes:
    a = bytearray(b)
    i = int(rng.integers(0, max(1, len(a) - 8)))
    v = [0xFFFFFFFF, 0x7FFFFFFF, 0xFFFFFFFFFFFFFFFF, 1 << 40][int(rng.integers(0, 4))]
    width = 8 if v > 0xFFFFFFFF else 4
    a[i : i + width] = v.to_bytes(width, "little")
    return bytes(a)


def _duplicate(b: bytes, rng: np.random.Generator) -> bytes:
    i = int(rng.integers(0, len(b)))
    n = int(rng.integers(1, max(2, min(65536, len(b) - i + 1))))
    j = int(rng.integers(0, len(b)))
    return b[:j] + b[i : i + n] + b[j:]


def _nonempty(
    f: Callable[[bytes, np.random.Generator], bytes],
) -> Callable[[bytes, np.random.Generator], bytes]:
    return lambda b, rng: f(b, rng) if b else b"\x00"


BYTE_MUTATORS: list[tuple[str, Callable[[bytes, np.random.Generator], bytes]]] = [
    ("truncate", _nonempty(_truncate)),
    ("flip", _nonempty(_flip)),
    ("zero", _nonempty(_zero)),
    ("magic", _nonempty(_swap_magic)),
    ("length", _nonempty(_huge_length)),
    ("duplicate", _nonempty(_duplicate)),
]


def _parquet_semantic(b: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    """A valid Parquet FlightLog with a value no flying vehicle has, or wrong metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(io.BytesIO(b))
    cols = {n: table[n].to_numpy().copy() for n in table.column_names}
    meta = json.loads(table.schema.metadata[b"quadlog"])
    kinds = [
        "thrust_x1000",
        "p_1e300",
        "acc_1e300",
        "v_1e155",
        "t_ns",
        "drop_q",
        "mass_heavy",
        "extra_string",
        "mass_tiny",
        "start_soon",
        "t_repeat",
        "nan_v",
    ]
    k = kinds[int(rng.integers(0, len(kinds)))]
    i = int(rng.integers(0, len(cols["t"])))
    if k == "thrust_x1000" and "thrust" in cols:
        cols["thrust"] = cols["thrust"] * 1000
    elif k == "p_1e300":
        cols["p_x"][i] = 1e300
    elif k == "acc_1e300" and "acc_x" in cols:
        cols["acc_x"][i] = 1e300
    elif k == "v_1e155":
        cols["v_y"][i] = 1e155
    elif k == "t_ns":
        cols["t"] = cols["t"] * 1e9 + 1.7e18
    elif k == "drop_q":
        del cols["q_w"]
    elif k == "mass_heavy":
        meta["mass"] = "heavy"
    elif k == "extra_string":
        meta["extra"] = "not a table"
    elif k == "mass_tiny":
        meta["mass"] = 1e-300
    elif k == "start_soon":
        meta["start_time_ns"] = "soon"
    elif k == "t_repeat":
        cols["t"][i] = cols["t"][max(0, i - 1)]
    elif k == "nan_v":
        cols["v_x"][i] = np.nan
    out = pa.Table.from_pydict(cols).replace_schema_metadata({"quadlog": json.dumps(meta)})
    buf = io.BytesIO()
    pq.write_table(out, buf)
    return k, buf.getvalue()


_HOVER = '[trajectory]\nkind = "hover"\nposition = [0.0, 0.0, -1.0]\n'
CONFIGS: dict[str, list[str | bytes]] = {
    "map": [
        "[topics]\npose = 3\n",
        '[topics]\npose = "/quadlog/pose"\nimu = "/quadlog/pose"\n',
        '[topics]\npose = "/quadlog/pose"\n[frames]\nworld = "sideways"\n',
        '[topics]\npose = "/quadlog/pose"\n[align]\nrate = 1e9\n',
        '[topics]\npose = "/quadlog/pose"\n[align]\nsedes = 1\n',
        '[topics]\npose = "/quadlog/pose"\n[vehicle]\nmass = "heavy"\n',
        "[topics\n",
        b"\xff\xfe[topics]\n",  # not UTF-8
    ],
    "drag": [
        "d = [1e300, 0.3, 0.0]\n",
        'd = ["a", 0.3, 0.0]\n',
        "d = [0.3, 0.3]\n",
        "d = [nan, 0.3, 0.0]\n",
        "d = [-0.3, 0.3, 0.0]\n",
        "",
    ],
    "gains": [
        "[gains]\nkp = [inf, 1, 1]\n",
        "[gains]\nkp = 3\n",
        '[gains]\nkp = ["x", 1, 1]\n',
        "[gainz]\n",
    ],
    "scenario": [
        'vehicle = "5inch"\nruns = 10000000\n' + _HOVER,
        'vehicle = "5inch"\nduration = 1e9\n' + _HOVER,
        'vehicle = "5inch"\nduration = 2.0\n[rates]\nphysics = 1e12\n' + _HOVER,
        'id = "../../ESCAPED"\nvehicle = "5inch"\nduration = 2.0\n' + _HOVER,
        'title = "[/b]"\nvehicle = "5inch"\nduration = 2.0\n' + _HOVER,
        'vehicle = "nosuch"\n',
        "vehicle = 5\n",
    ],
    "pipeline": [
        '[[tests]]\nscenario = "hover"\nseeds = [1.7]\n',
        '[[tests]]\nscenario = "hover"\nmethods = "wso"\n',
        "sedes = 1\n",
        '[wind]\nscenario = "test5"\nruns = 1000000000\n',
        "[logs]\npaths = 3\n",
        '[[tests]]\nscenario = "/nonexistent/x.toml"\n',
    ],
}


def _log_commands(rel: str) -> list[tuple[str, list[str], bool]]:
    src = "{in}/" + rel
    return [
        ("info", ["info", src, "--json"], True),
        ("identify", ["identify", src, "--json"], True),
        (
            "replay",
            [
                "replay",
                src,
                "--d",
                "0.3,0.3,0",
                "--preset",
                "5inch",
                "-o",
                "{out}/r.parquet",
                "--json",
            ],
            True,
        ),
        ("rmse", ["rmse", src, "--json"], True),
    ]


def generate(n: int, seed: int, tmp: Path, with_shared: bool = True) -> list[Case]:
    """``n`` cases drawn with a fixed ``seed``: byte mutations of every seed file, semantic
    mutations of valid tables, special files and bad configuration files, for every command."""
    rng = np.random.default_rng(seed)
    seeds = seed_files(tmp, with_shared)
    bag2 = _rosbag2_seed() if with_shared else None
    cases: list[Case] = []
    seed_names = sorted(seeds)
    hover = seeds["hover.mcap"]
    fixed: list[Case] = []
    for special in ("fifo", "devzero", "loop", "dir"):
        for cmd, args, js in _log_commands("special.mcap")[:2]:
            fixed.append(Case(f"special-{special}-{cmd}", cmd, args, {}, special, js))
    for kind, texts in CONFIGS.items():
        for j, text in enumerate(texts):
            files = {"c.toml": text.encode() if isinstance(text, str) else text}
            if kind == "map":
                files["log.mcap"] = hover
                args = ["identify", "{in}/log.mcap", "--map", "{in}/c.toml", "--json"]
            elif kind == "drag":
                files["log.parquet"] = seeds["hover.parquet"]
                args = [
                    "replay",
                    "{in}/log.parquet",
                    "--drag",
                    "{in}/c.toml",
                    "--preset",
                    "5inch",
                    "--json",
                ]
            elif kind == "gains":
                files["log.parquet"] = seeds["hover.parquet"]
                args = [
                    "replay",
                    "{in}/log.parquet",
                    "--d",
                    "0.3,0.3,0",
                    "--gains",
                    "{in}/c.toml",
                    "--json",
                ]
            elif kind == "scenario":
                args = ["sim", "{in}/c.toml", "-o", "{out}/s.parquet", "--json"]
            else:
                args = ["run", "{in}/c.toml", "-o", "{out}/study", "--json"]
            fixed.append(Case(f"config-{kind}-{j}", args[0], args, files, "", True))
    for bad in ("--d=1e300,0.3,0", "--d=nan,0.3,0", "--mass=-1"):
        opt, val = bad.split("=", 1)
        fixed.append(
            Case(
                f"option{bad}",
                "replay",
                ["replay", "{in}/log.parquet", opt, val, "--preset", "5inch", "--json"],
                {"log.parquet": seeds["hover.parquet"]},
                "",
                True,
            )
        )
    cases.extend(fixed)
    pool = _semantic_pool(max(0, n - len(cases)), seed, seeds)
    while len(cases) < n:
        r = float(rng.random())
        if r < 0.15 and pool:
            name, command, args, files = pool.pop()
            cases.append(Case(f"{name}-{len(cases)}", command, args, files, "", True))
            continue
        if r < 0.3 and "hover.parquet" in seeds:
            base = seeds["wind.parquet" if rng.random() < 0.5 else "hover.parquet"]
            kind, data = _parquet_semantic(base, rng)
            rel = "log.parquet"
            tag = f"semantic-{kind}"
        elif r < 0.37 and bag2 is not None:
            files = dict(bag2)
            keys = sorted(k for k in files if not k.endswith("metadata.yaml")) or sorted(files)
            key = keys[int(rng.integers(0, len(keys)))]
            mname, mut = BYTE_MUTATORS[int(rng.integers(0, len(BYTE_MUTATORS)))]
            files[key] = mut(files[key], rng)
            cmd, args, js = _log_commands("bag2")[int(rng.integers(0, 4))]
            cases.append(Case(f"rosbag2-{mname}-{cmd}-{len(cases)}", cmd, args, files, "", js))
            continue
        else:
            name = seed_names[int(rng.integers(0, len(seed_names)))]
            mname, mut = BYTE_MUTATORS[int(rng.integers(0, len(BYTE_MUTATORS)))]
            data = mut(seeds[name], rng)
            rel = "log" + Path(name).suffix
            tag = f"{Path(name).suffix[1:]}-{mname}"
        cmd, args, js = _log_commands(rel)[int(rng.integers(0, 4))]
        cases.append(Case(f"{tag}-{cmd}-{len(cases)}", cmd, args, {rel: data}, "", js))
    return cases  # the fixed cases always, then drawn ones up to n in all


_SEMANTIC_KINDS = (*semantic.KINDS, "meta", "columns")


def _semantic_pool(
    n: int, seed: int, seeds: dict[str, bytes]
) -> list[tuple[str, str, list[str], dict[str, bytes]]]:
    """About ``n`` // 6 cases from the hypothesis mutators (``semantic.py``), drawn with
    ``seed``: every config kind, log metadata and the columns of a valid table."""
    import pyarrow.parquet as pq

    k = -(-n // (6 * len(_SEMANTIC_KINDS))) if n else 0
    if not k:
        return []
    base = seeds["wind.parquet"]
    table = pq.read_table(io.BytesIO(base))
    meta = json.loads((table.schema.metadata or {})[b"quadlog"])
    drawn = semantic.draw_cases(k, seed, meta)
    columns = semantic._draw(semantic.column_mutation(table.column_names, table.num_rows), k, seed)
    scen = semantic.to_toml(semantic.SCENARIO).encode()
    veh_scen = scen.replace(b'"5inch"', b'"{in}/v.toml"')
    out: list[tuple[str, str, list[str], dict[str, bytes]]] = []
    for kind, texts in drawn.items():
        for what, text in texts:
            c = text.encode("utf-8", "surrogateescape")
            name = f"hyp-{kind}[{what[:60]}]"
            if kind == "map":
                out.append(
                    (
                        name,
                        "identify",
                        ["identify", "{in}/log.mcap", "--map", "{in}/c.toml", "--json"],
                        {"c.toml": c, "log.mcap": seeds["wind.mcap"]},
                    )
                )
            elif kind == "drag":
                out.append(
                    (
                        name,
                        "replay",
                        [
                            "replay",
                            "{in}/log.parquet",
                            "--drag",
                            "{in}/c.toml",
                            "--preset",
                            "5inch",
                            "--json",
                        ],
                        {"c.toml": c, "log.parquet": base},
                    )
                )
            elif kind == "gains":
                out.append(
                    (
                        name,
                        "replay",
                        [
                            "replay",
                            "{in}/log.parquet",
                            "--d",
                            "0.3,0.3,0",
                            "--gains",
                            "{in}/c.toml",
                            "--json",
                        ],
                        {"c.toml": c, "log.parquet": base},
                    )
                )
            elif kind == "vehicle":
                out.append(
                    (
                        name,
                        "sim",
                        [
                            "sim",
                            "{in}/s.toml",
                            "-o",
                            "{out}/s.parquet",
                            "--duration",
                            "1",
                            "--json",
                        ],
                        {"v.toml": c, "s.toml": veh_scen},
                    )
                )
            elif kind == "scenario":
                out.append(
                    (
                        name,
                        "sim",
                        [
                            "sim",
                            "{in}/c.toml",
                            "-o",
                            "{out}/s.parquet",
                            "--duration",
                            "1",
                            "--json",
                        ],
                        {"c.toml": c},
                    )
                )
            elif kind == "pipeline":
                out.append(
                    (
                        name,
                        "run",
                        ["run", "{in}/c.toml", "-o", "{out}/study", "--json"],
                        {"c.toml": c, "s.toml": scen},
                    )
                )
            else:
                data = semantic.parquet_with(base, text, None)
                cmd = ("info", "identify", "rmse")[len(out) % 3]
                out.append((name, cmd, [cmd, "{in}/log.parquet", "--json"], {"log.parquet": data}))
    for i, (what, change) in enumerate(columns):
        try:
            data = semantic.parquet_with(base, None, change)
        except Exception:  # a change pyarrow cannot even write: no case
            continue
        cmd = ("identify", "replay", "rmse")[i % 3]
        args = [cmd, "{in}/log.parquet", "--json"]
        if cmd == "replay":
            args[2:2] = ["--d", "0.3,0.3,0", "--preset", "5inch"]
        out.append((f"hyp-columns[{what[:60]}]", cmd, args, {"log.parquet": data}))
    order = np.random.default_rng(seed).permutation(len(out))
    out = [out[int(i)] for i in order]
    return out


# -- sanity of an answer ----------------------------------------------------------------------
MAX_WIND = 60.0  # m/s: beyond a hurricane's mean wind, no quadrotor flies in it
MAX_D = 10.0  # 1/s: rotor drag of a quadrotor is 0.01-1 1/s


def _numbers(x: Any) -> list[float]:
    if isinstance(x, bool) or x is None:
        return []
    if isinstance(x, int | float):
        return [float(x)]
    if isinstance(x, list):
        return [v for e in x for v in _numbers(e)]
    return []


def _absurd(command: str, doc: Any) -> str:
    """Why an exit-0 answer holds a number a user could act on that no vehicle has, or ''."""
    if not isinstance(doc, dict):
        return ""
    if command == "identify":
        d = [abs(v) for v in _numbers(doc.get("d"))]
        if any(v > MAX_D for v in d):
            return f"d = {doc.get('d')} 1/s"
        w = [abs(v) for v in _numbers(doc.get("wind"))]
        if any(v > MAX_WIND for v in w):
            return f"wind = {doc.get('wind')} m/s"
    if command == "replay":
        wso = (doc.get("estimators") or {}).get("wso") or {}
        w = [abs(v) for v in _numbers(wso.get("v_w_hat_mean_last5s"))]
        if any(v > MAX_WIND for v in w):
            return f"WSO wind = {wso.get('v_w_hat_mean_last5s')} m/s"
        ad = (doc.get("estimators") or {}).get("adaptive") or {}
        if any(abs(v) > MAX_D for v in _numbers(ad.get("d_hat_final"))):
            return f"d_hat = {ad.get('d_hat_final')} 1/s"
    return ""


# -- running -----------------------------------------------------------------------------------
def _tree(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink() or not p.is_file():
            continue
        try:
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
        except OSError:
            out[str(p.relative_to(root))] = "unreadable"
    return out


def _prepare(case: Case, d: Path) -> None:
    (d / "in").mkdir(parents=True)
    (d / "out").mkdir()
    (d / "home").mkdir()
    for rel, data in case.files.items():
        p = d / "in" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.suffix == ".toml":  # a config naming another input of the case
            data = data.replace(b"{in}", os.fsencode(d / "in"))
        p.write_bytes(data)
    target = d / "in" / "special.mcap"
    if case.special == "fifo":
        os.mkfifo(target)
    elif case.special == "devzero":
        target.symlink_to("/dev/zero")
    elif case.special == "loop":
        target.symlink_to(target)
    elif case.special == "dir":
        target.mkdir()


def _worker(conn: Any) -> None:
    """A warm worker: runs cases through the CLI in this process, one at a time."""
    from typer.testing import CliRunner

    from quadlog.cli import app

    # every command's modules imported (and their kernels loaded) before the first case: a
    # case's budget is its own work, not the start-up of a fresh worker on a loaded machine

    for mod in ("identify", "pipeline", "replay", "report", "sim"):
        importlib.import_module(f"quadlog.{mod}")

    runner = CliRunner()
    runner.invoke(app, ["info", "/nonexistent.mcap"])
    conn.send("ready")
    while True:
        msg = conn.recv()
        if msg is None:
            return
        d, args = msg
        os.chdir(d)
        os.environ["HOME"] = str(Path(d) / "home")
        os.environ["QUADLOG_CACHE_DIR"] = str(Path(d) / "cache")
        res = runner.invoke(app, args)
        tb = ""
        if res.exception is not None and not isinstance(res.exception, SystemExit):
            import traceback

            assert res.exc_info is not None  # click records it with the exception
            tb = "".join(traceback.format_exception(*res.exc_info))
        conn.send((res.exit_code, res.stdout, res.stderr, tb))


@dataclasses.dataclass
class Result:
    case: str
    command: str
    outcome: str
    detail: str
    seconds: float


class Pool:
    """Warm workers with a time and memory budget per case (kill and restart past either)."""

    def __init__(self, n: int, timeout: float, memory: int, startup: float = 300.0) -> None:
        self.ctx = mp.get_context("spawn")
        self.startup = startup  # seconds a fresh worker may take to be ready
        self.timeout = timeout
        self.memory = memory
        self.n = n

    def _start(self) -> tuple[Any, Any]:
        parent, child = self.ctx.Pipe()
        p = self.ctx.Process(target=_worker, args=(child,), daemon=True)
        p.start()
        if parent.poll(self.startup):  # warm before its first case (else that case's budget)
            parent.recv()
        return p, parent

    def run(
        self, cases: list[Case], root: Path, progress: Callable[[int, int], None] | None = None
    ) -> list[Result]:
        import psutil

        workers = [self._start() for _ in range(self.n)]
        busy: dict[int, tuple[int, float, Path]] = {}
        results: list[Result | None] = [None] * len(cases)
        todo = list(range(len(cases)))[::-1]
        before: dict[int, tuple[dict[str, str], list[str]]] = {}
        done = 0
        while todo or busy:
            for w in range(self.n):
                if w not in busy and todo:
                    i = todo.pop()
                    # the case's own directory inside a parent of its own: anything that
                    # appears beside it was written outside where the case was told
                    d = root / f"case{i:05d}" / "box"
                    _prepare(cases[i], d)
                    before[i] = (_tree(d / "in"), sorted(os.listdir(d.parent)))
                    args = [
                        a.replace("{in}", str(d / "in")).replace("{out}", str(d / "out"))
                        for a in cases[i].args
                    ]
                    workers[w][1].send((str(d), args))
                    busy[w] = (i, time.monotonic(), d)
            time.sleep(0.01)
            for w, (i, t0, d) in list(busy.items()):
                proc, conn = workers[w]
                outcome = None
                if conn.poll():
                    try:
                        msg = conn.recv()
                        if msg == "ready":  # a worker that was not waited for
                            continue
                        code, out, err, tb = msg
                        outcome = self._classify(cases[i], d, code, out, err, tb, before[i], root)
                    except EOFError:
                        outcome = ("crash", "worker died")
                elif not proc.is_alive():
                    outcome = ("crash", f"worker exit {proc.exitcode}")
                elif time.monotonic() - t0 > self.timeout:
                    outcome = ("hang", f"over {self.timeout:g} s")
                else:
                    with contextlib.suppress(psutil.Error):
                        rss = psutil.Process(proc.pid).memory_info().rss
                        if rss > self.memory:
                            outcome = ("memory", f"rss {rss / 2**30:.1f} GiB")
                if outcome is None:
                    continue
                if outcome[0] in ("hang", "memory", "crash"):
                    proc.kill()
                    proc.join()
                    workers[w] = self._start()
                    # the input check still applies
                    if _tree(d / "in") != before[i][0]:
                        outcome = ("data_loss", outcome[1])
                results[i] = Result(
                    cases[i].name, cases[i].command, outcome[0], outcome[1], time.monotonic() - t0
                )
                del busy[w]
                done += 1
                if progress:
                    progress(done, len(cases))
                shutil.rmtree(d.parent, ignore_errors=True)
        for proc, conn in workers:
            with contextlib.suppress(Exception):
                conn.send(None)
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
        return [r for r in results if r is not None]

    @staticmethod
    def _classify(
        case: Case,
        d: Path,
        code: int,
        out: str,
        err: str,
        tb: str,
        before: tuple[dict[str, str], list[str]],
        root: Path,
    ) -> tuple[str, str]:
        lines = [x for x in err.strip().splitlines() if x.strip()]
        last = lines[-1] if lines else ""
        if _tree(d / "in") != before[0]:
            return "data_loss", "an input changed"
        new_root = sorted(set(os.listdir(d.parent)) - set(before[1]))
        if new_root:
            return "outside_write", f"new beside the case directory: {new_root[:3]}"
        allowed = ("in", "out", "cache", "home")
        stray = [p.name for p in d.iterdir() if p.name not in allowed]
        if stray:
            return "outside_write", f"wrote {stray[:3]} beside out/"
        if tb or "Traceback" in err:
            return "traceback", (tb.strip().splitlines() or [last])[-1][:200]
        if code == 1:
            return "internal", last[:200]
        if code == 2:
            if len(lines) != 1 and not any(x.startswith("quadlog: error:") for x in lines[-1:]):
                return "long_refusal", " | ".join(lines)[:200]
            if len(lines) != 1:
                return "long_refusal", " | ".join(lines)[:200]
            return "refused", last[:200]
        if code == 0:
            if case.json:
                try:
                    doc = json.loads(
                        out, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c))
                    )
                except ValueError as e:
                    return "bad_json", str(e)[:200]
                why = _absurd(case.command, doc)
                if why:
                    return "absurd", why
            return "ok", ""
        return "crash", f"exit {code}"


def run_cases(
    cases: list[Case],
    workers: int = 2,
    timeout: float = 30.0,
    memory: int = 2 * 2**30,
    progress: Callable[[int, int], None] | None = None,
) -> list[Result]:
    with tempfile.TemporaryDirectory(prefix="quadlog-fuzz-") as tmp:
        root = Path(tmp) / "cases"
        root.mkdir()
        return Pool(workers, timeout, memory).run(cases, root, progress)


def summary(results: list[Result]) -> str:
    by = Counter((r.command, r.outcome) for r in results)
    cmds = sorted({r.command for r in results})
    outs = sorted({r.outcome for r in results}, key=lambda o: (o in FAILURES, o))
    w = max(len(c) for c in cmds) + 2
    lines = ["command".ljust(w) + "".join(o.rjust(14) for o in outs) + "total".rjust(8)]
    for c in cmds:
        lines.append(
            c.ljust(w)
            + "".join(str(by[(c, o)]).rjust(14) for o in outs)
            + str(sum(by[(c, o)] for o in outs)).rjust(8)
        )
    lines.append(
        "all".ljust(w)
        + "".join(str(sum(by[(c, o)] for c in cmds)).rjust(14) for o in outs)
        + str(len(results)).rjust(8)
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--json", type=Path, help="write every result here")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        cases = generate(a.cases, a.seed, Path(tmp))
    t0 = time.monotonic()

    def tick(i: int, n: int) -> None:
        if i % 50 == 0 or i == n:
            print(f"  {i}/{n} cases, {time.monotonic() - t0:.0f} s", file=sys.stderr)

    results = run_cases(cases, a.workers, a.timeout, progress=tick)
    print(summary(results))
    bad = [r for r in results if r.outcome in FAILURES]
    for r in bad[:200]:
        print(f"{r.outcome:14s} {r.case}: {r.detail}")
    if a.json:
        a.json.write_text(json.dumps([dataclasses.asdict(r) for r in results], indent=1))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
