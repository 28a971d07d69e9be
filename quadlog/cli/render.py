"""The console form of each workflow's result, chosen by its type: answers (tables, headlines)
on stdout (:data:`out_console`), warnings on stderr. With ``--json`` the commands print the
result's ``to_dict()`` instead, and nothing else on stdout."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from rich.table import Table
from rich.text import Text

from quadlog.cli._app import out_console, warn

if TYPE_CHECKING:
    from quadlog.identify import IdentifyResult
    from quadlog.model.fleet import DriftFlag, FleetRow
    from quadlog.pipeline import PipelineSummary
    from quadlog.replay.results import DragFusionEstimate, WindEstimate
    from quadlog.replay.whatif import WhatIf
    from quadlog.report.rmse import RmseTable
    from quadlog.workflows.analyse import LogAnalysis
    from quadlog.workflows.identify import IdentifyAnswer
    from quadlog.workflows.replay import ReplayAnswer
    from quadlog.workflows.tune import TuneAnswer

__all__ = [
    "render_batch",
    "render_identify",
    "render_info",
    "render_pipeline",
    "render_replay",
    "render_rmse",
    "render_tune",
    "say",
]


def say(line: str | Text) -> None:
    """One line of the answer, on stdout."""
    out_console.print(line, soft_wrap=True)


def render_info(d: dict[str, Any], title: str) -> None:
    t = Table(title=title, show_header=False)
    for key in (
        "format",
        "profile",
        "profile_reason",
        "duration_s",
        "n_samples",
        "n_messages",
        "size_bytes",
        "sha256",
    ):
        if key in d:
            t.add_row(key, str(d.get(key)))
    for key, value in _autopilot_rows(d):
        t.add_row(key, value)
    out_console.print(t)
    if d.get("topics"):
        rates = any("rate_hz" in tp for tp in d["topics"])
        tt = Table("topic", "type", "count", *(["rate (Hz)"] if rates else []))
        for tp in d["topics"]:
            row = [str(tp["topic"]), str(tp["type"]), str(tp["count"])]
            if rates:
                r = tp.get("rate_hz")
                row.append("-" if r is None else f"{r:g}")
                if tp.get("instances", 1) > 1 and tp.get("rate_hz_per_instance") is not None:
                    row[-1] += f" ({tp['instances']} x {tp['rate_hz_per_instance']:g})"
            tt.add_row(*row)
        out_console.print(tt)
    for w in d.get("warnings", []):
        warn(str(w))
    say("columns: " + (", ".join(d.get("columns", [])) or "none"))


def _autopilot_rows(d: dict[str, Any]) -> list[tuple[str, str]]:
    """The rows an ArduPilot log's ``info`` adds: firmware, vehicle, EKF, airborne time, and
    whether the autopilot estimated the wind."""
    ap = d.get("ardupilot")
    if not isinstance(ap, dict):
        return []
    rows = [("firmware", str(ap.get("firmware") or "not named in the log"))]
    kind = ap.get("vehicle_class") or ap.get("vehicle_type") or "unknown"
    frame = f", frame {ap['frame']}" if ap.get("frame") else ""
    sim = " (simulator, SITL)" if ap.get("is_simulation") else ""
    rows.append(("vehicle", f"{kind}{frame}{sim}"))
    ekf = ap.get("ekf")
    if isinstance(ekf, dict):
        rows.append(
            (
                "ekf",
                f"EKF{ekf.get('ekf')} ({ekf.get('ekf_reason')}), core {ekf.get('core')} "
                f"({ekf.get('core_reason')}), IMU {ekf.get('imu')}",
            )
        )
    elif ap.get("ekf_type") is not None:
        rows.append(("ekf", f"AHRS_EKF_TYPE = {ap['ekf_type']:g}"))
    if ap.get("airborne_s") is not None:
        rows.append(("airborne_s", f"{float(ap['airborne_s']):.1f}"))
    wind = ap.get("autopilot_wind")
    if isinstance(wind, dict):
        why = f": {wind['reason']}" if wind.get("reason") else ""
        rows.append(("autopilot_wind", f"{wind.get('status')}{why}"))
    sw = ap.get("sim_wind")
    if isinstance(sw, dict) and sw.get("SIM_WIND_SPD") is not None:
        rows.append(
            (
                "sim_wind",
                f"{sw['SIM_WIND_SPD']:g} m/s from {sw.get('SIM_WIND_DIR', 0):g} deg, "
                f"{sw.get('model')}",
            )
        )
    return rows


def _fmt_r2(r2: list[float | None] | None) -> str:
    return ", ".join("-" if x is None else f"{x:.3f}" for x in (r2 or []))


def _identify_headlines(d: dict[str, Any]) -> list[str]:
    """The lines under identify's table: the quadratic term and every held-out score of the
    JSON (the time split of one log, each ``--validate`` log)."""
    out = []
    quad = d.get("quadratic")
    if quad:
        txt = ", ".join(f"{k} {'-' if v is None else f'{v:.3e}'}" for k, v in sorted(quad.items()))
        out.append(f"quadratic drag c_a |u| u_a (1/m): {txt}")
    val = d.get("validation") or {}
    ho = val.get("holdout")
    if ho:
        out.append(f"held-out R^2 ({ho['method']}): {_fmt_r2(ho.get('r2'))}")
    for v in val.get("logs") or []:
        if v.get("error"):
            out.append(f"held-out {v['source']}: {v['error']}")
        else:
            out.append(f"held-out R^2 {v['source']} ({v['method']}): {_fmt_r2(v.get('r2'))}")
    return out


def _quadratic_warnings(d: dict[str, Any]) -> list[str]:
    """A negative quadratic coefficient is drag that pushes: not physical, a sign of a model
    that does not fit (or of too little speed range to separate the two terms)."""
    quad = d.get("quadratic") or {}
    return [
        f"quadratic coefficient {k} = {v:.3e} 1/m is negative (drag cannot push): not a "
        "physical coefficient; do not use it as an autopilot parameter"
        for k, v in sorted(quad.items())
        if v is not None and v < 0
    ]


def render_identify(ans: IdentifyAnswer) -> None:
    """identify's answer: D with intervals (or the calibrated model, or the winds)."""
    from quadlog.identify import IdentifyResult
    from quadlog.identify.calibrate import Calibration

    d = ans.to_dict()
    res = ans.result
    if isinstance(res, IdentifyResult):
        _render_drag(d, res)
    elif isinstance(res, Calibration):
        _render_calibration(d)
    else:
        _render_model_wind(d)
    for w_ in [*d["warnings"], *_quadratic_warnings(d)]:
        warn(str(w_))
    if ans.output is not None:
        say(f"written: {ans.output}")
    if ans.export is not None:
        say(ans.export.summary)
        if ans.export.recommended:
            out_console.out(d["export"], end="")


