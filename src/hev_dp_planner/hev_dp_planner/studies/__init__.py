"""Many plans at once: ``sweep_spec`` (the study file), ``sweep_job`` (one job), ``sweep`` (the
``hev-sweep`` command on Dask distributed), ``sweep_report`` (tables and plots) and
``synthetic_routes`` (seeded long routes for studies and benchmarks).
"""
