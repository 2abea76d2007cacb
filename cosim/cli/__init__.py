"""The ``auv-cosim`` command line (``main``); ``python -m cosim.cli`` runs it too."""

from cosim.cli.commands import main

__all__ = ["main"]
