"""quadlog's workflows: one module per user question, a typed request in, a typed result out,
every choice made once. The command line (:mod:`quadlog.cli`), the pipelines and batches
(:mod:`quadlog.pipeline`) and the Python API (``quadlog.identify`` ...) all call these.

- :mod:`~quadlog.workflows.requests`: :class:`IdentifyRequest`, :class:`ReplayRequest`,
  :class:`TuneRequest`, :class:`ReportRequest` and the option choices (``Model``, ...).
- :mod:`~quadlog.workflows.identify`: D, a calibration on known winds, or the wind with a
  calibrated model (:func:`identify`, :func:`run_identify`).
- :mod:`~quadlog.workflows.replay`: the choice of D, gains and drag-fusion parameters, the
  replay and the checked what-if (:func:`replay`, :func:`choose_gains`, :func:`choose_d`).
- :mod:`~quadlog.workflows.tune`: the current parameters of every kind of log, found once
  (:func:`current_parameters`), and the recommendation (:func:`tune`).
- :mod:`~quadlog.workflows.analyse`: one recorded flight's every estimate, for the report and
  the viewer (:func:`analyse_log`).
- :mod:`~quadlog.workflows.report`: the HTML report (:func:`report`).
- :mod:`~quadlog.workflows.fleet`: one fleet-table row per log (:func:`identify_row`).

The functions are ``quadlog.identify``, ``quadlog.replay``, ``quadlog.tune`` and
``quadlog.report`` (the modules here share their names, so import a workflow's functions from
its module: ``from quadlog.workflows.identify import run_identify``); the requests are also
here (``quadlog.workflows.IdentifyRequest``). This package imports nothing heavy on its own.
"""

from __future__ import annotations

import importlib

__all__ = [
    "IdentifyRequest",
    "ReplayRequest",
    "ReportRequest",
    "TuneRequest",
]

_WHERE = {
    "IdentifyRequest": "quadlog.workflows.requests",
    "ReplayRequest": "quadlog.workflows.requests",
    "ReportRequest": "quadlog.workflows.requests",
    "TuneRequest": "quadlog.workflows.requests",
}


def __getattr__(name: str) -> object:
    module = _WHERE.get(name)
    if module is None:
        msg = f"module 'quadlog.workflows' has no attribute {name!r}"
        raise AttributeError(msg)
    return getattr(importlib.import_module(module), name)
