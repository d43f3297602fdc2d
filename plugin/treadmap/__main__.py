"""``python -m treadmap`` runs the command line."""

from treadmap.cli import main

main()
