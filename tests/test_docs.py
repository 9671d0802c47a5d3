"""The docs' examples run: every ```python block of docs/*.md and README.md, the blocks of one
page in order in one fresh interpreter from the repository root (as a reader would paste them).
A block followed by "It prints" and a ```text block must print exactly that text."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
BLOCK = re.compile(r"```python\n(.*?)```(?:\s*\nIt prints\s*\n\s*```text\n(.*?)```)?", re.S)
SEPARATOR = "----- end of block -----"


def examples(page: Path) -> list[tuple[str, str]]:
    """(code, expected output or "") of each Python block of a page."""
    return BLOCK.findall(page.read_text(encoding="utf-8"))


def test_the_docs_have_examples_and_expected_outputs():
    """The pattern finds the blocks (so the test below is not vacuous)."""
    found = {page.name: examples(page) for page in PAGES}
    assert sum(len(blocks) for blocks in found.values()) >= 7
    assert any(expected for code, expected in found["policies.md"])


@pytest.mark.parametrize("page", [p for p in PAGES if examples(p)], ids=lambda p: p.name)
def test_doc_examples_run(page):
    blocks = examples(page)
    script = "".join(f"{code}\nprint({SEPARATOR!r})\n" for code, _ in blocks)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    run = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, f"{page.name}: {run.stderr[-3000:]}"
    outputs = run.stdout.split(SEPARATOR + "\n")
    assert len(outputs) == len(blocks) + 1
    for k, ((_, expected), out) in enumerate(zip(blocks, outputs)):
        if expected:
            assert out == expected, f"{page.name}, block {k + 1}"
