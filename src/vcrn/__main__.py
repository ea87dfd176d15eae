"""``python -m vcrn`` runs the command line."""

from vcrn.cli.app import main

main()
