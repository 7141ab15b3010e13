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
    """rip_dash.controllers and rip_dash.sim.angles sit at the bottom of the import flow (angles
    takes ``njit`` from rip_dash.numba_start and its ahead-of-time runner from rip_dash.sim.kernel_aot,
    which import nothing from rip_dash either)."""
    root = Path(rip_dash.__file__).parent
    allowed = {"sim/angles.py": {"rip_dash.numba_start", "rip_dash.sim.kernel_aot"}}
    for name in ("controllers.py", "sim/angles.py", "numba_start.py", "sim/kernel_aot.py"):
        tree = ast.parse((root / name).read_text(encoding="utf-8"))
        imported = [
            n.module if isinstance(n, ast.ImportFrom) else a.name
            for n in ast.walk(tree)
            if isinstance(n, ast.Import | ast.ImportFrom)
            for a in n.names
        ]
        ours = [m for m in imported if m and m.startswith("rip_dash")]
        assert set(ours) <= allowed.get(name, set()), (name, imported)


#: The engine's layers, bottom first: a module imports from its own layer and those below it only
#: (README, "What is inside"). The modules beside the plant at the bottom import nothing from rip_dash.
LAYERS = (
    {"errors", "controllers", "numba_start", "display"},
    {"plant"},
    {"design"},
    {"sim"},
    {"results"},
)


def _rip_dash_imports(path: Path) -> set[str]:
    """The top-level rip_dash modules or packages a file imports (``rip_dash.sim.kernel`` gives ``sim``)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("rip_dash."):
            found.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            found |= {a.name.split(".")[1] for a in node.names if a.name.startswith("rip_dash.")}
    return found


def test_the_engine_imports_flow_one_way():
    """plant, design, sim, results: each imports only from itself and the layers below it (never the
    export, the figures, the rig, the lab, the command line or the UI)."""
    root = Path(rip_dash.__file__).parent
    below: set[str] = set()
    checked = 0
    for layer in LAYERS:
        below |= layer
        for name in sorted(layer):
            files = sorted((root / name).rglob("*.py")) if (root / name).is_dir() else [root / f"{name}.py"]
            for path in files:
                checked += 1
                assert _rip_dash_imports(path) <= below, (path.relative_to(root).as_posix(), below)
    assert checked >= 25  # the walk saw the packages
