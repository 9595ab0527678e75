"""What every benchmark records next to its figures, and how it writes its JSON."""

from __future__ import annotations

import json
import os
import platform
import sys
from typing import Any


def machine_info() -> dict[str, Any]:
    """Versions and machine facts, so that figures from different runs can be told apart."""
    info: dict[str, Any] = {
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "processor": platform.processor(),
    }
    for name in ("numpy", "pinocchio"):
        module = sys.modules.get(name)
        if module is not None:
            info[name] = getattr(module, "__version__", "unknown")
    if hasattr(os, "getloadavg"):
        info["load_average"] = os.getloadavg()
    return info


def write_json(path: str | None, report: dict[str, Any]) -> None:
    """Write ``report`` (and the machine facts) to ``path`` as strict JSON (no NaN), if a path is given."""
    if not path:
        return
    with open(path, "w", encoding="utf-8") as fh:
        json.dump({**report, **machine_info()}, fh, indent=2, allow_nan=False)
        fh.write("\n")