def _render_drag(d: dict[str, Any], res: IdentifyResult) -> None:
    t = Table("axis", "d (1/s)", "95 % interval", "R^2", title="drag (mass-normalised)")
    for i in range(3):
        val = d["d"][i]
        if val is None:
            fitted = i in res.fit.axes
            t.add_row("xyz"[i], "not determined" if fitted else "not identified", "", "")
            continue
        lo, hi = d["d_ci95"][i]
        r2 = d["r2"][res.fit.axes.index(i)]
        t.add_row("xyz"[i], f"{val:.4f}", f"{lo:.4f} .. {hi:.4f}", f"{r2:.3f}")
    out_console.print(t)
    if d["wind"] is not None:
        rows = d["wind"] if len(res.fit.log_names) > 1 else [d["wind"]]
        for k, w in enumerate(rows):
            txt = ", ".join("not determined" if x is None else f"{x:.2f}" for x in w)
            who = f" {res.sources[k]}" if len(rows) > 1 else ""
            say(f"wind{who} (NED, m/s): [{txt}]")
    wbh = d.get("wind_by_height")
    if wbh is not None:
        profiles = wbh if len(res.fit.log_names) > 1 else [wbh]
        for k, prof in enumerate(profiles):
            _render_height_bands(prof, f" {res.sources[k]}" if len(profiles) > 1 else "")
    for key, reason in d["not_determined"].items():
        say(f"{key} not determined: {reason}")
    _what_to_fly(d.get("what_to_fly"))
    for line in _identify_headlines(d):
        say(line)
    say(f"{d['n_samples']} samples; uncertainty: {d['uncertainty']['method']}")


