"""The ``auv-cosim`` command line: ``main(argv)`` runs one command and returns its exit status;
``console()`` is the installed program (``python -m cosim.cli`` runs it too).

This package's own import is light: the program's entry point catches a Ctrl-C that comes
while the command's modules are still being imported (numpy, fmpy, ...), which would otherwise
end in a traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

__all__ = ["console", "main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command (:func:`cosim.cli.commands.main`); its exit status."""
    from cosim.cli.commands import main as run

    return run(argv)


def console() -> None:
    """The ``auv-cosim`` program (:func:`cosim.cli.commands.console`); a Ctrl-C while it starts
    ends it with status 130 and one line."""
    try:
        from cosim.cli.commands import console as run
    except KeyboardInterrupt:
        sys.stderr.write("auv-cosim: interrupted by signal SIGINT while starting; nothing was written\n")
        raise SystemExit(130) from None
    run()
