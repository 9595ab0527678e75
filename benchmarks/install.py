"""What installing comanip costs: the README's two quick-start commands, in order, in one fresh clone.

    python benchmarks/install.py [--json PATH] [--repo DIR] [--keep]

Clones ``--repo`` (default: this checkout's repository, its committed HEAD) into a temporary folder and runs the
README's command 1 (fresh venv, ``pip install .``, the paper scenario) and then command 2 (``pip install -e
'.[test]'`` into the same venv, without the tests' run: that is the suite's own time), each timed separately:
wall-clock time and peak memory (the largest resident set of any process the command started, as
``/usr/bin/time`` reports it: the C++ compiler's). Targets: command 1 ≤ 4 min wall and ≤ 2.5 GB peak on the
2-core machines. Needs the package registries (pip downloads what is not cached).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import run_measured, write_json  # benchmarks/ is on sys.path when a script runs

ROOT = Path(__file__).resolve().parents[1]


def readme_command(marker: str) -> str:
    """The one-line ```bash block after ``<!-- marker -->`` in the README (as tests/test_packaging.py reads it)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(rf"<!-- {marker} -->\s*```bash\n(.+?)\n```", text, re.S)
    if m is None:
        raise SystemExit(f"README.md has no ```bash block after <!-- {marker} -->")
    return m.group(1).strip()


def timed(command: str, cwd: Path, log: Path) -> tuple[float, float, int]:
    """Run ``command`` in a shell: (wall [s], peak RSS of its processes [MB], exit code). Output goes to ``log``."""
    with open(log, "wb") as out:
        return run_measured(["bash", "-c", command], cwd=cwd, stdout=out, stderr=subprocess.STDOUT)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--repo", default=str(ROOT), help="the repository to clone (default: this checkout)")
    ap.add_argument("--keep", action="store_true", help="keep the clone and its logs (their folder is printed)")
    args = ap.parse_args(argv)

    run_cmd, test_cmd = readme_command("quickstart-run"), readme_command("quickstart-test")
    install_cmd = test_cmd.split(" && .venv/bin/python -m pytest")[0]  # command 2 without the test run
    work = Path(tempfile.mkdtemp(prefix="comanip-install-"))
    clone = work / "comanip"
    subprocess.run(["git", "clone", "--quiet", args.repo, str(clone)], check=True)
    rows = []
    for label, cmd in (("command 1 (install, paper run)", run_cmd), ("command 2 (install '.[test]')", install_cmd)):
        wall, peak, code = timed(cmd, clone, work / f"{len(rows) + 1}.log")
        rows.append({"step": label, "command": cmd, "wall_s": wall, "peak_mb": peak, "exit_code": code})
        if code != 0:
            print(f"{label} failed (exit {code}); its output: {work / f'{len(rows)}.log'}", file=sys.stderr)
            break
    print(f"{'step':<34} {'wall [s]':>9} {'peak [MB]':>10}  exit")
    for r in rows:
        print(f"{r['step']:<34} {r['wall_s']:9.1f} {r['peak_mb']:10.0f}  {r['exit_code']}")
    print(f"(peak of the children so far: {resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024:.0f} MB; "
          f"cores: {os.cpu_count()})")
    report = {
        "steps": rows,
        "command1_wall_s": rows[0]["wall_s"],
        "command1_peak_mb": rows[0]["peak_mb"],
        "command2_wall_s": rows[1]["wall_s"] if len(rows) > 1 else None,
        "command2_peak_mb": rows[1]["peak_mb"] if len(rows) > 1 else None,
        "cpu_count": os.cpu_count(),
    }
    write_json(args.json, report)
    if args.keep:
        print(f"clone and logs kept in {work}")
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if all(r["exit_code"] == 0 for r in rows) and len(rows) == 2 else 1


if __name__ == "__main__":
    sys.exit(main())
