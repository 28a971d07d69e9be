"""A pipeline TOML loaded and checked, and the plan of each stage, before any stage runs.

Every table and key is typed: an unknown key, or a value of the wrong type, stops the run with
one line naming the key (:class:`PipelineError`). Every scenario and vehicle is loaded here,
so a bad one is named before any flight is flown, and each plan lists the files its stage
reads (the stage key covers their contents, :func:`file_contents`).

The tables: ``title`` (a string), ``runs`` (seeds per test: seeds ``0 .. runs - 1`` for every
``[[tests]]`` entry without its own ``seeds``; default: the scenario's ``runs``),
``[[identify]]`` (``vehicle``, ``scenario``, ``seed``,
``axes``), ``[[tests]]`` (``scenario``, ``methods``, ``seeds``), ``[wind]`` (``scenario``,
``runs``) and ``[logs]`` (``paths``, ``map``, ``mass``, ``axes``, ``wind``, ``model``, the
plausibility bounds ``max_wind_horizontal``, ``max_wind_vertical``, ``max_wind_ci`` and
``max_offset``, ``replay``, ``vehicle`` (every log's, else each log says), ``drift_z``; the
identify options default as in ``quadlog
identify``, so a log gives the same numbers on every path).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from quadlog.errors import QuadlogError
from quadlog.pipeline.executor import BatchError
from quadlog.pipeline.fleet import find_logs
from quadlog.sim.scenario import MAX_RUNS
from quadlog.sim.variants import variant_suffix

if TYPE_CHECKING:
    from quadlog.sim import Scenario

__all__ = [
    "IdentifyPlan",
    "LogsPlan",
    "PipelineError",
    "PipelineSpec",
    "TestsPlan",
    "WindPlan",
    "find_pipeline",
    "load_spec",
]


class PipelineError(QuadlogError, ValueError):
    """A pipeline that cannot run: the stage, the key or file, the reason, and (once the file
    is known) the pipeline file it is in."""

    def __init__(self, stage: str, what: str, reason: str, source: str | None = None) -> None:
        self.stage = stage
        self.what = what
        self.reason = reason
        self.source = source
        super().__init__(stage, what, reason)

    def __str__(self) -> str:
        where = f"{self.source}: " if self.source is not None else ""
        return f"{where}stage {self.stage}: {self.what}: {self.reason}"


def find_pipeline(name: str) -> Path:
    p = Path(name)
    if p.is_file():
        return p
    pkg = Path(__file__).resolve().parent.parent
    for d in (pkg.parent / "pipelines", pkg / "_data" / "pipelines"):
        if (d / f"{name}.toml").is_file():
            return d / f"{name}.toml"
    raise PipelineError("load", name, "pipeline file does not exist")


@dataclasses.dataclass(frozen=True)
class IdentifyPlan:
    """``[[identify]]``: its entries as the pipeline gives them (the stage key hashes them)
    and the scenario and vehicle files they read."""

    items: list[dict[str, Any]]
    files: list[str]


@dataclasses.dataclass(frozen=True)
class TestsPlan:
    """``[[tests]]``: its entries, the runs as (scenario id, method, seed) in order, the
    scenarios by id and as the pipeline names them (a name or a file), the files read."""

    items: list[dict[str, Any]]
    runs: list[tuple[str, str, int]]
    scenarios: dict[str, Scenario]
    specs: dict[str, str]
    files: list[str]
    # scenario id -> the sweep settings of a variant (``vary``; empty: the scenario as written)
    variants: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    # scenario id -> the id of the scenario as written that a variant was made from
    bases: dict[str, str] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class WindPlan:
    """``[wind]``: the table as given (None or empty: no wind stage), its scenario and number
    of runs, the files read."""

    table: Any
    scenario: Scenario | None
    runs: int
    files: list[str]


@dataclasses.dataclass(frozen=True)
class LogsPlan:
    """``[logs]``: the table as given (None: no logs stage), the log files its patterns match
    (absolute) and its options, checked (``map``, ``mass``, ``identify``, ``replay``,
    ``drift_z``)."""

    table: Any
    paths: list[str]
    options: dict[str, Any]


@dataclasses.dataclass(frozen=True)
class PipelineSpec:
    """A pipeline file, loaded and checked: ``title`` as given (None when absent) and the
    plan of each stage."""

    path: Path
    title: Any
    identify: IdentifyPlan
    tests: TestsPlan
    wind: WindPlan
    logs: LogsPlan

    def inputs(self) -> list[str]:
        """Every file the run reads: the pipeline, the logs, the scenarios and vehicles, and
        the topic map and gains files."""
        opts = self.logs.options
        inputs = [
            str(self.path),
            *self.logs.paths,
            *self.identify.files,
            *self.tests.files,
            *self.wind.files,
        ]
        inputs += [opts[k] for k in ("map", "replay") if opts.get(k) and Path(opts[k]).exists()]
        drag = (opts.get("identify") or {}).get("drag")
        if drag and Path(drag).exists():
            inputs.append(drag)
        return inputs


_TOP_KEYS = ("identify", "logs", "runs", "tests", "title", "wind")
_IDENTIFY_KEYS = ("axes", "scenario", "seed", "vehicle")
_TESTS_KEYS = ("methods", "scenario", "seeds", "vary")
_WIND_KEYS = ("runs", "scenario")


def _refuse_unknown(
    table: Mapping[str, object], known: tuple[str, ...], stage: str, prefix: str
) -> None:
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise PipelineError(
            stage, f"{prefix}{unknown[0]}", f"unknown key; known: {', '.join(sorted(known))}"
        )


def load_spec(pipeline: str | Path) -> PipelineSpec:
    """The pipeline file (a path, or a bundled name) read and checked, every scenario and
    vehicle loaded, the ``[logs]`` patterns matched; raises :class:`PipelineError` naming the
    stage, the key and the reason."""
    path = find_pipeline(str(pipeline)).resolve()
    try:
        cfg = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:  # TOML is UTF-8
        raise PipelineError("load", str(path), f"not valid TOML: {err}") from None
    except OSError as err:
        raise PipelineError("load", str(path), f"cannot read: {err.strerror or err}") from None
    try:
        return _spec(path, cfg)
    except PipelineError as err:  # the one line names the pipeline file too
        if err.source is None and err.what != str(path):
            err.source = str(path)
        raise


def _spec(path: Path, cfg: Mapping[str, object]) -> PipelineSpec:
    _refuse_unknown(cfg, _TOP_KEYS, "load", "")
    title = cfg.get("title")
    if title is not None and not isinstance(title, str):
        raise PipelineError("load", "title", f"must be a string, got {title!r}")
    # the recorded flights and their options are checked before any stage runs
    logs_cfg = cfg.get("logs")
    fleet_paths: list[str] = []
    logs_spec: dict[str, Any] = {}
    if logs_cfg is not None:
        fleet_paths, logs_spec = _recorded_logs(logs_cfg, path.parent)
    # every scenario and vehicle is loaded and checked before any stage runs; each stage's key
    # covers the content of every file the stage reads
    ident_cfg, ident_files = _identify_plan(cfg)
    tests_cfg, plan, scenarios, specs, tests_files, variants = _tests_plan(cfg)
    wind_cfg, wind_plan, wind_files = _wind_plan(cfg)
    return PipelineSpec(
        path=path,
        title=title,
        identify=IdentifyPlan(ident_cfg, ident_files),
        tests=TestsPlan(
            tests_cfg,
            plan,
            scenarios,
            specs,
            tests_files,
            variants,
            {sid: sid[: len(sid) - len(variant_suffix(v))] for sid, v in variants.items()},
        ),
        wind=WindPlan(
            wind_cfg,
            None if wind_plan is None else wind_plan[0],
            0 if wind_plan is None else wind_plan[1],
            wind_files,
        ),
        logs=LogsPlan(logs_cfg, fleet_paths, logs_spec),
    )


_LOGS_KEYS = (
    "axes",
    "drag",
    "drift_z",
    "known_wind",
    "map",
    "mass",
    "max_offset",
    "max_wind_ci",
    "max_wind_horizontal",
    "max_wind_vertical",
    "model",
    "offset_group",
    "offsets",
    "paths",
    "replay",
    "vehicle",
    "wind",
    "wind_window",
)
# the defaults of ``quadlog identify`` (and ``batch identify``): the same fit on every path
_BOUNDS = {
    "max_wind_horizontal": 25.0,
    "max_wind_vertical": 5.0,
    "max_wind_ci": 5.0,
    "max_offset": 1.5,
}


def _recorded_logs(cfg: object, base: Path) -> tuple[list[str], dict[str, Any]]:
    """The ``[logs]`` table: the files its globs match (relative to the pipeline file) and
    its options, checked; errors name the key or the pattern."""
    if not isinstance(cfg, dict) or not cfg:
        raise PipelineError("logs", "[logs]", "must be a table with paths = [...] (and options)")
    _refuse_unknown(cfg, _LOGS_KEYS, "logs", "[logs] ")
    pats = cfg.get("paths")
    if isinstance(pats, str):
        pats = [pats]
    if not pats or not isinstance(pats, list) or not all(isinstance(p, str) for p in pats):
        raise PipelineError("logs", "[logs] paths", "give a list of files or glob patterns")
    try:
        files = find_logs(pats, base)
    except BatchError as err:
        raise PipelineError("logs", err.what, err.reason) from None

    def rel(key: str) -> str | None:
        v = cfg.get(key)
        if v is None:
            return None
        if not isinstance(v, str):
            raise PipelineError("logs", f"[logs] {key}", f"must be a string, got {v!r}")
        if key == "replay" and Path(v).suffix != ".toml":
            return v  # a bundled vehicle's gains
        return v if Path(v).is_absolute() else str(base / v)

    mass = cfg.get("mass")
    if mass is not None and (
        isinstance(mass, bool) or not isinstance(mass, int | float) or not mass > 0
    ):
        raise PipelineError("logs", "[logs] mass", f"must be a positive number (kg), got {mass!r}")
    axes = cfg.get("axes", "auto")
    if axes not in ("auto", "xy", "xyz"):
        raise PipelineError("logs", "[logs] axes", f"must be auto, xy or xyz, got {axes!r}")
    wind = cfg.get("wind", False)
    if not isinstance(wind, bool):
        raise PipelineError("logs", "[logs] wind", f"must be true or false, got {wind!r}")
    model = cfg.get("model")
    if model is not None and model not in ("linear", "quadratic", "rotor", "aero", "auto"):
        raise PipelineError(
            "logs", "[logs] model", f"must be linear, quadratic, rotor, aero or auto, got {model!r}"
        )
    family: dict[str, Any] = {}
    kw = cfg.get("known_wind")
    if kw is not None:
        if not (
            isinstance(kw, list)
            and len(kw) == 3
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in kw)
            and all(math.isfinite(x) for x in kw)
        ):
            raise PipelineError(
                "logs", "[logs] known_wind", f"must be [x, y, z] in m/s (NED), got {kw!r}"
            )
        family["known_wind"] = [[float(x) for x in kw]]
    if cfg.get("drag") is not None:
        family["drag"] = rel("drag")
    for key in ("offsets", "offset_group"):  # checked by the request, one line
        if cfg.get(key) is not None:
            family[key] = cfg[key]
    ww = cfg.get("wind_window")
    if ww is not None:
        if isinstance(ww, bool) or not isinstance(ww, int | float) or not ww > 0:
            raise PipelineError(
                "logs", "[logs] wind_window", f"must be a positive number of seconds, got {ww!r}"
            )
        family["wind_window"] = float(ww)
    bounds = {}
    for key, default in _BOUNDS.items():
        v = cfg.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
            raise PipelineError("logs", f"[logs] {key}", f"must be a positive number, got {v!r}")
        bounds[key] = float(v)
    vehicle = cfg.get("vehicle")
    if vehicle is not None and (not isinstance(vehicle, str) or not vehicle.strip()):
        raise PipelineError(
            "logs", "[logs] vehicle", f"must be a vehicle name (a string), got {vehicle!r}"
        )
    z = cfg.get("drift_z", 3.0)
    if isinstance(z, bool) or not isinstance(z, int | float) or not z > 0:
        raise PipelineError("logs", "[logs] drift_z", f"must be a positive number, got {z!r}")
    for key, check in (("map", _check_map), ("replay", _check_gains)):
        value = rel(key)
        if value is not None:
            try:
                check(value)
            except QuadlogError as err:
                raise PipelineError("logs", f"[logs] {key}", str(err)) from None
    try:
        from quadlog.workflows.identify import check_drag_file
        from quadlog.workflows.requests import IdentifyRequest

        req = IdentifyRequest.from_dict(
            {"axes": axes, "wind": wind, "model": model, "plausibility": bounds, **family}
        )
        req.check()
        check_drag_file(req)
    except QuadlogError as err:
        raise PipelineError("logs", "[logs]", str(err)) from None
    spec = {
        "map": rel("map"),
        "mass": None if mass is None else float(mass),
        "identify": {
            "axes": axes,
            "wind": wind,
            "model": model,
            "plausibility": bounds,
            **family,
        },
        "replay": rel("replay"),
        "vehicle": None if vehicle is None else vehicle.strip(),
        "drift_z": float(z),
    }
    return files, spec


def _check_map(path: str) -> None:
    from quadlog.io.profiles import load_map

    load_map(path)


def _check_gains(spec: str) -> None:
    from quadlog.replay import gains_from_spec

    gains_from_spec(spec)


_MANAGED = ("logs", "tables", "figures", "report.html", "study.rrd", ".quadlog-state.json")


def check_outputs_apart(out: Path, inputs: list[str]) -> None:
    """Refuse a pipeline whose inputs lie where ``quadlog run -o DIR`` writes (``DIR/logs``,
    ``DIR/tables``, ``DIR/figures``, the report, the recording, the state file)."""
    from quadlog.io.atomic import is_same_or_inside

    for inp in inputs:
        for name in _MANAGED:
            if is_same_or_inside(inp, out / name):
                raise PipelineError(
                    "load",
                    inp,
                    f"is an input but lies in {out / name}, which this run writes; "
                    "move it or choose another -o",
                )


def check_output_folder(out: Path) -> None:
    """Before the first stage: every path a run writes (``logs/``, ``tables/``, ``figures/``,
    the report, the recording, the state file) lies inside ``out`` once resolved (a symbolic
    link there, to anywhere, is refused: the run writes only inside ``-o``), and ``out`` can be
    written (a read-only folder fails now, not after the first stage)."""
    import tempfile

    for name in _MANAGED:
        p = out / name
        if p.is_symlink():
            raise PipelineError(
                "load",
                str(p),
                f"is a symbolic link (to {os.readlink(p)}): quadlog run writes only inside "
                f"{out}; remove the link or choose another -o",
            )
        check_inside(out, p)
    try:
        with tempfile.NamedTemporaryFile(dir=out, prefix=".quadlog-probe-"):
            pass
    except OSError as err:
        raise PipelineError(
            "load", str(out), f"the output directory cannot be written: {err.strerror}"
        ) from None


def check_inside(out: Path, p: Path) -> None:
    """Every file a run writes lies inside its output directory."""
    if out != p.resolve() and out not in p.resolve().parents:
        raise PipelineError("load", str(p), f"would be written outside the output {out}")


def _table_list(cfg: Mapping[str, object], key: str) -> list[dict[str, Any]]:
    v = cfg.get(key, [])
    if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
        raise PipelineError("load", f"[[{key}]]", "must be an array of tables ([[" + key + "]])")
    return v


def _scenario_files(sc: Scenario) -> list[str]:
    return [str(sc.source), str(sc.vehicle.source)]


def _identify_plan(cfg: Mapping[str, object]) -> tuple[list[dict[str, Any]], list[str]]:
    from quadlog.sim import load_scenario, load_vehicle

    items = _table_list(cfg, "identify")
    files: list[str] = []
    for i, item in enumerate(items):
        what = f"identify[{i}]"
        _refuse_unknown(item, _IDENTIFY_KEYS, "identify", f"{what} ")
        for k in ("scenario", "vehicle"):
            if not isinstance(item.get(k), str):
                raise PipelineError(
                    "identify", f"{what} {k}", "must be a scenario or vehicle name or file"
                )
        seed = item.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise PipelineError(
                "identify", f"{what} seed", f"must be a whole number >= 0, got {seed!r}"
            )
        axes = item.get("axes", "xy")
        if axes not in ("auto", "xy", "xyz"):
            raise PipelineError(
                "identify", f"{what} axes", f"must be auto, xy or xyz, got {axes!r}"
            )
        try:
            sc = load_scenario(item["scenario"])
            veh = load_vehicle(item["vehicle"])
        except QuadlogError as err:
            raise PipelineError("identify", what, str(err)) from None
        files += [*_scenario_files(sc), str(veh.source)]
    return items, files


def _tests_plan(
    cfg: Mapping[str, object],
) -> tuple[
    list[dict[str, Any]],
    list[tuple[str, str, int]],
    dict[str, Scenario],
    dict[str, str],
    list[str],
    dict[str, dict[str, Any]],
]:
    """The ``[[tests]]`` runs as (scenario id, method, seed), checked: methods are method ids,
    seeds whole numbers. An entry's ``vary`` table (axis -> list of values, the axes of
    :mod:`quadlog.sim.variants`) flies every combination, each as a scenario variant of its
    own id."""
    from quadlog.sim import load_scenario
    from quadlog.sim.variants import apply_variation, expand_vary

    runs = cfg.get("runs")
    if runs is not None and (
        isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= MAX_RUNS
    ):
        raise PipelineError(
            "tests", "runs", f"must be a whole number 1 .. {MAX_RUNS}, got {runs!r}"
        )
    items = [
        {**it, "seeds": list(range(runs))}
        if runs is not None and isinstance(it, dict) and "seeds" not in it
        else it
        for it in _table_list(cfg, "tests")
    ]  # the seeds each entry flies, as the stage key hashes them
    planned: set[tuple[str, str, int]] = set()
    plan: list[tuple[str, str, int]] = []
    scenarios: dict[str, Scenario] = {}
    specs: dict[str, str] = {}  # scenario id -> as the pipeline names it (a name or a file)
    files: list[str] = []
    variants: dict[str, dict[str, Any]] = {}
    for i, item in enumerate(items):
        what = f"tests[{i}]"
        _refuse_unknown(item, _TESTS_KEYS, "tests", f"{what} ")
        if not isinstance(item.get("scenario"), str):
            raise PipelineError("tests", f"{what} scenario", "must be a scenario name or file")
        vary = item.get("vary", {})
        if not isinstance(vary, dict):
            raise PipelineError("tests", f"{what} vary", "must be a table of axis = [values]")
        try:
            base = load_scenario(item["scenario"])
            combos = expand_vary(vary, "")
            flown = [apply_variation(base, c, what) for c in combos]
        except QuadlogError as err:
            raise PipelineError("tests", what, str(err)) from None
        files += _scenario_files(base)
        methods = item.get("methods", list(base.methods))
        if (
            not isinstance(methods, list)
            or not methods
            or not all(isinstance(m, str) for m in methods)
        ):
            raise PipelineError(
                "tests", f"{what} methods", f"must be a list of method ids, got {methods!r}"
            )
        for sc, combo in zip(flown, combos, strict=True):
            _plan_entry(item, what, sc, combo, methods, scenarios, specs, variants, plan, planned)
    return items, plan, scenarios, specs, files, variants


def _plan_entry(
    item: dict[str, Any],
    what: str,
    sc: Scenario,
    combo: dict[str, Any],
    methods: list[str],
    scenarios: dict[str, Scenario],
    specs: dict[str, str],
    variants: dict[str, dict[str, Any]],
    plan: list[tuple[str, str, int]],
    planned: set[tuple[str, str, int]],
) -> None:
    """The runs of one scenario (or variant) of a ``[[tests]]`` entry, appended to ``plan``."""
    from quadlog.core.laws import METHODS

    if sc.id in scenarios and (
        Path(sc.source).resolve() != Path(scenarios[sc.id].source).resolve()
        or variants.get(sc.id, {}) != combo
    ):
        raise PipelineError(
            "tests",
            f"{what} scenario",
            f"id {sc.id!r} is also the id of {scenarios[sc.id].source} (an id names the "
            "run's files: give each scenario its own)",
        )
    scenarios[sc.id] = sc
    specs[sc.id] = item["scenario"]
    variants[sc.id] = combo
    for m in methods:
        if m not in METHODS:
            raise PipelineError(
                "tests", f"{what} methods", f"unknown method {m!r}; known: {', '.join(METHODS)}"
            )
    seeds = item.get("seeds", list(range(sc.runs)))
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in seeds)
    ):
        raise PipelineError(
            "tests", f"{what} seeds", f"must be a list of whole numbers >= 0, got {seeds!r}"
        )
    if len(seeds) > MAX_RUNS:
        raise PipelineError(
            "tests",
            f"{what} seeds",
            f"{len(seeds)} seeds: at most {MAX_RUNS} runs per scenario",
        )
    for m in methods:
        for seed in seeds:
            run = (sc.id, m, seed)
            if run in planned:
                raise PipelineError(
                    "tests",
                    f"{what}",
                    f"{sc.id} {m} seed {seed} is planned twice (repeated method, seed or "
                    "[[tests]] entry): each run writes one file",
                )
            plan.append(run)
            planned.add(run)


def _wind_plan(cfg: Mapping[str, object]) -> tuple[object, tuple[Scenario, int] | None, list[str]]:
    from quadlog.sim import load_scenario

    wind_cfg = cfg.get("wind")
    if not wind_cfg:
        return wind_cfg, None, []
    if isinstance(wind_cfg, dict):
        _refuse_unknown(wind_cfg, _WIND_KEYS, "wind", "[wind] ")
    if not isinstance(wind_cfg, dict) or not isinstance(wind_cfg.get("scenario"), str):
        raise PipelineError("wind", "[wind] scenario", "must be a scenario name or file")
    try:
        sc5 = load_scenario(wind_cfg["scenario"])
    except QuadlogError as err:
        raise PipelineError("wind", wind_cfg["scenario"], str(err)) from None
    runs_v = wind_cfg.get("runs", sc5.runs)
    if isinstance(runs_v, bool) or not isinstance(runs_v, int) or not 1 <= runs_v <= MAX_RUNS:
        raise PipelineError(
            "wind",
            "[wind] runs",
            f"must be a whole number from 1 to {MAX_RUNS}, got {runs_v!r}",
        )
    return wind_cfg, (sc5, int(runs_v)), _scenario_files(sc5)


def file_contents(files: list[str]) -> list[tuple[str, str]]:
    """Each file read by a stage with the SHA-256 of its content, sorted, once each."""
    return sorted({(f, file_content(f)) for f in files})


def file_content(p: str) -> str:
    """SHA-256 of a small input file (topic map, gains); a bundled name stands for itself."""
    f = Path(p)
    if not f.is_file():
        return p
    return hashlib.sha256(f.read_bytes()).hexdigest()
