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

# the command line: argument parsing and printing only, all of it in the ``comanip.cli`` package (``__main__``
# modules are entry points too)
CLI_PACKAGE = "comanip.cli"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_cli(name: str) -> bool:
    return name == CLI_PACKAGE or name.startswith(CLI_PACKAGE + ".") or name.endswith(".__main__")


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
    assert {CLI_PACKAGE, "comanip.cli.run", "comanip.cli.logs"} <= names
    assert {"comanip.sim.simulate", "comanip.scenario.build", "comanip.analysis", "comanip.model.arm"} <= names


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
        f"{name} imports argparse: argument parsing belongs to the CLI package {CLI_PACKAGE}"


def test_the_checker_sees_local_and_relative_imports():
    source = ("def f():\n    from comanip.cli.run import parse_floats\n"
              "from ..cli import urdf\nfrom . import gains\nimport argparse as ap\n")
    found = imported_modules(source, "comanip.cli.x")
    assert {"comanip.cli.run", "comanip.cli.urdf", "comanip.cli.gains", "argparse"} <= found
    assert {m for m in found if _is_cli(m)} >= {"comanip.cli.run", "comanip.cli.urdf", "comanip.cli.gains"}


def _runtime_imports(path: Path) -> set[str]:
    """The comanip modules that ``path`` imports when it runs (``if TYPE_CHECKING:`` blocks left out; imports
    inside functions count: a cycle that a function-local import hides is still a cycle)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))

    class _DropTypeChecking(ast.NodeTransformer):
        def visit_If(self, node: ast.If) -> ast.AST | None:
            test = node.test
            if (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
                    isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"):
                return None
            return self.generic_visit(node)

    name = _module_name(path)
    source = ast.unparse(_DropTypeChecking().visit(tree))
    known = {_module_name(p) for p in MODULES}
    out = set()
    for m in imported_modules(source, name, is_package=path.name == "__init__.py"):
        while m and m not in known:  # `from comanip.log import read_log` is the module comanip.log
            m = m.rpartition(".")[0]
        # importing comanip.control.cycle runs comanip/control/__init__.py first: the parent packages count too
        while m:
            if m != name and not name.startswith(m + "."):
                out.add(m)
            m = m.rpartition(".")[0]
    return out


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    cycles.append(sorted(comp))
    return cycles


def test_the_cycle_finder_finds_cycles():
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert import_cycles({"a": {"b"}, "b": set(), "c": {"b"}}) == []


def test_no_import_cycle():
    graph = {_module_name(p): _runtime_imports(p) for p in MODULES}
    cycles = import_cycles(graph)
    assert not cycles, f"import cycles (move what both need into a module of its own): {cycles}"
