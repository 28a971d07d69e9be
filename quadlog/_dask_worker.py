"""Preload of the Dask workers that ``quadlog ... --workers N`` starts (not of workers started
by hand): Ctrl-C in the terminal reaches the whole process group, and the client alone should
answer it (one line, ``interrupted``), closing its cluster. Without this, each worker process
also prints a ``KeyboardInterrupt`` traceback."""

from __future__ import annotations

import signal


def dask_setup(worker: object) -> None:
    """Called by Dask in the worker process, in its main thread, before it takes tasks."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
