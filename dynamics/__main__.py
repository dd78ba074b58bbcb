"""``python -m dynamics <subcommand>``: see :mod:`dynamics.cli`."""

import sys

from dynamics.cli import main

sys.exit(main())
