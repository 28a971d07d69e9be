"""The fleet table ``fleet.parquet`` (one row per log, errors included): its writer and reader."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from quadlog.model.fleet import FleetRow

__all__ = ["read_fleet", "write_fleet"]


def write_fleet(rows: Sequence[FleetRow], path: Path) -> None:
    """``fleet.parquet``: one row per log (errors included), written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from quadlog.io.atomic import atomic_output

    cols = sorted({k for r in rows for k in r}, key=lambda k: (k != "log", k))
    table = pa.table({c: [r.get(c) for r in rows] for c in cols})
    with atomic_output(path) as tmp:
        pq.write_table(table, tmp)


def read_fleet(path: str | Path) -> list[FleetRow]:
    """The rows of a ``fleet.parquet`` (from :func:`write_fleet`); a file that is not one
    raises :class:`quadlog.io.errors.LogReadError` naming it."""
    import pyarrow.parquet as pq

    from quadlog.io.errors import LogReadError

    try:
        rows: list[FleetRow] = pq.read_table(str(path)).to_pylist()
    except (OSError, ValueError) as err:
        raise LogReadError(str(path), f"not a fleet table: {err}") from None
    return rows
