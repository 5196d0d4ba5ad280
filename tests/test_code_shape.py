"""The shape the architecture issue asked for, kept: short functions and filters
with few parameters (a new stage or option that breaks these belongs in the core's
options objects or a function of its own)."""
from __future__ import annotations

import ast
from pathlib import Path

import meshfilters
from meshfilters.registry import all_filters

PACKAGE = Path(meshfilters.__file__).resolve().parent
#: Longest function body (lines, docstring excluded) that still reads at once.
MAX_BODY_LINES = 80
#: Most parameters a filter shows a user; the rest are fixed by measurement or derived from the scan.
MAX_FILTER_PARAMS = 8


def _body_lines(fn: ast.FunctionDef) -> int:
    body = fn.body
    if len(body) > 1 and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant):
        body = body[1:]
    return fn.end_lineno - body[0].lineno + 1


def test_no_function_in_the_package_is_longer_than_a_screen():
    long = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and _body_lines(node) > MAX_BODY_LINES:
                long.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {node.name} ({_body_lines(node)} lines)")
    assert not long, long


def test_every_filter_keeps_few_parameters():
    ours = {n: s for n, s in all_filters().items() if s.func.__module__.startswith("meshfilters.")}
    assert len(ours) >= 7
    assert {n: len(s.params) for n, s in ours.items() if len(s.params) > MAX_FILTER_PARAMS} == {}
