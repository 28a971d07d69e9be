"""``plan``: a flight that determines D, the wind and the autopilot's drag parameters, as
missions a ground station loads (:mod:`quadlog.workflows.plan`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from quadlog.cli._app import AutopilotOpt, JsonOpt, app, emit_json, run_command
from quadlog.workflows.requests import Autopilot

__all__ = ["plan"]


@app.command()
def plan(
    vehicle: Annotated[
        str,
        typer.Option(
            "--vehicle",
            metavar="NAME|FILE",
            help="A bundled vehicle (5inch, rotorpy-hummingbird, ...) or a vehicle TOML.",
        ),
    ],
    drag: Annotated[
        Path | None,
        typer.Option(
            "--drag",
            metavar="FILE",
            help="Calibrated drag.toml / vehicle.toml: its D, quadratic term and residual RMS.",
            readable=False,
        ),
    ] = None,
    purpose: Annotated[
        str,
        typer.Option("--for", metavar="drag|wind|tune|all", help="What the flight determines."),
    ] = "all",
    box: Annotated[
        str | None,
        typer.Option(
            "--box", metavar="X,Y,Z", help="Room round home, m (north, east, up); 30,30,10."
        ),
    ] = None,
    radius: Annotated[
        float | None,
        typer.Option("--radius", metavar="R", help="A cylinder of R m round home, 10 m high."),
    ] = None,
    max_speed: Annotated[
        float | None, typer.Option("--max-speed", metavar="V", help="Ground speed limit, m/s.")
    ] = None,
    max_tilt: Annotated[
        float | None,
        typer.Option("--max-tilt", metavar="DEG", help="Tilt limit, deg (default 35)."),
    ] = None,
    expected_wind: Annotated[
        str | None,
        typer.Option(
            "--expected-wind",
            metavar="W",
            help="Expected wind: a speed in m/s, or X,Y,Z (NED, m/s).",
        ),
    ] = None,
    duration: Annotated[
        float | None,
        typer.Option(
            "--duration", metavar="S", help="Flight time to fill, s (default: until determined)."
        ),
    ] = None,
    home: Annotated[
        str | None,
        typer.Option(
            "--home", metavar="LAT,LON,ALT", help="Home position (deg, deg, m AMSL) for missions."
        ),
    ] = None,
    autopilot: AutopilotOpt = Autopilot.px4,
    noise: Annotated[
        str | None,
        typer.Option(
            "--noise",
            metavar="SD[,TAU]",
            help="Residual noise, m/s^2, and its correlation time, s (over --drag's).",
        ),
    ] = None,
    output: Annotated[
        list[Path] | None,
        typer.Option(
            "-o",
            "--output",
            metavar="PLAN",
            help="Write .plan (QGC), .waypoints/.txt (QGC WPL 110), .csv or .toml (scenario).",
            readable=False,
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Plan the flight that determines D, the wind and tune's values.

    Chooses legs (speeds, headings, yaw, accelerations) inside the room and the vehicle's
    limits by the expected Fisher information of the models identify and tune fit, and
    predicts the 95 % half-widths they will give. Outputs by suffix; repeat -o.

    Example: quadlog plan --vehicle 5inch --for all --box 30,30,10 --expected-wind 2,1,0
    --home 47.397742,8.545594,488 -o flight.plan -o flight.toml
    """

    def body() -> None:
        from quadlog.workflows.plan import (
            PlanRequest,
            parse_box,
            parse_expected_wind,
            parse_home,
            parse_noise,
        )
        from quadlog.workflows.plan import plan as run_plan

        req = PlanRequest(
            vehicle=vehicle,
            drag=None if drag is None else str(drag),
            purpose=purpose,
            box=None if box is None else parse_box(box),
            radius=radius,
            max_speed=max_speed,
            max_tilt=max_tilt,
            expected_wind=(0.0, 0.0, 0.0)
            if expected_wind is None
            else parse_expected_wind(expected_wind),
            duration=duration,
            home=None if home is None else parse_home(home),
            autopilot=autopilot,
            noise=None if noise is None else parse_noise(noise),
            outputs=tuple(str(o) for o in output or ()),
        )
        ans = run_plan(req)
        if as_json:
            emit_json(ans.to_dict())
        else:
            _render(ans.to_dict())

    run_command(body)


def _render(d: dict[str, object]) -> None:
    from rich.table import Table

    from quadlog.cli.render import say

    pred = d["predicted"]
    assert isinstance(pred, list)
    t = Table("model", "quantity", "expected", "95 % half-width", "target", title="predicted")
    for q in pred:
        tg = q["target"]
        t.add_row(
            q["model"],
            q["quantity"],
            f"{q['expected']:.4g}",
            f"{q['half_width_95']:.3g}",
            "-" if tg is None else f"{tg:.3g}" + ("" if q["met"] else " (not met)"),
        )
    from quadlog.cli._app import out_console

    out_console.print(t)
    tp = d["tune_parameters"]
    assert isinstance(tp, list)
    for p in tp:
        ci = p["ci95"]
        if ci is None:
            say(f"{p['name']}: {p['action']}: {p['note']}")
            continue
        lo = "-" if ci[0] is None else f"{ci[0]:.4g}"
        hi = "inf" if ci[1] is None else f"{ci[1]:.4g}"
        val = "-" if p["expected"] is None else f"{p['expected']:.4g}"
        say(f"{p['name']}: expected {val} {p['unit']}, 95 % {lo} .. {hi}")
    legs = d["legs"]
    assert isinstance(legs, list)
    lt = Table("start s", "time s", "leg", "why", title="legs")
    groups: list[list[dict[str, object]]] = []
    for leg in legs:  # repeats of one leg in a row: one line
        if groups and groups[-1][0]["reason"] == leg["reason"]:
            groups[-1].append(leg)
        else:
            groups.append([leg])
    for g in groups:
        total = sum(float(str(x["duration_s"])) for x in g)
        times = f" (x{len(g)})" if len(g) > 1 else ""
        lt.add_row(
            f"{float(str(g[0]['start_s'])):.1f}",
            f"{total:.1f}",
            str(g[0]["kind"]),
            f"{g[0]['reason']}{times}",
        )
    out_console.print(lt)
    air = d["airspeed_range_m_s"]
    assert isinstance(air, list)
    say(
        f"{d['vehicle']} for {d['for']} in {d['room']}: {d['duration_s']:.0f} s, heading span "
        f"{d['heading_span_deg']:.0f} deg, airspeed {air[0]:.1f}-{air[1]:.1f} m/s at the "
        f"expected wind, tilt up to {d['max_tilt_deg']:.0f} deg"
        + ("" if d["inside_room"] else " (the reference leaves the room)")
    )
    notes = d["notes"]
    assert isinstance(notes, list)
    for n in notes:
        say(f"note: {n}")
    written = d["written"]
    assert isinstance(written, list)
    for w in written:
        say(f"written: {w}")