def _h(x: float) -> str:
    """A height to 0.1 m, never "-0.0"."""
    return f"{x if abs(x) >= 0.05 else 0.0:.1f}"


def _render_height_bands(prof: dict[str, Any], who: str) -> None:
    """The wind per height band of one log (identify --wind), its verdict and power law."""
    if "bands" not in prof:
        say(f"wind by height{who}: not determined: {prof.get('not_determined')}")
        return
    t = Table(
        "heights (m)", "samples", "wind (NED, m/s)", "95 % intervals", "speed (m/s)",
        title=f"wind by height{who}",
    )  # fmt: skip
    for b in prof["bands"]:
        if b["speed"] is None:
            t.add_row(
                f"{_h(b['lo'])} .. {_h(b['hi'])} (median {_h(b['h'])})",
                str(b["n"]),
                "not determined",
                "",
                "",
            )
            continue
        comps = [x for x in b["wind"] if x is not None]
        cis = [c for c in b["ci95"] if c is not None]
        t.add_row(
            f"{_h(b['lo'])} .. {_h(b['hi'])} (median {_h(b['h'])})",
            str(b["n"]),
            "[" + ", ".join(f"{x:.2f}" for x in comps) + "]",
            "; ".join(f"{lo:.2f} .. {hi:.2f}" for lo, hi in cis),
            f"{b['speed']:.2f} ({b['speed_ci95'][0]:.2f} .. {b['speed_ci95'][1]:.2f})",
        )
    out_console.print(t)
    for i, b in enumerate(prof["bands"]):
        if b["speed"] is None:
            why = next(x for x in b["not_determined"] if x is not None)
            say(f"  band {i + 1} ({_h(b['lo'])} .. {_h(b['hi'])} m): not determined: {why}")
    say(prof["verdict"])
    pr = prof["profile"]
    if pr.get("alpha") is not None:
        lo, hi = pr["alpha_ci95"]
        say(
            f"power law: |w| = {pr['speed_ref']:.2f} m/s (h / {pr['h_ref']:.1f} m)^alpha, "
            f"alpha {pr['alpha']:.3f} ({lo:.3f} .. {hi:.3f}; ArduPilot SITL's square law is 0.5)"
        )
    else:
        say(f"power law not determined: {pr.get('not_determined')}")


def _render_calibration(d: dict[str, Any]) -> None:
    t = Table("axis", "d (1/s)", "c (1/m)", "offset (m/s^2)", title=f"{d['model']['form']} model")
    for i in range(3):
        if d["d"][i] is None:
            continue
        c = d["c"][i]
        t.add_row(
            "xyz"[i],
            f"{d['d'][i]:.4f}",
            "-" if c is None else f"{c:.4f}",
            "-" if d["offset"][i] is None else f"{d['offset'][i]:.3f}",
        )
    out_console.print(t)
    if d.get("rotor_input"):
        say(f"rotor form fed by {d['rotor_input']}")
    tm = d.get("thrust_map")
    if tm is not None and tm["kind"] == "airspeed":
        lo, hi = tm["k_u_ci95"]
        say(
            f"thrust map k_T (1 + k_u |u|) T: k_T {tm['k_T']:.5g}, k_u {tm['k_u']:.5f} "
            f"1/(m/s) (95 % {lo:.5f} .. {hi:.5f})"
        )
    for g, e in (d.get("offset_groups") or {}).items():
        txt = ", ".join("-" if x is None else f"{x:.3f}" for x in e["offset"])
        say(f"offset of group {g} (m/s^2): [{txt}] ({len(e['flights'])} flight(s))")
    if d.get("offset_mode") == "per-flight":
        say("offsets per flight: a new flight gets their mean")
    sel = d["selection"]
    if sel is not None:
        for f, v in sel["mean_heldout_rms"].items():
            werr = sel["mean_wind_error_m_s"][f]
            say(f"held-out RMS {f}: {v:.4f} m/s^2; held-out wind error {werr:.3f} m/s")
        say(f"--model auto chose {sel['chosen']} by the held-out {sel['score']} error")
    tied = d["model"].get("tied_forms") or []
    if tied:
        say(
            f"tied with {d['model']['form']} and written with it: {', '.join(tied)} (a new "
            "flight's wind is fitted with each too, its interval widened to cover theirs)"
        )


