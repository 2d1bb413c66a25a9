"""Many trials (variants x seeds) on Dask distributed, and their aggregate report.

``spec`` reads and checks a sweep spec (a TOML file) up front into frozen dataclasses
and the list of trials; ``trial`` runs one trial in a worker process (train, then
optionally evaluate and the one-hour pause, each into its own recording) and
measures it; ``cluster`` hands the trials to Dask (a LocalCluster, or a scheduler's
address) and reports them as they finish; ``aggregate`` (what `softarm sweep report`
prints) measures every recording of a sweep folder with the top-level ``report.py``'s
rules and gives each measure over seeds, from the recordings alone. docs/sweep.md has
the spec format.
"""
