"""The layering of docs/architecture.md, enforced: a module imports only from the layers above it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src" / "labsuite"

#: Layer order (top first). A module of layer i may import labsuite modules of layers < i (and its own).
LAYERS = ["errors", "models", "fmu", "cosim", "control", "experiments", "report", "grading", "cli"]
#: Top-level helpers that every layer may import: they import the standard library and labsuite.errors only.
HELPERS = ("errors", "outputs", "processes")
#: Extra restrictions beyond the order: design math never needs the FMU or the master; report and grading
#: never simulate directly (they go through experiments).
FORBIDDEN = {
    "control.design": {"fmu", "cosim", "control.blocks"},
    "report": {"fmu", "cosim", "control.blocks"},
}


def _layer(module: str) -> str:
    parts = module.split(".")
    if parts[0] != "labsuite" or len(parts) == 1:
        return ""
    return parts[1] if parts[1] in LAYERS else "errors" if parts[1] in ("__init__",) else parts[1]


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
    return [m for m in out if m.startswith("labsuite.")]


def _modules():
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC.parent).with_suffix("")
        if len(rel.parts) == 2 and rel.parts[1] in HELPERS and rel.parts[1] not in LAYERS:
            continue  # top-level helpers: test_top_level_helpers_import_only_the_standard_library
        yield ".".join(rel.parts), path


@pytest.mark.parametrize(("module", "path"), list(_modules()), ids=lambda v: v if isinstance(v, str) else "")
def test_module_imports_only_from_layers_above(module, path):
    own = _layer(module)
    if own not in LAYERS:
        pytest.skip(f"{module} is not in a layer (top-level helper)")
    problems = []
    for imp in _imports(path):
        other = _layer(imp)
        if other in ("", "errors") or other not in LAYERS:
            continue
        if LAYERS.index(other) > LAYERS.index(own):
            problems.append(f"{module} imports {imp} (layer '{other}' is below '{own}')")
        sub = ".".join(module.split(".")[1:3])
        for scope, banned in FORBIDDEN.items():
            if sub.startswith(scope) or module.split(".")[1] == scope:
                target = ".".join(imp.split(".")[1:3])
                if any(target == b or target.startswith(b + ".") or imp.split(".")[1] == b for b in banned):
                    problems.append(f"{module} imports {imp} (forbidden for {scope})")
    assert not problems, "\n".join(problems)



@pytest.mark.parametrize("name", HELPERS)
def test_top_level_helpers_import_only_the_standard_library(name):
    import sys

    tree = ast.parse((SRC / f"{name}.py").read_text(encoding="utf-8"))
    imported = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    imported += [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module and n.level == 0]
    bad = [m for m in imported if m.split(".")[0] not in sys.stdlib_module_names | {"__future__"}
           and m != "labsuite.errors"]
    assert bad == [], f"labsuite.{name} imports {bad}"
