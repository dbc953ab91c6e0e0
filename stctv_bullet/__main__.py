"""``python -m stctv_bullet``: the same as the ``stctv-bullet`` command."""

import sys

from .cli import main

sys.exit(main())