def _render_model_wind(d: dict[str, Any]) -> None:
    rin = d.get("rotor_input")
    for r_ in rin if isinstance(rin, list) else [rin]:
        if r_:
            say(f"rotor form fed by {r_}")
    grp = d.get("offset_group")
    for g in grp if isinstance(grp, list) else [grp]:
        if g is not None:
            say(f"offset held: group {g}'s")
    for w_ in d["windows"] if isinstance(d["windows"][0], dict) else d["windows"][0]:
        span = f"{w_['t'][0]:.1f}-{w_['t'][1]:.1f} s"
        if w_["wind"] is None:
            say(f"wind t {span}: not determined ({w_['not_determined']})")
        else:
            txt = ", ".join("-" if x is None else f"{x:.2f}" for x in w_["wind"])
            cis = "; ".join(
                "-" if c is None else f"{c[0]:.2f} .. {c[1]:.2f}" for c in w_["wind_ci95"]
            )
            say(f"wind t {span} (NED, m/s): [{txt}] (95 %: {cis})")
        forms = w_.get("forms")
        if forms:
            for f, e in [(forms["chosen"] + " alone", forms["chosen_own"]), *forms["tied"].items()]:
                if e is None:
                    say(f"  form {f}: beyond the physical bounds")
                    continue
                txt = ", ".join("-" if x is None else f"{x:.2f}" for x in e["wind"])
                cis = "; ".join(
                    "-" if c is None else f"{c[0]:.2f} .. {c[1]:.2f}" for c in e["wind_ci95"]
                )
                say(f"  form {f}: [{txt}] (95 %: {cis})")
            say("  the interval covers every tied form's: the calibration cannot tell them apart")

    wbh = d.get("wind_by_height")
    if wbh is not None:
        srcs = d.get("sources") or []
        for k, prof in enumerate(wbh if isinstance(wbh, list) else [wbh]):
            _render_height_bands(prof, f" {srcs[k]}" if isinstance(wbh, list) else "")


def _what_to_fly(w: object) -> None:
    """The ``what_to_fly`` of an answer: the plan command, and what to replace in it."""
    if isinstance(w, dict) and w.get("command"):
        say(f"what to fly: {w['command']}")
        if w.get("replace"):
            say(f"  (replace {w['replace']})")


def render_tune(ans: TuneAnswer) -> None:
    d = ans.to_dict()
    t = Table("parameter", "current", "recommended", "95 % interval", "action", title=ans.autopilot)
    for r in d["parameters"]:
        ci = r["ci95"]
        t.add_row(
            r["name"],
            "-" if r["current"] is None else f"{r['current']:.4g}",
            "-" if r["recommended"] is None else f"{r['recommended']:.4g}",
            "" if ci is None else f"{ci[0]:.4g} .. {ci[1]:.4g}",
            r["action"],
        )
    out_console.print(t)
    for r in d["parameters"]:
        say(f"{r['name']}: {r['action']}: {r['reason']}")
    _what_to_fly(d.get("what_to_fly"))
    m = d["model"]
    r2 = ", ".join(f"{x:.3f}" for x in m["r2"])
    say(
        f"{d['estimator_model']} at {d['air_density_kg_m3']:g} kg/m^3; {m['n_samples']} "
        f"samples; R^2 (x, y): {r2}; current values: {d['current_from']}"
    )
    for w in d["warnings"]:
        warn(str(w))
    say(ans.summary)
    if ans.output is not None:
        say(f"written: {ans.output}" + ("" if ans.recommended else " (no parameter to change)"))
    if ans.recommended:
        out_console.out(d["param_set"], end="")


