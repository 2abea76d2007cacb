import sys

from cosim.cli.commands import main

sys.exit(main())
