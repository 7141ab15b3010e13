"""Rules of the code base that an ast walk can check (the brief's code style)."""

from __future__ import annotations

import ast
from pathlib import Path

import rip_dash

MAX_FUNCTION_LINES = 110


def test_no_function_in_rip_dash_is_over_110_lines():
    """Every function, from its ``def`` to its last line, fits in 110 lines."""
    root = Path(rip_dash.__file__).parent
    long = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(root)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, long
    assert any(root.rglob("kernel.py"))  # the walk saw the package


def test_the_registry_and_the_angles_import_nothing_from_rip_dash():
    """rip_dash.controllers and rip_dash.angles sit at the bottom of the import flow (angles
    takes ``njit`` from rip_dash.numba_start and its ahead-of-time runner from rip_dash.kernel_aot,
    which import nothing from rip_dash either)."""
    root = Path(rip_dash.__file__).parent
    allowed = {"angles.py": {"rip_dash.numba_start", "rip_dash.kernel_aot"}}
    for name in ("controllers.py", "angles.py", "numba_start.py", "kernel_aot.py"):
        tree = ast.parse((root / name).read_text(encoding="utf-8"))
        imported = [
            n.module if isinstance(n, ast.ImportFrom) else a.name
            for n in ast.walk(tree)
            if isinstance(n, ast.Import | ast.ImportFrom)
            for a in n.names
        ]
        ours = [m for m in imported if m and m.startswith("rip_dash")]
        assert set(ours) <= allowed.get(name, set()), (name, imported)