def render_replay(ans: ReplayAnswer, title: str) -> None:
    from quadlog.replay.results import AdaptiveEstimate, DragFusionEstimate, WindEstimate

    summ = ans.result.summary
    t = Table("estimator", "result", title=f"replay of {title}")
    for name_, e in summ.estimators.items():
        if isinstance(e, WindEstimate):
            _wind_rows(t, e)
        elif isinstance(e, DragFusionEstimate):
            _drag_fusion_rows(t, name_, e)
        elif isinstance(e, AdaptiveEstimate):
            t.add_row(
                "adaptive",
                "d_hat final ["
                + ", ".join("-" if x is None else f"{x:.3f}" for x in e.d_hat_final)
                + "] 1/s"
                + (f"; DIVERGED ({', '.join(e.diverged_axes)})" if e.diverged else ""),
            )
        else:
            t.add_row(
                name_,
                "disturbance (last 5 s) ["
                + ", ".join(f"{x:.2f}" for x in e.disturbance_mean_last5s)
                + f"] {e.unit}",
            )
        if isinstance(e, DragFusionEstimate):
            continue  # a replica's convergence is its RMS difference to the logged wind
        conv = e.convergence_time_s
        t.add_row(
            "",
            "converged after ["
            + ", ".join("not" if x is None else f"{x:.1f}" for x in conv)
            + "] s",
        )
    out_console.print(t)
    if summ.thrust is not None:
        say(f"thrust ({summ.thrust_source}): {summ.thrust}")
    if ans.what_if is not None:
        _render_what_if(ans.what_if)
    for w_ in summ.warnings:
        warn(str(w_))
    if ans.output is not None:
        say(f"written: {ans.output}")


def _nums(xs: Sequence[float | None], fmt: str = ".2f", none: str = "-") -> str:
    return ", ".join(none if x is None else format(x, fmt) for x in xs)


def _wind_rows(t: Table, e: WindEstimate) -> None:
    w = ", ".join(
        f"{x:.2f}" if x is not None else "not determined" if ok else "unobservable"
        for x, ok in zip(e.v_w_hat_mean_last5s, e.observable.world, strict=True)
    )
    t.add_row("wso", f"wind (NED, last 5 s) [{w}] m/s")
    if e.autopilot_wind is not None:
        a = e.autopilot_wind
        t.add_row(
            "",
            f"autopilot wind [{_nums(a.autopilot_mean)}], difference "
            f"[{_nums(a.mean_difference, '+.2f')}]",
        )
    gc = e.gain_condition
    t.add_row("", "Theorem 1 gain condition: " + ("holds" if gc.holds else gc.reason or "fails"))
    t.add_row(
        "",
        f"time constant 1/(L d) [{_nums(e.time_constant_s, '.1f')}] s"
        + (
            ""
            if e.unsettled_fraction is None
            else f"; still unsettled at the end: {100 * e.unsettled_fraction:.1f} %"
        ),
    )


