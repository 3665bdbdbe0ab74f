"""``python -m patopt``: the same as the ``patopt`` command."""

import sys

from patopt.cli import main

sys.exit(main())
