"""``python -m jaxik.cli``: the ``jaxik`` command line."""

import sys

from . import main

sys.exit(main())
