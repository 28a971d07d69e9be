"""Fleet batches on Dask: the logs a batch names (:func:`find_logs`) and
:func:`run_batch_identify`, which maps :func:`quadlog.workflows.fleet.identify_row` over them
with :func:`quadlog.pipeline.executor.map_jobs`, one Dask task per log when a client is given.
The drift check is :func:`quadlog.model.fleet.drift_check`; the table is written and read by
:mod:`quadlog.io.fleet`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from quadlog.errors import QuadlogError
from quadlog.model.fleet import FleetRow
from quadlog.pipeline.executor import BatchError, DaskClient, map_jobs
from quadlog.workflows.fleet import identify_row
from quadlog.workflows.requests import IdentifyRequest

__all__ = ["find_logs", "run_batch_identify"]


def find_logs(patterns: Sequence[str], base: Path) -> list[str]:
    """The logs that ``patterns`` name (files, or glob patterns relative to ``base``), as
    absolute paths (workers elsewhere read them), each once where patterns overlap. A glob
    keeps files and rosbag2 bag directories; a pattern that matches no log, a named file that
    does not exist, or a directory that is not a bag raises :class:`BatchError` naming it."""
    import glob
    import os

    from quadlog.io.detect import detect_format

    def is_bag(p: str) -> bool:
        try:
            return detect_format(p) == "rosbag2"
        except QuadlogError:
            return False

    out: list[str] = []
    seen: set[str] = set()
    for pat in patterns:
        rel = not Path(pat).is_absolute()
        if any(ch in pat for ch in "*?["):
            full = f"{glob.escape(str(base))}/{pat}" if rel else pat
            hits = [h for h in sorted(glob.glob(full)) if Path(h).is_file() or is_bag(h)]
            if not hits:
                raise BatchError(pat, "the pattern matches no log file")
        else:
            full = str(base / pat) if rel else pat
            if Path(full).is_dir() and not is_bag(full):
                raise BatchError(pat, "is a directory, not a rosbag2 bag")
            if not Path(full).exists():
                raise BatchError(pat, "no such file")
            hits = [full]
        for h in map(os.path.normpath, map(os.path.abspath, hits)):
            if h not in seen:
                seen.add(h)
                out.append(h)
    return out


def run_batch_identify(
    paths: Sequence[str],
    request: IdentifyRequest | Mapping[str, object] | None = None,
    client: DaskClient | None = None,
    *,
    topic_map: str | None = None,
    replay_gains: str | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    vehicle: str | None = None,
) -> list[FleetRow]:
    """Rows in the order of ``paths``; on Dask when a client is given, one task per log (a log
    that takes down every worker that reads it becomes a row with that error). ``vehicle``
    names the vehicle of every log (else each log says, see
    :func:`quadlog.workflows.fleet.identify_row`)."""
    if request is None or isinstance(request, IdentifyRequest):
        req = request or IdentifyRequest()
    else:
        req = IdentifyRequest.from_dict(request)
    jobs = [(p, req, topic_map, replay_gains, vehicle) for p in paths]
    return map_jobs(
        client,
        identify_row,
        jobs,
        progress or (lambda _s, _i, _n: None),
        "logs",
        per_task=1,  # one task per log: a log that takes its worker down costs only its row
        lost=_lost_row,
    )


def _lost_row(job: tuple[str, IdentifyRequest, str | None, str | None, str | None]) -> FleetRow:
    return FleetRow(
        log=str(job[0]),
        vehicle=job[4] if len(job) > 4 else None,
        start_time_ns=None,
        error="every worker that read this log died (4 in a row): it needs more memory "
        "than a worker has, or it crashes the reader",
    )
