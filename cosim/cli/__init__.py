"""The ``auv-cosim`` command line: ``main(argv)`` runs one command and returns its exit status;
``console()`` is the installed program (``python -m cosim.cli`` runs it too).

A Ctrl-C while the program's modules are still being imported (numpy, fmpy, the commands: the
first half second of a command) ends it with status 130 and one line, not a traceback.
"""

import sys

try:
    from cosim.cli.commands import console, main
except KeyboardInterrupt:
    sys.stderr.write("auv-cosim: interrupted by signal SIGINT while starting; nothing was written\n")
    raise SystemExit(130) from None

__all__ = ["console", "main"]
