"""`flightstack study`: many batch flights over a distribution of cases, on a Dask cluster.

- `cases`: case k of a study drawn from (profile, study seed, k) alone, a plain description, and `fly`.
- `runner`: batches of runs as Dask tasks, rows written to Parquet as they finish, resume.
- `report`: the summary table, `summary.json` and the figure.
- `command`: the command line.
"""
