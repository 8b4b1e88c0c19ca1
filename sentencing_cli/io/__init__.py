"""Input and output shared by every part: atomic staging of output folders, JSON with versions,
the progress display. Imports nothing from the package but :mod:`sentencing_cli.errors`."""
