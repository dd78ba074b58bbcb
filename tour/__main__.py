"""``python -m tour``: the main job (see :mod:`tour`)."""

import sys

from tour import main

sys.exit(main())
