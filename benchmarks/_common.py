"""What every benchmark records next to its figures, and how it writes its JSON."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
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


def run_measured(argv: list[str], **popen: Any) -> tuple[float, float, int]:
    """Run a command to its end: (wall time [s], peak resident memory [MB], exit code). The peak is the largest
    resident set of the command or of any process it waited for (``ru_maxrss`` of ``os.wait4``, as
    ``/usr/bin/time`` reports it); ``popen`` goes to :class:`subprocess.Popen` (cwd, stdout, ...)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, **popen)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return time.perf_counter() - t0, usage.ru_maxrss / 1024.0, proc.returncode  # ru_maxrss: KiB on Linux
