"""The ``auv-cosim`` command line: ``main(argv)`` runs one command and returns its exit status;
``console()`` is the installed program (``python -m cosim.cli`` runs it too)."""

from cosim.cli.commands import console, main

__all__ = ["console", "main"]
