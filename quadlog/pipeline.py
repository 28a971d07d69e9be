"""``quadlog run PIPELINE.toml -o DIR``: a study as data, with stages that are skipped when
their inputs did not change.

Stages: ``identify`` (D per vehicle from an excitation flight), ``tests`` (every method of each
scenario, its runs, the identified D in the controllers), ``wind`` (the WSO's estimate over
repeated hover runs), ``logs`` (recorded flights: each ingested, its D identified and the
flight replayed through the WSO, a row per log in ``tables/fleet.parquet`` with a drift check
per vehicle), ``outputs`` (per-run metrics, tables CSV/JSON, figures SVG/PNG, ``report.html``).
Everything independent per run or per log is a Dask task when a client is given
(:func:`quadlog.batch.map_jobs`); the results are the same wherever the tasks ran. Each
stage's key is a hash of its configuration, the software version and the keys of the stages
it depends on; ``DIR/.quadlog-state.json`` records the keys of finished stages. Every file is
written atomically, so a failure leaves the outputs of finished stages intact, and the error
names the stage, the input and the reason.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadlog._version import code_version
from quadlog.batch import BatchError, JobError, find_logs, map_jobs
from quadlog.errors import QuadlogError

__all__ = [
    "PipelineError",
    "find_pipeline",
    "fly_and_write",
    "identify_item",
    "log_metrics",
    "run_pipeline",
    "wind_run",
]


class PipelineError(QuadlogError, ValueError):
    def __init__(self, stage: str, what: str, reason: str) -> None:
        self.stage = stage
        self.what = what
        self.reason = reason
        super().__init__(stage, what, reason)

    def __str__(self) -> str:
        return f"stage {self.stage}: {self.what}: {self.reason}"


def find_pipeline(name: str) -> Path:
    p = Path(name)
    if p.is_file():
        return p
    here = Path(__file__).resolve().parent
    for d in (here.parent / "pipelines", here / "_data" / "pipelines"):
        if (d / f"{name}.toml").is_file():
            return d / f"{name}.toml"
    raise PipelineError("load", name, "pipeline file does not exist")


def _key(*parts: Any) -> str:
    h = hashlib.sha256()
    h.update(json.dumps([code_version(), *parts], sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def _write_text(path: Path, text: str) -> None:
    from quadlog.io.atomic import atomic_output

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _write_json(path: Path, obj: Any) -> None:
    _write_text(path, json.dumps(obj, indent=2, default=_np) + "\n")


def _np(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.floating | np.integer):
        return o.item()
    raise TypeError(type(o).__name__)


@dataclasses.dataclass
class _State:
    path: Path
    keys: dict[str, str]

    @classmethod
    def load(cls, out: Path) -> _State:
        p = out / ".quadlog-state.json"
        try:
            keys = json.loads(p.read_text())["stages"]
        except (OSError, ValueError, KeyError, TypeError):
            keys = {}
        return cls(p, dict(keys))

    def done(self, stage: str, key: str) -> bool:
        return self.keys.get(stage) == key

    def begin(self, stage: str) -> None:
        """The stage is running: until it is marked again it counts as not done (a stage that
        fails half-way must not be skipped later, whatever its configuration is then)."""
        if self.keys.pop(stage, None) is not None:
            _write_json(self.path, {"stages": self.keys})

    def mark(self, stage: str, key: str) -> None:
        self.keys[stage] = key
        _write_json(self.path, {"stages": self.keys})


def fly_and_write(
    scenario: str, method: str, seed: int, controller_d: list[float] | None, path: str
) -> str | None:
    """One simulated run written to ``path`` (a Dask task); the error message, or None."""
    from quadlog.io import write_parquet
    from quadlog.sim import load_scenario, simulate

    try:
        run = simulate(
            load_scenario(scenario),
            method,
            seed=seed,
            controller_d=None if controller_d is None else np.asarray(controller_d),
        )
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        write_parquet(run.log, path)
    except QuadlogError as err:
        return str(err)
    return None


def identify_item(item: dict[str, Any]) -> dict[str, Any]:
    """One ``[[identify]]`` entry (a Dask task): the excitation flight simulated and D fitted;
    ``{"vehicle", "result"}`` or ``{"error"}``."""
    from quadlog.identify import IdentifyOptions, identify
    from quadlog.sim import load_scenario, load_vehicle, simulate

    try:
        sc = load_scenario(str(item["scenario"]))
        veh = load_vehicle(str(item["vehicle"]))
        sc = dataclasses.replace(sc, vehicle=veh)
        lg = simulate(sc, sc.proposed, seed=int(item.get("seed", 0))).log
        r = identify([lg], IdentifyOptions(axes=str(item.get("axes", "xy"))))
    except QuadlogError as err:
        return {"error": str(err)}
    except KeyError as err:
        return {"error": f"missing key {err}"}
    return {
        "vehicle": veh.name,
        "result": {
            "d": [x if x is not None else 0.0 for x in r.d],
            "d_ci95": r.to_dict()["d_ci95"],
            "true_d": veh.drag_d.tolist(),
            "scenario": sc.id,
            "warnings": r.warnings,
        },
    }


def wind_run(scenario: str, seed: int, controller_d: list[float] | None) -> dict[str, Any]:
    """One hover run of the wind stage (a Dask task): the WSO's estimate over time (every 10th
    sample), its mean over the last 5 s and the true wind's; or ``{"error"}``."""
    from quadlog.sim import load_scenario, simulate

    try:
        run = simulate(
            load_scenario(scenario),
            "wso",
            seed=seed,
            controller_d=None if controller_d is None else np.asarray(controller_d),
        )
    except QuadlogError as err:
        return {"error": str(err)}
    lg = run.log
    summ = run.summary()
    return {
        "t": lg.t[::10].tolist(),
        "v_w_hat_x": lg["v_w_hat_x"][::10].tolist(),
        "final": list(summ["v_w_hat_mean_last5s"]),
        "truth": list(summ["wind_true_mean_last5s"]),
    }


