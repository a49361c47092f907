"""Design of experiments: plan files (TOML), sampling, run kinds, campaigns and the result store.

* :mod:`enginecal.doe.plan` — ``load_plan``, ``PlanSpec.sample``, ``PlanTable`` (bundled plans:
  ``maf``, ``maf_reference``, ``burn``, ``calibration``, ``stability``);
* :mod:`enginecal.doe.runners` — the registry of run kinds (``point``, ``testcell``, …):
  ``register_runner``, ``get_runner``, ``RunResult``;
* :mod:`enginecal.doe.campaign` — ``run_campaign``: any kind on the local pool or Dask, with
  resume, progress and per-run timeouts;
* :mod:`enginecal.doe.store` — the crash-safe SQLite ``RunStore``;
* :mod:`enginecal.doe.results` — reading stores: ``store_rows``, ``read_runs``.
"""
