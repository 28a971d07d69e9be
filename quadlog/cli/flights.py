"""``quadlog sim``: a closed-loop flight written as a log."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from quadlog.cli._app import (
    JsonOpt,
    app,
    emit_json,
    existing_paths,
    finite_or_none,
    out_console,
    run_command,
)


@app.command()
def sim(
    scenario: Annotated[
        str,
        typer.Argument(help="Scenario id (test1..test5, hover, excitation, ...) or a TOML file."),
    ],
    output: Annotated[
        Path,
        typer.Option(
            "-o",
            "--output",
            help="Output log; the suffix picks the format: .mcap (ROS 2), .bag (ROS 1), "
            ".parquet, .csv.",
            readable=False,
        ),
    ],
    method: Annotated[
        str | None,
        typer.Option(
            "--method", "-m", help="Tracking method (default: the scenario's proposed method)."
        ),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Noise seed.")] = 0,
    duration: Annotated[
        float | None,
        typer.Option("--duration", help="Flight time in seconds (default: the scenario's)."),
    ] = None,
    drag: Annotated[
        Path | None,
        typer.Option(
            "--drag",
            help="drag.toml (from quadlog identify -o) replacing the vehicle's D.",
            readable=False,
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Fly a closed-loop simulation and write its log.

    Example: quadlog sim test3 -o wind.mcap --method wso --seed 1
    """

    def body() -> None:
        from quadlog.io import write_log
        from quadlog.io.atomic import check_output_path
        from quadlog.sim import load_scenario, simulate

        check_output_path(output, existing_paths(scenario, drag))
        sc = load_scenario(scenario)
        if drag is not None:
            import dataclasses

            from quadlog.identify.dragfile import read_drag_toml

            sc = dataclasses.replace(
                sc, vehicle=dataclasses.replace(sc.vehicle, drag_d=read_drag_toml(drag))
            )
        m = method or sc.proposed
        run = simulate(sc, m, seed=seed, duration=duration)
        write_log(run.log, output)
        summary = run.summary()
        summary["rmse_m"] = finite_or_none(run.rmse)
        summary["output"] = str(output)
        summary["title"] = sc.title
        if as_json:
            emit_json(summary)
            return
        t = Table(title=sc.title, show_header=False)
        t.add_row("method", m)
        t.add_row("seed", str(seed))
        t.add_row(
            "duration",
            f"{run.log.duration:.2f} s ({len(run.log)} samples at {sc.translation_rate:g} Hz)",
        )
        if run.diverged:
            t.add_row(
                "result",
                Text(
                    f"diverged at t = {run.diverged_at:.2f} s: {run.divergence_cause}",
                    style="red",
                ),
            )
        else:
            t.add_row("RMSE (eq. 28)", f"{run.rmse:.4f} m over t >= {sc.metric_start:g} s")
        if run.wind_estimate_last5s is not None and run.wind_true_last5s is not None:
            e = run.wind_estimate_last5s
            w = run.wind_true_last5s
            t.add_row("wind estimate (last 5 s)", f"[{e[0]:.2f}, {e[1]:.2f}, {e[2]:.2f}] m/s")
            t.add_row("true wind (last 5 s)", f"[{w[0]:.2f}, {w[1]:.2f}, {w[2]:.2f}] m/s")
            zero = [i for i, d in enumerate(sc.vehicle.drag_d) if d == 0.0]
            if zero:
                axes = ", ".join("xyz"[i] for i in zero)
                t.add_row("note", f"body {axes}: d = 0, wind along it is unobservable")
        if run.d_hat_final is not None:
            d = run.d_hat_final
            t.add_row("d_hat (final)", f"[{d[0]:.3f}, {d[1]:.3f}, {d[2]:.3f}] 1/s")
        t.add_row("log", str(output))
        out_console.print(t)

    run_command(body)