def log_metrics(path: str) -> dict[str, Any]:
    """Per-run metrics of one written log (a Dask task): its RMSE row and the facts the report
    lists (checksum, size, reader warnings); or ``{"error"}``."""
    from quadlog.io import read_log
    from quadlog.report.html import log_facts
    from quadlog.report.rmse import log_row

    try:
        lg = read_log(path)
        return {"row": log_row(lg), "facts": log_facts(lg)}
    except QuadlogError as err:
        return {"error": str(err)}


def run_pipeline(
    pipeline: str | Path,
    out: Path,
    progress: Callable[[str, int, int], None] | None = None,
    client: Any = None,
) -> dict[str, Any]:
    """Run a pipeline into ``out``; returns a summary (what ran, what was skipped, where).

    With a Dask ``client`` every run and every log is a Dask task; the results (files) are
    identical to an in-process run. Paths are made absolute first (the pipeline file, the
    output directory, the ``[logs]`` files), since workers run in their own directories.
    """
    from quadlog.io import read_log
    from quadlog.report.html import build_report_from_rows, figure_jobs
    from quadlog.report.rmse import table_from_rows

    path = find_pipeline(str(pipeline)).resolve()
    out = Path(out).resolve()
    try:
        cfg = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise PipelineError("load", str(path), f"not valid TOML: {err}") from None
    # the recorded flights and their options are checked before any stage runs
    logs_cfg = cfg.get("logs")
    fleet_paths: list[str] = []
    logs_spec: dict[str, Any] = {}
    if logs_cfg is not None:
        fleet_paths, logs_spec = _recorded_logs(logs_cfg, path.parent)
    # every scenario and vehicle is loaded and checked before any stage runs; each stage's key
    # covers the content of every file the stage reads
    ident_cfg, ident_files = _identify_plan(cfg)
    tests_cfg, plan, scenarios, specs, tests_files = _tests_plan(cfg)
    wind_cfg, wind_plan, wind_files = _wind_plan(cfg)
    inputs = [str(path), *fleet_paths, *ident_files, *tests_files, *wind_files]
    inputs += [
        logs_spec[k] for k in ("map", "replay") if logs_spec.get(k) and Path(logs_spec[k]).exists()
    ]
    _check_outputs_apart(out, inputs)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise PipelineError(
            "load", str(out), f"cannot create the output directory: {err.strerror}"
        ) from None
    state = _State.load(out)
    summary: dict[str, Any] = {
        "pipeline": str(path),
        "output": str(out),
        "ran": [],
        "skipped": [],
        "seconds": {},
    }
    import time

    clock = [time.perf_counter()]

    def lap(stage: str) -> None:
        now = time.perf_counter()
        summary["seconds"][stage] = now - clock[0]
        clock[0] = now

    tick = progress or (lambda _s, _i, _n: None)

    def stage_error(stage: str, what: str) -> Callable[[Exception], PipelineError]:
        def wrap(err: Exception) -> PipelineError:
            return PipelineError(stage, what, str(err))

        return wrap

    # 1. identify ---------------------------------------------------------------------------
    ident: dict[str, list[float]] = {}
    k_ident = _key("identify", ident_cfg, _contents(ident_files))
    ident_file = out / "tables" / "identify.json"
    if not ident_cfg:
        pass  # no identification flights: the controllers use the vehicles' own D
    elif state.done("identify", k_ident) and ident_file.is_file():
        ident = {k: v["d"] for k, v in json.loads(ident_file.read_text()).items()}
        summary["skipped"].append("identify")
    else:
        state.begin("identify")
        results = {}
        items = [(dict(item),) for item in ident_cfg]
        try:
            done_items = map_jobs(client, identify_item, items, tick, "identify", failure=_error_of)
        except JobError as f:
            item = ident_cfg[f.index]
            what = f"identify[{f.index}] ({item.get('vehicle')}, {item.get('scenario')})"
            raise PipelineError("identify", what, f.reason) from None
        for res in done_items:
            results[res["vehicle"]] = res["result"]
            ident[res["vehicle"]] = res["result"]["d"]
        _write_json(ident_file, results)
        state.mark("identify", k_ident)
        summary["ran"].append("identify")

    lap("identify")

    # 2. tests ------------------------------------------------------------------------------
    k_tests = _key("tests", tests_cfg, k_ident, _contents(tests_files))
    logdir = out / "logs"
    log_paths = [logdir / sc_id / f"{m}_s{s}.parquet" for sc_id, m, s in plan]
    for lp in log_paths:
        _check_inside(out, lp)
    if not plan:
        pass
    elif state.done("tests", k_tests) and all(p.is_file() for p in log_paths):
        summary["skipped"].append("tests")
    else:
        state.begin("tests")
        jobs = [
            (specs[sc_id], m, s, ident.get(scenarios[sc_id].vehicle.name), str(lp))
            for (sc_id, m, s), lp in zip(plan, log_paths, strict=True)
        ]
        try:
            map_jobs(client, fly_and_write, jobs, tick, "tests", failure=lambda r: r)
        except JobError as f:
            job = f.job
            raise PipelineError("tests", f"{job[0]} {job[1]} seed {job[2]}", f.reason) from None
        state.mark("tests", k_tests)
        summary["ran"].append("tests")

    lap("tests")

    # 3. wind -------------------------------------------------------------------------------
    k_wind = _key("wind", wind_cfg, k_ident, _contents(wind_files))
    wind_file = out / "tables" / "test5.json"
    wind: dict[str, Any] | None = None
    if wind_cfg:
        if state.done("wind", k_wind) and wind_file.is_file():
            wind = json.loads(wind_file.read_text())
            summary["skipped"].append("wind")
        else:
            state.begin("wind")
            assert wind_plan is not None
            sc5, n_runs = wind_plan
            d5 = ident.get(sc5.vehicle.name)
            try:
                runs = map_jobs(
                    client,
                    wind_run,
                    [(str(wind_cfg["scenario"]), s, d5) for s in range(n_runs)],
                    tick,
                    "wind",
                    failure=_error_of,
                )
            except JobError as f:
                raise PipelineError("wind", f"{sc5.id} seed {f.index}", f.reason) from None
            t5 = runs[0]["t"] if runs else []
            series = [r["v_w_hat_x"] for r in runs]
            finals = [r["final"] for r in runs]
            truths = [r["truth"] for r in runs]
            est = np.asarray(finals)
            tru = np.asarray(truths)
            rel = np.linalg.norm(est[:, :2] - tru[:, :2], axis=1) / np.linalg.norm(
                tru[:, :2], axis=1
            )
            wind = {
                "scenario": sc5.id,
                "runs": n_runs,
                "estimates": est.tolist(),
                "truth": tru.tolist(),
                "estimate_mean_m_s": est.mean(axis=0).tolist(),
                "estimate_std_m_s": est.std(axis=0, ddof=1).tolist() if n_runs > 1 else None,
                "truth_mean_m_s": tru.mean(axis=0).tolist(),
                "horizontal_relative_error_mean": float(rel.mean()),
                "t": t5,
                "v_w_hat_x_runs": series,
                "controller_d": d5,
            }
            # the estimate starts at zero and its error decays as exp(-t / tau), tau =
            # 1 / (l_wso d): the last-5 s mean of a short run still misses part of the wind
            d_obs = np.asarray(d5 if d5 is not None else sc5.vehicle.drag_d, dtype=float)
            l_obs = sc5.vehicle.gains.l_wso
            taus = [
                1.0 / (float(l_obs[i]) * float(d_obs[i])) if l_obs[i] * d_obs[i] > 0 else None
                for i in (0, 1)
            ]
            slow = max((x for x in taus if x is not None), default=None)
            wind["time_constant_s"] = taus
            wind["unsettled_fraction"] = (
                None if slow is None else float(np.exp(-(sc5.duration - 5.0) / slow))
            )
            _write_json(wind_file, wind)
            state.mark("wind", k_wind)
            summary["ran"].append("wind")

    lap("wind")

    # 4. logs: recorded flights, ingested, identified and replayed one task per log ---------
    fleet_file = out / "tables" / "fleet.parquet"
    if logs_cfg is not None:
        # every log, the map and the gains by their whole content (and a log's size and time)
        from quadlog.io.cache import fingerprint

        stats = [(p, fingerprint(p)) for p in fleet_paths]
        option_files = {k: _content(logs_spec[k]) for k in ("map", "replay") if logs_spec[k]}
        k_logs = _key("logs", logs_spec, stats, option_files)
    else:
        k_logs = _key("logs", None)
    if logs_cfg is not None:
        if state.done("logs", k_logs) and fleet_file.is_file():
            summary["skipped"].append("logs")
        else:
            from quadlog.batch import drift_check, run_batch_identify, write_fleet

            state.begin("logs")

            fleet_rows = run_batch_identify(
                fleet_paths,
                logs_spec["identify"],
                logs_spec["mass"],
                client,
                topic_map=logs_spec["map"],
                replay_gains=logs_spec["replay"],
                progress=tick,
            )
            fleet_file.parent.mkdir(parents=True, exist_ok=True)
            write_fleet(fleet_rows, fleet_file)
            _write_json(
                out / "tables" / "fleet.json",
                {
                    "rows": fleet_rows,
                    "drift": drift_check(fleet_rows, float(logs_spec["drift_z"])),
                },
            )
            state.mark("logs", k_logs)
            summary["ran"].append("logs")
        summary["fleet"] = str(fleet_file)

    lap("logs")

    # 5. outputs ----------------------------------------------------------------------------
    k_out = _key("outputs", k_tests, k_wind, k_logs, cfg.get("title"))
    report = out / "report.html"
    if state.done("outputs", k_out) and report.is_file():
        summary["skipped"].append("outputs")
    else:
        state.begin("outputs")
        try:
            metrics = map_jobs(
                client,
                log_metrics,
                [(str(p),) for p in log_paths],
                tick,
                "metrics",
                failure=_error_of,
            )
        except JobError as f:
            raise PipelineError("outputs", str(f.job[0]), f.reason) from None
        log_rows = [m["row"] for m in metrics]
        facts = [m["facts"] for m in metrics]
        table = table_from_rows(log_rows)
        lap("metrics")  # the per-run part of the outputs stage, timed apart
        tick("outputs", 0, 1)
        tdict = table.to_dict()
        _write_json(out / "tables" / "rmse.json", tdict)
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(tdict["logs"][0]) if tdict["logs"] else ["log"])
        w.writeheader()
        for row in tdict["logs"]:
            w.writerow(row)
        _write_text(out / "tables" / "rmse.csv", buf.getvalue())
        figdir = out / "figures"
        figdir.mkdir(parents=True, exist_ok=True)
        papers = {
            sc_id: dict(sc.paper["rmse"])
            for sc_id, sc in scenarios.items()
            if isinstance(sc.paper.get("rmse"), dict)
        }
        titles = {sc_id: sc.title for sc_id, sc in scenarios.items()}
        fig_jobs = figure_jobs(table, papers=papers, titles=titles)
        # every figure, and the recording, is drawn as a task of its own (saved beside the
        # report as SVG and PNG); the slowest (recording, top views) first
        out_jobs: list[tuple[str, dict[str, Any], str]] = [
            ("rrd", {"logs": _first_runs(log_rows)}, str(out / "study.rrd"))
        ]
        out_jobs += sorted(
            ((kind, spec, str(figdir / key)) for key, kind, spec in fig_jobs),
            key=lambda j: j[0] != "topview",
        )
        extra: list[dict[str, Any]] = []
        if ident_cfg and ident_file.is_file():
            idr = json.loads(ident_file.read_text())
            rows = []
            notes = []
            for veh, r in idr.items():
                for i in (0, 1, 2):
                    ci = r["d_ci95"][i]
                    rows.append(
                        [
                            veh,
                            f"d{i + 1}",
                            f"{r['d'][i]:.4f}",
                            "-" if ci is None else f"{ci[0]:.4f} .. {ci[1]:.4f}",
                            f"{r['true_d'][i]:.4f}",
                        ]
                    )
                notes += [f"{veh}: {w}" for w in r.get("warnings", [])]
            extra.append(
                {
                    "heading": "Drag identified from the excitation flights (used by the "
                    "controllers)",
                    "table": {
                        "header": [
                            "vehicle",
                            "coefficient",
                            "identified (1/s)",
                            "95 % interval",
                            "true (1/s)",
                        ],
                        "rows": rows,
                    },
                    "notes": notes,
                    "caption": "",
                }
            )
        if logs_cfg is not None and fleet_file.is_file():
            from quadlog.report.html import fleet_section

            extra.append(fleet_section(fleet_file, float(logs_spec["drift_z"])))
        if wind is not None and wind.get("v_w_hat_x_runs"):
            spec = {
                "t": wind["t"],
                "runs": wind["v_w_hat_x_runs"],
                "truth": float(np.asarray(wind["truth"])[:, 0].mean()),
            }
            out_jobs.append(("wind_band", spec, str(figdir / "wind_estimate")))
        try:
            drawn = map_jobs(client, output_task, out_jobs, tick, "figures", per_task=1)
        except QuadlogError as err:
            raise stage_error("outputs", "figures")(err) from None
        svgs = {Path(j[2]).name: svg for j, svg in zip(out_jobs, drawn, strict=True)}
        if wind is not None and "wind_estimate" in svgs:
            extra.append(
                {
                    "heading": "Test #5: wind estimate over repeated runs (paper Fig. 6b)",
                    "svg": svgs["wind_estimate"],
                    "caption": f"WSO estimate (x) over {wind['runs']} hover runs: mean and "
                    + (
                        f"+-1 std; final spread {wind['estimate_std_m_s'][0]:.2f} m/s, "
                        if wind["estimate_std_m_s"] is not None
                        else "(one run: no spread); "
                    )
                    + f"error {100 * wind['horizontal_relative_error_mean']:.0f} %. "
                    "Paper: spread below 0.3 m/s, error about 40 %." + _transient_note(wind),
                }
            )
        html = build_report_from_rows(
            log_rows,
            facts,
            read_log,
            cfg.get("title", "quadlog study"),
            settings={"pipeline": str(path), "identified_d": ident, "test5": wind},
            extra_sections=extra,
            papers=papers,
            titles=titles,
            svgs=svgs,
        )
        _write_text(report, html)
        state.mark("outputs", k_out)
        summary["ran"].append("outputs")
    lap("outputs")
    summary["report"] = str(report)
    summary["identified_d"] = ident
    return summary


