"""Jobs that tie data, engine and report together: replay a table into a run folder, fit a model
file, and ``run`` (replay plus report), the library behind the CLI's commands."""
