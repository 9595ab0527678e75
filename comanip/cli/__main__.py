"""``python -m comanip.cli ...``: the same as the ``comanip`` command."""

from __future__ import annotations

import sys

from comanip.cli import main

if __name__ == "__main__":
    sys.exit(main())
