"""``python -m codesign_bo`` runs the command line."""

from .cli import main

main()
