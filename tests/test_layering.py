"""The architecture's layering: each layer imports only the layers before it."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "modelgen"
ORDER = ["model", "analysis", "controllers", "codegen", "verify", "rig", "tune", "cli"]
# importable from every layer
BASE = {"errors", "resources", "parallel", "plugins", "__init__", "__main__"}


def layer_of(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "modelgen" or len(parts) == 1 or parts[1] in BASE:
        return None
    return ORDER.index(parts[1]) if parts[1] in ORDER else None


def imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


SOURCES = sorted(p for p in PACKAGE.rglob("*.py") if p.parent != PACKAGE)


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_imports_only_earlier_layers(path):
    own = ORDER.index(path.relative_to(PACKAGE).parts[0])
    for module in imports(path):
        layer = layer_of(module)
        assert layer is None or layer <= own, f"{path.name} ({ORDER[own]}) imports {module}"


@pytest.mark.parametrize(
    "path",
    [p for p in SOURCES if p.relative_to(PACKAGE).parts[0] in ("codegen", "verify", "cli")],
    ids=lambda p: str(p.relative_to(PACKAGE)),
)
def test_generic_modules_import_no_controller_kind(path):
    from modelgen.controllers.registry import case_kinds

    kinds = {cls.__module__ for cls in case_kinds().values()}
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module, *(f"{node.module}.{alias.name}" for alias in node.names)]
        for module in names:
            assert module not in kinds, f"{path.name} imports the controller kind {module}"
