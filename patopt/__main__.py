"""``python -m patopt``: the same as the ``patopt`` command."""

import sys

from .cli import main

sys.exit(main())
