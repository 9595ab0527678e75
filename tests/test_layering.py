"""The layering rule, checked on the source: domain modules never import a CLI module; argparse is CLI-only.

Every module of the ``comanip`` package is parsed with :mod:`ast` (nothing is imported), and every ``import``
and ``from … import`` in it (at module level or inside a function) is resolved to absolute module names.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import comanip

PACKAGE = Path(comanip.__file__).parent

# the command line: argument parsing and printing only (``__main__`` modules are entry points too)
CLI_MODULES = frozenset({
    "comanip.cli",
    "comanip.commands",
    "comanip.anyarm_commands",
    "comanip.control.commands",
    "comanip.log.commands",
    "comanip.sweep.commands",
})


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_cli(name: str) -> bool:
    return name in CLI_MODULES or name.endswith(".__main__")


def imported_modules(source: str, name: str, *, is_package: bool = False) -> set[str]:
    """Absolute names of the modules that module ``name`` imports (``from a import b`` counts ``a`` and ``a.b``)."""
    package = name if is_package else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            found.update(f"{mod}.{alias.name}" for alias in node.names)
    return found


def _imports_of(path: Path) -> set[str]:
    return imported_modules(path.read_text(encoding="utf-8"), _module_name(path), is_package=path.name == "__init__.py")


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_the_walk_finds_the_package():
    names = {_module_name(p) for p in MODULES}
    assert CLI_MODULES <= names, CLI_MODULES - names  # a renamed CLI module must be renamed here too
    assert {"comanip.sim.simulate", "comanip.build", "comanip.analysis", "comanip.robot"} <= names


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_domain_modules_import_no_cli_module(path):
    name = _module_name(path)
    if _is_cli(name):
        pytest.skip("a CLI module")
    bad = sorted(m for m in _imports_of(path) if _is_cli(m))
    assert not bad, f"{name} (domain) imports the CLI module(s) {bad}: move the logic it needs to a domain module"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_argparse_only_in_cli_modules(path):
    name = _module_name(path)
    if _is_cli(name):
        pytest.skip("a CLI module")
    assert not {m for m in _imports_of(path) if m == "argparse" or m.startswith("argparse.")}, \
        f"{name} imports argparse: argument parsing belongs to the CLI modules {sorted(CLI_MODULES)}"


def test_the_checker_sees_local_and_relative_imports():
    source = ("def f():\n    from comanip.commands import parse_floats\n"
              "from .. import anyarm_commands\nfrom . import commands\nimport argparse as ap\n")
    found = imported_modules(source, "comanip.control.x")
    assert {"comanip.commands", "comanip.anyarm_commands", "comanip.control.commands", "argparse"} <= found
    assert {m for m in found if _is_cli(m)} == {"comanip.commands", "comanip.anyarm_commands",
                                                "comanip.control.commands"}
