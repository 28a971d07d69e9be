"""The stages of a pipeline, in the order they run, one module each: ``identify`` (D per
vehicle from an excitation flight), ``tests`` (every method of each scenario, its runs, the
identified D in the controllers), ``wind`` (the WSO's estimate over repeated hover runs),
``logs`` (recorded flights: each ingested, its D identified and the flight replayed through the
WSO) and ``outputs`` (per-run metrics, tables, figures, ``report.html``, ``study.rrd``).

Each is a function of its plan (:mod:`quadlog.pipeline.spec`), the outcomes of the stages it
depends on and a :class:`quadlog.pipeline.state.StageRun`; it returns its outcome (its key and
what it did, with its results). Its Dask tasks are module-level functions, pure functions of
their arguments.
"""