_LOGS_KEYS = {"paths", "map", "mass", "axes", "wind", "replay", "drift_z"}


def _recorded_logs(cfg: Any, base: Path) -> tuple[list[str], dict[str, Any]]:
    """The ``[logs]`` table: the files its globs match (relative to the pipeline file) and
    its options, checked; errors name the key or the pattern."""
    if not isinstance(cfg, dict) or not cfg:
        raise PipelineError("logs", "[logs]", "must be a table with paths = [...] (and options)")
    unknown = sorted(set(cfg) - _LOGS_KEYS)
    if unknown:
        raise PipelineError(
            "logs", f"[logs] {unknown[0]}", f"unknown key; known: {', '.join(sorted(_LOGS_KEYS))}"
        )
    pats = cfg.get("paths")
    if isinstance(pats, str):
        pats = [pats]
    if not pats or not all(isinstance(p, str) for p in pats):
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
    axes = cfg.get("axes", "xy")
    if axes not in ("auto", "xy", "xyz"):
        raise PipelineError("logs", "[logs] axes", f"must be auto, xy or xyz, got {axes!r}")
    wind = cfg.get("wind", False)
    if not isinstance(wind, bool):
        raise PipelineError("logs", "[logs] wind", f"must be true or false, got {wind!r}")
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
    spec = {
        "map": rel("map"),
        "mass": None if mass is None else float(mass),
        "identify": {"axes": axes, "wind": wind},
        "replay": rel("replay"),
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


def _check_outputs_apart(out: Path, inputs: list[str]) -> None:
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


def _check_inside(out: Path, p: Path) -> None:
    """Every file a run writes lies inside its output directory."""
    if out != p.resolve() and out not in p.resolve().parents:
        raise PipelineError("load", str(p), f"would be written outside the output {out}")


def _table_list(cfg: dict[str, Any], key: str) -> list[dict[str, Any]]:
    v = cfg.get(key, [])
    if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
        raise PipelineError("load", f"[[{key}]]", "must be an array of tables ([[" + key + "]])")
    return v


def _scenario_files(sc: Any) -> list[str]:
    return [str(sc.source), str(sc.vehicle.source)]


def _identify_plan(cfg: dict[str, Any]) -> tuple[list[dict[str, Any]], list[str]]:
    from quadlog.sim import load_scenario, load_vehicle

    items = _table_list(cfg, "identify")
    files: list[str] = []
    for i, item in enumerate(items):
        what = f"identify[{i}]"
        for k in ("scenario", "vehicle"):
            if not isinstance(item.get(k), str):
                raise PipelineError(
                    "identify", f"{what} {k}", "must be a scenario or vehicle name or file"
                )
        try:
            sc = load_scenario(item["scenario"])
            veh = load_vehicle(item["vehicle"])
        except QuadlogError as err:
            raise PipelineError("identify", what, str(err)) from None
        files += [*_scenario_files(sc), str(veh.source)]
    return items, files


def _tests_plan(
    cfg: dict[str, Any],
) -> tuple[
    list[dict[str, Any]], list[tuple[str, str, int]], dict[str, Any], dict[str, str], list[str]
]:
    """The ``[[tests]]`` runs as (scenario id, method, seed), checked: methods are method ids,
    seeds whole numbers."""
    from quadlog.core.laws import METHODS
    from quadlog.sim import load_scenario

    items = _table_list(cfg, "tests")
    plan: list[tuple[str, str, int]] = []
    scenarios: dict[str, Any] = {}
    specs: dict[str, str] = {}  # scenario id -> as the pipeline names it (a name or a file)
    files: list[str] = []
    for i, item in enumerate(items):
        what = f"tests[{i}]"
        if not isinstance(item.get("scenario"), str):
            raise PipelineError("tests", f"{what} scenario", "must be a scenario name or file")
        try:
            sc = load_scenario(item["scenario"])
        except QuadlogError as err:
            raise PipelineError("tests", what, str(err)) from None
        scenarios[sc.id] = sc
        specs[sc.id] = item["scenario"]
        files += _scenario_files(sc)
        methods = item.get("methods", list(sc.methods))
        if (
            not isinstance(methods, list)
            or not methods
            or not all(isinstance(m, str) for m in methods)
        ):
            raise PipelineError(
                "tests", f"{what} methods", f"must be a list of method ids, got {methods!r}"
            )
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
        for m in methods:
            for seed in seeds:
                plan.append((sc.id, m, seed))
    return items, plan, scenarios, specs, files


def _wind_plan(cfg: dict[str, Any]) -> tuple[Any, tuple[Any, int] | None, list[str]]:
    from quadlog.sim import load_scenario

    wind_cfg = cfg.get("wind")
    if not wind_cfg:
        return wind_cfg, None, []
    if not isinstance(wind_cfg, dict) or not isinstance(wind_cfg.get("scenario"), str):
        raise PipelineError("wind", "[wind] scenario", "must be a scenario name or file")
    try:
        sc5 = load_scenario(wind_cfg["scenario"])
    except QuadlogError as err:
        raise PipelineError("wind", wind_cfg["scenario"], str(err)) from None
    runs_v = wind_cfg.get("runs", sc5.runs)
    if isinstance(runs_v, bool) or not isinstance(runs_v, int) or runs_v < 1:
        raise PipelineError(
            "wind", "[wind] runs", f"must be a whole number of at least 1, got {runs_v!r}"
        )
    return wind_cfg, (sc5, int(runs_v)), _scenario_files(sc5)


def _contents(files: list[str]) -> list[tuple[str, str]]:
    """Each file read by a stage with the SHA-256 of its content, sorted, once each."""
    return sorted({(f, _content(f)) for f in files})


def _content(p: str) -> str:
    """SHA-256 of a small input file (topic map, gains); a bundled name stands for itself."""
    f = Path(p)
    if not f.is_file():
        return p
    return hashlib.sha256(f.read_bytes()).hexdigest()


def _error_of(result: dict[str, Any]) -> str | None:
    return result.get("error")


def _transient_note(wind: dict[str, Any]) -> str:
    taus = [x for x in wind.get("time_constant_s") or [] if x is not None]
    frac = wind.get("unsettled_fraction")
    if not taus or frac is None:
        return ""
    return (
        f" The observer's time constant 1 / (l_wso d) is {max(taus):.1f} s and its estimate "
        f"starts at zero, so the last-5 s mean of these runs still misses up to "
        f"{100 * frac:.0f} % of a constant wind: a start-up transient, not a bias."
    )


def output_task(kind: str, spec: dict[str, Any], path: str) -> str | None:
    """One output of a pipeline's outputs stage (a Dask task): a report figure drawn and saved
    as ``path``.svg and .png (its SVG text returned, see
    :func:`quadlog.report.html.draw_figure`), or with ``kind`` ``rrd`` the rerun recording."""
    if kind == "rrd":
        _write_rrd(Path(path), spec["logs"])
        return None
    from quadlog.report.html import draw_figure

    return draw_figure(kind, spec, path)


def _first_runs(rows: list[dict[str, Any]]) -> dict[str, str]:
    """The first run of every method of every scenario, by ``SCENARIO_METHOD``."""
    first: dict[str, str] = {}
    for r in rows:
        first.setdefault(f"{r['scenario']}_{r['method']}", str(r["log"]))
    return first


def _write_rrd(path: Path, logs: dict[str, str]) -> None:
    """One rerun recording of ``logs`` (name: path), side by side."""
    from quadlog.io import read_log
    from quadlog.io.atomic import atomic_output
    from quadlog.report.view import record_flights

    chosen = {k: read_log(src) for k, src in logs.items()}
    with atomic_output(path) as tmp:
        rec = record_flights(chosen, save=tmp)
        rec.flush()
        rec.disconnect()  # closes the file sink before the rename
