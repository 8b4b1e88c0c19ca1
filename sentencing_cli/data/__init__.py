"""Case tables: the schema, reading and coercing any CSV, Parquet or JSON Lines table, validation,
the causal featuriser that turns cases into ``phi``, the statutory tiers and the synthetic
generator.

Imports only :mod:`sentencing_cli.engine`-free helpers from :mod:`sentencing_cli.io` and
:mod:`sentencing_cli.errors`.
"""
