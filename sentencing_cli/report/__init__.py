"""The report of a run folder: metrics (the paper's criterion and the field's measures), tables,
figures and their rendering to ``metrics.json``, ``report.md`` and ``report.html``."""
