"""Durable jobs: a queue in the database, run by local processes or a Dask cluster."""
