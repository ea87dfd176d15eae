"""``python -m vcrn`` runs the command line."""

from vcrn.cli import main

main()
