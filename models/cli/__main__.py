"""``python -m models.cli``: the same as the ``hhmm`` console script."""

import sys

from .main import main

sys.exit(main())
