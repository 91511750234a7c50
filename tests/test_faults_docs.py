"""docs/faults.md: every row of its tables names a test, and every test it names exists."""

from __future__ import annotations

import ast
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "faults.md"
REFERENCE = re.compile(r"(test_\w+)?::(test_\w+)")


def _test_functions_of(module: str) -> set[str]:
    tree = ast.parse((REPO / "tests" / f"{module}.py").read_text())
    return {node.name for node in tree.body if isinstance(node, ast.FunctionDef) and node.name.startswith("test_")}


def table_rows(text: str) -> list[str]:
    return [line for line in text.splitlines()
            if line.startswith("| ") and not line.startswith("|---") and "| Test |" not in line]


def references(row: str) -> list[tuple[str, str]]:
    out, module = [], None
    for match in REFERENCE.finditer(row):
        module = match.group(1) or module
        assert module is not None, f"'::{match.group(2)}' without a file before it: {row[:80]}"
        out.append((module, match.group(2)))
    return out


def test_every_fault_row_names_a_test_and_every_named_test_exists():
    text = DOC.read_text()
    fault_tables = text.split("## Fault injection")[0]          # the tables of faults and bad input
    rows = table_rows(fault_tables)
    assert len(rows) > 40
    missing_tests = [row[:60] for row in rows if "| Input |" not in row and "| Fault |" not in row
                     and not references(row)]
    assert missing_tests == []
    named = {ref for row in table_rows(text) for ref in references(row)}
    unknown = sorted(f"{m}::{t}" for m, t in named if t not in _test_functions_of(m))
    assert unknown == []
