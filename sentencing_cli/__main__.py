"""``python -m sentencing_cli`` runs the command line."""

from sentencing_cli.cli import main

main()