def _drag_fusion_rows(t: Table, name_: str, e: DragFusionEstimate) -> None:
    runs = [("current parameters", e)]
    if e.recommended is not None:
        runs.append(("recommended parameters", e.recommended.estimate))
    for k_, (what, r_) in enumerate(runs):
        b_ = r_.accel_bias_last5s
        t.add_row(
            name_ if k_ == 0 else "",
            f"{r_.model}, {what}: wind (N, E, last 5 s) [{_nums(r_.v_w_hat_mean_last5s)}] m/s"
            + (
                ""
                if b_ is None
                else f"; accelerometer bias (body x, y) [{_nums(b_, '+.3f')}] m/s^2"
            ),
        )
        why = r_.refused or r_.untrusted_why
        if why:
            t.add_row("", f"  {why}")
        refs = []
        if r_.autopilot_wind is not None:
            a_w = r_.autopilot_wind
            refs.append(("logged autopilot", a_w.autopilot_mean, a_w.rms_difference))
        if r_.wso_wind is not None:
            refs.append(("WSO", r_.wso_wind.wso_mean, r_.wso_wind.rms_difference))
        for ref, ref_mean, rms in refs:
            t.add_row(
                "",
                f"  {ref} wind [{_nums(ref_mean)}], RMS difference [{_nums(rms)}] m/s "
                "(second half)",
            )
    if e.recommended is not None:
        for n_ in e.recommended.notes:
            t.add_row("", f"  recommended run: {n_}")
    elif e.recommended_why is not None:
        t.add_row("", e.recommended_why)


def _render_what_if(closed: WhatIf) -> None:
    """The checked what-if: the re-flight against the log, then the ranking (or why none)."""
    c = closed.check
    pred, rel, rng = c.predicted_rmse_m, c.relative_error, c.predicted_range_m
    ck = Table("", "logged", "re-flown (simulated)", title=f"check: {c.method} re-flown")
    ck.add_row(
        "RMSE (m)",
        f"{c.logged_rmse_m:.4f}",
        "diverged"
        if pred is None or rel is None or rng is None
        else f"{pred:.4f} ({100 * rel:+.0f} %, range {rng[0]:.4f}-{rng[1]:.4f})",
    )
    for b in c.error_spectrum:
        lo, pr = b.logged_rms_m, b.predicted_rms_m
        ck.add_row(
            f"error {b.band_hz[0]:g}-{b.band_hz[1]:g} Hz (m)",
            "-" if lo is None else f"{lo:.4f}",
            "-" if pr is None else f"{pr:.4f}",
        )
    out_console.print(ck)
    say(f"method: {c.method} ({c.method_from})")
    for z in closed.wind_zeroed:
        say(f"wind {z['axis']} set to 0: {z['reason']}")
    if closed.table is not None:
        ct = Table("method", "predicted RMSE (m)", title="closed-loop what-if (simulated)")
        for row in closed.table:
            v_ = row.rmse_m
            ct.add_row(row.method, "diverged" if v_ is None else f"{v_:.4f}")
        out_console.print(ct)
    if closed.reason is not None:
        warn(f"no ranking: {closed.reason}")
    for a_ in closed.assumptions:
        say(f"assumption: {a_}")


def render_rmse(table: RmseTable, group_by: str) -> None:
    from quadlog.report.claims import bootstrap_text, improvement_text, summary_line
    from quadlog.report.figures import method_label

    for g in table.groups:
        t = Table(
            "method",
            "median RMSE (m)",
            "95 % interval",
            "runs",
            f"{method_label(g.proposed) if g.proposed else '-'} vs it [95 %]",
            title=f"{group_by}: {g.group}",
        )
        imp_ci = g.intervals.improvement_ci95 or {}
        dist = g.intervals.improvement_distinguishable or {}
        for m, v in sorted(g.median_rmse_m.items(), key=lambda kv: kv[1]):
            imp = (g.improvement_percent or {}).get(m)
            ci = g.intervals.median_rmse_ci95.get(m)
            t.add_row(
                method_label(m),
                f"{v:.4f}",
                "-" if ci is None else f"{ci[0]:.4f} .. {ci[1]:.4f}",
                str(g.runs[m]),
                improvement_text(imp, imp_ci.get(m), dist.get(m)),
            )
        for m, n in sorted(g.diverged.items()):
            if n and m not in g.median_rmse_m:
                t.add_row(method_label(m), "diverged", "-", "0", "")
        out_console.print(t)
        say(summary_line(g, group_by))
        say(bootstrap_text(g.intervals.bootstrap))
        for m, n in sorted(g.diverged.items()):
            if n:
                warn(f"{m}: {n} run(s) diverged, left out of the median")
    for row in table.rows:
        if row.diverged:
            warn(f"{row.log}: {row.rmse_reason}")


