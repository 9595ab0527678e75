"""``python -m comanip.sweep SWEEP [options]``: the same as ``comanip sweep``."""

from __future__ import annotations

import sys

from comanip.cli.sweep import main

if __name__ == "__main__":
    sys.exit(main())
