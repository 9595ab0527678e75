"""Every ```python block of README.md runs as written: each in a fresh namespace, in a temporary directory."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
_FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)


def python_blocks(text: str) -> list[tuple[int, str]]:
    """(line of the opening fence, code) of every ```python block of ``text``."""
    return [(text.count("\n", 0, m.start()) + 1, m.group(1)) for m in _FENCE.finditer(text)]


BLOCKS = python_blocks(README.read_text(encoding="utf-8"))


def test_the_block_finder_finds_multi_line_blocks_and_only_python_ones():
    text = "x\n```python\na = 1\nb = 2\n```\n```bash\nls\n```\n\n```python\nc = 3\n```\n"
    assert python_blocks(text) == [(2, "a = 1\nb = 2\n"), (10, "c = 3\n")]


def test_the_readme_has_python_blocks():
    assert BLOCKS, "README.md has no ```python block: the test below would check nothing"


@pytest.mark.parametrize(("line", "code"), BLOCKS, ids=[f"README.md:{line}" for line, _ in BLOCKS])
def test_readme_python_block_runs_as_written(line, code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"README.md (block at line {line})", "exec"), {"__name__": "__readme__"})