def render_batch(rows: Sequence[FleetRow], drift: Sequence[DriftFlag], title: str) -> None:
    from pathlib import Path

    def num(x: float | None) -> str:
        return "-" if x is None else f"{x:.3f}"

    t = Table("log", "vehicle", "d1", "d2", "error or warnings", title=title)
    for r in rows:
        t.add_row(
            Path(r["log"]).name,
            str(r.get("vehicle") or "-"),
            num(r.get("d1")),
            num(r.get("d2")),
            " | ".join(x for x in (r.get("error"), r.get("warnings")) if x),
        )
    out_console.print(t)
    for d_ in drift:
        if d_.drift:
            say(Text.assemble(("drift: ", "yellow"), f"{d_.vehicle} {d_.log}: {d_.detail}"))


def render_pipeline(summary: PipelineSummary) -> None:
    ran = ", ".join(summary["ran"]) or "nothing (all stages up to date)"
    say(f"stages run: {ran}")
    if summary["skipped"]:
        say(f"unchanged, skipped: {', '.join(summary['skipped'])}")
    shown = 20  # a sweep can have hundreds: the first ones, then a count
    for d in summary["diverged"][:shown]:
        at = d["diverged_at_s"]
        when = "" if at is None else f" at t = {at:.2f} s"
        say(
            Text(
                f"diverged: {d['scenario']} {d['method']} seed {d['seed']}{when}: "
                f"{d['divergence_cause']} (left out of the medians)",
                style="red",
            )
        )
    if len(summary["diverged"]) > shown:
        say(
            Text(
                f"... and {len(summary['diverged']) - shown} more diverged runs (tables/rmse.json)",
                style="red",
            )
        )
    gap = summary.get("paper_gap")
    if gap is not None:
        for c in gap["closest"]:
            say(
                f"paper's gap, {', '.join(c['tests'])}: closest in magnitude: "
                f"{c['by_magnitude']} (x{c['by_magnitude_factor']:.2f} off); in ordering: "
                f"{c['by_ordering']} ({c['by_ordering_agreed']} of {c['orderings_total']} "
                f"agreed, {c['by_ordering_contradicted']} contradicted)"
            )
        say(f"paper's gap table: {gap['table']}")
    say(Text.assemble("report: ", (str(summary["report"]), "bold")))


def render_analysis(an: LogAnalysis, title: str) -> None:
    """``quadlog analyse``: the winds with their intervals, then the verdict per pair."""
    t = Table("estimate", "x (m/s)", "y (m/s)", "z (m/s)", "how", title=f"winds of {title}")
    for s in an.wind_sources:
        if s.missing is not None:
            t.add_row(s.name, "-", "-", "-", f"none: {s.missing}")
            continue
        cells = [
            "-" if v is None else f"{v:+.2f}" + ("" if h is None else f" +- {h:.2f}")
            for v, h in zip(s.value, s.half_width, strict=True)
        ]
        t.add_row(s.name, *cells, s.how)
    out_console.print(t)
    if an.wind_checks:
        c = Table("pair", "axis", "verdict", "likely cause", title="cross-checks (NED)")
        for k in an.wind_checks:
            c.add_row(f"{k.a} / {k.b}", k.component, k.verdict, "; ".join(k.causes))
        out_console.print(c)
    bad = [k for k in an.wind_checks if not k.agree]
    say(
        f"{len(bad)} of {len(an.wind_checks)} comparisons disagree beyond both intervals"
        if bad
        else f"all {len(an.wind_checks)} comparisons agree within their intervals"
        if an.wind_checks
        else "fewer than two wind estimates: nothing to compare"
    )
    for note in (an.drag_note, an.gains_note, an.replay_why, an.tuning_why):
        if note:
            warn(str(note))
