"""The README's quick start, .ci/run and the console script agree with each other."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import comanip
from comanip.cli import main

ROOT = Path(__file__).resolve().parents[1]


def readme_command(marker: str) -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(rf"<!-- {marker} -->\s*```bash\n(.+?)\n```", text, re.S)
    assert m, f"README.md has no ```bash block after <!-- {marker} -->"
    lines = [ln for ln in m.group(1).splitlines() if ln.strip()]
    assert len(lines) == 1, "each quick-start step is one command"
    return lines[0]


def test_ci_runs_both_readme_commands_verbatim_in_order():
    """.ci/run is a newcomer's first hour: command 1, then command 2, in one clone, one shell, nothing between."""
    ci = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    run, test = readme_command("quickstart-run"), readme_command("quickstart-test")
    assert run in ci and test in ci, ".ci/run must hold both quick-start commands verbatim"
    i, j = ci.index(run), ci.index(test)
    assert j == i + 1, "the test command must follow the run command directly"
    assert not any("rm " in ln or ".venv" in ln for ln in ci[:i]), ".ci/run must not prepare the venv itself"


def test_quickstart_run_installs_and_runs_comanip():
    cmd = readme_command("quickstart-run")
    assert "pip install" in cmd and "comanip " in cmd


def test_version_everywhere():
    out = subprocess.run([sys.executable, "-m", "comanip.cli", "--version"], capture_output=True, text=True)
    assert out.stdout.strip() == f"comanip {comanip.__version__}"
    assert f'__version__ = "{comanip.__version__}"' in (ROOT / "comanip" / "__init__.py").read_text()
    assert f'\nversion = "{comanip.__version__}"' in (ROOT / "pyproject.toml").read_text()


def test_check_prints_the_penducobot(capsys):
    assert main(["check"]) == 0
    out = capsys.readouterr().out
    assert "active theta; passive phi" in out and "stable" in out


def test_check_reports_errors_without_traceback(capsys, tmp_path):
    assert main(["check", str(tmp_path / "missing.urdf")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("comanip: error: URDF file not found") and "Traceback" not in err
    assert main(["check", "--passive", "nope"]) == 2
    assert "valid joint names are: 'theta', 'phi'" in capsys.readouterr().err


def test_changelog_follows_keep_a_changelog():
    text = (ROOT / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in text and "keepachangelog.com" in text


def test_every_public_name_resolves():
    for name in comanip.__all__:
        assert getattr(comanip, name) is not None, name
    assert comanip.PlanarArm.__module__ == "comanip.model.arm"


def test_readme_layout_names_every_module_example_and_benchmark():
    """The README's layout tree lists each file of comanip/, examples/ and benchmarks/ (by name or stem)."""
    text = (ROOT / "README.md").read_text()
    tree = text[text.index("## Layout"):]
    tree = tree[: tree.index("```", tree.index("```") + 3)]
    words = set(re.findall(r"[\w.]+", tree))
    missing = []
    for folder in ("comanip", "examples", "benchmarks"):
        for path in (ROOT / folder).rglob("*"):
            if path.is_dir() or "__pycache__" in path.parts or path.suffix in {".so", ".typed"}:
                continue
            if path.name == "__init__.py":
                continue
            if path.name not in words and path.stem not in words:
                missing.append(str(path.relative_to(ROOT)))
    assert not missing, f"README's layout tree misses {missing}"
